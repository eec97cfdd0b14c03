"""Streaming a trajectory at the control rate, retargetable mid-motion.

The ruckig part of :class:`mscript.player.Player` (only ``mscript.timing``
imports ruckig). A :class:`Stream` hands out one joint state per control
cycle and can be sent, at any cycle, to a new goal posture or onto a new
trajectory; it then continues from the state it is in (position, velocity
and acceleration) with ruckig's online generator, under the velocity,
acceleration and jerk limits, so the commanded motion never jumps.

Two phases:

``follow``
    on a trajectory: cycle ``k`` hands out sample ``k``. A
    :class:`~mscript.timing.Trajectory` made by :mod:`mscript.timing.sample`
    is already ruckig's own output at this rate (every sample the exact
    state of the previous cycle's jerk-limited profile) and has passed
    validation, so its samples are handed out as they are. (Asking ruckig
    to reach sample ``k+1`` in exactly one cycle does not work: those steps
    are exactly time-optimal, bang-bang in jerk, and ruckig's synchronised
    solution misses them by rounding and falls back to a profile ten times
    longer, lagging the motion by tenths of a radian.)
``transition``
    after :meth:`Stream.retarget`: ruckig's online mode, every cycle
    ``Ruckig.update`` from the current state toward the target (a goal
    posture at rest, or the first sample of the new trajectory, after which
    the stream follows that trajectory).

No numpy array is allocated per cycle: the samples are kept as Python
lists and copied into three reused arrays.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from mscript.errors import MscriptError
from mscript.timing.limits import Limits
from mscript.timing.trajectory import Trajectory

__all__ = ["Stream", "RATE_TOLERANCE"]

#: Relative difference between the stream's rate and a trajectory's rate
#: below which they count as equal.
RATE_TOLERANCE = 1e-9

#: Transitions that take longer than this are refused (a bug or absurd limits).
_MAX_TRANSITION_S = 600.0

_FOLLOW, _TRANSITION, _HOLD = "follow", "transition", "hold"


class Stream:
    """One joint state per control cycle; see the module documentation.

    Args:
        trajectory: what to stream first; sampled at ``rate``.
        limits: the hard limits (:class:`~mscript.timing.Limits`), in the
            trajectory's joint order.
        rate: the control rate, Hz; None uses the trajectory's rate. It must
            equal the trajectory's rate (run the script at the control rate:
            ``Interpreter(rate=...)``).
        start: ``(q, qd, qdd)`` the robot is in, if not the trajectory's
            first sample: then the stream starts with a transition to it.
    """

    def __init__(self, trajectory: Trajectory, limits: Limits, rate: float | None = None,
                 start: tuple | None = None) -> None:
        import ruckig

        self._ruckig = ruckig
        if not isinstance(limits, Limits):
            raise MscriptError(f"the player needs Limits, not {type(limits).__name__}",
                               hint="Limits.from_robot(robot) or Limits.from_robot(robot, velocity_scale)")
        self.limits = limits
        n = limits.n_joints
        rate = float(trajectory.rate if rate is None else rate)
        if not (math.isfinite(rate) and rate > 0):
            raise MscriptError(f"the control rate must be more than 0 Hz, not {rate!r}")
        self.rate = rate
        self.dt = 1.0 / rate
        self.n = n
        self._otg = ruckig.Ruckig(n, self.dt)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)
        self._inp.max_velocity = limits.v_max.tolist()
        self._inp.max_acceleration = limits.a_max.tolist()
        self._inp.max_jerk = limits.j_max.tolist()
        self._ok = (ruckig.Result.Working, ruckig.Result.Finished)
        self._finished = ruckig.Result.Finished
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.qdd = np.zeros(n)
        self.cycle = 0
        self.phase = _FOLLOW
        self.transition_time = 0.0
        self._load(trajectory)
        P, V, A = self._P, self._V, self._A
        self._set_state(P[0], V[0], A[0])
        if start is not None:
            q0, v0, a0 = (self._vector(x, "start state") for x in start)
            self._check_inside(q0, "start posture")
            self._set_state(q0.tolist(), v0.tolist(), a0.tolist())
            self._begin_transition(P[0], V[0], A[0], then_follow=True)

    # -- loading
    def _vector(self, x, what: str) -> np.ndarray:
        a = np.asarray(x, dtype=np.float64)
        if a.shape != (self.n,):
            raise MscriptError(f"the {what} has shape {a.shape}, expected ({self.n},) "
                               f"(one value per joint of the limits)")
        if not np.all(np.isfinite(a)):
            raise MscriptError(f"the {what} has a value that is not a finite number")
        return a

    def _check_inside(self, q: np.ndarray, what: str) -> None:
        tol = 1e-9
        bad = np.flatnonzero((q < self.limits.q_min - tol) | (q > self.limits.q_max + tol))
        if bad.size:
            j = int(bad[0])
            raise MscriptError(f"the {what} puts joint '{self.limits.joint_names[j]}' at {q[j]:.4f} rad, "
                               f"outside its limits [{self.limits.q_min[j]:.4f}, {self.limits.q_max[j]:.4f}]")

    def _load(self, traj: Trajectory) -> None:
        if tuple(traj.joint_names) != tuple(self.limits.joint_names):
            raise MscriptError("the trajectory's joints are not those of the limits",
                               hint="make the limits from the robot the trajectory was made for")
        if traj.n_samples == 0:
            raise MscriptError("the trajectory is empty")
        if abs(float(traj.rate) - self.rate) > RATE_TOLERANCE * self.rate:
            raise MscriptError(f"the trajectory is sampled at {traj.rate:g} Hz, the player runs at "
                               f"{self.rate:g} Hz",
                               hint=f"run the script at the control rate: Interpreter(rate={self.rate:g})")
        self.trajectory = traj
        self._P = np.asarray(traj.q, dtype=np.float64).tolist()
        self._V = np.asarray(traj.qd, dtype=np.float64).tolist()
        self._A = np.asarray(traj.qdd, dtype=np.float64).tolist()
        self._m = len(self._P)
        self._k = 0

    def _set_state(self, p: Sequence[float], v: Sequence[float], a: Sequence[float]) -> None:
        self.q[:] = p
        self.qd[:] = v
        self.qdd[:] = a

    def _begin_transition(self, p, v, a, then_follow: bool) -> None:
        inp = self._inp
        inp.current_position = self.q.tolist()
        inp.current_velocity = self.qd.tolist()
        inp.current_acceleration = self.qdd.tolist()
        inp.target_position = list(p)
        inp.target_velocity = list(v)
        inp.target_acceleration = list(a)
        inp.minimum_duration = None
        self._then_follow = then_follow
        self.phase = _TRANSITION
        self.transition_time = 0.0

    # -- the public part
    @property
    def done(self) -> bool:
        """True once the motion has ended and the robot is at rest (holding)."""
        return self.phase == _HOLD

    @property
    def time(self) -> float:
        """Seconds since the stream started (``cycle * dt``)."""
        return self.cycle * self.dt

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one control cycle; the state the robot must be in at its end.

        Returns the stream's own ``(q, qd, qdd)`` arrays, updated in place
        every cycle (copy them to keep them).
        """
        self.cycle += 1
        phase = self.phase
        if phase == _FOLLOW:
            k = self._k + 1
            if k < self._m:
                self._k = k
                self.q[:] = self._P[k]
                self.qd[:] = self._V[k]
                self.qdd[:] = self._A[k]
                return self.q, self.qd, self.qdd
            if any(self._V[-1]) or any(self._A[-1]):  # a trajectory that does not end at rest
                self._begin_transition(self._P[-1], [0.0] * self.n, [0.0] * self.n, then_follow=False)
                phase = _TRANSITION
            else:
                self.phase = _HOLD
                return self.q, self.qd, self.qdd
        if phase == _TRANSITION:
            out = self._out
            result = self._otg.update(self._inp, out)
            if result not in self._ok:
                raise MscriptError(f"the player cannot continue: ruckig returned {result} at "
                                   f"{self.time:.3f} s")
            out.pass_to_input(self._inp)
            self.q[:] = out.new_position
            self.qd[:] = out.new_velocity
            self.qdd[:] = out.new_acceleration
            self.transition_time += self.dt
            if result == self._finished:
                if self._then_follow:
                    self.phase = _FOLLOW
                    self._k = 0
                    # ruckig reports the target state itself: the first sample
                    self.q[:] = self._P[0]
                    self.qd[:] = self._V[0]
                    self.qdd[:] = self._A[0]
                else:
                    self.phase = _HOLD
            elif self.transition_time > _MAX_TRANSITION_S:
                raise MscriptError(f"the player's transition did not end within {_MAX_TRANSITION_S:g} s")
        return self.q, self.qd, self.qdd

    def retarget(self, goal) -> None:
        """Go on from the current state to ``goal`` without a jump.

        ``goal`` is a :class:`~mscript.timing.Trajectory` (the stream moves,
        jerk-limited, to its first sample and then follows it), a posture
        ``(n_joints,)`` (reached at rest, as fast as the limits allow), or a
        mapping ``{joint_name: q}`` (the other joints come to rest where
        they are). Positions outside the limits are refused.
        """
        if isinstance(goal, Trajectory):
            self._check_inside(np.asarray(goal.q[0], dtype=np.float64), "new trajectory's first posture")
            self._load(goal)
            self._begin_transition(self._P[0], self._V[0], self._A[0], then_follow=True)
            return
        if isinstance(goal, Mapping):
            q = self.q.copy()
            for name, value in goal.items():
                q[self.limits.index(str(name))] = float(value)
            goal = q
        q = self._vector(goal, "goal posture")
        self._check_inside(q, "goal posture")
        zeros = [0.0] * self.n
        self._begin_transition(q.tolist(), zeros, zeros, then_follow=False)
