"""Segments to a :class:`~mscript.timing.Trajectory` at the control rate, and
the limit check.

A path segment is timed on its path (:mod:`mscript.timing.pathtime`): the
samples are ``q(s(t))`` with ``s(t)`` jerk-limited. :func:`time_segment`
checked them at its check rate (default 100 Hz) as :func:`check_limits`
sees them (reported states and finite differences); at that control rate
:func:`sample` takes those checked samples as they are, at another rate it
checks them the same way and lowers a copy of the timing locally should one
fail.
Transitions (ruckig trajectories) and holds are sampled as they are.
Segments join at rest.

Why the samples then meet the limits, also by finite differences: for any
continuous trajectory whose k-th derivative stays within a bound, the k-th
finite difference of its samples is a weighted average of that derivative
(a B-spline kernel of unit weight), hence within the same bound. The only
error is rounding, see :func:`check_limits`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from mscript.errors import MscriptError
from mscript.timing.limits import Limits
from mscript.timing.trajectory import SourceInterval, Trajectory

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from mscript.timing.parameterize import Segment

__all__ = ["sample", "check_limits", "worst_ratios", "Violation", "LOOKAHEAD", "JOIN_TOLERANCE",
           "CHECK_RTOL"]

#: Kept for compatibility: the jerk stage no longer looks ahead (the
#: ``lookahead`` argument of :func:`sample` is accepted and ignored).
LOOKAHEAD = 0.1

#: Consecutive segments must join within this, rad (positions) and rad/s.
JOIN_TOLERANCE = 1e-6

#: Relative tolerance of :func:`check_limits` (see there).
CHECK_RTOL = 1e-6


@dataclass(frozen=True)
class Violation:
    """One sample outside a limit.

    Attributes:
        kind: ``"position"``, ``"velocity"``, ``"acceleration"`` or ``"jerk"``.
        source: ``"samples"`` (the reported q, qd, qdd) or ``"finite
            differences"`` (of positions, or of qdd for jerk).
        joint: URDF joint name.
        time: seconds (the first sample of the difference stencil).
        value: the offending value (SI units).
        limit: the limit it exceeds (bound nearest to ``value``).
    """

    kind: str
    source: str
    joint: str
    time: float
    value: float
    limit: float

    def __str__(self) -> str:
        return (f"{self.kind} of '{self.joint}' at {self.time:.3f} s is {self.value:.6g} "
                f"({self.source}), limit {self.limit:.6g}")


def _on_path(seg, dt: float):
    """A path segment at the control rate: ``q(s(t))`` on its path.

    The segment's timing was checked at its check rate; at another ``dt`` the
    samples are checked here as :func:`check_limits` sees them (reported
    states and finite differences) and, where one fails, a copy of the
    timing is lowered locally and solved again. Returns
    ``(q, qd, qdd, times, rounds)``.
    """
    ref = seg.evaluate
    timer = ref.timer.copy()
    r0 = timer.rounds
    timer.refine(dt)  # the check time_segment made, if at this rate
    times, (q, qd, qdd) = timer.sampled(dt)  # new arrays (the check's own stay intact)
    q[-1] = seg.q_end
    qd[-1] = 0.0
    qdd[-1] = 0.0
    qd[0] = 0.0
    qdd[0] = 0.0
    return q, qd, qdd, times, timer.rounds - r0


def _exact(seg, dt: float):
    """A jerk-limited segment sampled as it is, held at rest up to the next sample."""
    m = int(math.ceil(seg.duration / dt - 1e-9))
    t = np.minimum(np.arange(m + 1) * dt, seg.duration)
    q, qd, qdd = seg.evaluate(t)
    q[-1] = seg.q_end
    qd[-1] = 0.0
    qdd[-1] = 0.0
    return q, qd, qdd


def sample(segments: Sequence, limits: Limits, rate: float = 100.0, robot_name: str = "", *,
           lookahead: float = LOOKAHEAD, meta: dict | None = None) -> Trajectory:
    """Concatenate segments and sample them at the control rate.

    Args:
        segments: :class:`~mscript.timing.parameterize.Segment`\\ s in play
            order; each must start where the previous one ends, and the first
            at rest (all segments end at rest).
        limits: the hard limits every sample must meet.
        rate: the control rate, Hz (``--rate``).
        robot_name: written into the trajectory.
        lookahead: ignored (kept for compatibility).
        meta: extra metadata to store (copied).

    Returns:
        a :class:`Trajectory` at ``rate`` starting and ending at rest, whose
        positions, velocities, accelerations and jerks (reported and by finite
        differences) are within ``limits`` at every sample, with a
        ``source_map`` entry per segment (and per ``Segment.parts``).
        ``meta["timing"]`` holds the rate and, per segment, its sampled start
        and end, its planned duration, the rounds the control-rate check
        added; ``meta["warnings"]`` the segments' warning texts.

    Raises:
        MscriptError: no segments, a bad rate, joint names that do not match,
            segments that do not join, or no timing that passes the checks.
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise MscriptError(f"the control rate must be more than 0 Hz, got {rate!r}")
    if not (math.isfinite(lookahead) and lookahead > 0):
        raise MscriptError(f"the look-ahead must be more than 0 s, got {lookahead!r}")
    segments = list(segments)
    if not segments:
        raise MscriptError("nothing to sample: no segments")
    dt = 1.0 / float(rate)
    zeros = np.zeros(limits.n_joints)
    prev_end = None
    pieces = []
    spans = []
    info = []
    n_done = 0  # samples so far, the shared one included
    for i, seg in enumerate(segments):
        where = f"'{seg.label}'" if seg.label else f"segment {i + 1}"
        if tuple(seg.joint_names) != limits.joint_names:
            raise MscriptError(f"cannot sample {where}: its joints do not match the limits' "
                               f"({len(seg.joint_names)} vs {limits.n_joints} joints)", seg.span)
        if prev_end is None:
            if np.any(seg.v_start != 0) or np.any(seg.a_start != 0):
                raise MscriptError(f"cannot sample {where}: a trajectory starts at rest, but this "
                                   f"segment starts moving", seg.span)
            start_q = seg.q_start
        else:
            gap = np.abs(seg.q_start - prev_end)
            if gap.max() > JOIN_TOLERANCE or np.any(seg.v_start != 0) or np.any(seg.a_start != 0):
                j = int(np.argmax(gap))
                raise MscriptError(
                    f"cannot sample {where}: it does not start where the previous segment ends "
                    f"(joint '{limits.joint_names[j]}' jumps {gap[j]:.3g} rad, or it starts moving)",
                    seg.span, hint="insert a transition between them")
            start_q = prev_end
        if seg.jerk_limited:
            q, qd, qdd = _exact(seg, dt)
            retries = 0
            tau = np.minimum(np.arange(len(q)) * dt, seg.duration)
        else:
            try:
                q, qd, qdd, _, retries = _on_path(seg, dt)
            except (ArithmeticError, FloatingPointError) as exc:
                raise MscriptError(f"cannot sample {where}: {exc}", seg.span) from None
            tau = np.arange(len(q)) * dt
        if prev_end is not None:
            q, qd, qdd = q[1:], qd[1:], qdd[1:]  # its first sample is the previous one's last
        start_index = n_done - 1 if prev_end is not None else 0
        n_done += len(q)
        end_index = n_done - 1
        t0, t1 = start_index * dt, end_index * dt
        spans.append(SourceInterval(t0, t1, seg.label, seg.span))
        for part in seg.parts:
            # reference time -> output time through the jerk stage's progress
            ks = np.searchsorted(tau, [part.start, part.end], side="left")
            ks = np.minimum(ks, len(tau) - 1)
            p0, p1 = t0 + float(ks[0]) * dt, t0 + float(ks[1]) * dt
            spans.append(SourceInterval(p0, min(p1, t1), part.label, part.span))
        entry = {"label": seg.label, "kind": seg.kind, "start": t0, "end": t1,
                 "planned_duration": seg.duration, "rate_rounds": retries}
        info.append(entry)
        pieces.append((q, qd, qdd))
        prev_end = seg.q_end
    if len(pieces) == 1:  # the segment's own (new) arrays
        q, qd, qdd = pieces[0]
    else:
        q = np.concatenate([p[0] for p in pieces])
        qd = np.concatenate([p[1] for p in pieces])
        qdd = np.concatenate([p[2] for p in pieces])
    times = np.arange(len(q)) / float(rate)
    # Sub-intervals (parts) come after their segment; keep time order.
    order = sorted(range(len(spans)), key=lambda k: (spans[k].start, k))
    source_map = tuple(spans[k] for k in order)
    warnings = tuple(w.message for seg in segments for w in seg.warnings)
    md = dict(meta or {})
    md["timing"] = {"rate": float(rate), "segments": info,
                    "velocity_scale": limits.velocity_scale}
    md["warnings"] = warnings
    traj = Trajectory(robot=robot_name, joint_names=limits.joint_names, times=times, q=q, qd=qd,
                      qdd=qdd, rate=float(rate), source_map=source_map, meta=md)
    pos = [v for v in check_limits(traj, limits, kinds=("position",))]
    if pos:
        raise MscriptError(f"internal error: the jerk stage left the position limits: {pos[0]}")
    return traj


def _tolerances(q: np.ndarray, dt: float, rtol: float):
    """Absolute rounding allowance of the k-th finite difference of positions."""
    eps = np.finfo(np.float64).eps
    scale = float(np.max(np.abs(q))) if q.size else 0.0
    scale = max(scale, 1.0)
    return {k: (2 ** k) * 4 * eps * scale / dt ** k for k in (1, 2, 3)}


def check_limits(trajectory: Trajectory, limits: Limits, *, rtol: float = CHECK_RTOL,
                 kinds: Sequence[str] = ("position", "velocity", "acceleration", "jerk"),
                 max_reports: int = 100) -> list[Violation]:
    """Every sample that leaves a limit, by the reported states and by finite
    differences at the output rate.

    Checked: ``q`` within ``[q_min, q_max]``; ``|qd|``, ``|qdd|`` and the finite
    differences ``|dq/dt|``, ``|d2q/dt2|``, ``|dqd/dt|`` (acceleration),
    ``|d3q/dt3|``, ``|dqdd/dt|`` (jerk) within ``v_max``, ``a_max``,
    ``j_max``.

    Tolerance: a value passes if it is within ``limit * (1 + rtol)`` plus the
    rounding of the difference, ``2^k * 4 * eps * max|q| / dt^k`` for the k-th
    difference (about 5e-9 rad/s^3 for jerk at 100 Hz). No allowance for
    discretization is needed: the finite differences of samples of a
    continuous trajectory that stays within a bound are weighted averages of
    the corresponding derivative, so they stay within that bound too. ``rtol``
    (1e-6) covers ruckig's own numerical tolerance on its profiles (~1e-12
    relative) with room to spare and is far below anything physical.

    Returns:
        at most ``max_reports`` violations, in order of kind, then time.
    """
    q, qd, qdd = trajectory.q, trajectory.qd, trajectory.qdd
    if len(q) == 0:
        return []
    dt = 1.0 / trajectory.rate
    tol = _tolerances(q, dt, rtol) if set(kinds) - {"position"} else {}
    names = limits.joint_names
    out: list[Violation] = []

    def report(kind, source, values, bound, abs_tol, lower=None):
        if len(out) >= max_reports or values.size == 0:
            return
        hi = bound * (1 + rtol) + abs_tol
        lo = -hi if lower is None else lower
        bad = (values > hi) | (values < lo)
        for k, j in zip(*np.nonzero(bad)):
            if len(out) >= max_reports:
                return
            val = float(values[k, j])
            lim = float(bound[j]) if val > 0 or lower is None else float(lower[j])
            if lower is None and val < 0:
                lim = -float(bound[j])
            out.append(Violation(kind, source, names[j], float(k * dt), val, lim))

    if "position" in kinds:
        bad_hi = q > limits.q_max + 1e-12
        bad_lo = q < limits.q_min - 1e-12
        for k, j in zip(*np.nonzero(bad_hi | bad_lo)):
            if len(out) >= max_reports:
                break
            lim = limits.q_max[j] if bad_hi[k, j] else limits.q_min[j]
            out.append(Violation("position", "samples", names[j], float(k * dt), float(q[k, j]), float(lim)))
    if "velocity" in kinds:
        report("velocity", "samples", qd, limits.v_max, 0.0)
        report("velocity", "finite differences", np.diff(q, axis=0) / dt, limits.v_max, tol[1])
    if "acceleration" in kinds:
        report("acceleration", "samples", qdd, limits.a_max, 0.0)
        report("acceleration", "finite differences", np.diff(q, 2, axis=0) / dt ** 2, limits.a_max, tol[2])
        report("acceleration", "finite differences", np.diff(qd, axis=0) / dt, limits.a_max, tol[1])
    if "jerk" in kinds:
        report("jerk", "finite differences", np.diff(q, 3, axis=0) / dt ** 3, limits.j_max, tol[3])
        report("jerk", "finite differences", np.diff(qdd, axis=0) / dt, limits.j_max, tol[1])
    return out


def worst_ratios(trajectory: Trajectory, limits: Limits) -> dict[str, float]:
    """Largest ``|value| / limit`` over all samples and joints, per kind
    (position: how far into the range, 1 = at a limit), by reported states
    and finite differences alike. Every ratio is <= 1 for a valid trajectory
    (up to :func:`check_limits`' tolerance)."""
    q, qd, qdd = trajectory.q, trajectory.qd, trajectory.qdd
    dt = 1.0 / trajectory.rate
    mid = 0.5 * (limits.q_min + limits.q_max)
    half = np.maximum(0.5 * (limits.q_max - limits.q_min), 1e-12)

    def r(x, lim):
        return float(np.max(np.abs(x) / lim)) if x.size else 0.0

    return {
        "position": r(q - mid, half),
        "velocity": max(r(qd, limits.v_max), r(np.diff(q, axis=0) / dt, limits.v_max)),
        "acceleration": max(r(qdd, limits.a_max), r(np.diff(q, 2, axis=0) / dt ** 2, limits.a_max),
                            r(np.diff(qd, axis=0) / dt, limits.a_max)),
        "jerk": max(r(np.diff(q, 3, axis=0) / dt ** 3, limits.j_max),
                    r(np.diff(qdd, axis=0) / dt, limits.j_max)),
    }


def path_deviation(trajectory: Trajectory, segment: Segment, info: dict, n_dense: int = 40) -> float:
    """Largest distance (rad, max over joints) from ``trajectory``'s samples of
    ``segment`` to the segment's path as a curve: each sample is projected on
    the nearest of the chords of a dense polyline (``n_dense`` per knot
    interval) around where the segment's ``s(t)`` says it is; ``info`` is the
    segment's entry in ``trajectory.meta["timing"]["segments"]`` (its
    ``start`` and ``end``, s). All samples at once, no loop over samples."""
    ev = segment.evaluate
    path = ev.timer.path
    s_knots = path.waypoints[0]
    f = np.linspace(0, 1, n_dense, endpoint=False)
    dense_s = np.concatenate([(s_knots[:-1, None] + np.diff(s_knots)[:, None] * f).ravel(), s_knots[-1:]])
    dense = path(dense_s)                                                    # (m, n_joints)
    i0 = int(round(info["start"] * trajectory.rate))
    n = int(round(info["end"] * trajectory.rate)) - i0 + 1
    x = np.asarray(trajectory.q[i0:i0 + n], dtype=float)                    # (n, n_joints)
    s = ev.s_at(np.arange(len(x)) / trajectory.rate)[0]
    c = np.searchsorted(dense_s, s)
    # chords lo .. lo + 5 around each sample (the window of -3 .. +3 knots, clipped at the ends)
    lo = np.arange(-3, 3)[None, :] + c[:, None]                              # (n, 6)
    valid = (lo >= 0) & (lo < len(dense_s) - 1)
    lo = np.clip(lo, 0, len(dense_s) - 2)
    a, d = dense[lo], dense[lo + 1] - dense[lo]                              # (n, 6, n_joints)
    den = np.maximum(np.einsum("ckj,ckj->ck", d, d), 1e-300)
    u = np.clip(np.einsum("ckj,ckj->ck", x[:, None] - a, d) / den, 0, 1)
    r = np.abs(x[:, None] - (a + u[..., None] * d)).max(axis=2)             # (n, 6)
    r[~valid] = np.inf
    return float(r.min(axis=1).max()) if len(x) else 0.0
