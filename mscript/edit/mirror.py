r"""Mirror: left and right exchanged by the sagittal reflection of every target.

With :math:`S = \mathrm{diag}(1, -1, 1)` (body-frame y -> -y):

* the new left arm is the old right arm reflected, and the other way round:
  :math:`w_{left}' = S\,w_{right}`, :math:`e_{left}' = S\,e_{right}` (wrist
  and elbow relative to the shoulder, so shoulder moves to shoulder);
* head and torso rotations are conjugated, :math:`R' = S R S` (still a
  rotation; a head turned left now turns right, a tilt to the left tilts
  right, a nod stays a nod);
* the demonstrator's segment lengths swap sides with their arms.

Every operation is a sign flip or a swap, so ``mirror(mirror(t)) == t``
bit for bit. ``body`` (the demonstrator's body frame in world coordinates,
which no robot stage uses) is kept as it is: a mirrored frame would be
left-handed, and the world has no preferred mirror plane.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Sequence

import numpy as np

from mscript.errors import Span
from mscript.edit._common import Edited, readonly
from mscript.retarget.normalize import LimbTargets

__all__ = ["mirror", "mirror_limbs"]

#: Sign pattern of S v (per component) and of S R S (per matrix entry).
_VEC = np.array([1.0, -1.0, 1.0])
_MAT = np.outer(_VEC, _VEC)


def mirror_limbs(limbs: Sequence[str]) -> tuple[str, ...]:
    """The limbs that perform a mirrored motion: ``left_arm`` <-> ``right_arm``, others kept.

    >>> mirror_limbs(("left_arm", "head"))
    ('right_arm', 'head')
    """
    swap = {"left_arm": "right_arm", "right_arm": "left_arm"}
    return tuple(swap.get(l, l) for l in limbs)


def mirror(targets: LimbTargets, *, span: Span | None = None) -> Edited:
    """Left and right exchanged, every target reflected in the sagittal plane.

    Returns :class:`~mscript.edit.Edited` ``(targets, ())``: a reflection of
    a reachable motion is reachable, so there are no warnings here (joint
    limits of an asymmetric robot show up after IK, see
    :func:`~mscript.edit.limit_warnings`). ``span`` is accepted for a uniform API.

    >>> from mscript.edit._doc import example_targets
    >>> m, _ = mirror(example_targets())
    >>> m.arms["right"].wrist[0].tolist(), m.arms["left"].wrist[0].tolist()
    ([1.0, -0.0, 0.0], [0.0, -0.0, -1.0])
    """
    del span
    arms = {}
    for side, other in (("left", "right"), ("right", "left")):
        src = targets.arms[other]
        arms[side] = dataclasses.replace(src, wrist=readonly(src.wrist * _VEC), elbow=readonly(src.elbow * _VEC))
    lengths = dict(targets.arm_lengths)
    lengths = {"left": lengths["right"], "right": lengths["left"]}
    out = dataclasses.replace(
        targets, arms=MappingProxyType(arms), torso=readonly(targets.torso * _MAT),
        head=readonly(targets.head * _MAT), arm_lengths=MappingProxyType(lengths))
    return Edited(out, ())
