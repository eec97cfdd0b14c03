"""The :class:`Trajectory` value: what a robot can actually perform.

Pure numpy; importing it does not import toppra or ruckig.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mscript.errors import Span

__all__ = ["SourceInterval", "Trajectory"]


@dataclass(frozen=True)
class SourceInterval:
    """The part ``[start, end)`` of a trajectory (seconds) that one script
    construct produced; ``span`` points at it (None for a transition that
    the interpreter inserted: then ``label`` says between what)."""

    start: float
    end: float
    label: str
    span: Span | None = None


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A time-parameterized joint trajectory sampled at a control rate.

    Attributes:
        robot: the robot's name.
        joint_names: ``(n_joints,)`` URDF joint names (every actuated joint).
        times: ``(n_samples,)`` seconds from 0, uniform at ``rate``.
        q: ``(n_samples, n_joints)`` positions, rad.
        qd: ``(n_samples, n_joints)`` velocities, rad/s.
        qdd: ``(n_samples, n_joints)`` accelerations, rad/s^2.
        rate: samples per second, Hz.
        source_map: which script construct produced each time interval, in
            time order.
        meta: free-form metadata written with the output (report, options).
    """

    robot: str
    joint_names: tuple[str, ...]
    times: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    rate: float
    source_map: tuple[SourceInterval, ...] = ()
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for a in (self.times, self.q, self.qd, self.qdd):
            if isinstance(a, np.ndarray):
                a.setflags(write=False)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0

    @property
    def n_samples(self) -> int:
        return int(len(self.times))

    def at_time(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)`` at time ``t`` (seconds), each ``(n_joints,)``.

        Between samples, position is interpolated with the cubic Hermite of
        the neighbouring positions and velocities, velocity and acceleration
        linearly; outside ``[0, duration]`` the end states are held (at rest).
        """
        times = self.times
        if t <= times[0]:
            return self.q[0].copy(), self.qd[0].copy(), self.qdd[0].copy()
        if t >= times[-1]:
            return self.q[-1].copy(), self.qd[-1].copy(), self.qdd[-1].copy()
        i = int(np.searchsorted(times, t, side="right") - 1)
        h = float(times[i + 1] - times[i])
        u = (t - float(times[i])) / h
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        q = h00 * self.q[i] + h10 * h * self.qd[i] + h01 * self.q[i + 1] + h11 * h * self.qd[i + 1]
        qd = (1 - u) * self.qd[i] + u * self.qd[i + 1]
        qdd = (1 - u) * self.qdd[i] + u * self.qdd[i + 1]
        return q, qd, qdd

    def source_at(self, t: float) -> SourceInterval | None:
        """The script construct that produced the motion at time ``t``."""
        for iv in self.source_map:
            if iv.start <= t < iv.end:
                return iv
        if self.source_map and t >= self.source_map[-1].end:
            return self.source_map[-1]
        return None
