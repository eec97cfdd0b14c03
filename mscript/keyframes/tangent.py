r"""Key frames that carry their tangents: posture, velocity and acceleration (ours; the default playback).

A key frame here is what an animation key is in a motion editor: the posture
at the key, and how fast and how sharply it is moving there. Between two
keys the playback is the quintic Hermite curve that matches the posture,
velocity and acceleration at both (``QuinticPath(..., v=, a=)`` of the
timing stage, :class:`mscript.timing.pathtime.QuinticPath`): C2 everywhere,
which the jerk bound of the timing stage needs, and **local**: an interval's
curve depends on its two keys only, never on keys further away.

**The key data.** The posture is the demonstrated posture at the key frame
(as the paper's key frames are). Its velocity and acceleration are the
dense motion's own, estimated at every frame by a Savitzky-Golay filter
(:func:`frame_derivatives`: the least-squares cubic over ``SG_WINDOW`` = 5
frames; on times that are not uniform, finite differences). The first and
last key have zero velocity (the motion starts and ends at rest, as the
spline did), and a key on a position limit has zero velocity and its
acceleration pointing away from the limit, as the timing stage plays it
(:func:`limit_key_data`; :func:`mscript.keyframes.motion.frame_tangents`
applies all three).

**Choosing the keys** (:func:`refine_quintic_keys`), from the paper's
Lowe + Fuzzy ART key frames. Because intervals are independent, every
question about a key set is a question about single intervals:

1. **greedy**: from the first frame, each key is followed by the farthest
   frame (within ``GREEDY_SPAN``) whose interval from it keeps the max
   bound (:func:`_greedy`; the quintic basis of every interval length is
   tabulated once, :class:`_Ahead`);
2. **split** (Lowe's rule applied to the playback): the paper's keys and the
   greedy keys together; every interval whose playback is more than the max
   bound from the dense motion on some joint gets a key at its frame of
   greatest deviation; repeated, all intervals at once, until every
   interval keeps the bound;
3. **merge** (exact on the current keys): the fewest of the current keys
   whose intervals all keep the max bound, by dynamic programming over the
   keys (an interval may span up to ``MERGE_REACH`` current ones; ties go to
   the least squared error); repeated until it removes nothing. This is
   the optimum over subsets of the current keys, not over all frames;
4. **RMS**: if a joint's RMS error is over its bound, stages 1-3 are
   repeated with a tighter max bound (``TIGHTEN``, and last a max bound
   within the RMS bound, which then holds whatever the clip);
5. **played path**: with position limits, stages 1-3 treat an interval the
   timing stage would flatten (past a limit, or above both its keys and
   within 1e-5 rad of the limit: :func:`_leaves`) as broken; the bounds are
   then checked on the exact timing path, and stage 2 repeated on it until
   they hold.
"""

from __future__ import annotations

import numpy as np

from mscript.timing.pathtime import _quintic_coefficients

__all__ = ["SG_WINDOW", "SG_ORDER", "frame_derivatives", "limit_key_data", "quintic_playback",
           "refine_quintic_keys"]

#: Frames in the Savitzky-Golay window of the key velocities and accelerations (odd).
SG_WINDOW = 5
#: Degree of its local polynomial.
SG_ORDER = 3
#: An interval of the merge may span up to this many current intervals.
MERGE_REACH = 8
#: The greedy pass looks this many frames ahead of each key.
GREEDY_SPAN = 64
#: On clips of at most this many frames, stages 1-3 check the timing stage's flattening exactly on
#: every interval they keep (:func:`_flattened`: between the frames too), on longer ones at the frames
#: only (the played-path check then repairs what they miss): the exact check costs about 40 ms and 6
#: keys on the 63 s clip (it refuses intervals that flattening would leave within the bounds) and saves
#: a key on punch.
EXACT_FRAMES = 600
#: Max bounds (fractions of ``max_tolerance``) tried in turn until the RMS bound holds too.
TIGHTEN = (0.995, 0.94, 0.88, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2)
#: Rounds of stage 4 (each inserts a key in every interval that breaks a bound on the played path).
PLAYED_ROUNDS = 20


def frame_derivatives(times: np.ndarray, q: np.ndarray, window: int = SG_WINDOW,
                      order: int = SG_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration of a dense path at every frame: ``(v, a)``, each ``(n, j)``, in the
    unit of ``q`` per second and per second squared.

    ``times`` ``(n,)`` s (increasing), ``q`` ``(n, j)``. On uniform times (within 1e-6 of the mean
    step) the Savitzky-Golay derivatives of ``order`` over ``window`` frames (``mode="interp"``: the
    same fit over the first and last window); otherwise, or on clips shorter than ``window``,
    second-order finite differences (:func:`numpy.gradient`). Columns that do not move get exact
    zeros."""
    t = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    n = len(t)
    v = np.zeros_like(q)
    a = np.zeros_like(q)
    if n < 2 or q.shape[1] == 0:
        return v, a
    moving = np.flatnonzero(np.ptp(q, axis=0) > 0)
    if len(moving) == 0:
        return v, a
    qm = q[:, moving]
    dt = np.diff(t)
    step = float(dt.mean())
    if n >= window and np.all(np.abs(dt - step) <= 1e-6 * step):
        d1, d2 = _savgol_rows(window, order)
        h = window // 2
        for out, rows, scale in ((v, d1, step), (a, d2, step * step)):
            r = rows / scale
            inner = sum(r[h, k] * qm[k:n - window + 1 + k] for k in range(window))
            out[h:n - h, moving] = inner
            out[:h, moving] = r[:h] @ qm[:window]
            out[n - h:, moving] = r[h + 1:] @ qm[n - window:]
    elif n >= 3:
        v[:, moving] = np.gradient(qm, t, axis=0, edge_order=2)
        a[:, moving] = np.gradient(v[:, moving], t, axis=0, edge_order=2)
    else:
        v[:, moving] = (qm[1] - qm[0]) / dt[0]
    return v, a


def _savgol_rows(window: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """``(window, window)`` each: row ``p`` gives the first (second) derivative at position ``p`` of a
    window of ``window`` unit-spaced samples of the least-squares polynomial of ``order`` through them
    (Savitzky-Golay; the rows of the first and last ``window // 2`` positions are
    ``scipy.signal.savgol_filter``'s ``mode="interp"``, the centre row its filter)."""
    x = np.arange(window, dtype=float) - window // 2
    vander = x[:, None] ** np.arange(order + 1)                 # (window, order + 1)
    fit = np.linalg.pinv(vander)                                # coefficients from samples
    powers = np.arange(order + 1)
    d1 = np.where(powers >= 1, powers * x[:, None] ** np.maximum(powers - 1, 0), 0.0)
    d2 = np.where(powers >= 2, powers * (powers - 1) * x[:, None] ** np.maximum(powers - 2, 0), 0.0)
    return d1 @ fit, d2 @ fit


def limit_key_data(q: np.ndarray, v: np.ndarray, a: np.ndarray, lower: np.ndarray,
                   upper: np.ndarray) -> None:
    """In place, the key data ``v``, ``a`` ``(n, j)`` of frames where ``q`` ``(n, j)`` (rad) is at a
    limit ``lower``/``upper`` ``(j,)`` (within 1e-5 rad) as the timing stage plays them: zero
    velocity, and the acceleration pointing away from that limit (or zero)."""
    top = q > upper - 1e-5
    bottom = q < lower + 1e-5
    v[top | bottom] = 0.0
    a[top] = np.minimum(a[top], 0.0)
    a[bottom] = np.maximum(a[bottom], 0.0)


def _horner(C: np.ndarray, rows: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``(m, j)``: the quintics ``C[rows]`` at local parameters ``x`` ``(m,)``, one gather per power."""
    xc = x[:, None]
    p = C[rows, 5] * xc
    for k in (4, 3, 2, 1):
        p += C[rows, k]
        p *= xc
    p += C[rows, 0]
    return p


def quintic_playback(t: np.ndarray, Y: np.ndarray, V: np.ndarray, A: np.ndarray,
                     keys: np.ndarray) -> np.ndarray:
    """``(n, j)``: the quintic Hermite playback through the key data ``Y, V, A`` ``(n, j)`` taken at
    frames ``keys`` ``(k,)`` (sorted, ends included), at every frame of ``t`` ``(n,)``."""
    keys = np.asarray(keys, dtype=np.int64)
    if len(keys) < 2:
        return np.repeat(Y[keys[:1]], len(t), axis=0)
    a, c = keys[:-1], keys[1:]
    C = _quintic_coefficients(t[c] - t[a], Y[a], V[a], A[a], Y[c], V[c], A[c])
    seg = np.clip(np.searchsorted(t[keys], t, side="right") - 1, 0, len(keys) - 2)
    return _horner(C, seg, t - t[keys][seg])


#: deg: how near a limit an interval that rises above both its keys may come before the timing stage
#: flattens it (its ``_OVERSHOOT_MARGIN``, 1e-5 rad).
NEAR = np.degrees(1e-5)


def _leaves(P, lo, hi, y0, y1):
    """Where played values ``P`` ``(m, j)`` (degrees) would make the timing stage flatten their interval:
    past a limit ``lo``/``hi`` ``(j,)``, or above (below) both the interval's key values ``y0``,
    ``y1`` ``(m, j)`` and within :data:`NEAR` of the upper (lower) limit."""
    top, bottom = np.maximum(y0, y1), np.minimum(y0, y1)
    return (P > hi) | (P < lo) | ((P > top) & (P > hi - NEAR)) | ((P < bottom) & (P < lo + NEAR))


#: deg: the timing stage's hull tolerance past a limit (its ``_HULL_TOLERANCE``, 1e-13 rad).
HULL = np.degrees(1e-13)


def _flattened(t, Y, V, A, a: np.ndarray, c: np.ndarray, limits) -> np.ndarray:
    """``(m,)``: whether the timing stage would flatten the intervals from frame ``a`` to frame ``c``
    (``(m,)`` each) at the limits ``(lo, hi, cols)`` (degrees, the joints ``cols`` only): its own rule
    (:func:`mscript.timing.pathtime._overshoots`) on each interval, between the frames as well, with
    its margins in degrees."""
    from mscript.timing.pathtime import _overshoots

    lo, hi, cols = limits[:3]
    m, k = len(a), len(cols)
    if m == 0 or k == 0:
        return np.zeros(m, dtype=bool)
    y0, y1 = Y[a][:, cols], Y[c][:, cols]
    C = _quintic_coefficients(t[c] - t[a], y0, V[a][:, cols], A[a][:, cols], y1, V[c][:, cols], A[c][:, cols])
    bad, _, _ = _overshoots(np.moveaxis(C, 2, 1).reshape(m * k, 6), np.repeat(t[c] - t[a], k),
                            np.maximum(y0, y1).reshape(-1), np.minimum(y0, y1).reshape(-1),
                            np.tile(lo, m), np.tile(hi, m), margin=NEAR, tol=HULL)
    return bad.reshape(m, k).any(axis=1)


def _edge_errors(t, Y, V, A, a: np.ndarray, c: np.ndarray, limits=None,
                 bound: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For intervals from frame ``a`` to frame ``c`` (each ``(m,)``, ``a < c``) played as one quintic:
    ``(m,)`` the largest absolute error of any joint at a frame strictly inside, and ``(m, j)`` the
    squared errors summed over those frames (0 for intervals with no frame inside). With ``limits``
    ``(lo, hi, cols)`` (degrees, ``(len(cols),)``, the joints ``cols``), an interval the timing stage
    would flatten there has an infinite error (:func:`_leaves` at the frames; with ``bound``, the
    exact rule, :func:`_flattened`, on the intervals that keep ``bound``)."""
    m = len(a)
    worst = np.zeros(m)
    sse = np.zeros((m, Y.shape[1]))
    inner = c - a - 1
    has = np.flatnonzero(inner > 0)
    if len(has) == 0:
        return worst, sse
    a, c, inner = a[has], c[has], inner[has]
    C = _quintic_coefficients(t[c] - t[a], Y[a], V[a], A[a], Y[c], V[c], A[c])
    rows = np.repeat(np.arange(len(has)), inner)
    first = np.cumsum(inner) - inner
    frames = np.arange(len(rows)) - np.repeat(first, inner) + np.repeat(a + 1, inner)
    err = _horner(C, rows, t[frames] - t[a][rows])
    if limits is not None:
        lo, hi, cols = limits[:3]
        out = _leaves(err[:, cols], lo, hi, Y[a][rows][:, cols], Y[c][rows][:, cols]).any(axis=1)
    err -= Y[frames]
    worst[has] = np.maximum.reduceat(np.abs(err).max(axis=1), first)
    if limits is not None:
        worst[has[np.logical_or.reduceat(out, first)]] = np.inf
        if bound is not None and limits[3]:
            check = has[worst[has] <= bound]
            worst[check[_flattened(t, Y, V, A, a[np.searchsorted(has, check)], c[np.searchsorted(has, check)],
                                   limits)]] = np.inf
    np.square(err, out=err)
    sse[has] = np.add.reduceat(err, first, axis=0)
    return worst, sse


def _split(t, Y, V, A, keys: np.ndarray, bound: float, playback=None, limits=None) -> np.ndarray:
    """Stage 1: keys inserted at the worst frame of every interval over ``bound`` until none is (with
    ``limits``, a frame where the timing stage would flatten the interval counts as worst)."""
    n = len(t)
    while True:
        P = quintic_playback(t, Y, V, A, keys) if playback is None else playback(keys)
        w = np.abs(P - Y).max(axis=1)
        seg = np.clip(np.searchsorted(keys, np.arange(n), side="right") - 1, 0, len(keys) - 2)
        if limits is not None and playback is None:
            lo, hi, cols = limits[:3]
            w[_leaves(P[:, cols], lo, hi, Y[keys[seg]][:, cols], Y[keys[seg + 1]][:, cols]).any(axis=1)] = np.inf
        peak = np.maximum.reduceat(w, keys[:-1])
        over = (w > bound) & (w == peak[seg])
        over[keys] = False
        if not over.any():
            return keys
        f = np.flatnonzero(over)
        _, first = np.unique(seg[f], return_index=True)    # the first worst frame of each interval
        keys = np.union1d(keys, f[first])


class _Ahead:
    """The playback errors of intervals from one key to each of the next frames, on uniform frames:
    the quintic Hermite basis at every inner frame of every interval length up to
    :data:`GREEDY_SPAN` is tabulated once (rows ordered by length), so an interval set from one key
    is a few array operations on a slice of the table."""

    def __init__(self, t, Y, V, A, limits):
        self.t, self.Y, self.V, self.A, self.limits = t, Y, V, A, limits
        self.D = np.ascontiguousarray(np.stack([Y, V, A], axis=1))       # (n, 3, j)
        step = (t[-1] - t[0]) / (len(t) - 1)
        L = np.concatenate([np.full(k - 1, k) for k in range(1, GREEDY_SPAN + 1)])
        m = np.concatenate([np.arange(1, k) for k in range(1, GREEDY_SPAN + 1)])
        self.start = np.concatenate([[0], np.cumsum([k - 1 for k in range(1, GREEDY_SPAN + 1)])])
        u = m / L
        u2, u3 = u * u, u * u * u
        u4, u5 = u3 * u, u3 * u2
        h = L * step
        self.L, self.m = L, m
        # weights of the start key's (posture, velocity, acceleration) and of the end key's, per row
        self.b0 = np.stack([1 - 10 * u3 + 15 * u4 - 6 * u5, h * (u - 6 * u3 + 8 * u4 - 3 * u5),
                            h * h * (0.5 * u2 - 1.5 * u3 + 1.5 * u4 - 0.5 * u5)], axis=1)
        self.b1 = np.stack([10 * u3 - 15 * u4 + 6 * u5, h * (-4 * u3 + 7 * u4 - 3 * u5),
                            h * h * (0.5 * u3 - u4 + 0.5 * u5)], axis=1)

    def worst(self, i: int, l0: int, l1: int, bound: float | None = None) -> np.ndarray:
        """``(l1 - l0 + 1,)``: the largest error of the intervals from frame ``i`` to ``i + l0 .. i + l1``
        (``l0 >= 1``; infinite where the timing stage would flatten them at the limits: at the frames,
        and with ``bound`` exactly on the intervals that keep it, :func:`_flattened`)."""
        r0, r1 = self.start[l0 - 1], self.start[l1]
        out = np.zeros(l1 - l0 + 1)
        if r1 <= r0:
            return out
        Y, D = self.Y, self.D
        end = i + self.L[r0:r1]
        P = self.b0[r0:r1] @ D[i]
        P += np.einsum("rk,rkj->rj", self.b1[r0:r1], D[end])
        err = np.abs(P - Y[i + self.m[r0:r1]]).max(axis=1)
        if self.limits is not None:
            lo, hi, cols = self.limits[:3]
            if len(cols):
                err[_leaves(P[:, cols], lo, hi, Y[i, cols], Y[end][:, cols]).any(axis=1)] = np.inf
        lengths = np.arange(max(l0, 2), l1 + 1)
        out[lengths - l0] = np.maximum.reduceat(err, self.start[lengths - 1] - r0)
        if self.limits is not None and bound is not None and self.limits[3]:
            keep = np.flatnonzero(out <= bound) + l0
            if len(keep):
                out[keep[_flattened(self.t, Y, self.V, self.A, np.full(len(keep), i), i + keep,
                                    self.limits)] - l0] = np.inf
        return out


def _uniform(t: np.ndarray) -> bool:
    dt = np.diff(t)
    return len(dt) > 0 and bool(np.all(np.abs(dt - dt.mean()) <= 1e-6 * dt.mean()))


def _greedy(t, Y, V, A, bound: float, limits=None) -> np.ndarray:
    """Keys from the first frame on, each the farthest frame within :data:`GREEDY_SPAN` whose interval
    from the previous key keeps ``bound``. The frames looked at from a key are twice the last step,
    more while the farthest good one is near the end of them."""
    n = len(t)
    ahead = _Ahead(t, Y, V, A, limits) if _uniform(t) else None
    keys = [0]
    i = 0
    look = 8
    while i < n - 1:
        lo, j = 1, i + 1                                  # the next frame always qualifies
        while True:
            top = min(n - 1 - i, look, GREEDY_SPAN)
            if ahead is not None:
                worst = ahead.worst(i, lo, top, bound)
            else:
                js = np.arange(i + lo, i + top + 1)
                worst, _ = _edge_errors(t, Y, V, A, np.full(len(js), i), js, limits, bound)
            ok = np.flatnonzero(worst <= bound)
            if len(ok):
                j = i + lo + int(ok[-1])
            if top == n - 1 - i or top == GREEDY_SPAN or (len(ok) and j - i < top - look // 4):
                break
            lo, look = top + 1, 2 * look
        keys.append(j)
        look = max(8, 2 * (j - i))
        i = j
    return np.array(keys, dtype=np.int64)


def _merge(t, Y, V, A, keys: np.ndarray, bound: float, limits=None) -> np.ndarray:
    """Stage 2: the fewest of ``keys`` whose intervals all keep ``bound`` (ends kept), least squared
    error among those; an interval spans at most :data:`MERGE_REACH` current ones."""
    k = len(keys)
    if k <= 2:
        return keys
    _, own = _edge_errors(t, Y, V, A, keys[:-1], keys[1:])      # the current intervals (kept: always ok)
    cost = {(i, i + 1): float(s) for i, s in enumerate(own.sum(axis=1))}
    # spans of r intervals, r = 2, 3, ...; a start is dropped after two spans in a row break the bound
    alive = np.arange(k - 1)
    misses = np.zeros(k, dtype=np.int64)
    for r in range(2, min(MERGE_REACH, k - 1) + 1):
        alive = alive[alive + r <= k - 1]
        if len(alive) == 0:
            break
        worst, sse = _edge_errors(t, Y, V, A, keys[alive], keys[alive + r], limits, bound)
        ok = worst <= bound
        cost.update({(int(i), int(i) + r): float(e) for i, e in zip(alive[ok], sse[ok].sum(axis=1))})
        misses[alive] = np.where(ok, 0, misses[alive] + 1)
        alive = alive[misses[alive] < 2]
    into: list[list[tuple[int, float]]] = [[] for _ in range(k)]
    for (i, j), s in cost.items():
        into[j].append((i, s))
    best = [(0, 0.0)] + [(k + 1, 0.0)] * (k - 1)
    back = [-1] * k
    for j in range(1, k):
        for i, s in into[j]:
            cand = (best[i][0] + 1, best[i][1] + s)
            if cand < best[j]:
                best[j], back[j] = cand, i
    out = [k - 1]
    while out[-1] != 0:
        out.append(back[out[-1]])
    return keys[np.array(out[::-1])]


def refine_quintic_keys(times: np.ndarray, q_deg: np.ndarray, v_deg: np.ndarray, a_deg: np.ndarray,
                        keys: np.ndarray, rms_tolerance: float, max_tolerance: float,
                        playback=None, limits_deg=None) -> np.ndarray:
    """Key frames ``(k,)`` whose quintic playback keeps both bounds on every column (stages 1-5 above).

    Args:
        times: ``(n,)`` s. q_deg, v_deg, a_deg: ``(n, j)`` the dense angles (degrees) and the key data
            of every frame (deg/s, deg/s^2; see :func:`frame_derivatives`).
        keys: ``(k0,)`` starting key frames (the paper's), sorted.
        rms_tolerance, max_tolerance: deg, per column.
        playback: ``playback(keys) -> (n, j)`` degrees, the curve the keys are really played as (the
            timing stage's, flattened at the position limits), or None (the plain quintic).
        limits_deg: ``(lower, upper)`` ``(j,)`` degrees, the position limits ``playback`` keeps: stages
            1-2 then avoid intervals it would flatten (the key data at a limit should have zero
            velocity, as the timing stage gives it: :func:`limit_key_data`).
    """
    t = np.asarray(times, dtype=float)
    n = len(t)
    keys = np.union1d(np.asarray(keys, dtype=np.int64), [0, n - 1])
    if n <= 2 or q_deg.shape[1] == 0:
        return keys
    Y, V, A = q_deg, v_deg, a_deg
    start = keys
    if limits_deg is not None:
        # only joints that come within the max bound of a limit can be played past one by an interval
        # that keeps the bound: the limit checks look at those alone
        lo, hi = (np.asarray(x, dtype=float) for x in limits_deg)
        cols = np.flatnonzero((Y.min(axis=0) < lo + max_tolerance + 2 * NEAR)
                              | (Y.max(axis=0) > hi - max_tolerance - 2 * NEAR))
        limits_deg = (lo[cols], hi[cols], cols, len(t) <= EXACT_FRAMES)
    # the last bound is within the RMS bound too, so that the RMS bound then holds whatever the clip
    for bound in [share * max_tolerance for share in TIGHTEN] + [0.995 * min(max_tolerance, rms_tolerance)]:
        keys = _split(t, Y, V, A, np.union1d(start, _greedy(t, Y, V, A, bound, limits_deg)), bound,
                      limits=limits_deg)
        while True:
            fewer = _merge(t, Y, V, A, keys, bound, limits_deg)
            if len(fewer) == len(keys):
                break
            keys = fewer
        e = quintic_playback(t, Y, V, A, keys) - Y
        if np.sqrt(np.mean(e ** 2, axis=0)).max() <= rms_tolerance:
            break
    if playback is not None:
        for _ in range(PLAYED_ROUNDS):
            e = playback(keys) - Y
            rms = np.sqrt(np.mean(e ** 2, axis=0))
            if np.abs(e).max() <= max_tolerance and rms.max() <= rms_tolerance:
                break
            bound = max_tolerance if np.abs(e).max() > max_tolerance else 0.5 * np.abs(e).max()
            keys = _split(t, Y, V, A, keys, min(bound, max_tolerance), playback)
    return keys
