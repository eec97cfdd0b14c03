"""Key-frame benchmark: every non-walk clip in ../shared/demos, retargeted to G1 (cached).

Per clip: dense frames, then

* ``ours``: the default (:class:`KeyframeOptions`): the paper's Lowe + Fuzzy
  ART, then the error-bounded refinement with fitted key postures (and, on clips of at most 600 frames,
  the exact search of ``refine._exact_prune``). Key frames, compression (dense /
  key), and the playback error from the key frames against the dense
  motion: the worst joint's RMS and the largest error of any joint at any
  frame (degrees). ``*``: meets all targets, ``!``: breaks an error bound;
* ``uni@ours``: uniform subsampling with as many key frames as ours (RMS, max), with the dense
  postures at its keys, then (``fitted``) with the least-squares key postures at them
  (:func:`uniform_fitted_error`: the least RMS any postures give there);
* ``paper``: Lowe + Fuzzy ART alone (``refine=False``): keys, RMS, max;
* ``uni@paper`` and ``dp@paper``: uniform subsampling and Douglas-Peucker
  with as many key frames as the paper's method (RMS, max). Douglas-Peucker
  here splits, over all joints at once, the segment farthest from its chord
  (in the same time-angle plane as Lowe's method) until it has that many.

Every method is played back the same way: the timing stage's path through
the key postures (the clamped C2 cubic spline, flattened where it would
leave G1's position limits: :func:`mscript.keyframes.timing_path`), which
is what the robot plays. Targets: compression >= 8x with RMS
<= 3 deg and max <= 8 deg on every joint, and the extraction of a 60 s clip
(the 63 s dance) under 100 ms (best of 7 after one warm-up run, wall clock
and CPU time; measure with OMP_NUM_THREADS=1, and on a shared machine read
the CPU time).

``--bounds`` adds a lower bound on the key frames any placement needs for
3/8 deg (see :func:`lower_bound`) and, for clips of at most ``--exhaustive``
frames (default 60), whether any choice of ``n // 8`` keys keeps both bounds
with the plain spline (exhaustive search: whether 8x is possible at all).
It takes two to four minutes (the 4 million key sets of the 59-frame clip).

``--natural-ends`` (with ``--bounds``) repeats a failed exhaustive search
with natural spline ends (zero end curvature, free end slopes), to tell
whether the clamped ends are what makes 8x impossible.

``--free-greedy N`` (a heuristic, seconds per clip) drops keys from ours,
on each clip of at most N frames that misses 8x, while key postures fitted
to the dense path (:func:`fit_free_postures`) keep both bounds on the
timing path: how few keys fitted postures need (an upper bound on the
optimum).

``--free-postures MODE`` asks, for each clip of at most ``--exhaustive``
frames that misses 8x, whether ANY key postures (fitted values, not the dense
postures) at some choice of ``n // 8`` key frames keep both bounds: every
choice is tried, the key values of each left free (see
:func:`free_postures_search`). ``spline``: played as the plain clamped
spline (as the exhaustive search); ``timing``: as the robot plays it (the
timing path, flattened at the limits); ``both``. ``spline`` takes seconds on
the 51-frame clip and about ten minutes on the 59-frame one; ``timing``
about ten minutes on the 51-frame clip and is not run on clips with more
than ``--free-timing-frames`` frames (default 55: hours).

``--pinned-ends`` asks the same on the plain spline with the first and last key values pinned to the
dense postures, as the extraction has them (:func:`pinned_ends_search`: least squares on the interior
values, certified; the key sets it cannot rule out fitted and played as the extraction does). About three
minutes on the 59-frame clip.

    python bench/bench_keyframes.py [--robot g1] [--cache DIR] [--bounds] [--exhaustive 60] [--natural-ends]
                                    [--free-postures spline|timing|both] [--free-timing-frames 55]
                                    [--free-greedy 400] [--pinned-ends]
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mscript.demos import SUPPORTED_EXTENSIONS, read_demo  # noqa: E402
from mscript.keyframes import KeyframeOptions, as_curve, extract_keyframes, frame_tangents, timing_path  # noqa: E402
from mscript.keyframes.refine import _hermite, _window_slopes  # noqa: E402
from mscript.retarget import Cache, retarget  # noqa: E402
from mscript.robots import load_robot  # noqa: E402

DEMOS = REPO.parent / "shared" / "demos"
#: Walks (by the MANIFEST's description): excluded, as the brief says.
WALKS = ("dataset-1_walk_normal_001.bvh", "neutral_01_000.bvh", "131_01.bvh")
TARGET_COMPRESSION, TARGET_RMS, TARGET_MAX, TARGET_MS = 8.0, 3.0, 8.0, 100.0
LONG_CLIP = "dataset-1_dance-short_normal_001.bvh"


def clips() -> list[Path]:
    return sorted(p for p in DEMOS.rglob("*") if p.suffix.lower() in SUPPORTED_EXTENSIONS
                  and p.suffix.lower() == ".bvh" and p.name not in WALKS)


def playback_error(path, keys: np.ndarray, limits, tangents=None) -> tuple[float, float]:
    """(worst joint RMS, largest error) in degrees of the timing stage's path through ``path.q[keys]``
    (with ``tangents``, the ``(v, a)`` of every frame from :func:`frame_tangents`: through the keys'
    postures, velocities and accelerations, as quintic key frames are played)."""
    t = np.asarray(path.times, float)
    v, a = (None, None) if tangents is None else (tangents[0][keys], tangents[1][keys])
    d = np.degrees(timing_path(t[keys], path.q[keys], t, *limits, v, a) - path.q)
    return float(np.sqrt((d ** 2).mean(axis=0)).max()), float(np.abs(d).max())


def uniform_fitted_error(path, k: int, limits) -> tuple[float, float]:
    """(worst joint RMS, largest error) in degrees of uniform subsampling with ``k`` keys and FITTED key
    postures: per joint the least-squares key values (the least RMS any values give, no max bound), held to
    the limits and the demonstrated range, played on the timing path. A fairer comparison with ours than
    the dense postures at the uniform keys."""
    from mscript.keyframes.fit import FitBounds, fit_key_values

    t = np.asarray(path.times, float)
    q = np.asarray(path.q, float)
    keys = uniform_keys(path.n_frames, k)
    moving = np.flatnonzero(np.ptp(q, axis=0) > 0)
    d = np.degrees(q[:, moving])
    lo, hi = (np.degrees(np.asarray(a, float)[moving]) for a in limits)
    fb = FitBounds(d, d - 1e9, d + 1e9, np.maximum(lo, d.min(0)), np.minimum(hi, d.max(0)), pin_ends=False)
    y, _ = fit_key_values(t, keys, fb, rounds=0)
    Q = q[keys].copy()
    Q[:, moving] = np.radians(y)
    e = np.degrees(timing_path(t[keys], Q, t, *limits) - q)
    return float(np.sqrt((e ** 2).mean(axis=0)).max()), float(np.abs(e).max())


def uniform_keys(n: int, k: int) -> np.ndarray:
    """``k`` frames of ``n`` evenly spread, ends included."""
    return np.unique(np.rint(np.linspace(0, n - 1, max(k, 2))).astype(int))


def dp_keys(path, k: int, angular_speed: float = 90.0) -> np.ndarray:
    """Douglas-Peucker to exactly ``k`` frames over all joints: split the segment whose farthest point (any
    joint, perpendicular distance in the time-angle plane of :func:`as_curve`) is farthest, until ``k``."""
    x, y = as_curve(path.times, path.q, angular_speed)
    n = len(x)

    def farthest(i, j):
        if j - i < 2:
            return None
        dx, dy = x[j] - x[i], y[j] - y[i]
        px, py = x[i + 1:j, None] - x[i], y[i + 1:j] - y[i]
        d = (np.abs(dx * py - dy * px) / np.maximum(np.hypot(dx, dy), 1e-12)).max(axis=1)
        m = int(np.argmax(d))
        return (-float(d[m]), i, j, i + 1 + m)

    keys = {0, n - 1}
    heap = [s for s in [farthest(0, n - 1)] if s]
    while len(keys) < k and heap:
        _, i, j, m = heapq.heappop(heap)
        keys.add(m)
        heap.extend(s for s in (farthest(i, m), farthest(m, j)) if s)
        heapq.heapify(heap)
    return np.array(sorted(keys))


# ------------------------------------------------------------------ feasibility


def lower_bound(path, rms: float = TARGET_RMS, mx: float = TARGET_MAX, max_frames: int = 600) -> int | None:
    """A lower bound on the key frames of ANY piecewise-cubic playback through key postures (the spline's
    included: it is one) that keeps every joint within ``rms`` RMS and ``mx`` at every frame.

    Relaxation: each piece between two keys may be any cubic through its two
    end postures (two free coefficients per joint, no continuity). For a
    piece, the least-squares cubic gives the smallest squared error any such
    cubic can have; its RMS over the piece's frames is also at most the max
    error of any cubic (RMS <= max). So a piece is possible only if, for
    every joint, that RMS is <= ``mx``, and a set of pieces only if, for each
    joint, their least squared errors sum to <= ``n rms^2``. A dynamic
    programme over the last key then gives, per joint, the fewest keys with
    possible pieces and a squared error within budget; the largest over the
    joints is the bound. It ignores the spline's continuity, so the true
    optimum can be far above it. ``None`` for clips over ``max_frames``
    frames (the table of pieces is ``n^2`` per joint).
    """
    t = np.asarray(path.times, float)
    y = np.degrees(np.asarray(path.q, float))
    y = y[:, np.ptp(y, axis=0) > 0]
    n, J = y.shape
    if J == 0 or n <= 2:
        return min(n, 2)
    if n > max_frames:
        return None
    top = n - 1
    sse = np.full((n, top + 1, J), np.inf)       # sse[i, L]: least squared error of the piece i .. i + L
    sse[:-1, 1] = 0.0
    sse[:-2, 2] = 0.0                            # one interior frame, two free coefficients
    for L in range(3, top + 1):
        i = np.arange(n - L)
        k = i[:, None] + np.arange(1, L)[None, :]
        u = (t[k] - t[i, None]) / (t[i + L] - t[i])[:, None]
        r = y[k] - y[i][:, None] - (y[i + L] - y[i])[:, None] * u[..., None]
        b1 = u * (1 - u)
        b2 = b1 * u
        a11, a12, a22 = (b1 * b1).sum(1), (b1 * b2).sum(1), (b2 * b2).sum(1)
        r1, r2 = np.einsum("ml,mlj->mj", b1, r), np.einsum("ml,mlj->mj", b2, r)
        det = (a11 * a22 - a12 ** 2)[:, None]
        proj = (a22[:, None] * r1 ** 2 - 2 * a12[:, None] * r1 * r2 + a11[:, None] * r2 ** 2) / det
        sse[i, L] = np.maximum((r ** 2).sum(1) - proj, 0.0)
    inner = np.maximum(np.arange(top + 1) - 1, 1)[None, :, None]
    ok = (sse / inner <= mx ** 2 + 1e-9).all(axis=2)
    cost = np.where(ok[:, :, None], sse, np.inf)
    f = np.full((n, J), np.inf)
    f[0] = 0.0
    first = np.zeros(J, dtype=int)
    keys = 1
    while (first == 0).any() and keys < n:
        keys += 1
        g = np.full((n, J), np.inf)
        for L in range(1, top + 1):
            np.minimum(g[L:], f[:n - L] + cost[:n - L, L], out=g[L:])
        f = g
        first[(first == 0) & (f[-1] <= n * rms ** 2)] = keys
    first[first == 0] = n
    return int(first.max())


def key_sets(n: int, k: int, batch: int):
    """Every choice of ``k`` key frames of ``n`` with the first and the last, ``(B, k)`` at a time
    (at most ``batch`` rows), in lexicographic order."""
    combos = itertools.combinations(range(1, n - 1), k - 2)
    while True:
        chunk = np.array(list(itertools.islice(combos, batch)), dtype=np.intp).reshape(-1, k - 2)
        if not len(chunk):
            return
        yield np.column_stack([np.zeros(len(chunk), np.intp), chunk, np.full(len(chunk), n - 1)])


def exhaustive_feasible(path, k: int, rms: float = TARGET_RMS, mx: float = TARGET_MAX,
                        batch: int = 4000, ends: str = "clamped") -> tuple[bool, float]:
    """Whether some choice of ``k`` key frames (ends included) keeps both bounds with the plain spline,
    by trying every one; also the best ``max(worst max / mx, worst RMS / rms)`` found (<= 1: feasible).

    ``ends``: ``"clamped"`` (zero end slopes, what the robot plays) or ``"natural"`` (zero end
    curvature: free end slopes, for a clip that ends mid-motion)."""
    t = np.asarray(path.times, float)
    y = np.degrees(np.asarray(path.q, float))
    y = y[:, np.ptp(y, axis=0) > 0]
    n = len(t)
    best = np.inf
    for keys in key_sets(n, k, batch):
        err = _batch_spline_error(t, y, keys, ends)
        score = np.maximum(err.max(axis=(1, 2)) / mx, np.sqrt((err ** 2).mean(axis=1)).max(axis=1) / rms)
        best = min(best, float(score.min()))
        if best <= 1.0:
            return True, best
    return bool(best <= 1.0), float(best)


def _batch_spline_error(t, y, keys, ends: str = "clamped"):
    """``(B, n, J)`` absolute errors of the clamped (or natural) splines through ``y[keys[b]]`` (``keys``
    ``(B, K)``): the knot slopes by a Thomas solver, vectorized over the ``B`` key sets and ``J`` joints."""
    B, K = keys.shape
    x, v = t[keys], y[keys]                                   # (B, K), (B, K, J)
    h = np.diff(x, axis=1)
    if ends == "natural":
        m = _natural_slopes(x, v)
    else:
        rest = np.zeros((B, v.shape[2]))
        m = _window_slopes(x, v, rest, rest)                  # zero end slopes: at rest at both ends
    f = np.arange(len(t))
    idx = np.clip((keys[:, None, :] <= f[None, :, None]).sum(-1) - 1, 0, K - 2)
    bi = np.arange(B)[:, None]
    x0, hh = x[bi, idx], h[bi, idx][..., None]
    u = ((t[None, :] - x0)[..., None]) / hh
    val = _hermite(u, hh, v[bi, idx], v[bi, idx + 1], m[bi, idx], m[bi, idx + 1])
    return np.abs(val - y[None])


def _natural_slopes(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Knot slopes ``(B, K, J)`` of the natural C2 cubic splines (zero curvature at both ends) through
    ``v`` ``(B, K, J)`` at ``x`` ``(B, K)``: the full tridiagonal system by Thomas' algorithm, vectorized
    over the ``B`` key sets and ``J`` joints (a loop over the ``K`` knots only)."""
    B, K, J = v.shape
    h = np.diff(x, axis=1)[..., None]                          # (B, K-1, 1)
    d = np.diff(v, axis=1) / h
    sub, dia, sup = np.zeros((B, K, 1)), np.zeros((B, K, 1)), np.zeros((B, K, 1))
    rhs = np.zeros((B, K, J))
    sub[:, 1:-1], sup[:, 1:-1] = 1 / h[:, :-1], 1 / h[:, 1:]
    dia[:, 1:-1] = 2 * (1 / h[:, :-1] + 1 / h[:, 1:])
    rhs[:, 1:-1] = 3 * (d[:, :-1] / h[:, :-1] + d[:, 1:] / h[:, 1:])
    dia[:, 0], sup[:, 0], rhs[:, 0] = 2 / h[:, 0], 1 / h[:, 0], 3 * d[:, 0] / h[:, 0]
    sub[:, -1], dia[:, -1], rhs[:, -1] = 1 / h[:, -1], 2 / h[:, -1], 3 * d[:, -1] / h[:, -1]
    cp, dp = np.zeros_like(sup), np.zeros_like(rhs)
    cp[:, 0], dp[:, 0] = sup[:, 0] / dia[:, 0], rhs[:, 0] / dia[:, 0]
    for i in range(1, K):
        den = dia[:, i] - sub[:, i] * cp[:, i - 1]
        cp[:, i], dp[:, i] = sup[:, i] / den, (rhs[:, i] - sub[:, i] * dp[:, i - 1]) / den
    m = np.empty_like(rhs)
    m[:, -1] = dp[:, -1]
    for i in range(K - 2, -1, -1):
        m[:, i] = dp[:, i] - cp[:, i] * m[:, i + 1]
    return m


# ------------------------------------------------------------------ free key postures

#: deg: slack on the free-posture verdicts. A key set is declared infeasible only where a certified lower
#: bound on the best max error exceeds the bound by more than this (floating point and solver tolerances).
FREE_SLACK = 1e-6
#: deg: how far inside the limits the spline's Bernstein coefficients must stay for the timing stage to play
#: the plain spline (it flattens knots where the curve comes within 1e-5 rad = 5.7e-4 deg of a limit).
FREE_LIMIT_MARGIN = 1e-3


def spline_bases(t: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The clamped spline as linear maps, for ``B`` key sets ``keys`` ``(B, K)`` (ends included) of frames at
    ``t`` ``(n,)``: ``S`` ``(B, n, K)``, the values at every frame, and ``M`` ``(B, K, K)``, the knot slopes,
    of the splines through the ``K`` unit key vectors (``S[b] @ y`` is the spline through key values ``y``).

    Built vectorized (Thomas' algorithm, as :func:`_batch_spline_error`); :func:`check_bases` checks it
    against the package's own :func:`mscript.keyframes.motion.interpolate`."""
    B, K = keys.shape
    x = t[keys]
    eye = np.ascontiguousarray(np.broadcast_to(np.eye(K), (B, K, K)))
    rest = np.zeros((B, K))
    m = _window_slopes(x, eye, rest, rest)                      # (B, K knots, K unit vectors)
    f = np.arange(len(t))
    idx = np.clip((keys[:, None, :] <= f[None, :, None]).sum(-1) - 1, 0, K - 2)
    bi = np.arange(B)[:, None]
    h = np.diff(x, axis=1)
    hh = h[bi, idx][..., None]
    u = (t[None, :] - x[bi, idx])[..., None] / hh
    return _hermite(u, hh, eye[bi, idx], eye[bi, idx + 1], m[bi, idx], m[bi, idx + 1]), m


def check_bases(t: np.ndarray, keys: np.ndarray, S: np.ndarray, rng, tol: float = 1e-9) -> None:
    """Assert, for each key set ``keys[b]``, that ``S[b]`` is the package's spline: the unit vectors
    interpolated by :func:`mscript.keyframes.motion.interpolate` give ``S[b]`` and a random key vector
    gives ``S[b] @ r`` (linearity), within ``tol`` (key values of order 1)."""
    from mscript.keyframes.motion import interpolate

    for b in range(len(keys)):
        K = keys.shape[1]
        r = rng.normal(size=K)
        out = interpolate(t[keys[b]], np.column_stack([np.eye(K), r]), t)
        assert np.abs(out[:, :K] - S[b]).max() <= tol, f"spline basis differs on keys {keys[b].tolist()}"
        assert np.abs(out[:, K] - S[b] @ r).max() <= tol, f"spline not linear on keys {keys[b].tolist()}"


def _certified(S: np.ndarray, d: np.ndarray, u: np.ndarray, yabs: np.ndarray) -> np.ndarray:
    """Certified lower bounds ``(B, J)`` on ``min_y max_f |S y - d|`` from dual vectors ``u`` ``(B, n, J)``.

    For any ``u`` and any ``y``: ``|u . d - (S^T u) . y| = |u . (d - S y)| <= ||u||_1 max|S y - d|``. With
    ``S^T u = 0`` that bounds every ``y`` at once; ``u`` from a solver has ``S^T u`` only near 0, and the
    term is bounded by ``||S^T u||_1 yabs``, where ``yabs`` ``(J,)`` bounds ``|y|`` for every ``y`` within
    the bound (the spline passes through its keys, so ``|y_k| <= max |d| + bound``)."""
    res = np.abs(np.einsum("bnk,bnj->bjk", S, u)).sum(-1)
    num = (u * d).sum(1)
    den = np.maximum(np.abs(u).sum(1), 1e-300)
    return (np.abs(num) - res * yabs) / den


def lawson_bounds(S: np.ndarray, d: np.ndarray, yabs: np.ndarray, iters: int,
                  target: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the best max error with free key values, for ``P`` problems ``min_y max_f |S_p y - d_p|``
    (``S`` ``(P, n, K)``, ``d`` ``(P, n)``): Lawson's iteratively reweighted least squares (weights times the
    absolute residual), ``iters`` rounds from uniform weights (round 0 is plain least squares).

    Returns ``(lower, upper)``, each ``(P,)``: a certified lower bound (the weighted residual ``u = w r``
    has ``S^T u = 0``: :func:`_certified`) and the max error of the best ``y`` found. With ``target``, a
    problem stops once its lower bound exceeds ``target + FREE_SLACK`` or its upper bound is ``<= target``."""
    P, n, K = S.shape
    lower = np.full(P, -np.inf)
    upper = np.full(P, np.inf)
    w = np.full((P, n), 1.0 / n)
    act = np.arange(P)
    for it in range(max(iters, 1)):
        Sa, da, wa = S[act], d[act], w[act]
        Sw = Sa.transpose(0, 2, 1) * wa[:, None, :]             # (A, K, n)
        y = np.linalg.solve(Sw @ Sa, (Sw @ da[..., None]))[..., 0]
        r = da - np.einsum("ank,ak->an", Sa, y)
        u = wa * r
        lower[act] = np.maximum(lower[act], _certified(Sa, da[..., None], u[..., None], yabs[act, None])[:, 0])
        upper[act] = np.minimum(upper[act], np.abs(r).max(1))
        wa = wa * np.abs(r)
        wa = wa / wa.sum(1, keepdims=True) + 1e-12               # keep every frame in (the system stays regular)
        w[act] = wa / wa.sum(1, keepdims=True)
        if target is not None:
            act = act[(lower[act] <= target + FREE_SLACK) & (upper[act] > target)]
            if not len(act):
                break
    return lower, upper


def least_squares_bounds(S: np.ndarray, d: np.ndarray, yabs: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                                np.ndarray]:
    """Round 0 of :func:`lawson_bounds` for every joint at once (``S`` ``(B, n, K)``, ``d`` ``(n, J)``, ``yabs``
    ``(J,)``): ``(lower, upper, rms)`` ``(B, J)``: the certified lower bound on the best max error, the max
    error of the least-squares key values, and their RMS error, which is the least RMS any key values give
    (exact: least squares is the minimum of the RMS)."""
    St = S.transpose(0, 2, 1)
    y = np.linalg.solve(St @ S, St @ d[None])                     # (B, K, J)
    r = d[None] - S @ y
    return (_certified(S, d, r / S.shape[1], yabs), np.abs(r).max(1),
            np.sqrt((r ** 2).mean(1)))


def chebyshev_lp(S: np.ndarray, d: np.ndarray, ybounds=None):
    """Exact ``min_y max_f |S y - d|`` for one key set and joint (``S`` ``(n, K)``, ``d`` ``(n,)``) by
    ``scipy.optimize.linprog(method="highs")``; ``ybounds`` ``(lo, hi)`` bounds the key values.

    Returns ``(value, certified lower bound, y)``: the bound from the LP's dual (:func:`_certified`)."""
    from scipy.optimize import linprog

    n, K = S.shape
    shift = 0.5 * (d.max() + d.min())                            # the spline keeps constants: same problem
    d = d - shift
    c = np.zeros(K + 1)
    c[-1] = 1.0
    A = np.block([[S, -np.ones((n, 1))], [-S, -np.ones((n, 1))]])
    b = np.concatenate([d, -d])
    bounds = ([(None, None)] * K if ybounds is None
              else [(ybounds[0] - shift, ybounds[1] - shift)] * K)
    for method in ("highs", "highs-ds", "highs-ipm"):
        res = linprog(c, A_ub=A, b_ub=b, bounds=bounds + [(0, None)], method=method)
        if res.status == 0:
            break
    else:                                                        # no verdict: proves nothing, keeps nothing
        return np.inf, -np.inf, np.full(K, shift)
    lam = -res.ineqlin.marginals                                 # >= 0
    u = (lam[:n] - lam[n:])[None, :, None]
    yabs = np.array([np.abs(d).max() + res.fun + 1.0])
    lb = float(_certified(S[None], d[:, None], u, yabs)[0, 0]) if ybounds is None else -np.inf
    return float(res.fun), lb, res.x[:K] + shift


def plain_spline_certificate(S_keys_t: np.ndarray, M: np.ndarray, dk: np.ndarray, lo: np.ndarray,
                             hi: np.ndarray, mx: float) -> np.ndarray:
    """``(B, J)``: whether the timing stage must play joint ``j`` through key set ``b`` as the plain spline
    whenever its playback is within ``mx`` of the dense values at the key frames (then a key set whose plain
    spline cannot keep ``mx`` cannot keep it with the timing stage's path either).

    The timing path (:func:`mscript.keyframes.timing_path`) clips the key values to the limits and plays
    :class:`~mscript.timing.pathtime.QuinticPath`: the plain clamped spline, unless a knot is within 1e-5
    rad of a limit or the Bernstein hull of an interval (on 24 pieces) comes that near or past a limit;
    then knots are flattened (zero slope, curvature clipped or zero): not a clipping of the curve. Every
    such curve passes through the (clipped) key values, so a playback within ``mx`` has key values ``y_k``
    in ``[d_k - mx, d_k + mx] & [lo, hi]``. On that box, the cubic Bernstein coefficients of each interval
    (``y_i``, ``y_i + h m_i / 3``, ``y_(i+1) - h m_(i+1) / 3``, ``y_(i+1)``; the pieces' hulls, after degree
    elevation and subdivision, lie in their hull) are linear in ``y``; if their range over the box stays
    :data:`FREE_LIMIT_MARGIN` inside the limits, nothing is flattened and the playback is the plain spline.

    ``S_keys_t`` ``(B, K)`` key times, ``M`` ``(B, K, K)`` slope maps, ``dk`` ``(B, K, J)`` dense values
    at the keys, ``lo``, ``hi`` ``(J,)`` (degrees, as ``mx``)."""
    B, K = S_keys_t.shape
    h = np.diff(S_keys_t, axis=1)                                # (B, K-1)
    a = np.maximum(dk - mx, lo)                                  # box (B, K, J)
    b = np.minimum(dk + mx, hi)
    eye = np.eye(K)
    c1 = eye[None, :-1] + (h[..., None] / 3) * M[:, :-1]          # (B, K-1, K): y_i + h m_i / 3
    c2 = eye[None, 1:] - (h[..., None] / 3) * M[:, 1:]            # y_(i+1) - h m_(i+1) / 3
    c = np.concatenate([c1, c2], axis=1)                          # (B, 2K-2, K)
    cp, cn = np.maximum(c, 0), np.minimum(c, 0)
    top = np.einsum("brk,bkj->brj", cp, b) + np.einsum("brk,bkj->brj", cn, a)
    bot = np.einsum("brk,bkj->brj", cp, a) + np.einsum("brk,bkj->brj", cn, b)
    top = np.maximum(top.max(1), b.max(1))
    bot = np.minimum(bot.min(1), a.min(1))
    return (top <= hi - FREE_LIMIT_MARGIN) & (bot >= lo + FREE_LIMIT_MARGIN)


def min_rms_within(S: np.ndarray, d: np.ndarray, mx: float, y0: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The least RMS error ``sqrt(mean (S y - d)^2)`` subject to ``|S y - d| <= mx`` at every frame (convex:
    SLSQP from the feasible ``y0``). Returns ``(rms, max, y)``."""
    from scipy.optimize import minimize

    n = len(d)
    res = minimize(lambda y: float(((S @ y - d) ** 2).sum() / n), y0, jac=lambda y: 2 * S.T @ (S @ y - d) / n,
                   method="SLSQP", constraints=[{"type": "ineq", "fun": lambda y: mx - (S @ y - d), "jac": lambda y: -S},
                                                {"type": "ineq", "fun": lambda y: mx + (S @ y - d), "jac": lambda y: S}],
                   options={"maxiter": 500, "ftol": 1e-12})
    e = S @ res.x - d
    return float(np.sqrt((e ** 2).mean())), float(np.abs(e).max()), res.x


def flattening_bases(t: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """``(L, n, K)``: every linear map from key values to the frames that the timing stage's path through the
    keys ``keys`` ``(K,)`` can be, for one joint (see :func:`plain_spline_certificate`).

    :class:`~mscript.timing.pathtime.QuinticPath` plays each interval as the quintic Hermite curve through
    the key values with knot slopes and curvatures ``(v_k, a_k)``: the clamped spline's
    (``mscript.timing.pathtime._clamped_spline``, linear in the key values), or, at a flattened knot, zero
    slope with the curvature kept or clipped to zero (``(0, a_k)`` or ``(0, 0)``), or both zero. So each knot
    is one of three linear maps (two at the ends, whose slope is zero anyway): ``2^2 3^(K-2)`` maps in all,
    the first of them the plain spline. Which one plays depends on the key values; all are tried."""
    from mscript.timing.pathtime import _clamped_spline, _quintic_coefficients

    K = len(keys)
    x = t[keys]
    slope, curv = _clamped_spline(x, np.eye(K))                  # (K knots, K unit vectors)
    f = np.arange(len(t))
    idx = np.clip(np.searchsorted(x, t, side="right") - 1, 0, K - 2)
    h = np.diff(x)[idx]
    unit = np.eye(6)
    c = _quintic_coefficients(h, *(np.tile(unit[i], (len(t), 1)) for i in range(6)))   # (n, 6 powers, 6 data)
    xp = (t - x[idx])[:, None] ** np.arange(6)[None]
    H = np.einsum("npd,np->nd", c, xp)                           # (n, 6): y0 v0 a0 y1 v1 a1
    options = [(1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
    per_knot = [options[1:] if i in (0, K - 1) else options for i in range(K)]
    combos = list(itertools.product(*per_knot))
    sv = np.array([[o[0] for o in c_] for c_ in combos])          # (L, K)
    sa = np.array([[o[1] for o in c_] for c_ in combos])
    V, A = sv[:, :, None] * slope[None], sa[:, :, None] * curv[None]   # (L, K, K)
    E = np.eye(K)
    return (H[None, :, 0, None] * E[idx][None] + H[None, :, 3, None] * E[idx + 1][None]
            + H[None, :, 1, None] * V[:, idx] + H[None, :, 4, None] * V[:, idx + 1]
            + H[None, :, 2, None] * A[:, idx] + H[None, :, 5, None] * A[:, idx + 1])


def spline_hull_functionals(t: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """``(3K - 2, K)``: the key values and each interval's two inner cubic Bernstein coefficients
    (``y_i + h m_i / 3``, ``y_(i+1) - h m_(i+1) / 3``) of the plain spline through keys ``keys`` ``(K,)``, as
    linear functionals of the key values. The spline, and every sample and piece hull the timing stage
    checks, lies within their range on each interval (:func:`plain_spline_certificate`)."""
    from mscript.timing.pathtime import _clamped_spline

    K = len(keys)
    x = t[keys]
    slope, _ = _clamped_spline(x, np.eye(K))
    h = np.diff(x)[:, None]
    E = np.eye(K)
    return np.concatenate([E, E[:-1] + h / 3 * slope[:-1], E[1:] - h / 3 * slope[1:]])


def _map_can_arise(Q: np.ndarray, d: np.ndarray, gam: np.ndarray, lo: float, hi: float, mx: float) -> bool:
    """Whether a flattening map ``Q`` ``(n, K)`` (not the plain spline) can be what the timing stage plays
    for key values that keep ``mx`` on it: only if the plain spline comes near a limit, so some functional
    of ``gam`` (:func:`spline_hull_functionals`) reaches within :data:`FREE_LIMIT_MARGIN` of ``lo`` or ``hi``
    (degrees) for some key values in ``[lo, hi]`` with ``|Q y - d| <= mx``: ``2 len(gam)`` LPs."""
    from scipy.optimize import linprog

    A = np.vstack([Q, -Q])
    b = np.concatenate([d + mx + FREE_SLACK, -(d - mx - FREE_SLACK)])
    for g in gam:
        for sign, limit in ((-1.0, hi - FREE_LIMIT_MARGIN), (1.0, lo + FREE_LIMIT_MARGIN)):
            res = linprog(sign * g, A_ub=A, b_ub=b, bounds=[(lo, hi)] * len(g), method="highs")
            if res.status == 2:                                  # infeasible: the map cannot keep mx at all
                return False
            if res.status != 0:
                return True                                      # no verdict: it may
            if (sign < 0 and g @ res.x >= limit) or (sign > 0 and g @ res.x <= limit):
                return True
    return False


def _all_maps_impossible(Q: np.ndarray, d: np.ndarray, yabs: float, rms: float, mx: float, iters: int,
                         gam: np.ndarray | None = None, lo: float = -np.inf, hi: float = np.inf) -> bool:
    """Whether every map ``Q_l`` of ``Q`` ``(L, n, K)`` (``Q[0]``: the plain spline) breaks a bound for every
    key vector ``y``: its least RMS (least squares) is over ``rms``, or a certified lower bound on its best
    max error (least squares, Lawson, then the LP) is over ``mx``, or its least RMS within ``mx``
    (:func:`min_rms_within`) is over ``rms``, or (given ``gam``, ``lo``, ``hi``) it is a flattening map that
    cannot arise for key values keeping ``mx`` on it (:func:`_map_can_arise`)."""
    L = len(Q)
    Qt = Q.transpose(0, 2, 1)
    y = np.linalg.solve(Qt @ Q, Qt @ d[None, :, None])[..., 0]
    r = d[None] - np.einsum("lnk,lk->ln", Q, y)
    left = np.flatnonzero(np.sqrt((r ** 2).mean(1)) <= rms + FREE_SLACK)
    if not len(left):
        return True
    lower, upper = lawson_bounds(Q[left], np.broadcast_to(d, (len(left), len(d))), np.full(len(left), yabs), iters,
                                 target=mx)
    for l, lb0, ub in zip(left, lower, upper):
        if lb0 > mx + FREE_SLACK:
            continue
        if ub > mx:
            val, lb, y0 = chebyshev_lp(Q[l], d)
            if lb > mx + FREE_SLACK:
                continue
        else:
            y0 = chebyshev_lp(Q[l], d)[2]
        if min_rms_within(Q[l], d, mx, y0)[0] <= rms + FREE_SLACK:
            if l == 0 or gam is None or _map_can_arise(Q[l], d, gam, lo, hi, mx):
                return False
    return True


def free_postures_search(path, k: int, limits, rms: float = TARGET_RMS, mx: float = TARGET_MAX,
                         playback: str = "timing", batch: int = 2000, iters: int = 40, top: int = 2,
                         checks: int = 2, seed: int = 0, progress: bool = False) -> dict:
    """Whether ANY key postures, at some choice of ``k`` key frames (the first and last frame always keys,
    as :func:`exhaustive_feasible` and the extraction have them), keep every joint within ``rms`` RMS and
    ``mx`` at every frame of the dense path: every choice is tried.

    Per key set and joint the plain spline is linear in the key values (:func:`spline_bases`), and the
    joints are independent. So the least RMS any key values give is least squares (exact), "max error <=
    ``mx``" is a linear feasibility problem, and the least RMS within ``mx`` a convex one. The key values are
    left free (not even held to the limits): a relaxation, so "impossible" holds for any key postures. A key
    set is proved impossible when one joint breaks a bound whatever its key values, by the first test that
    shows it: its least RMS over ``rms``; a certified lower bound on its best max error over ``mx`` (least
    squares, then Lawson's algorithm on the ``top`` most promising joints, then the exact LP:
    :func:`least_squares_bounds`, :func:`lawson_bounds`, :func:`chebyshev_lp`); its least RMS within ``mx``
    over ``rms`` (:func:`min_rms_within`, SLSQP on a convex problem: numerical, not certified).

    ``playback="spline"``: the plain clamped spline (what :func:`exhaustive_feasible` plays).
    ``"timing"``: what the robot plays (:func:`mscript.keyframes.timing_path`): a joint proves a key set
    impossible only where the timing stage is bound to play it as the plain spline
    (:func:`plain_spline_certificate`), or, failing that, where every map the flattening can make of it
    (:func:`flattening_bases`) breaks a bound (:func:`_all_maps_impossible`).

    A key set not proved impossible is played back with each joint's key values of least RMS within ``mx``
    (``"timing"``: for real, clipped, :func:`mscript.keyframes.timing_path`): ``feasible`` if that keeps
    both bounds, else ``undecided``.

    Returns a dict: ``choices``, ``proved`` (per test), ``feasible``, ``undecided``, ``max_feasible`` (key
    sets where every joint can keep ``mx``, RMS aside), ``best`` (the key sets with the least worst-joint RMS
    lower bound), ``joints`` (which joint proved how many sets), ``checked`` (key sets whose basis was checked
    against :func:`mscript.keyframes.motion.interpolate`), ``seconds`` (CPU)."""
    if playback not in ("spline", "timing"):
        raise ValueError(playback)
    start = time.process_time()
    rng = np.random.default_rng(seed)
    t = np.asarray(path.times, float)
    q = np.asarray(path.q, float)
    moving = np.flatnonzero(np.ptp(q, axis=0) > 0)
    names = [path.joint_names[j] for j in moving]
    y = np.degrees(q[:, moving])
    lo, hi = (np.degrees(np.asarray(a, float)[moving]) for a in limits)
    centre = 0.5 * (y.min(0) + y.max(0))
    d = y - centre                                               # centred: better conditioned, same problem
    yabs = np.abs(d).max(0) + mx + 1.0
    n, J = y.shape
    stages = ("least squares: RMS", "least squares: max", "Lawson: max", "LP: max", "RMS within max",
              "flattening maps")
    out = {"choices": 0, "proved": dict.fromkeys(stages, 0), "feasible": [], "undecided": [], "max_feasible": 0,
           "joints": dict.fromkeys(names, 0), "checked": 0}
    best: list[tuple[float, tuple[int, ...], str]] = []
    for keys in key_sets(n, k, batch):
        B = len(keys)
        out["choices"] += B
        S, M = spline_bases(t, keys)
        pick = rng.choice(B, size=min(checks, B), replace=False)
        check_bases(t, keys[pick], S[pick], rng)
        out["checked"] += len(pick)
        cert = (np.ones((B, J), bool) if playback == "spline"
                else plain_spline_certificate(t[keys], M, y[keys], lo, hi, mx))
        lower, upper, rmin = least_squares_bounds(S, d, yabs)
        stage = np.full(B, "", dtype=object)
        proof = np.full(B, -1)                                    # the joint that proved it

        def mark(rows, ratio, name):
            """Key sets ``rows`` with a certified joint whose ``ratio`` (len(rows), J) (bound over target) is
            over 1 are proved by ``name``; the joint recorded is the one most over."""
            r = np.where(cert[rows], ratio, -np.inf)
            got = (r.max(1) > 1 + FREE_SLACK / mx) & (stage[rows] == "")
            stage[rows[got]] = name
            proof[rows[got]] = np.argmax(r[got], axis=1)

        every = np.arange(B)
        mark(every, rmin / rms, stages[0])
        mark(every, lower / mx, stages[1])
        rest = np.flatnonzero(stage == "")
        if len(rest):                                            # Lawson on the top joints of each set left
            cand = np.where(cert[rest] & (upper[rest] > mx), lower[rest], -np.inf)
            js = np.argsort(-cand, axis=1)[:, :top]
            ok = np.take_along_axis(cand, js, 1) > -np.inf
            bi, ji = np.repeat(rest, top)[ok.ravel()], js.ravel()[ok.ravel()]
            lw, up = lawson_bounds(S[bi], d.T[ji], yabs[ji], iters, target=mx)
            lower[bi, ji] = np.maximum(lower[bi, ji], lw)
            upper[bi, ji] = np.minimum(upper[bi, ji], up)
            mark(rest, lower[rest] / mx, stages[2])
        rest = np.flatnonzero(stage == "")
        if playback == "timing" and len(rest):                  # flattening maps, least squares, vectorized
            worst = np.where(~cert[rest] & (rmin[rest] > rms + FREE_SLACK), rmin[rest], -np.inf)
            rows, js = rest[worst.max(1) > -np.inf], np.argmax(worst, axis=1)[worst.max(1) > -np.inf]
            if len(rows):
                Q = np.stack([flattening_bases(t, keys[b]) for b in rows])     # (R, L, n, K)
                Qt = Q.transpose(0, 1, 3, 2)
                dj = d.T[js][:, None, :, None]                                # (R, 1, n, 1)
                r = dj[..., 0] - (Q @ np.linalg.solve(Qt @ Q, Qt @ dj))[..., 0]
                gone = (np.sqrt((r ** 2).mean(-1)) > rms + FREE_SLACK).all(1)
                stage[rows[gone]], proof[rows[gone]] = stages[5], js[gone]
        for b in np.flatnonzero(stage == ""):
            lp = np.full(J, np.nan)
            for j in np.argsort(-np.where(cert[b], lower[b], -np.inf)):
                if upper[b, j] <= mx or not cert[b, j]:
                    continue
                val, lb, _ = chebyshev_lp(S[b], d[:, j])
                lp[j], lower[b, j] = val, max(lower[b, j], lb)
                if lb > mx + FREE_SLACK:
                    stage[b], proof[b] = stages[3], j
                    break
            if stage[b] == "":
                Y, rbest = np.zeros((k, J)), np.zeros(J)
                for j in range(J):
                    val, _, Y[:, j] = chebyshev_lp(S[b], d[:, j])
                    lp[j] = val
                    rbest[j] = min_rms_within(S[b], d[:, j], mx, Y[:, j])[0] if val <= mx else np.inf
                    if val <= mx:
                        Y[:, j] = min_rms_within(S[b], d[:, j], mx, Y[:, j])[2]
                out["max_feasible"] += bool((lp <= mx + FREE_SLACK).all())
                hit = cert[b] & (rbest > rms + FREE_SLACK) & (lp <= mx + FREE_SLACK)
                if hit.any():
                    stage[b], proof[b] = stages[4], int(np.argmax(hit))
            if stage[b] == "" and playback == "timing":
                for j in np.argsort(-rmin[b]):
                    if cert[b, j] or (lp[j] <= mx + FREE_SLACK and rbest[j] <= rms + FREE_SLACK):
                        continue                                  # certified (and not broken), or keeps both
                    if _all_maps_impossible(flattening_bases(t, keys[b]), d[:, j], yabs[j], rms, mx,
                                            iters, spline_hull_functionals(t, keys[b]), lo[j] - centre[j],
                                            hi[j] - centre[j]):
                        stage[b], proof[b] = stages[5], j
                        break
            if stage[b] == "":
                res = _free_playback(t, keys[b], S[b], Y, d, centre, moving, limits, mx, rms, names, playback)
                res["lp max"] = dict(zip(names, lp.round(3).tolist()))
                res["least rms within max"] = dict(zip(names, rbest.round(3).tolist()))
                (out["feasible"] if res["keeps both"] else out["undecided"]).append(res)
        for b in np.flatnonzero(stage != ""):
            out["proved"][stage[b]] += 1
            out["joints"][names[proof[b]]] += 1
        sc = np.where(cert, rmin, -np.inf).max(1)
        for b in [b for b in np.argsort(sc) if np.isfinite(sc[b])][:10]:
            item = (-float(sc[b]), tuple(int(i) for i in keys[b]), names[int(np.argmax(np.where(cert[b], rmin[b], -np.inf)))])
            if len(best) < 10:
                heapq.heappush(best, item)
            elif item > best[0]:
                heapq.heapreplace(best, item)
        if progress:
            print(f"    {out['choices']} choices, {time.process_time() - start:.0f} s CPU, {out['proved']}, "
                  f"{len(out['feasible'])} feasible, {len(out['undecided'])} undecided", file=sys.stderr, flush=True)
    out["best"] = sorted((-b, keys_, j) for b, keys_, j in best)
    out["seconds"] = time.process_time() - start
    return out


def _free_playback(t, keys, S, Y, d, centre, moving, limits, mx, rms, names, playback) -> dict:
    """A key set not proved impossible, played back with key values ``Y`` ``(K, J)`` (degrees, centred;
    ``"timing"``: for real, clipped to the limits, :func:`mscript.keyframes.timing_path`)."""
    lo, hi = (np.asarray(a, float)[moving] for a in limits)
    timed = np.degrees(timing_path(t[keys], np.radians(Y + centre), t, lo, hi)) - (d + centre)
    e = timed if playback == "timing" else S @ Y - d
    real_rms, real_max = np.sqrt((e ** 2).mean(0)), np.abs(e).max(0)
    t_rms, t_max = np.sqrt((timed ** 2).mean(0)), np.abs(timed).max(0)
    return {"keys": [int(i) for i in keys], "keeps max": bool(real_max.max() <= mx + 1e-6),
            "keeps both": bool(real_max.max() <= mx + 1e-6 and real_rms.max() <= rms + 1e-6),
            "rms": dict(zip(names, real_rms.round(3).tolist())), "max": dict(zip(names, real_max.round(3).tolist())),
            "timing path keeps both": bool(t_max.max() <= mx + 1e-6 and t_rms.max() <= rms + 1e-6),
            "timing path worst": (round(float(t_rms.max()), 3), round(float(t_max.max()), 3)),
            "key postures deg": (Y + centre).round(3).tolist()}


def _free_summary(name: str, n: int, mode: str, res: dict) -> str:
    """One report paragraph of :func:`free_postures_search`'s result."""
    k = n // int(TARGET_COMPRESSION)
    proved = sum(res["proved"].values())
    how = ", ".join(f"{v} by {s}" for s, v in res["proved"].items() if v)
    who = ", ".join(f"{j} {v}" for j, v in sorted(res["joints"].items(), key=lambda x: -x[1]) if v)
    txt = (f"{name}, {mode}: {res['choices']} key sets of {k} ({res['checked']} bases checked against "
           f"interpolate), {proved} impossible ({how}; joints: {who}); {len(res['feasible'])} FEASIBLE, "
           f"{len(res['undecided'])} undecided; {res['max_feasible']} of the sets that reached the LP test keep "
           f"{TARGET_MAX:g} deg max; {res['seconds']:.0f} s CPU")
    if res["best"] and mode == "spline":               # on the timing path only certified joints count: not a bound
        b, keys, j = res["best"][0]
        txt += f"\n    least worst-joint RMS lower bound {b:.3f} deg (keys {list(keys)}, {j})"
    for f in res["feasible"][:1] + res["undecided"][:1]:
        worst_r = max(f["rms"], key=f["rms"].get)
        worst_m = max(f["max"], key=f["max"].get)
        txt += (f"\n    {'FEASIBLE' if f['keeps both'] else 'undecided'}: keys {f['keys']}: worst RMS "
                f"{f['rms'][worst_r]:.3f} deg ({worst_r}), worst max {f['max'][worst_m]:.3f} deg ({worst_m}); "
                f"the same key values on the timing path: RMS {f['timing path worst'][0]:.3f}, max "
                f"{f['timing path worst'][1]:.3f} deg ({'keeps' if f['timing path keeps both'] else 'breaks'} both)")
    return txt



def fit_free_postures(path, keys: np.ndarray, limits, rms: float = TARGET_RMS, mx: float = TARGET_MAX,
                      margin: float = 0.0) -> tuple[np.ndarray | None, float, float]:
    """Key postures at the frames ``keys`` (ends included) fitted to the dense path, joint by joint (the
    timing path treats joints apart): the key values of least RMS error within ``mx - margin`` at every
    frame on the plain spline (:func:`chebyshev_lp`, then :func:`min_rms_within`), held to the limits;
    where those, played on the timing path, break a bound (the path flattens where the spline would leave
    the limits), the dense postures at the keys. Returns ``(q, rms, max)``: the key postures ``(k,
    n_joints)`` rad, and the worst RMS and max error in degrees of their playback on the timing path
    (:meth:`mscript.keyframes.KeyframeMotion.error`, with the limits)."""
    from mscript.keyframes import KeyframeMotion

    t = np.asarray(path.times, float)
    q = np.asarray(path.q, float)
    lower, upper = (np.asarray(a, float) for a in limits)
    keys = np.asarray(keys, dtype=int)
    S = spline_bases(t, keys[None])[0][0]
    Y = q[keys].copy()
    for j in np.flatnonzero(np.ptp(q, axis=0) > 0):
        dj = np.degrees(q[:, j])
        val, _, y0 = chebyshev_lp(S, dj)
        if val > mx - margin:
            continue
        yj = np.clip(np.radians(min_rms_within(S, dj, mx - margin, y0)[2]), lower[j], upper[j])
        e = np.degrees(timing_path(t[keys], yj[:, None], t, lower[j:j + 1], upper[j:j + 1])[:, 0]) - dj
        if np.abs(e).max() <= mx and np.sqrt((e ** 2).mean()) <= rms:
            Y[:, j] = yj
    m = KeyframeMotion(times=t[keys] - t[0], q=Y, joint_names=tuple(path.joint_names), limbs=tuple(path.limbs),
                       source="fitted", robot=path.robot, indices=keys, frames=path.n_frames,
                       lower=lower, upper=upper)
    e = m.error(path)
    return Y, e.worst_rms_deg, e.worst_max_deg


def free_greedy(path, keys: np.ndarray, limits, rms: float = TARGET_RMS, mx: float = TARGET_MAX,
                margin: float = 0.05) -> np.ndarray:
    """Drop keys from ``keys`` one at a time while the fitted postures (:func:`fit_free_postures`, within
    ``mx - margin``) still keep both bounds on the timing path: a heuristic (not exhaustive) for how few keys
    fitted postures need. Tries first the key whose neighbours' chord predicts it best, as the refinement."""
    keys = [int(k) for k in keys]
    q = np.degrees(np.asarray(path.q, float))
    t = np.asarray(path.times, float)
    changed = True
    while changed and len(keys) > 2:
        changed = False
        k = np.array(keys)
        w = ((t[k[1:-1]] - t[k[:-2]]) / (t[k[2:]] - t[k[:-2]]))[:, None]
        pred = (1 - w) * q[k[:-2]] + w * q[k[2:]]
        for cand in k[1:-1][np.argsort(np.abs(pred - q[k[1:-1]]).max(axis=1), kind="stable")].tolist():
            trial = [i for i in keys if i != cand]
            _, r, m = fit_free_postures(path, np.array(trial), limits, rms, mx, margin)
            if r <= rms and m <= mx:
                keys, changed = trial, True
                break
    return np.array(keys)


def pinned_ends_search(path, k: int, limits, rms: float = TARGET_RMS, mx: float = TARGET_MAX,
                       batch: int = 4000) -> dict:
    """As :func:`free_postures_search` on the plain spline, but with the first and last key values pinned
    to the dense postures, as the extraction has them (``FitBounds.pin_ends``): every choice of ``k`` key
    frames (the ends always keys). Per key set and joint the spline is ``S_int y_int + S_0 d_0 + S_last
    d_last``, so the pinned ends move to the right-hand side and the rest is least squares on the interior
    columns: the least RMS any interior values give (exact), and the certified lower bound on the max error
    of its residual (:func:`_certified`). A key set that neither proves impossible is fitted by the
    extraction's own fit (:func:`mscript.keyframes.fit.fit_key_values`, least RMS within the max bound, the
    key values held to the limits and the demonstrated range) and played on the timing path.

    Returns a dict: ``choices``, ``by_rms``, ``by_max`` (key sets proved impossible by each), ``left``,
    ``feasible`` (key sets that keep both bounds with our fit, played), ``best_left`` (the five least ratios
    to the bounds of the sets left, with our fit), ``best_relaxed`` (the least ratio of the relaxation and
    its key set), ``seconds`` (CPU)."""
    from mscript.keyframes.fit import fit_key_values
    from mscript.keyframes.motion import FIT_MARGIN, _timing_playback, fit_bounds

    start = time.process_time()
    rng = np.random.default_rng(0)
    t = np.asarray(path.times, float)
    q = np.asarray(path.q, float)
    moving = np.flatnonzero(np.ptp(q, axis=0) > 0)
    Y = np.degrees(q[:, moving])
    n = len(t)
    lo, hi = (np.asarray(a, float)[moving] for a in limits)
    fb = fit_bounds(Y, mx - FIT_MARGIN, (np.degrees(lo), np.degrees(hi)))
    played = _timing_playback(t, q[:, moving], lo, hi)
    yabs = np.abs(Y).max(0) + mx + 1.0
    out = {"choices": 0, "by_rms": 0, "by_max": 0, "left": 0, "feasible": [], "best_left": [],
           "best_relaxed": (np.inf, None)}
    left = []
    for keys in key_sets(n, k, batch):
        out["choices"] += len(keys)
        S, _ = spline_bases(t, keys)
        if out["choices"] == len(keys):
            check_bases(t, keys[:2], S[:2], rng)
        Si = S[:, :, 1:-1]
        dp = Y[None] - S[:, :, :1] * Y[0][None, None] - S[:, :, -1:] * Y[-1][None, None]      # (B, n, J)
        St = Si.transpose(0, 2, 1)
        r = dp - Si @ np.linalg.solve(St @ Si, St @ dp)
        rmin = np.sqrt((r ** 2).mean(1))                                                 # (B, J), exact
        lower = _pinned_certified(Si, dp, r, yabs)
        bad_rms = (rmin > rms + FREE_SLACK).any(1)
        bad_max = ~bad_rms & (lower > mx + FREE_SLACK).any(1)
        out["by_rms"] += int(bad_rms.sum())
        out["by_max"] += int(bad_max.sum())
        score = np.maximum(rmin.max(1) / rms, lower.max(1) / mx)
        i = int(np.argmin(score))
        if score[i] < out["best_relaxed"][0]:
            out["best_relaxed"] = (float(score[i]), keys[i].tolist())
        for b in np.flatnonzero(~bad_rms & ~bad_max):
            e = played(keys[b], fit_key_values(t, keys[b], fb)[0]) - Y
            ratio = max(np.abs(e).max() / mx, np.sqrt((e ** 2).mean(0)).max() / rms)
            left.append((float(ratio), keys[b].tolist()))
            if ratio <= 1.0:
                out["feasible"].append(keys[b].tolist())
    out["left"] = len(left)
    out["best_left"] = sorted(left)[:5]
    out["seconds"] = time.process_time() - start
    return out


def _pinned_certified(S: np.ndarray, d: np.ndarray, u: np.ndarray, yabs: np.ndarray) -> np.ndarray:
    """:func:`_certified` with a right-hand side per key set (``d`` ``(B, n, J)``, pinned ends moved over)."""
    res = np.abs(np.einsum("bnk,bnj->bjk", S, u)).sum(-1)
    num = (u * d).sum(1)
    den = np.maximum(np.abs(u).sum(1), 1e-300)
    return (np.abs(num) - res * yabs) / den


# ------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--cache", default=None, help="retarget cache folder (default: the user cache)")
    ap.add_argument("--bounds", action="store_true", help="add lower bounds (slow: a few minutes)")
    ap.add_argument("--exhaustive", type=int, default=60, metavar="N",
                    help="with --bounds: exhaustive search on clips of at most N frames")
    ap.add_argument("--natural-ends", action="store_true",
                    help="with --bounds: where the exhaustive search fails, search again with natural "
                         "(free-slope) spline ends")
    ap.add_argument("--free-postures", choices=("spline", "timing", "both"), default=None,
                    help="on clips of at most --exhaustive frames that miss 8x: whether any key postures at any "
                         "n // 8 key frames keep both bounds (exhaustive, key values free)")
    ap.add_argument("--free-timing-frames", type=int, default=55, metavar="N",
                    help="with --free-postures timing|both: only on clips of at most N frames")
    ap.add_argument("--free-greedy", type=int, default=0, metavar="N",
                    help="on clips of at most N frames that miss 8x: drop keys from ours while fitted key "
                         "postures keep both bounds on the timing path (a heuristic; see free_greedy)")
    ap.add_argument("--postures-only", action="store_true",
                    help="key frames without tangents (interpolation='spline', fitted postures), every method "
                         "played as the spline through postures: the table before quintic key frames")
    ap.add_argument("--pinned-ends", action="store_true",
                    help="on clips of at most --exhaustive frames that miss 8x: whether any n // 8 key frames "
                         "keep both bounds with the end values pinned, as the extraction (see pinned_ends_search)")
    args = ap.parse_args(argv)
    robot = load_robot(args.robot)
    cache = Cache(Path(args.cache)) if args.cache else Cache.default()
    kind = "spline" if args.postures_only else "quintic"
    ours, paper = KeyframeOptions(interpolation=kind), KeyframeOptions(refine=False, interpolation=kind)
    limits = (robot.lower, robot.upper)
    d = ours
    print(f"robot {robot.name}; defaults: angular_speed {d.angular_speed} deg/s, floor {d.floor} deg, "
          f"window {d.window} s (vigilance = 1 - window/duration), alpha {d.alpha}, beta {d.beta}, "
          f"interpolation {d.interpolation}, tolerances {d.rms_tolerance}/{d.max_tolerance} deg")
    head = (f"{'clip':42s} {'frames':>6s} | {'ours: keys':>10s} {'x':>5s} {'rms':>5s} {'max':>5s}  {'ms':>4s}"
            f" | {'uni@ours':>8s} {'max':>5s} {'fitted':>6s} {'max':>5s}"
            f" | {'paper':>5s} {'rms':>5s} {'max':>5s} | {'uni@paper':>9s} {'max':>5s}"
            f" | {'dp@paper':>8s} {'max':>5s}")
    if args.bounds:
        head += f" | {'bound':>5s} {'8x?':>4s}"
    print(head)
    rows = meets = within = 0
    ours_beat_uni = ours_beat_unifit = paper_beat_uni = paper_beat_dp = 0
    keys_total = paper_total = 0
    long_path = None
    natural_notes: list[str] = []
    free_notes: list[str] = []
    t0 = time.time()
    for clip in clips():
        path = retarget(read_demo(clip), robot, cache=cache)
        if clip.name == LONG_CLIP:
            long_path = path
        s = time.perf_counter()
        m = extract_keyframes(path, ours, source=str(clip), position_limits=limits)
        ms = 1e3 * (time.perf_counter() - s)
        tangents = None if args.postures_only else frame_tangents(path, limits)
        err = m.error(path)
        ok = err.worst_rms_deg <= TARGET_RMS + 1e-9 and err.worst_max_deg <= TARGET_MAX + 1e-9
        good = ok and m.compression >= TARGET_COMPRESSION
        rows += 1
        meets += good
        within += ok
        keys_total += m.n_keyframes
        u_rms, u_max = playback_error(path, uniform_keys(path.n_frames, m.n_keyframes), limits, tangents)
        uf_rms, uf_max = uniform_fitted_error(path, m.n_keyframes, limits)
        ours_beat_uni += err.worst_rms_deg < u_rms
        ours_beat_unifit += err.worst_rms_deg < uf_rms
        p = extract_keyframes(path, paper, source=str(clip))
        paper_total += p.n_keyframes
        p_rms, p_max = playback_error(path, p.indices, limits, tangents)
        pu_rms, pu_max = playback_error(path, uniform_keys(path.n_frames, p.n_keyframes), limits, tangents)
        pd_rms, pd_max = playback_error(path, dp_keys(path, p.n_keyframes, paper.angular_speed), limits, tangents)
        paper_beat_uni += p_rms < pu_rms
        paper_beat_dp += p_rms < pd_rms
        flag = "*" if good else (" " if ok else "!")
        line = (f"{clip.parent.name + '/' + clip.name:42.42s} {path.n_frames:6d} | {m.n_keyframes:10d} "
                f"{m.compression:5.1f} {err.worst_rms_deg:5.2f} {err.worst_max_deg:5.1f}{flag} {ms:4.0f}"
                f" | {u_rms:8.2f} {u_max:5.1f} {uf_rms:6.2f} {uf_max:5.1f}"
                f" | {p.n_keyframes:5d} {p_rms:5.2f} {p_max:5.1f}"
                f" | {pu_rms:9.2f} {pu_max:5.1f} | {pd_rms:8.2f} {pd_max:5.1f}")
        if args.bounds:
            lb = lower_bound(path)
            need = path.n_frames // int(TARGET_COMPRESSION)
            verdict = "no" if lb is not None and lb > need else "?"
            if verdict == "?" and path.n_frames <= args.exhaustive:
                feasible, best = exhaustive_feasible(path, max(need, 2))
                verdict = "yes" if feasible else "no"
                if not feasible and args.natural_ends:
                    nat, nbest = exhaustive_feasible(path, max(need, 2), ends="natural")
                    natural_notes.append(f"{clip.name}: {need} keys, clamped best {best:.3f}x the bounds, "
                                         f"natural ends {'feasible' if nat else f'best {nbest:.3f}x'}")
            line += f" | {lb if lb is not None else '-':>5} {verdict:>4s}"
        if args.free_greedy and not good and path.n_frames <= args.free_greedy:
            s = time.process_time()
            fk = free_greedy(path, m.indices, limits)
            _, f_rms, f_max = fit_free_postures(path, fk, limits, margin=0.05)
            free_notes.append(f"{clip.name}, greedy: {len(fk)} keys with fitted postures ({path.n_frames / len(fk):.1f}x, "
                              f"{path.n_frames // int(TARGET_COMPRESSION)} allowed for 8x, ours {m.n_keyframes}): "
                              f"RMS {f_rms:.2f}, max {f_max:.2f} deg on the timing path; keys {fk.tolist()}; "
                              f"{time.process_time() - s:.0f} s CPU")
        if args.pinned_ends and not good and path.n_frames <= args.exhaustive:
            res = pinned_ends_search(path, max(path.n_frames // int(TARGET_COMPRESSION), 2), limits)
            free_notes.append(f"{clip.name}, pinned ends: {res['choices']} key sets of "
                              f"{path.n_frames // int(TARGET_COMPRESSION)}; impossible by least RMS {res['by_rms']}, "
                              f"by the certified max {res['by_max']}; {res['left']} left, {len(res['feasible'])} "
                              f"keep both bounds with our fit on the timing path (best left: {res['best_left'][:3]}); "
                              f"least ratio of the relaxation {res['best_relaxed'][0]:.3f} at "
                              f"{res['best_relaxed'][1]}; {res['seconds']:.0f} s CPU")
        if args.free_postures and not good and path.n_frames <= args.exhaustive:
            modes = ("spline", "timing") if args.free_postures == "both" else (args.free_postures,)
            for mode in modes:
                if mode == "timing" and path.n_frames > args.free_timing_frames:
                    free_notes.append(f"{clip.name}: timing path not run ({path.n_frames} frames > "
                                      f"--free-timing-frames {args.free_timing_frames})")
                    continue
                res = free_postures_search(path, max(path.n_frames // int(TARGET_COMPRESSION), 2), limits,
                                           playback=mode)
                free_notes.append(_free_summary(clip.name, path.n_frames, mode, res))
        print(line, flush=True)
    print(f"({rows} clips, {time.time() - t0:.1f} s; * = meets all targets (>= {TARGET_COMPRESSION:g}x, "
          f"RMS <= {TARGET_RMS:g}, max <= {TARGET_MAX:g} deg), ! = error bound broken; ms = extraction)")
    print(f"  ours : {keys_total} key frames in all; {meets}/{rows} clips meet all targets; {within}/{rows} "
          f"within the error bounds; lower RMS than uniform at the same count on {ours_beat_uni}/{rows} (than "
          f"uniform with fitted least-squares postures on {ours_beat_unifit}/{rows})")
    print(f"  paper: {paper_total} key frames in all; lower RMS than uniform at the same count on "
          f"{paper_beat_uni}/{rows}, than Douglas-Peucker on {paper_beat_dp}/{rows}")
    if args.bounds:
        print("  bound: fewest keys any piecewise-cubic playback through key postures needs for 3/8 deg "
              "(a relaxation; see lower_bound). 8x? no = impossible (bound > n/8, or exhaustive search), "
              "yes = possible (exhaustive), ? = not decided")
        for note in natural_notes:
            print(f"  exhaustive, {note}")
    for note in free_notes:
        print(f"  free postures, {note}")
    if long_path is not None:
        extract_keyframes(long_path, ours, position_limits=limits)          # warm-up
        wall, cpu = [], []
        for _ in range(7):
            s, c = time.perf_counter(), time.process_time()
            extract_keyframes(long_path, ours, position_limits=limits)
            wall.append(1e3 * (time.perf_counter() - s))
            cpu.append(1e3 * (time.process_time() - c))
        wall.sort()
        print(f"  extraction of the {long_path.duration:.0f} s clip ({long_path.n_frames} frames): best "
              f"{wall[0]:.0f} ms, median {wall[3]:.0f} ms wall clock, best {min(cpu):.0f} ms CPU, of 7 "
              f"(target < {TARGET_MS:g} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
