"""Playing a trajectory on a robot at its control rate (the embedding API).

>>> import mscript                                                  # doctest: +SKIP
>>> from mscript.player import Player                               # doctest: +SKIP
>>> traj = mscript.Interpreter(rate=500).run_file("welcome.motion")  # doctest: +SKIP
>>> player = Player(traj, robot)                                    # doctest: +SKIP
>>> player.run(send_to_robot)      # send_to_robot(t, q, qd, qdd)    # doctest: +SKIP

A :class:`Player` hands out one joint state ``(q, qd, qdd)`` per control
cycle. At any cycle it can be :meth:`~Player.retarget`\\ ed to a new goal
posture or a new trajectory: it goes on from the state it is in with
ruckig's jerk-limited online generator, so the command never jumps and
stays within the velocity, acceleration and jerk limits. The stepping
itself lives in :mod:`mscript.timing.stream`; see there for the details.
"""

from __future__ import annotations

import time as _time
from typing import Callable

import numpy as np

from mscript.errors import MscriptError
from mscript.timing.limits import Limits
from mscript.timing.stream import Stream
from mscript.timing.trajectory import Trajectory

__all__ = ["Player"]


def _limits_of(trajectory: Trajectory, limits) -> Limits:
    if isinstance(limits, Limits):
        return limits
    if limits is not None and hasattr(limits, "jerk") and hasattr(limits, "joint_names"):
        return Limits.from_robot(limits)  # a Robot
    if limits is None:
        lim = trajectory.meta.get("limits")
        if not lim:
            raise MscriptError("this trajectory carries no limits; give them: Player(traj, Limits.from_robot(robot))")
        return Limits(trajectory.joint_names, lim["position_lower"], lim["position_upper"], lim["velocity"],
                      lim["acceleration"], lim["jerk"])
    raise MscriptError(f"the player needs Limits or a Robot, not {type(limits).__name__}")


class Player:
    """Streams a trajectory at the control rate; retargetable mid-motion.

    Args:
        trajectory: a :class:`~mscript.timing.Trajectory` (from
            :meth:`mscript.Interpreter.run_file` at the control rate).
        limits: :class:`~mscript.timing.Limits`, or a ``Robot`` (its limits),
            or None for the limits recorded in the trajectory's metadata
            (those it was validated against, velocity scale included).
        rate: the control rate, Hz; None uses the trajectory's (they must be
            equal: make the trajectory at the control rate).
        start: the robot's ``(q, qd, qdd)`` if it is not at the trajectory's
            first posture: the player first moves there, jerk-limited.

    Attributes:
        dt: the control period, s. ``cycle``: cycles stepped. ``time``: s.
        joint_names: the joints of ``q``, in order.
    """

    def __init__(self, trajectory: Trajectory, limits=None, rate: float | None = None, *,
                 start: tuple | None = None) -> None:
        self.limits = _limits_of(trajectory, limits)
        self._stream = Stream(trajectory, self.limits, rate, start)
        self.rate = self._stream.rate
        self.dt = self._stream.dt
        self.joint_names = self.limits.joint_names

    @property
    def cycle(self) -> int:
        return self._stream.cycle

    @property
    def time(self) -> float:
        return self._stream.time

    @property
    def done(self) -> bool:
        """The motion has ended and the robot holds its last posture at rest."""
        return self._stream.done

    @property
    def phase(self) -> str:
        """``follow`` (on a trajectory), ``transition`` (after a retarget) or ``hold``."""
        return self._stream.phase

    @property
    def trajectory(self) -> Trajectory:
        """The trajectory being followed (the last one given)."""
        return self._stream.trajectory

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the current ``(q, qd, qdd)``."""
        s = self._stream
        return s.q.copy(), s.qd.copy(), s.qdd.copy()

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control cycle: the ``(q, qd, qdd)`` to command for its end.

        The arrays are reused every cycle (no allocation): copy to keep.
        """
        return self._stream.step()

    def retarget(self, goal) -> None:
        """From now on go to ``goal`` without a jump: a posture ``(n_joints,)``,
        a ``{joint_name: q}`` mapping, or a new :class:`Trajectory` (moved to,
        then followed)."""
        self._stream.retarget(goal)

    def run(self, callback: Callable[[float, np.ndarray, np.ndarray, np.ndarray], object],
            cycles: int | None = None, *, realtime: bool = False) -> int:
        """Step and call ``callback(t, q, qd, qdd)`` every cycle.

        Runs ``cycles`` cycles, or until the motion is done when None; stops
        early when the callback returns ``False``. The callback may call
        :meth:`retarget`. With ``realtime`` each cycle waits for its slot of
        the wall clock (``time.perf_counter``). Returns the cycles run.
        """
        step, dt = self._stream.step, self.dt
        n = 0
        t0 = _time.perf_counter()
        while cycles is None or n < cycles:
            if cycles is None and self._stream.done:
                break
            q, qd, qdd = step()
            n += 1
            if realtime:
                wait = t0 + n * dt - _time.perf_counter()
                if wait > 0:
                    _time.sleep(wait)
            if callback(self._stream.time, q, qd, qdd) is False:
                break
        return n
