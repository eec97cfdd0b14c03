"""Time-parameterization of joint paths (on the path, jerk-limited) and
transitions (ruckig).

Two kinds of :class:`Segment`:

* :func:`time_segment` -- a path through postures at a demonstrated tempo.
  The postures are joined by a C2 cubic spline whose parameter ``s`` is the
  demonstrated time (seconds), clamped (zero slope) at both ends so the path
  starts and ends at rest, kept inside the position limits
  (:class:`~mscript.timing.pathtime.QuinticPath`). ``s(t)`` is planned under
  all four limits (:class:`~mscript.timing.pathtime.PathTimer`), with one
  more bound, ``ds/dt <= speed``: the robot is never faster than the
  demonstrator (times ``speed``), and slower only where a limit forces it.
  The joints are ``q(s(t))``: exactly on the path. Where it is slower, the
  segment carries a warning naming the joint(s), the limit, when, and by how
  much. ``fastest=True`` lifts the tempo bound.
* :func:`transition` -- a jerk-limited, time-optimal, time-synchronized move
  from one posture (at rest, or from a given state) to another at rest, by
  ruckig (offline).

:func:`mscript.timing.sample` samples segments at the control rate into a
:class:`~mscript.timing.Trajectory` that obeys all four limits at every
sample.

ruckig is imported inside the functions; toppra only by
:func:`toppra_optimal_duration` (the reference figure; it imports
matplotlib and scipy.interpolate, over a second).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from mscript.errors import Diagnostic, MscriptError, Span
from mscript.timing.limits import Limits
from mscript.timing.pathtime import (FASTEST_JERK_SHARE, FASTEST_U_SHARE, PathTimer, QuinticPath,
                                     const_accel_times, reachability, refine_grid, split_points)
from mscript.timing.trajectory import SourceInterval

__all__ = [
    "Segment",
    "SlowDown",
    "time_segment",
    "transition",
    "uniform_scaling_duration",
    "toppra_optimal_duration",
    "smoothing_window",
    "jerk_bound_duration",
    "MAX_GRID_STEP",
]

#: The profile is planned with ``v_max`` and ``a_max`` times these; the
#: checks then hold the hard limits. The averaging window mixes neighbouring
#: stretches of the profile, a little headroom saves rounds of the loop.
VELOCITY_SHARE = 0.997
ACCELERATION_SHARE = 0.99

#: The same in fastest mode: none. Its check-and-lower loop checks every sample
#: (exact values and finite differences) against the hard limits anyway and
#: lowers gently; without the margins the demos come out 0.1-0.4% shorter
#: (heart 0.04% longer), for a few more rounds. (The refined grid is still
#: estimated with the margins above, so it is the grid the references use.)
FASTEST_VELOCITY_SHARE = 1.0
FASTEST_ACCELERATION_SHARE = 1.0

#: The averaging window is this times the longest ``a_max / j_max``: the time
#: the jerk limit needs to swing the acceleration from one limit to the other.
WINDOW_FACTOR = 2.0

#: Hz at which :func:`time_segment` checks the samples (the default control
#: rate: :func:`mscript.timing.sample` at this rate reuses the check).
CHECK_RATE = 100.0

#: Largest grid step, seconds of demonstrated time: key frames far apart get
#: grid points in between (dense frames at >= 25 Hz use one per posture).
MAX_GRID_STEP = 0.04

#: The first and last grid intervals are split geometrically this many times
#: (at 1/2, 1/4, ... of the interval) so the rest-to-rest ramp costs next to no
#: time: a path demonstrated from rest plays at its tempo from the first instant.
END_REFINEMENT = 10

#: In fastest mode ``ds/dt`` is still bounded, by this times ``speed``: a
#: stretch where nothing moves would otherwise take zero time and make the
#: problem ill-conditioned (sd up to 1e8).
FASTEST_TEMPO_CAP = 100.0

#: In fastest mode every interval of the (refined) grid is split in this many
#: equal pieces: the jerk caps at a grid point hold both intervals beside it,
#: so a finer grid lets the profile follow the path's own jerk more closely
#: (the demos 0.5-1.6% shorter, the 1.2 rad jump test 4%; the 60 s synthetic
#: path, the slowest case, 1.2x the CPU). Splitting only the intervals where
#: the path turns (a non-uniform grid) made the jump test 8% longer instead.
FASTEST_SPLIT = 2

#: Fastest mode averages over a centred window whose width ramps from 0 at the
#: ends of the segment (:class:`mscript.timing.pathtime.CenteredTiming`): the
#: segment lasts the reference's duration instead of that plus the window
#: (0.02 s on the profiles): 0.0-1.4% shorter on the demos, 2.1% on the 1.2
#: rad jump test. Default mode keeps the trailing window (its output is
#: compared byte for byte elsewhere).
FASTEST_CENTERED = True

#: Fastest mode on a short segment (at most :data:`FASTEST_ALTERNATIVES_UP_TO`
#: seconds demonstrated, where one plan costs a few tens of ms) also plans with
#: these other ramp lengths of the centred window (in windows; the default is
#: :data:`mscript.timing.pathtime.CENTERED_RAMP`) and keeps the shortest plan.
#: Each plan is a whole one, checked at the samples like any other. The best
#: ramp differs from path to path and is not predictable from it (on the
#: demos 1.5 makes raise_left 1.4% shorter and heart 0.6% longer).
FASTEST_ALTERNATIVE_RAMPS: tuple[float, ...] = (1.5,)
FASTEST_ALTERNATIVES_UP_TO = 10.0

#: A stretch is reported as slowed down when it needs this much more time
#: than demonstrated (ratio), and at least :data:`SLOWDOWN_MIN_EXTRA` seconds.
SLOWDOWN_RATIO = 1.05
SLOWDOWN_MIN_EXTRA = 0.02
#: Slowed stretches closer than this (seconds of demonstrated time) are merged.
SLOWDOWN_MERGE_GAP = 0.1

#: Input postures may lie outside the position limits by this much (rad).
POSITION_TOLERANCE = 1e-6

_log = logging.getLogger(__name__)

Evaluate = Callable[[np.ndarray], "tuple[np.ndarray, np.ndarray, np.ndarray]"]


@dataclass(frozen=True)
class SlowDown:
    """A stretch of a path that the limits force to play slower than demonstrated.

    Attributes:
        demo_start, demo_end: where, seconds of demonstrated time from the
            segment's first posture.
        start, end: the same stretch in the timed segment, seconds from its start.
        ratio: timed / demonstrated duration of the stretch (>= 1; speed applied).
        joints: URDF names of the joints whose limits bind there, most binding first.
        kinds: for each joint, ``"velocity"``, ``"acceleration"`` or ``"jerk"``.
    """

    demo_start: float
    demo_end: float
    start: float
    end: float
    ratio: float
    joints: tuple[str, ...]
    kinds: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Segment:
    """One timed piece of a motion, before sampling.

    Attributes:
        kind: ``"path"`` (on-path timing; :func:`mscript.timing.sample`
            checks it again at the control rate) or ``"transition"`` (ruckig,
            or a hold: sampled as it is).
        label: what it is, for messages and the source map.
        span: the script construct that produced it (None if inserted).
        joint_names: ``(n_joints,)``.
        duration: seconds.
        evaluate: ``evaluate(t) -> (q, qd, qdd)`` for times ``t`` ``(m,)``
            seconds in ``[0, duration]`` (clipped), each ``(m, n_joints)``.
        q_start, q_end: ``(n_joints,)`` first and last posture, rad.
        v_start, a_start: ``(n_joints,)`` state at the start (zero for paths).
        demonstrated: the demonstrated duration divided by ``speed``, seconds
            (None for transitions).
        warnings: slow-down warnings (:class:`~mscript.errors.Diagnostic`).
        slowdowns: the same, as values.
        parts: sub-intervals (reference times within the segment) that other
            script constructs produced, for the source map.
        info: numbers about how it was timed (grid size, speed, fastest...).
    """

    kind: str
    label: str
    span: Span | None
    joint_names: tuple[str, ...]
    duration: float
    evaluate: Evaluate = field(repr=False)
    q_start: np.ndarray = field(repr=False)
    q_end: np.ndarray = field(repr=False)
    v_start: np.ndarray = field(repr=False)
    a_start: np.ndarray = field(repr=False)
    demonstrated: float | None = None
    warnings: tuple[Diagnostic, ...] = ()
    slowdowns: tuple[SlowDown, ...] = ()
    parts: tuple[SourceInterval, ...] = ()
    info: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for name in ("q_start", "q_end", "v_start", "a_start"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def jerk_limited(self) -> bool:
        return self.kind == "transition"


# ---------------------------------------------------------------- helpers


def _silence_toppra() -> None:
    for name in ("toppra", "matplotlib"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _where(span: Span | None, label: str) -> str:
    return f"'{label}'" if label else "the motion"


def joint_phrase(name: str) -> str:
    """``left_elbow_joint`` -> ``left elbow``."""
    base = name[:-6] if name.endswith("_joint") else name
    return base.replace("_", " ")


def _check_postures(q, t_demo, limits: Limits, label: str, span: Span | None):
    what = _where(span, label)
    try:
        q = np.array(q, dtype=np.float64)
        t = np.array(t_demo, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MscriptError(f"cannot time {what}: postures and times must be numbers ({exc})", span) from None
    if q.ndim != 2 or q.shape[1] != limits.n_joints:
        raise MscriptError(f"cannot time {what}: postures have shape {q.shape}, expected "
                           f"(n_points, {limits.n_joints}) for {limits.n_joints} joints", span)
    if t.shape != (q.shape[0],):
        raise MscriptError(f"cannot time {what}: {t.shape[0] if t.ndim == 1 else t.shape} times for "
                           f"{q.shape[0]} postures", span)
    if q.shape[0] < 2:
        raise MscriptError(f"cannot time {what}: a path needs at least 2 postures, got {q.shape[0]}", span,
                           hint="a single posture is a hold or a transition target, not a path")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise MscriptError(f"cannot time {what}: time {i} is {t[i]}", span)
    bad = ~np.isfinite(q)
    if bad.any():
        i, j = (int(x[0]) for x in np.nonzero(bad))
        raise MscriptError(f"cannot time {what}: joint '{limits.joint_names[j]}' is {q[i, j]} at "
                           f"{t[i] - t[0]:.3f} s (posture {i})", span)
    dt = np.diff(t)
    if np.any(dt < 1e-6):
        i = int(np.flatnonzero(dt < 1e-6)[0])
        if t[-1] - t[0] <= 0:
            raise MscriptError(f"cannot time {what}: the path has zero length in time "
                               f"(all {len(t)} postures at {t[0]:g} s)", span)
        raise MscriptError(f"cannot time {what}: times must increase, but posture {i + 1} is at "
                           f"{t[i + 1]:g} s after {t[i]:g} s", span)
    _check_inside(q, t - t[0], limits, what, span)
    return q, t


def _check_inside(q: np.ndarray, t: np.ndarray | None, limits: Limits, what: str, span: Span | None) -> None:
    below = q < limits.q_min - POSITION_TOLERANCE
    above = q > limits.q_max + POSITION_TOLERANCE
    out = below | above
    if out.any():
        over = np.maximum(limits.q_min - q, q - limits.q_max)
        i, j = np.unravel_index(int(np.argmax(np.where(out, over, -np.inf))), q.shape)
        when = f" at {t[i]:.3f} s" if t is not None else ""
        n_out = int(out.any(axis=0).sum())
        more = f" ({n_out - 1} more joint{'s' if n_out > 2 else ''} outside too)" if n_out > 1 else ""
        raise MscriptError(
            f"cannot time {what}: joint '{limits.joint_names[j]}' is {q[i, j]:.4f} rad{when}, outside "
            f"its limits [{limits.q_min[j]:.4f}, {limits.q_max[j]:.4f}] rad{more}", span,
            hint="postures must be inside the robot's joint limits (retargeting clips them)")


def _grid(s_knots: np.ndarray, max_step: float, end_refinement: int) -> np.ndarray:
    """Grid points: every knot, intervals longer than ``max_step`` split evenly,
    the first and last interval split geometrically ``end_refinement`` times."""
    d = np.diff(s_knots)
    k = np.maximum(np.ceil(d / max_step - 1e-9).astype(np.int64), 1)
    # knot i plus k_i - 1 evenly spaced points after it
    idx = np.repeat(np.arange(len(d)), k)
    offs = np.arange(len(idx)) - np.repeat(np.cumsum(k) - k, k)
    pts = s_knots[idx] + d[idx] * offs / k[idx]
    grid = np.concatenate([pts, s_knots[-1:]])
    if end_refinement > 0 and len(grid) >= 2:
        fr = 0.5 ** np.arange(end_refinement, 0, -1)
        first = grid[0] + (grid[1] - grid[0]) * fr
        last = grid[-1] - (grid[-1] - grid[-2]) * fr[::-1]
        if len(grid) == 2:
            mid = 0.5 * (grid[0] + grid[1])
            first, last = first[first < mid], last[last > mid]
            grid = np.concatenate([grid[:1], first, [mid], last, grid[1:]])
        else:
            grid = np.concatenate([grid[:1], first, grid[1:-1], last, grid[-1:]])
    return grid



def _Path(s: np.ndarray, q: np.ndarray, limits: Limits | None = None, dq: np.ndarray | None = None,
          ddq: np.ndarray | None = None) -> QuinticPath:
    """The path through postures ``q`` at demonstrated times ``s``: the clamped C2
    cubic spline, or with knot velocities ``dq`` (and accelerations ``ddq``) the
    quintic Hermite curve through them, kept inside ``limits`` when given (see
    :class:`QuinticPath`)."""
    if limits is None:
        return QuinticPath(s, q, v=dq, a=ddq)
    return QuinticPath(s, q, limits.q_min, limits.q_max, v=dq, a=ddq)


def _tempo_constraint(sd_max: float):
    """A toppra constraint ``ds/dt <= sd_max`` (for the toppra reference)."""
    from toppra.constraint import LinearConstraint

    class TempoConstraint(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.dof = -1  # not a joint constraint

        def get_dof(self):
            return self.dof

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            xbound = np.zeros((len(gridpoints), 2))
            xbound[:, 1] = sd_max * sd_max
            return None, None, None, None, None, None, xbound

    return TempoConstraint()


def _toppra_solve(path, grid: np.ndarray, v: np.ndarray, a: np.ndarray, sd_cap: float | None):
    """toppra's ``sd`` at the grid points, or (None, problem data). Rest to rest.
    Only the reference figure :func:`toppra_optimal_duration` uses toppra."""
    from mscript.timing._toppra import import_toppra

    toppra = import_toppra()
    constraint = toppra.constraint
    _silence_toppra()
    cons = [constraint.JointVelocityConstraint(v),
            constraint.JointAccelerationConstraint(a, discretization_scheme=constraint.DiscretizationType.Interpolation)]
    if sd_cap is not None:
        cons.append(_tempo_constraint(sd_cap))
    instance = toppra.algorithm.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel",
                                       parametrizer="ParametrizeConstAccel")
    instance.compute_parameterization(0.0, 0.0)
    data = instance.problem_data
    if data.return_code != toppra.algorithm.ParameterizationReturnCode.Ok or data.sd_vec is None:
        return None, data
    return np.asarray(data.sd_vec, dtype=np.float64).reshape(-1), data


_const_accel_times = const_accel_times


class _PathReference:
    """``evaluate(t) -> (q, qd, qdd)`` of a path timed by :class:`PathTimer`:
    ``q(s(t))`` exactly, ``qd = q' sd``, ``qdd = q'' sd^2 + q' sdd``."""

    def __init__(self, timer: PathTimer):
        self.timer = timer

    @property
    def duration(self) -> float:
        return self.timer.timing.duration

    def __call__(self, t: np.ndarray):
        return self.timer.full(np.atleast_1d(np.asarray(t, dtype=np.float64)))

    def s_at(self, t: np.ndarray):
        """Path parameter and its first two derivatives at output times ``t``."""
        s, sd, sdd, _ = self.timer.timing.state(np.atleast_1d(np.asarray(t, dtype=np.float64)))
        return s, sd, sdd

    def time_of(self, s: np.ndarray) -> np.ndarray:
        """Output time at path parameters ``s``."""
        return self.timer.timing.time_of(s)


def uniform_scaling_duration(q, t_demo, limits: Limits, *, max_step: float = MAX_GRID_STEP,
                             dq=None, ddq=None) -> float:
    """Duration (s) of the same path played with one global time scale, the
    largest one the slowest joint allows: ``c = min(v/|q'|, sqrt(a/|q''|))`` over
    the path (the baseline that :func:`time_segment` with ``fastest=True`` beats).
    ``dq``, ``ddq``: knot tangents, as :func:`time_segment`'s."""
    q = np.asarray(q, dtype=np.float64)
    s = np.asarray(t_demo, dtype=np.float64) - float(t_demo[0])
    path = _Path(s, q, limits, dq, ddq)
    grid = _grid(s, max_step / 4, 0)
    d1 = np.abs(path(grid, 1))
    d2 = np.abs(path(grid, 2))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        c = min(float(np.min(limits.v_max / d1)), float(np.sqrt(np.min(limits.a_max / d2))))
    return float(s[-1] / c)


def _subdivide(grid: np.ndarray, k: int) -> np.ndarray:
    """``grid`` with every interval split in ``k`` equal pieces."""
    if k <= 1:
        return grid
    d = np.diff(grid)
    return np.concatenate([(grid[:-1, None] + d[:, None] * (np.arange(k) / k)).ravel(), grid[-1:]])


def toppra_optimal_duration(q, t_demo, limits: Limits, *, max_step: float = MAX_GRID_STEP,
                            automatic_grid: bool = False, solver: str = "toppra",
                            refined: bool = False, subdivide: int = 1, dq=None, ddq=None) -> float:
    """The time-optimal duration (s) for the same path (the one
    :func:`time_segment` plays: the spline kept inside the position limits)
    under the hard velocity and acceleration limits (no margin, no jerk
    limit), rest to rest, ``ds/dt <= FASTEST_TEMPO_CAP`` as in fastest mode:
    the reference figure for ``fastest=True``, computed by toppra (imported
    here only). ``automatic_grid`` uses toppra's own grid and its default
    parametrizer; ``solver="own"`` uses mscript's reachability pass instead
    of toppra (same discretization, tested equal). ``refined`` uses the grid
    that fastest mode plans on (:func:`mscript.timing.pathtime.refine_grid`:
    split where the acceleration between grid points would be missed).
    ``subdivide=k`` splits every grid interval in ``k`` more: the optimum
    converges as the grid gets finer (a coarse grid holds ``d2s/dt2``
    constant over each interval, which overstates the optimum); on the
    bundled demos ``k = 32`` (about 1 ms of demonstrated time) is within 0.3%
    of ``k = 64``: the continuous optimum, for all practical purposes.
    ``automatic_grid`` returns the constant-``d2s/dt2`` duration of toppra's
    profile on the grid toppra proposes (its spline parametrizer's duration
    is unreliable: 64x on one demo). ``dq``, ``ddq``: knot tangents, as
    :func:`time_segment`'s."""
    q = np.asarray(q, dtype=np.float64)
    s = np.asarray(t_demo, dtype=np.float64) - float(t_demo[0])
    path = _Path(s, q, limits, dq, ddq)
    grid = _grid(s, max_step, END_REFINEMENT)
    if refined:
        moves = np.ptp(q, axis=0) > 0
        if dq is not None:
            moves |= np.any(np.asarray(dq) != 0, axis=0)
        cols = np.flatnonzero(moves)
        cols = cols if len(cols) else np.arange(1)
        grid = refine_grid(path, grid, cols, limits.v_max[cols] * VELOCITY_SHARE,
                           limits.a_max[cols] * ACCELERATION_SHARE, FASTEST_TEMPO_CAP)
    grid = _subdivide(grid, int(subdivide))
    if solver == "own":
        n1 = len(grid)
        d1, d2 = path.derivatives(grid, (1, 2))
        x = reachability(grid, d1, d2, np.tile(limits.v_max, (n1, 1)), np.tile(limits.a_max, (n1, 1)),
                         np.full(n1, FASTEST_TEMPO_CAP), np.full(n1, np.inf))
        t, _ = const_accel_times(grid, np.sqrt(x))
        return float(t[-1])
    from mscript.timing._toppra import import_toppra

    toppra = import_toppra()
    constraint = toppra.constraint
    _silence_toppra()
    if automatic_grid:
        cons = [constraint.JointVelocityConstraint(limits.v_max),
                constraint.JointAccelerationConstraint(limits.a_max)]
        cons.append(_tempo_constraint(FASTEST_TEMPO_CAP))
        inst = toppra.algorithm.TOPPRA(cons, path, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel")
        inst.compute_parameterization(0.0, 0.0)
        data = inst.problem_data
        if data.return_code != toppra.algorithm.ParameterizationReturnCode.Ok or data.sd_vec is None:
            raise MscriptError("toppra found no time-optimal parameterization")
        t, _ = _const_accel_times(np.asarray(data.gridpoints, dtype=np.float64),
                                  np.asarray(data.sd_vec, dtype=np.float64).reshape(-1))
        return float(t[-1])
    sd, _ = _toppra_solve(path, grid, limits.v_max, limits.a_max, FASTEST_TEMPO_CAP)
    if sd is None:
        raise MscriptError("toppra found no time-optimal parameterization")
    t, _ = _const_accel_times(grid, sd)
    return float(t[-1])


def jerk_bound_duration(q, t_demo, limits: Limits, *, max_step: float = MAX_GRID_STEP,
                        subdivide: int = 1, dq=None, ddq=None) -> float:
    """What the jerk limit alone forces on this path (s): the time-optimal
    duration under the hard velocity and acceleration limits plus ``ds/dt <=
    (j_max / |q3|)^(1/3)`` at every grid point, i.e. the path's own jerk
    ``q3 sd^3`` (q3 = d3q/ds3) within the limit (the other jerk terms, which involve
    ``sdd`` and ``sddd``, left out). An estimate rather than a strict bound
    (the terms can cancel), but a jerk-limited timing that stays on the path
    cannot be much shorter. ``subdivide`` as in :func:`toppra_optimal_duration`
    (``subdivide=32``: against the converged optimum, 1.01-1.04x on the
    bundled demos on g1). ``dq``, ``ddq``: knot tangents, as :func:`time_segment`'s."""
    q = np.asarray(q, dtype=np.float64)
    s = np.asarray(t_demo, dtype=np.float64) - float(t_demo[0])
    path = _Path(s, q, limits, dq, ddq)
    grid = _subdivide(_grid(s, max_step, END_REFINEMENT), int(subdivide))
    n1 = len(grid)
    d1, d2 = path.derivatives(grid, (1, 2))
    g0, g1 = grid[:-1], grid[1:]
    d3 = np.zeros(n1 - 1)
    for f in (1e-9, 0.25, 0.5, 0.75, 1 - 1e-9):
        d3 = np.maximum(d3, np.max(np.abs(path.derivatives(g0 + f * (g1 - g0), (3,))[0]) / limits.j_max, axis=1))
    d3p = np.maximum(np.concatenate([d3[:1], d3]), np.concatenate([d3, d3[-1:]]))
    with np.errstate(divide="ignore"):
        cap = np.minimum(FASTEST_TEMPO_CAP, np.where(d3p > 0, np.cbrt(1.0 / d3p), np.inf))
    x = reachability(grid, d1, d2, np.tile(limits.v_max, (n1, 1)), np.tile(limits.a_max, (n1, 1)),
                     cap, np.full(n1, np.inf))
    t, _ = const_accel_times(grid, np.sqrt(x))
    return float(t[-1])


def smoothing_window(limits: Limits) -> float:
    """The jerk stage's averaging window, seconds: :data:`WINDOW_FACTOR` times
    the longest ``a_max / j_max`` (the time the jerk limit needs to swing the
    acceleration from one limit to the other is twice that)."""
    return float(WINDOW_FACTOR * np.max(limits.a_max / limits.j_max))


# ---------------------------------------------------------------- paths


def time_segment(q, t_demo, limits: Limits, *, speed: float = 1.0, fastest: bool = False,
                 label: str = "", span: Span | None = None,
                 parts: Sequence[SourceInterval] = (), max_step: float = MAX_GRID_STEP,
                 window: float | None = None, check_rate: float = CHECK_RATE,
                 refine: bool | None = None, dq: np.ndarray | None = None,
                 ddq: np.ndarray | None = None) -> Segment:
    """Time a path through postures, at the demonstrated tempo where the robot can.

    Args:
        q: ``(n_points, n_joints)`` postures along the path, rad (dense frames
            or key frames), inside the position limits; ``n_points >= 2``.
        t_demo: ``(n_points,)`` demonstrated times, seconds, increasing.
        limits: the robot's limits (joint order of ``q``'s columns).
        speed: tempo factor (> 0): ``ds/dt <= speed`` where ``s`` is
            demonstrated time, so the segment lasts at least
            ``demonstrated / speed``.
        fastest: drop the tempo bound: as fast as the limits allow (near
            time-optimal), no slow-down warnings; averaged over the centred
            window (:data:`FASTEST_CENTERED`; ``info["centered_window"]``).
        label, span: what and where, for messages and the source map.
        parts: sub-intervals of the path that other script constructs
            produced, as ``SourceInterval``s in demonstrated time (seconds
            from ``t_demo[0]``); mapped to segment times in the result.
        max_step: largest grid step, seconds of demonstrated time.
        window: the jerk stage's averaging window, seconds (default
            :func:`smoothing_window`).
        check_rate: Hz at which the planning loop checks the samples (as
            :func:`mscript.timing.check_limits` does, plus their exact jerk);
            :func:`mscript.timing.sample` at this rate reuses the check, at
            another rate it checks again.
        dq, ddq: ``(n_points, n_joints)`` velocities (rad/s) and accelerations
            (rad/s^2) of the path at the postures, in demonstrated time (key
            frames that carry their tangents, :mod:`mscript.keyframes.tangent`):
            the path is then the quintic Hermite curve through them; by
            default the clamped C2 cubic spline through the postures.
        refine: split the grid where the reachability pass would miss
            acceleration between grid points
            (:func:`mscript.timing.pathtime.refine_grid`): fewer and smaller
            slow-downs by the checks, 5-10% shorter on mocap, about twice
            the cost. Default: in fastest mode only.

    Returns:
        a ``"path"`` :class:`Segment`, jerk-limited, on the path, at rest at
        both ends, with a warning per stretch the limits slow down.

    Raises:
        MscriptError: bad shapes, NaN, times not increasing, fewer than two
            postures, a posture outside the position limits, or no timing found.
    """
    what = _where(span, label)
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise MscriptError(f"cannot time {what}: speed must be more than 0, got {speed!r}", span)
    q, t = _check_postures(q, t_demo, limits, label, span)
    q = np.clip(q, limits.q_min, limits.q_max)  # within POSITION_TOLERANCE already
    if ddq is not None and dq is None:
        raise MscriptError(f"cannot time {what}: knot accelerations need knot velocities", span)
    tangents = []
    for name, arr in (("velocities", dq), ("accelerations", ddq)):
        if arr is None:
            tangents.append(None)
            continue
        arr = np.asarray(arr, dtype=float)
        if arr.shape != q.shape or not np.all(np.isfinite(arr)):
            raise MscriptError(f"cannot time {what}: knot {name} need shape {q.shape} and finite values, "
                               f"got {arr.shape}", span)
        tangents.append(arr)
    dq, ddq = tangents
    s_knots = t - t[0]
    path = _Path(s_knots, q, limits, dq, ddq)
    grid = _grid(s_knots, max_step, END_REFINEMENT)
    w = smoothing_window(limits) if window is None else float(window)
    sd_cap = speed * (FASTEST_TEMPO_CAP if fastest else 1.0)
    # joints that do not move along the path bind no limit: left out of the timing
    moves = np.ptp(q, axis=0) > 0
    for arr in (dq, ddq):
        if arr is not None:
            moves |= np.any(arr != 0, axis=0)
    cols = np.flatnonzero(moves)
    if len(cols) == 0:
        cols = np.arange(1)
    try:
        if fastest if refine is None else refine:
            grid = refine_grid(path, grid, cols, limits.v_max[cols] * VELOCITY_SHARE,
                               limits.a_max[cols] * ACCELERATION_SHARE, sd_cap)
        if fastest:
            grid = _subdivide(grid, FASTEST_SPLIT)
        shares = (FASTEST_VELOCITY_SHARE, FASTEST_ACCELERATION_SHARE) if fastest else \
            (VELOCITY_SHARE, ACCELERATION_SHARE)
        kw = dict(v_share=shares[0], a_share=shares[1], sd_cap=sd_cap, window=w, cols=cols, gentle=fastest,
                  interior=not fastest, points=split_points(FASTEST_SPLIT) if fastest else None)
        if fastest:  # looser first caps: the checks decide (default mode keeps its own, byte for byte)
            kw.update(jerk_share=FASTEST_JERK_SHARE, u_share=FASTEST_U_SHARE)
        centered = fastest and FASTEST_CENTERED

        def plan(**extra) -> PathTimer:
            timer = PathTimer(path, grid, limits.v_max, limits.a_max, limits.j_max, **kw, **extra)
            timer.refine(1.0 / check_rate)
            return timer

        try:
            timer = plan(centered=centered)
        except (ValueError, ArithmeticError, FloatingPointError):
            if not centered:
                raise
            # the centred window found none (not seen on the demos): the trailing one
            centered = False
            timer = plan()
        if centered and s_knots[-1] / speed <= FASTEST_ALTERNATIVES_UP_TO:
            for ramp in FASTEST_ALTERNATIVE_RAMPS:   # the shortest of whole, checked plans
                try:
                    other = plan(centered=True, ramp=ramp)
                except (ValueError, ArithmeticError, FloatingPointError):
                    continue
                if other.timing.duration < timer.timing.duration:
                    timer = other
    except (ValueError, ArithmeticError, FloatingPointError) as exc:
        raise MscriptError(f"cannot time {what}: no jerk-limited timing found ({exc})"
                           f"{_culprit(path, grid, None, limits, 0)}", span,
                           hint="the path may turn too sharply for the limits; smooth it or add postures") from None
    ref = _PathReference(timer)
    demonstrated = float(s_knots[-1] / speed)
    slowdowns: tuple[SlowDown, ...] = ()
    warnings: tuple[Diagnostic, ...] = ()
    if not fastest:
        # held down by a jerk cap (the path's own jerk, the window's reach, or
        # the checks) rather than by the tempo
        jerk_held = timer.lowered | ((timer.sd >= 0.995 * timer.sd_cap) & (timer.sd_cap < 0.999 * sd_cap))
        slowdowns = _slowdowns(path, grid, timer.sd, timer.t + 0.5 * w, timer.u, speed,
                               limits.v_max * VELOCITY_SHARE, limits.a_max * ACCELERATION_SHARE, limits,
                               jerk_held, moving=(cols, timer.d1, timer.d2))
        if slowdowns:
            hint_speed = _even_speed(path, grid, limits, speed, cols)
            warnings = tuple(_slowdown_warning(sl, limits, label, span, hint_speed if k == 0 else -1.0)
                             for k, sl in enumerate(slowdowns))
    if parts:
        ts = ref.time_of(np.array([x for p in parts for x in (p.start, p.end)], dtype=np.float64))
        mapped = tuple(SourceInterval(float(ts[2 * k]), float(ts[2 * k + 1]), p.label, p.span)
                       for k, p in enumerate(parts))
    else:
        mapped = ()
    zeros = np.zeros(limits.n_joints)
    return Segment(
        kind="path", label=label, span=span, joint_names=limits.joint_names,
        duration=float(timer.timing.duration), evaluate=ref, q_start=q[0], q_end=q[-1], v_start=zeros,
        a_start=zeros, demonstrated=demonstrated, warnings=warnings, slowdowns=slowdowns,
        parts=mapped,
        info={"grid_points": int(len(grid)), "postures": int(len(q)), "speed": float(speed),
              "fastest": bool(fastest), "window": w, "centered_window": bool(timer.centered),
              "rounds": int(timer.rounds),
              "flattened_knots": int(path.flattened.sum()),
              "spline_overshoot": float(path.spline_overshoot.max(initial=0.0))},
    )

def _culprit(path: _Path, grid, data, limits: Limits, i: int | None = None) -> str:
    """``: joint 'x' (acceleration limit ...) near 1.2 s`` where toppra gave up, if it can tell."""
    try:
        if i is None:
            K = getattr(data, "K", None)
            if K is None:
                return ""
            K = np.asarray(K)
            bad = np.flatnonzero(~np.all(np.isfinite(K), axis=1) | (K[:, 1] < K[:, 0]))
            if len(bad) == 0:
                return ""
            i = int(bad[-1])
        d2 = np.abs(path(grid[i:i + 1], 2))[0] / limits.a_max
        d1 = np.abs(path(grid[i:i + 1], 1))[0] / limits.v_max
        j = int(np.argmax(np.maximum(d1, d2)))
        kind = "acceleration" if d2[j] >= d1[j] else "velocity"
        return f": joint '{limits.joint_names[j]}' ({kind} limit) near {grid[i]:.3f} s"
    except Exception:  # noqa: BLE001 - best effort diagnosis only
        return ""


def _slowdowns(path, grid, sd, t_grid, u, speed, v_lim, a_lim, limits: Limits,
               lowered=None, moving=None) -> tuple[SlowDown, ...]:
    """Stretches slower than demonstrated. ``v_lim``, ``a_lim`` ``(n,)`` (or ``(N+1,
    n)``): the limits the profile was planned with; ``lowered`` ``(N+1,)``: grid
    points the jerk checks slowed down; ``moving``: ``(cols, d1, d2)``, the joints
    that move and their ``q'``, ``q''`` at the grid points ``(N+1, len(cols))``
    (the others bind nothing; default: every joint, from ``path``)."""
    ds = np.diff(grid)
    dt = np.diff(t_grid)
    demo = ds / speed
    slow = dt > demo * (1 + 0.25 * (SLOWDOWN_RATIO - 1))
    if not slow.any():
        return ()
    if lowered is None:
        lowered = np.zeros(len(grid), dtype=bool)
    # runs of slow intervals, merged across short gaps
    idx = np.flatnonzero(slow)
    breaks = np.flatnonzero(grid[idx[1:]] - grid[idx[:-1] + 1] > SLOWDOWN_MERGE_GAP)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]]) + 1  # exclusive interval index
    if moving is None:
        cols = np.arange(limits.n_joints)
        d1 = path(grid, 1)
        d2 = path(grid, 2)
    else:
        cols, d1, d2 = moving
        cols = np.asarray(cols)
    v_lim = np.asarray(v_lim)[..., cols]
    a_lim = np.asarray(a_lim)[..., cols]
    x = sd * sd
    vel_use = np.abs(d1) * sd[:, None] / v_lim
    u_left = np.concatenate([[0.0], u])
    u_right = np.concatenate([u, [0.0]])
    acc_use = np.maximum(np.abs(d1 * u_left[:, None] + d2 * x[:, None]),
                         np.abs(d1 * u_right[:, None] + d2 * x[:, None])) / a_lim
    jerk_use = np.abs(d1) / limits.j_max[cols]  # who the jerk checks slow down: the fastest-moving joints

    def top(values) -> int:  # the joint of the largest value (joint 0 if none moves: all zero)
        k = int(np.argmax(values))
        return int(cols[k]) if values[k] > 0 else 0

    out = []
    for i0, i1 in zip(starts, ends):
        t_sum = float(t_grid[i1] - t_grid[i0])
        d_sum = float((grid[i1] - grid[i0]) / speed)
        if t_sum - d_sum < SLOWDOWN_MIN_EXTRA or t_sum < SLOWDOWN_RATIO * d_sum:
            continue
        pts = slice(i0, i1 + 1)
        use = np.maximum(vel_use[pts], acc_use[pts])  # (m, len(cols))
        binding = use >= 0.995
        counts = binding.sum(axis=0)
        if counts.max(initial=0) == 0 and lowered[pts].any():
            order = [top(jerk_use[pts].max(axis=0))]
            kinds = ["jerk"]
        else:
            if counts.max(initial=0) == 0:
                order = [top(use.max(axis=0))]
            else:
                ks = [int(k) for k in np.lexsort((np.arange(len(cols)), -counts)) if counts[k] > 0]
                order = [int(cols[k]) for k in ks if counts[k] >= 0.25 * counts.max()][:3]
            kinds = []
            for j in order:
                k = int(np.searchsorted(cols, j))
                if k < len(cols) and cols[k] == j:
                    vmax = float(vel_use[pts, k].max())
                    amax = float(acc_use[pts, k].max())
                else:  # a joint that does not move
                    vmax = amax = 0.0
                kinds.append("velocity" if vmax >= amax else "acceleration")
        out.append(SlowDown(
            demo_start=float(grid[i0]), demo_end=float(grid[i1]), start=float(t_grid[i0]),
            end=float(t_grid[i1]), ratio=t_sum / d_sum,
            joints=tuple(limits.joint_names[j] for j in order), kinds=tuple(kinds)))
    return tuple(out)


def _even_speed(path, grid, limits: Limits, speed: float, cols=None) -> float:
    """The ``speed`` at which uniform scaling of this path meets the limits (no
    slow-down): velocity, acceleration and the path's own jerk (``q3 c^3``);
    ``cols``: the joints that move (the others bind nothing; default all)."""
    cols = np.arange(limits.n_joints) if cols is None else np.asarray(cols)
    d1, d2 = path.derivatives(grid, (1, 2), cols)
    d1, d2 = np.abs(d1), np.abs(d2)
    mid = 0.5 * (grid[1:] + grid[:-1])
    d3 = np.abs(path.derivatives(mid, (3,), cols)[0])
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        c = min(float(np.min(limits.v_max[cols] * VELOCITY_SHARE / d1)),
                float(np.sqrt(np.min(limits.a_max[cols] * ACCELERATION_SHARE / d2))),
                float(np.cbrt(np.min(limits.j_max[cols] * 0.9 / d3))))
    return min(c, speed)


def _slowdown_warning(sl: SlowDown, limits: Limits, label: str, span: Span | None,
                      even_speed: float) -> Diagnostic:
    parts = []
    for name, kind in zip(sl.joints, sl.kinds):
        j = limits.joint_names.index(name)
        if kind == "velocity":
            lim = f"velocity limit {limits.v_max[j]:.3g} rad/s"
        elif kind == "jerk":
            lim = f"jerk limit {limits.j_max[j]:.3g} rad/s^3"
        else:
            lim = f"acceleration limit {limits.a_max[j]:.3g} rad/s^2"
        parts.append(f"the {joint_phrase(name)} ({lim})")
    who = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    verb = "needs" if len(parts) == 1 else "need"
    pct = (sl.ratio - 1) * 100
    prefix = f"{label}: " if label else ""
    msg = (f"{prefix}{who} {verb} {pct:.0f}% more time than demonstrated between "
           f"{sl.demo_start:.2f} s and {sl.demo_end:.2f} s")
    hint = None
    if even_speed > 0:
        hint = (f"to keep the tempo even instead, slow the whole motion down "
                f"(speed {math.floor(even_speed * 100):d}% or less)")
    return Diagnostic(msg, span, hint=hint, severity="warning")


# ---------------------------------------------------------------- transitions


_RUCKIG_OK = None


def _ruckig_result_text(result) -> str:
    import ruckig

    return {
        ruckig.Result.Error: "an unclassified error",
        ruckig.Result.ErrorInvalidInput: "an invalid input (a state outside the limits?)",
        ruckig.Result.ErrorPositionalLimits: "the position limits",
        ruckig.Result.ErrorExecutionTimeCalculation: "a failed duration calculation",
        ruckig.Result.ErrorSynchronizationCalculation: "a failed time synchronization",
    }.get(result, str(result))


def _vector(x, n: int, name: str, what: str, span: Span | None) -> np.ndarray:
    try:
        a = np.array(x, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise MscriptError(f"cannot plan {what}: {name} is not a posture of numbers", span) from None
    if a.shape != (n,):
        raise MscriptError(f"cannot plan {what}: {name} has {a.size} values, expected {n} (one per joint)", span)
    if not np.all(np.isfinite(a)):
        raise MscriptError(f"cannot plan {what}: {name} has a value that is not a finite number", span)
    return a


class _RuckigReference:
    """``evaluate(t)`` of a ruckig trajectory (exact; jerk-limited)."""

    def __init__(self, traj, q_end: np.ndarray):
        self.traj = traj
        self.duration = float(traj.duration)
        self.q_end = q_end

    def __call__(self, t: np.ndarray):
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        n = len(self.q_end)
        q = np.empty((len(t), n))
        v = np.empty((len(t), n))
        a = np.empty((len(t), n))
        at = self.traj.at_time
        for k, tk in enumerate(t.tolist()):
            q[k], v[k], a[k] = at(tk)
        return q, v, a


def transition(q0, q1, limits: Limits, *, v0=None, a0=None, label: str = "transition",
               span: Span | None = None) -> Segment:
    """The shortest jerk-limited move from ``q0`` (at rest, or moving at
    ``v0``/``a0``) to rest at ``q1``: ruckig, offline, time-synchronized.

    Args:
        q0, q1: ``(n_joints,)`` postures, rad, inside the position limits.
        limits: hard limits (no margin: the result is sampled as it is).
        v0, a0: ``(n_joints,)`` initial velocity (rad/s) and acceleration
            (rad/s^2), default zero; must be inside the limits.
        label, span: for messages and the source map (span None: inserted).

    Raises:
        MscriptError: bad shapes or values, postures outside the limits, or
            any ruckig result other than Working/Finished.
    """
    import ruckig

    what = f"'{label}'" if label else "the transition"
    n = limits.n_joints
    q0 = _vector(q0, n, "the start posture", what, span)
    q1 = _vector(q1, n, "the end posture", what, span)
    v0 = np.zeros(n) if v0 is None else _vector(v0, n, "the start velocity", what, span)
    a0 = np.zeros(n) if a0 is None else _vector(a0, n, "the start acceleration", what, span)
    _check_inside(np.stack([q0, q1]), None, limits, what, span)
    if np.any(np.abs(v0) > limits.v_max * (1 + 1e-9)) or np.any(np.abs(a0) > limits.a_max * (1 + 1e-9)):
        j = int(np.argmax(np.maximum(np.abs(v0) / limits.v_max, np.abs(a0) / limits.a_max)))
        raise MscriptError(f"cannot plan {what}: joint '{limits.joint_names[j]}' starts at "
                           f"{v0[j]:.3g} rad/s, {a0[j]:.3g} rad/s^2, outside its limits "
                           f"({limits.v_max[j]:.3g} rad/s, {limits.a_max[j]:.3g} rad/s^2)", span)
    inp = ruckig.InputParameter(n)
    inp.current_position = q0.tolist()
    inp.current_velocity = v0.tolist()
    inp.current_acceleration = a0.tolist()
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = limits.v_max.tolist()
    inp.max_acceleration = limits.a_max.tolist()
    inp.max_jerk = limits.j_max.tolist()
    otg = ruckig.Ruckig(n)
    traj = ruckig.Trajectory(n)
    try:
        result = otg.calculate(inp, traj)
    except Exception as exc:  # ruckig raises RuckigError on invalid input  # noqa: BLE001
        raise MscriptError(f"cannot plan {what}: ruckig refused it ({exc})", span) from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise MscriptError(f"cannot plan {what}: ruckig failed with {_ruckig_result_text(result)}", span)
    ref = _RuckigReference(traj, q1)
    return Segment(
        kind="transition", label=label, span=span, joint_names=limits.joint_names,
        duration=float(traj.duration), evaluate=ref, q_start=q0, q_end=q1, v_start=v0, a_start=a0,
        info={"ruckig_duration": float(traj.duration)},
    )
