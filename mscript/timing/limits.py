"""The :class:`Limits` value: the kinematic limits a timed motion must respect.

Pure numpy; importing it does not import toppra or ruckig.

>>> import numpy as np
>>> lim = Limits(("a", "b"), np.array([-1.0, -2.0]), np.array([1.0, 2.0]),
...              np.array([2.0, 6.0]), np.array([10.0, 30.0]), np.array([100.0, 300.0]))
>>> lim.n_joints, float(lim.with_velocity_scale(0.5).v_max[1])
(2, 3.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mscript.errors import MscriptError

__all__ = ["Limits"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Limits:
    """Per-joint kinematic limits, SI units. Arrays are ``(n_joints,)``, read-only.

    Attributes:
        joint_names: ``(n_joints,)`` URDF joint names, in the robot's order.
        q_min, q_max: position limits, rad (``q_min <= q_max``).
        v_max: velocity limits, rad/s (> 0); symmetric, ``|qd| <= v_max``.
        a_max: acceleration limits, rad/s^2 (> 0); ``|qdd| <= a_max``.
        j_max: jerk limits, rad/s^3 (> 0); ``|qddd| <= j_max``.
        velocity_scale: the factor already applied to ``v_max`` (1 = the
            robot's content-playback limits), kept for messages and metadata.
    """

    joint_names: tuple[str, ...]
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    velocity_scale: float = 1.0

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.joint_names)
        object.__setattr__(self, "joint_names", names)
        n = len(names)
        for field_name in ("q_min", "q_max", "v_max", "a_max", "j_max"):
            try:
                arr = _frozen(getattr(self, field_name))
            except (TypeError, ValueError) as exc:
                raise MscriptError(f"limits: {field_name} is not an array of numbers ({exc})") from None
            if arr.shape != (n,):
                raise MscriptError(f"limits: {field_name} has shape {arr.shape}, expected ({n},) "
                                   f"(one value per joint)")
            if not np.all(np.isfinite(arr)):
                bad = names[int(np.flatnonzero(~np.isfinite(arr))[0])]
                raise MscriptError(f"limits: {field_name} of joint '{bad}' is not a finite number")
            if field_name in ("v_max", "a_max", "j_max") and np.any(arr <= 0):
                bad = names[int(np.flatnonzero(arr <= 0)[0])]
                raise MscriptError(f"limits: {field_name} of joint '{bad}' must be more than 0, "
                                   f"got {float(arr[names.index(bad)]):g}")
            object.__setattr__(self, field_name, arr)
        if np.any(self.q_min > self.q_max):
            bad = int(np.flatnonzero(self.q_min > self.q_max)[0])
            raise MscriptError(f"limits: joint '{names[bad]}' has q_min {self.q_min[bad]:g} > "
                               f"q_max {self.q_max[bad]:g}")
        if not (math.isfinite(self.velocity_scale) and self.velocity_scale > 0):
            raise MscriptError(f"limits: velocity_scale must be more than 0, got {self.velocity_scale}")

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @classmethod
    def from_robot(cls, robot, velocity_scale: float = 1.0) -> "Limits":
        """The limits of a :class:`~mscript.robots.Robot`.

        Args:
            robot: a ``Robot`` (``joint_names``, ``lower``, ``upper``,
                ``velocity`` (content-playback limits, rad/s),
                ``acceleration``, ``jerk``).
            velocity_scale: ``--velocity-scale`` as a fraction in (0, 1]
                (``80%`` is 0.8); multiplies the velocity limits only.

        Acceleration and jerk are left as they are: they stand for what the
        actuators and the structure tolerate (torque, vibration), which does
        not change with how fast the user wants the content to play, and
        scaling them too would slow down every start and stop by
        ``1/sqrt(scale)`` for no safety gain. ``velocity_scale`` above 1 would
        exceed the robot's content-playback limits and is refused.
        """
        _check_scale(velocity_scale)
        return cls(
            joint_names=tuple(robot.joint_names),
            q_min=np.asarray(robot.lower, dtype=np.float64),
            q_max=np.asarray(robot.upper, dtype=np.float64),
            v_max=np.asarray(robot.velocity, dtype=np.float64) * float(velocity_scale),
            a_max=np.asarray(robot.acceleration, dtype=np.float64),
            j_max=np.asarray(robot.jerk, dtype=np.float64),
            velocity_scale=float(velocity_scale),
        )

    def with_velocity_scale(self, velocity_scale: float) -> "Limits":
        """These limits with ``v_max`` multiplied by ``velocity_scale`` in (0, 1]."""
        _check_scale(velocity_scale)
        return Limits(self.joint_names, self.q_min, self.q_max, self.v_max * velocity_scale,
                      self.a_max, self.j_max, self.velocity_scale * float(velocity_scale))

    def scaled(self, factor: float) -> "Limits":
        """``v_max`` and ``a_max`` multiplied by ``factor`` (jerk and positions kept):
        the margin the path stage plans with, see :mod:`mscript.timing.parameterize`."""
        return Limits(self.joint_names, self.q_min, self.q_max, self.v_max * factor,
                      self.a_max * factor, self.j_max, self.velocity_scale)

    def index(self, name: str) -> int:
        """Index of joint ``name``; :class:`MscriptError` with a hint if unknown."""
        from mscript.errors import did_you_mean

        try:
            return self.joint_names.index(name)
        except ValueError:
            raise MscriptError(f"no joint '{name}' in the limits",
                               hint=did_you_mean(name, self.joint_names)) from None


def _check_scale(velocity_scale: float) -> None:
    try:
        ok = math.isfinite(velocity_scale) and 0 < velocity_scale <= 1
    except TypeError:
        ok = False
    if not ok:
        raise MscriptError(f"velocity scale must be more than 0% and at most 100%, got {velocity_scale!r}",
                           hint="e.g. --velocity-scale 80% plays the motion at most at 80% of the "
                                "robot's velocity limits")
