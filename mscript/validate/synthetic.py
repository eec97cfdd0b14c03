"""Reference trajectories built directly (no script, no timing stage), for
tests, benchmarks and sanity checks of a new robot profile."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from mscript.errors import Span
from mscript.robots import Robot
from mscript.timing.trajectory import SourceInterval, Trajectory

__all__ = ["standing_trajectory", "sinusoid_trajectory"]


def standing_trajectory(robot: Robot, duration: float, rate: float = 100.0) -> Trajectory:
    """Hold ``robot``'s standing posture for ``duration`` seconds at ``rate`` Hz."""
    return sinusoid_trajectory(robot, {}, duration=duration, rate=rate, label="stand")


def sinusoid_trajectory(robot: Robot, amplitudes: Mapping[str, float], *, period: float = 4.0,
                        duration: float = 8.0, rate: float = 100.0, offsets: Mapping[str, float] | None = None,
                        label: str = "wave", span: Span | None = None) -> Trajectory:
    """Joints swing as ``q = standing + offset + A (1 - cos(2 pi t / period)) / 2``.

    Starts and (for whole periods) ends at rest; velocity, acceleration and
    jerk peak at ``A pi / T``, ``2 A pi^2 / T^2``, ``4 A pi^3 / T^3``
    (``A`` rad, ``T = period`` s). ``amplitudes``/``offsets`` map joint
    names to radians. One :class:`SourceInterval` ``label`` (with ``span``)
    covers the whole motion.
    """
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    w = 2 * np.pi / period
    q = np.tile(np.asarray(robot.standing_q, dtype=float), (n, 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    for name, off in (offsets or {}).items():
        q[:, robot.joint_index(name)] += off
    for name, a in amplitudes.items():
        j = robot.joint_index(name)
        q[:, j] += a * (1 - np.cos(w * t)) / 2
        qd[:, j] = a * w * np.sin(w * t) / 2
        qdd[:, j] = a * w * w * np.cos(w * t) / 2
    return Trajectory(robot=robot.name, joint_names=tuple(robot.joint_names), times=t, q=q, qd=qd, qdd=qdd,
                      rate=float(rate), source_map=(SourceInterval(0.0, float(t[-1]) + 1.0 / rate, label, span),))
