r"""Direction transformation (paper section 4.2, eqs. 5-9): turn an arm motion about its shoulder.

The targets are in the body frame (x forward, y left, z up) with the
shoulder at the origin, so "about the axis through the shoulder" is a plain
rotation matrix :math:`R_{trans}` applied to every target vector.

**Wrist** (eq. 5): :math:`P_{wrist}^{rotated} = R_{trans} P_{wrist}`.
Wrist orientations (eq. 6, :math:`R_{wrist}^{rotated} = R_{trans} R_{wrist}`)
are not stored in :class:`~mscript.retarget.LimbTargets` (the robot's wrist
point depends on shoulder and elbow only); they enter through the elbow.

**Elbow** (eqs. 7-9). The paper recovers the elbow from the wrist frame:
:math:`P_{elbow} = P_{wrist} - R_{wrist} P^0_{elbow}` (eq. 2, with the
constant forearm vector :math:`P^0_{elbow}` of eq. 1). After the rotation,

.. math::

    P_{elbow}^{rotated} = P_{wrist}^{rotated} - R_{wrist}^{rotated} P^0_{elbow}
                        = R_{trans} P_{wrist} - R_{trans} R_{wrist} P^0_{elbow}
                        = R_{trans} (P_{wrist} - R_{wrist} P^0_{elbow})
                        = R_{trans} P_{elbow}.

So for targets that store the elbow position, eqs. 7-9 reduce to rotating
the elbow about the same axis, which is what :func:`rotate` does. Upper-arm
and forearm lengths and the distance of the wrist from the shoulder are
unchanged, so a rotated motion is as reachable as the original (joint limits
may still bind; see :func:`~mscript.edit.limit_warnings`).

**Conventions.** A positive angle turns counter-clockwise when looking down
the axis from its positive end (right-hand rule). For ``z`` (the default,
the body's vertical) that is counter-clockwise *seen from above*: a forward
reach turns towards the robot's left. For ``y`` (left) a positive angle
lowers a forward reach (forward turns towards down); for ``x`` (forward) a
positive angle lifts the left side (left turns towards up).

**Both arms.** By default both arms turn by the *same* rotation: the whole
gesture turns, as if the performer addressed someone standing at another
bearing (``rotate 30deg`` turns a two-hand wave to the left). This keeps
``mirror`` and ``rotate`` simply related, ``mirror(rotate(t, a)) ==
rotate(mirror(t), -a)`` for ``z``. With ``symmetric=True`` the right arm gets
the mirror image :math:`S R S` (``S = diag(1, -1, 1)``), so a positive ``z``
angle opens both arms outward (left arm to the left, right arm to the right).

Head and torso, when named in ``limbs``, turn with the arms:
:math:`R_{head}' = R_{trans} R_{head}` (their frames are expressed relative
to the pelvis in the same axes).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from mscript.errors import MscriptError, Span
from mscript.edit._common import ARM_LIMBS, Edited, check_limbs, readonly, with_arms
from mscript.retarget.normalize import LimbTargets

__all__ = ["rotation_matrix", "rotate", "MIRROR_S"]

#: The sagittal reflection (body-frame y -> -y).
MIRROR_S = np.diag([1.0, -1.0, 1.0])
MIRROR_S.setflags(write=False)

_AXES = {"x": 0, "y": 1, "z": 2}


def rotation_matrix(angle_rad: float, axis: str | Sequence[float] = "z") -> np.ndarray:
    """``(3, 3)`` rotation by ``angle_rad`` (radians, right-hand rule) about a body-frame axis.

    ``axis`` is ``"x"`` (forward), ``"y"`` (left), ``"z"`` (up) or any
    ``(3,)`` direction (normalized here).

    >>> rotation_matrix(np.pi / 2, "z").round(12) @ [1.0, 0.0, 0.0]   # forward turns to the left
    array([0., 1., 0.])
    """
    if isinstance(axis, str):
        key = axis.lower()
        if key not in _AXES:
            raise MscriptError(f"unknown rotation axis '{axis}' (expected x, y or z)")
        k = np.zeros(3)
        k[_AXES[key]] = 1.0
    else:
        k = np.asarray(axis, dtype=float).reshape(3)
        norm = np.linalg.norm(k)
        if not np.isfinite(norm) or norm < 1e-12:
            raise MscriptError(f"a rotation axis must be a non-zero direction, got {tuple(k)}")
        k = k / norm
    angle = float(angle_rad)
    if not np.isfinite(angle):
        raise MscriptError(f"a rotation angle must be finite, got {angle_rad}")
    c, s = np.cos(angle), np.sin(angle)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    # Rodrigues; for a coordinate axis this is the textbook matrix with exact zeros and ones.
    return c * np.eye(3) + s * K + (1.0 - c) * np.outer(k, k)


def rotate(targets: LimbTargets, angle_rad: float, axis: str | Sequence[float] = "z",
           limbs: Sequence[str] = ARM_LIMBS, *, symmetric: bool = False,
           span: Span | None = None) -> Edited:
    """Direction transformation (paper eqs. 5-9) of the named limbs; see the module docstring.

    Args:
        targets: the normalized demonstration (not modified).
        angle_rad: radians; positive = counter-clockwise seen from the
            axis' positive end (for ``z``: from above, towards the left).
        axis: ``"x"``, ``"y"``, ``"z"`` or a ``(3,)`` body-frame direction
            through the shoulder.
        limbs: which of ``left_arm``, ``right_arm``, ``head``, ``torso`` turn.
        symmetric: the right arm (and nothing else) gets the mirrored
            rotation ``S R S`` instead of ``R``.
        span: where the transform is written, for warnings.

    Returns:
        :class:`~mscript.edit.Edited` ``(targets, warnings)``. Rotation keeps
        every distance, so there is nothing to clamp here: ``warnings`` is
        empty; joint limits are reported after IK by
        :func:`~mscript.edit.limit_warnings`.

    >>> from mscript.edit._doc import example_targets
    >>> t = example_targets()                        # left wrist straight forward
    >>> r, warnings = rotate(t, np.radians(90))
    >>> r.arms["left"].wrist[0].round(6).tolist(), warnings
    ([0.0, 1.0, 0.0], ())
    """
    limbs = check_limbs(limbs, span=span)
    R = rotation_matrix(angle_rad, axis)
    arms = {}
    for limb in limbs:
        if not limb.endswith("_arm"):
            continue
        side = limb[: -len("_arm")]
        Rs = MIRROR_S @ R @ MIRROR_S if (symmetric and side == "right") else R
        arm = targets.arms[side]
        # row vectors: v' = R v  <=>  V' = V R^T
        arms[side] = (arm.wrist @ Rs.T, arm.elbow @ Rs.T)
    fields = {}
    for limb in ("head", "torso"):
        if limb in limbs:
            fields[limb] = readonly(np.einsum("ij,njk->nik", R, getattr(targets, limb)))
    return Edited(with_arms(targets, arms, **fields), ())
