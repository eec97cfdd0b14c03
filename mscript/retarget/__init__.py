"""Retargeting: a human demonstration onto a robot (paper section 3).

``Demo --normalize--> LimbTargets --IK--> JointPath``

>>> from mscript.demos import read_demo                      # doctest: +SKIP
>>> path = retarget(read_demo("wave.bvh"), "g1")             # doctest: +SKIP
>>> path.q.shape                                             # doctest: +SKIP
(187, 29)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Sequence

from mscript.errors import MscriptError, did_you_mean
from mscript.retarget.cache import Cache, cache_key
from mscript.retarget.normalize import ArmTargets, LimbTargets, normalize
from mscript.retarget.path import JointPath
from mscript.robots.profile import LIMBS

if TYPE_CHECKING:  # pragma: no cover
    from mscript.demos.types import Demo
    from mscript.retarget.ik import RetargetOptions
    from mscript.robots import Robot

__all__ = ["retarget", "normalize", "solve", "JointPath", "LimbTargets", "ArmTargets",
           "RetargetOptions", "Cache", "LIMBS", "USING"]

# The solver (mscript.retarget.ik: Pinocchio, scipy) is imported only when it
# is used: reading a cached path needs only JointPath and the cache.
_LAZY = {"RetargetOptions": "mscript.retarget.ik", "solve": "mscript.retarget.ik"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: What ``--using`` (and ``using`` in scripts) accepts -> limbs.
USING: dict[str, tuple[str, ...]] = {
    "left arm": ("left_arm",),
    "right arm": ("right_arm",),
    "both arms": ("left_arm", "right_arm"),
    "upper body": ("left_arm", "right_arm", "head", "torso"),
}


def limbs_for(using: str) -> tuple[str, ...]:
    """The limbs a ``using`` phrase names; :class:`MscriptError` with a hint otherwise."""
    key = " ".join(using.lower().replace("_", " ").split())
    if key not in USING:
        raise MscriptError(f"unknown limb choice '{using}' (expected one of: {', '.join(USING)})",
                           hint=did_you_mean(key, USING))
    return USING[key]


def retarget(demo: "Demo", robot: "Robot | str", limbs: Sequence[str] = LIMBS,
             options: "RetargetOptions | None" = None, *,
             progress: Callable[[int, int], None] | None = None,
             cache: "Cache | None" = None) -> JointPath:
    """Retarget ``demo`` onto ``robot`` with the given limbs.

    Args:
        demo: the demonstration (any reader's output).
        robot: a :class:`Robot` or a robot name / profile path for
            :func:`~mscript.robots.load_robot`.
        limbs: which of ``left_arm``, ``right_arm``, ``head``, ``torso`` to
            drive; the other joints stay at the standing posture.
        options: IK settings (default :class:`RetargetOptions`).
        progress: called as ``progress(done, total)`` while solving.
        cache: where to look up and store the result; None computes afresh.
    """
    from mscript.retarget.ik import RetargetOptions, solve
    from mscript.robots import Robot, load_robot

    if not isinstance(robot, Robot):
        robot = load_robot(robot)
    options = options or RetargetOptions()
    for limb in limbs:
        if limb not in LIMBS:
            raise MscriptError(f"unknown limb '{limb}'", hint=did_you_mean(limb, LIMBS))
    limbs = tuple(l for l in LIMBS if l in limbs)
    key = None
    if cache is not None:
        key = cache_key(demo, robot, limbs, options)
        hit = cache.get(key)
        if hit is not None:
            if progress is not None:
                progress(1, 1)
            return hit
    path = solve(normalize(demo), robot, limbs, options, progress)
    if cache is not None and key is not None:
        cache.put(key, path)
    return path
