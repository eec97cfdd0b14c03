"""Joint limits at every sample: position, velocity, acceleration, jerk.

Each quantity is taken from the trajectory's own arrays *and* from finite
differences at the output rate, and the larger of the two is judged:

* velocity: ``|qd|`` and ``|diff(q)| / dt``;
* acceleration: ``|qdd|`` and ``|diff(qd)| / dt``;
* jerk: ``|diff(qdd)| / dt`` (the trajectory carries no jerk).

A finite difference over one sample interval is the mean of the derivative
over it, so it never exceeds the derivative's true maximum (mean value
theorem): for a trajectory that respects its limits the differences respect
them too, up to rounding. A value counts as exceeding its limit when

    value > limit * (1 + rtol) + atol

with ``rtol = 1e-6`` by default (the timing stage's solvers work to about
1e-9 relative; 1e-6 leaves room for float64 differencing of positions
around 3 rad sampled at 1 kHz: 3 * 2.2e-16 / 1e-3 = 7e-13 rad/s) and
``atol = 1e-9`` in the quantity's unit. Positions use the same rule on the
distance outside ``[lower, upper]`` with ``atol = 1e-9`` rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JointMargin", "LimitHit", "LimitCheck", "check_limits", "KINDS", "UNITS", "ATOL"]

KINDS: tuple[str, ...] = ("position", "velocity", "acceleration", "jerk")
UNITS = {"position": "rad", "velocity": "rad/s", "acceleration": "rad/s^2", "jerk": "rad/s^3"}
#: absolute slack per kind, in its unit.
ATOL = 1e-9


@dataclass(frozen=True)
class JointMargin:
    """How close one joint comes to its limits over the whole trajectory.

    Ratios are ``value / limit`` at the worst sample: 1.0 is at the limit,
    above 1.0 is a violation. For position the ratio is the distance from
    the range's centre over the half-range, so 1.0 is at a bound.

    Attributes:
        joint: URDF joint name.
        position, velocity, acceleration, jerk: worst ratios (dimensionless).
        clearance: rad, the smallest distance to the nearest position bound
            (negative outside the range).
        times: kind -> seconds of the worst sample.
    """

    joint: str
    position: float
    velocity: float
    acceleration: float
    jerk: float
    clearance: float
    times: tuple[tuple[str, float], ...]

    def ratio(self, kind: str) -> float:
        return float(getattr(self, kind))

    def time(self, kind: str) -> float:
        return dict(self.times)[kind]


@dataclass(frozen=True)
class LimitHit:
    """One run of consecutive samples where a joint exceeds one limit.

    Attributes:
        kind: ``position``, ``velocity``, ``acceleration`` or ``jerk``.
        joint: index into the trajectory's joint names.
        index: sample index of the worst value.
        first, last: sample indices of the run (inclusive).
        value: the worst value (signed; for position, the position in rad).
        limit: the limit exceeded (for position, the bound crossed, rad).
    """

    kind: str
    joint: int
    index: int
    first: int
    last: int
    value: float
    limit: float


@dataclass(frozen=True)
class LimitCheck:
    margins: tuple[JointMargin, ...]
    hits: tuple[LimitHit, ...]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (first, last) of each run of True in a 1-D mask."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.where(d == 1)[0]
    ends = np.where(d == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


def check_limits(joint_names: tuple[str, ...], times: np.ndarray, q: np.ndarray, qd: np.ndarray,
                 qdd: np.ndarray, rate: float, lower: np.ndarray, upper: np.ndarray,
                 velocity: np.ndarray, acceleration: np.ndarray, jerk: np.ndarray, *,
                 rtol: float = 1e-6) -> LimitCheck:
    """Check ``(n_samples, n_joints)`` positions (rad), velocities (rad/s) and
    accelerations (rad/s^2) sampled at ``times`` (``(n_samples,)`` s, uniform
    at ``rate`` Hz; differences use the actual spacing) against per-joint
    limits (``(n_joints,)`` arrays in the same units, jerk in rad/s^3)."""
    n, nj = q.shape
    # The sample spacing actually present (uniform at ``rate`` for a Trajectory).
    dt = np.diff(np.asarray(times, dtype=float))[:, None] if n > 1 else np.full((0, 1), 1.0 / rate)
    if n > 1 and not np.all(dt > 0):
        dt = np.full((n - 1, 1), 1.0 / rate)

    def per_sample(fd: np.ndarray) -> np.ndarray:
        # A difference belongs to both samples it joins.
        a = np.abs(fd)
        out = np.zeros((n, nj))
        if n > 1:
            out[:-1] = a
            out[1:] = np.maximum(out[1:], a)
        return out

    if n > 1:
        vel = np.maximum(np.abs(qd), per_sample(np.diff(q, axis=0) / dt))
        acc = np.maximum(np.abs(qdd), per_sample(np.diff(qd, axis=0) / dt))
        jrk = per_sample(np.diff(qdd, axis=0) / dt)
    else:
        vel, acc, jrk = np.abs(qd), np.abs(qdd), np.zeros((n, nj))
    values = {"velocity": vel, "acceleration": acc, "jerk": jrk}
    limits = {"velocity": velocity, "acceleration": acceleration, "jerk": jerk}

    centre = (upper + lower) / 2
    half = np.maximum((upper - lower) / 2, 1e-12)
    pos_ratio = np.abs(q - centre) / half
    clearance = np.minimum(q - lower, upper - q)                   # (n, nj)
    ratios = {"position": pos_ratio}
    for kind in ("velocity", "acceleration", "jerk"):
        with np.errstate(divide="ignore", invalid="ignore"):
            unlimited = np.where(values[kind] > 0, np.inf, 0.0)
            ratios[kind] = np.where(limits[kind] > 0, values[kind] / limits[kind], unlimited)

    hits: list[LimitHit] = []
    bad_pos = clearance < -ATOL - rtol * np.maximum(np.abs(lower), np.abs(upper))
    for j in range(nj):
        for first, last in _runs(bad_pos[:, j]):
            k = first + int(np.argmin(clearance[first:last + 1, j]))
            bound = lower[j] if q[k, j] < lower[j] else upper[j]
            hits.append(LimitHit("position", j, k, first, last, float(q[k, j]), float(bound)))
    for kind in ("velocity", "acceleration", "jerk"):
        lim = limits[kind]
        bad = values[kind] > lim[None, :] * (1 + rtol) + ATOL
        for j in np.where(bad.any(axis=0))[0]:
            for first, last in _runs(bad[:, j]):
                k = first + int(np.argmax(values[kind][first:last + 1, j]))
                hits.append(LimitHit(kind, int(j), k, first, last, float(values[kind][k, j]), float(lim[j])))
    hits.sort(key=lambda h: (h.first, KINDS.index(h.kind), h.joint))

    margins = []
    worst = {kind: np.argmax(r, axis=0) if n else np.zeros(nj, int) for kind, r in ratios.items()}
    for j, name in enumerate(joint_names):
        margins.append(JointMargin(
            joint=name,
            **{kind: float(ratios[kind][worst[kind][j], j]) if n else 0.0 for kind in KINDS},
            clearance=float(clearance[:, j].min()) if n else np.inf,
            times=tuple((kind, float(times[worst[kind][j]]) if n else 0.0) for kind in KINDS),
        ))
    return LimitCheck(margins=tuple(margins), hits=tuple(hits))
