r"""Error-bounded refinement of a key-frame set (ours, after the paper's Lowe + Fuzzy ART).

The playback curve is the clamped C2 cubic spline through the key postures
(zero velocity at both ends; :func:`mscript.keyframes.motion.interpolate`),
or, when given, the curve the keys are really played as (the timing stage's
path, flattened at the position limits). Given key frames,
:func:`refine_spline_keys` returns key frames whose playback is within
``max_tol`` of the dense motion at every frame and within ``rms_tol`` RMS,
on every joint. The stages, all batched over the clip:

1. **insert**: while the max bound is broken, every gap between two keys
   where it is broken gets a key at its worst frame; then, for each joint
   over the RMS bound, the gaps holding most of its squared error get one
   (enough of them to hold the excess); all at once per round;
2. **prune**: every interior key's removal is scored at once (see below);
   removable keys (both bounds kept, with a 2 % margin on the estimate) are
   taken cheapest first, at least ``WINDOW + 1`` keys apart, their squared
   errors summed against the RMS budget; removed; checked on the whole clip
   (a removal near a frame that now breaks the max bound is undone);
   repeated, rescoring only keys near a change;
3. **merge**: two neighbouring keys are replaced by one key between them
   (the best of ``MERGE_TRIALS`` frames) where that keeps both bounds: a move
   plain removal cannot make (neither key can go alone, one in between can do
   the work of both). Pruning and merging alternate until neither gains;
4. **check**: the bounds are checked on the exact curve of the whole clip,
   and stage 1 run again where a batched step's estimate was off, so the
   result always keeps both bounds. With a playback curve, the keys are
   refined on the spline first, then keys are inserted until the playback
   keeps both bounds (and, with ``PLAYBACK_PRUNE``, the new keys pruned
   again on it).

**Scoring a change locally.** A spline's response to changing one knot
decays by a factor ``2 - sqrt(3) ~ 0.27`` per knot. So the effect of
removing or moving keys is computed on a window of ``WINDOW`` keys each
side, as the spline through the window's keys with the current spline's
slopes at the window's two ends (exact at the clip's ends, where both are
zero). Every candidate's window is solved at once (a tridiagonal solve
vectorized over candidates and joints, looping over the window's few
knots), and its frames evaluated in one flat array. The estimate is only
used to choose; every change is accepted on the exact curve.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["WINDOW", "spline_slopes", "spline_values", "refine_spline_keys"]

#: Keys each side of a change over which its effect is computed (0.27**2 ~ 7 %).
WINDOW = 2
#: Largest number of rounds of each batched stage (each round is a few array operations).
MAX_ROUNDS = 60
#: Frames tried for the one key that replaces two neighbours.
MERGE_TRIALS = 3
#: A pair is tried at ``MERGE_TRIALS`` frames only when the merge at its middle frame is estimated
#: (on a window of one key each side) within this multiple of the bounds.
MERGE_SCREEN = 1.5
#: A change is tried when its estimated errors are within this share of the bounds
#: (the local estimate is a little off; the exact check decides).
SAFETY = 0.98
#: After refining on the spline, if the playback differs (see :func:`refine_spline_keys`): keys are
#: inserted until it keeps both bounds, then pruned (each removal checked on the playback) when this is
#: set. Merging is not repeated there (too costly for what it gains).
PLAYBACK_PRUNE = False


def spline_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(k, n)`` knot slopes of the clamped (zero end slopes) C2 cubic spline through ``y`` ``(k, n)`` at
    ``x`` ``(k,)`` (strictly increasing).

    The same spline as :func:`mscript.timing.pathtime._clamped_spline`
    (first-derivative form, one banded LAPACK solve for all columns).
    """
    k = len(x)
    m = np.zeros_like(y, dtype=float)
    if k <= 2:
        return m
    from scipy.linalg.lapack import dgtsv

    h = np.diff(x)
    d = np.diff(y, axis=0) / h[:, None]
    # interior row i (1..k-2): h_i m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_{i-1} m_{i+1} = 3 (h_i d_{i-1} + h_{i-1} d_i)
    rhs = 3 * (h[1:, None] * d[:-1] + h[:-1, None] * d[1:])
    diag = 2 * (h[:-1] + h[1:])
    if k == 3:
        m[1] = rhs[0] / diag[0]
        return m
    _, _, _, sol, info = dgtsv(h[2:], diag, h[:-2], rhs)
    if info != 0:                        # cannot happen: the matrix is strictly diagonally dominant
        raise ArithmeticError(f"spline solve failed (LAPACK dgtsv info {info})")
    m[1:-1] = sol
    return m


def spline_values(x: np.ndarray, y: np.ndarray, m: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(len(t), n)`` values of the cubic Hermite curve through ``y`` ``(k, n)`` with slopes ``m`` ``(k, n)``
    at ``x`` ``(k,)``, at ``t`` ``(m,)`` inside ``[x[0], x[-1]]``."""
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2)
    h = (x[i + 1] - x[i])[:, None]
    u = (t - x[i])[:, None] / h
    return _hermite(u, h, y[i], y[i + 1], m[i], m[i + 1])


def _hermite(u, h, y0, y1, m0, m1):
    u2 = u * u
    u3 = u2 * u
    return ((2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * h * m0 + (3 * u2 - 2 * u3) * y1
            + (u3 - u2) * h * m1)


def _window_slopes(X: np.ndarray, V: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    """Knot slopes ``(R, P, n)`` of the C2 cubic splines through ``V`` ``(R, P, n)`` at ``X`` ``(R, P)`` with the
    end slopes ``s0``, ``s1`` ``(R, n)``: Thomas' algorithm vectorized over the ``R`` windows and ``n`` columns."""
    R, P = X.shape
    m = np.empty_like(V)
    m[:, 0], m[:, -1] = s0, s1
    if P <= 2:
        return m
    h = np.diff(X, axis=1)                                   # (R, P-1)
    d = np.diff(V, axis=1) / h[..., None]
    N = P - 2
    sub = h[:, 1:]                                           # coefficient of m_{i-1} in row i (i = 1..N)
    dia = 2 * (h[:, :-1] + h[:, 1:])
    sup = h[:, :-1]                                          # coefficient of m_{i+1}
    rhs = 3 * (h[:, 1:, None] * d[:, :-1] + h[:, :-1, None] * d[:, 1:])
    rhs[:, 0] -= sub[:, 0, None] * s0
    rhs[:, -1] -= sup[:, -1, None] * s1
    cp = np.empty((R, N))
    dp = np.empty((R, N) + V.shape[2:])
    cp[:, 0] = sup[:, 0] / dia[:, 0]
    dp[:, 0] = rhs[:, 0] / dia[:, 0, None]
    for i in range(1, N):
        den = dia[:, i] - sub[:, i] * cp[:, i - 1]
        cp[:, i] = sup[:, i] / den
        dp[:, i] = (rhs[:, i] - sub[:, i, None] * dp[:, i - 1]) / den[:, None]
    m[:, N] = dp[:, N - 1]
    for i in range(N - 2, -1, -1):
        m[:, i + 1] = dp[:, i] - cp[:, i, None] * m[:, i + 2]
    return m


#: ``playback(keys) -> (n, j)`` degrees: the curve the keys are played as, at every frame, when it is
#: not the plain spline (see :func:`refine_spline_keys`).
Playback = Callable[[np.ndarray], np.ndarray]


class _State:
    """Keys, the spline's knot slopes ``(k, j)`` (what the local estimates start from), and the playback's
    errors ``(n, j)`` at every frame: of the spline, or of ``playback`` when given (what the bounds are
    checked on)."""

    def __init__(self, t, Y, keys, playback: Playback | None = None):
        self.keys = np.asarray(keys, dtype=np.intp)
        self.playback = playback
        self.m = spline_slopes(t[self.keys], Y[self.keys])
        if playback is None:
            self.err = spline_values(t[self.keys], Y[self.keys], self.m, t) - Y
        else:
            self.err = playback(self.keys) - Y
        self.sse = (self.err ** 2).sum(axis=0)


def _window_errors(t, Y, st: _State, windows: np.ndarray, new_frames: np.ndarray | None):
    """Local effect of replacing keys: for each of ``R`` windows (``(R, 2)`` key positions ``[a, b]``,
    ``a < b``), the keys strictly inside replaced by ``new_frames`` ``(R, q)`` (sorted, strictly between
    ``keys[a]`` and ``keys[b]``; ``None``: no key).

    Returns ``(max_abs (R, j), sse_change (R, j))`` over the frames strictly between ``keys[a]`` and
    ``keys[b]``: the spline through the window's knots, with the current slopes at its two ends."""
    keys = st.keys
    a, b = windows[:, 0], windows[:, 1]
    R = len(a)
    q = 0 if new_frames is None else new_frames.shape[1]
    knots = np.empty((R, 2 + q), dtype=np.intp)
    knots[:, 0], knots[:, -1] = keys[a], keys[b]
    if q:
        knots[:, 1:-1] = new_frames
    X = t[knots]
    V = Y[knots]                                             # (R, P, j)
    M = _window_slopes(X, V, st.m[a], st.m[b])
    # per interval: cubic in (t - x0), ascending powers, flattened to (R * (P - 1), 4, j)
    h = np.diff(X, axis=1)[..., None]
    delta = np.diff(V, axis=1) / h
    m0, m1 = M[:, :-1], M[:, 1:]
    coef = np.stack([V[:, :-1], m0, (3 * delta - 2 * m0 - m1) / h, (m0 + m1 - 2 * delta) / h ** 2], axis=2)
    coef = coef.reshape((-1,) + coef.shape[2:])
    # the frames strictly inside each window, laid end to end
    lo, hi = knots[:, 0] + 1, knots[:, -1]
    length = hi - lo
    starts = np.concatenate([[0], np.cumsum(length)[:-1]])
    total = int(length.sum())
    win = np.repeat(np.arange(R), length)
    f = np.arange(total) - np.repeat(starts - lo, length)
    # interval of each frame: the window's inner knots at or before it (a running count)
    seg = np.zeros(total + 1, dtype=np.intp)
    if q:
        at = (starts[:, None] + (new_frames - lo[:, None])).ravel()
        np.add.at(seg, at, 1)
        seg = np.cumsum(seg[:-1]) - np.repeat(np.cumsum(seg[:-1])[starts] - seg[starts], length)
    else:
        seg = seg[:-1]
    c = coef[win * (q + 1) + seg]                            # (total, 4, j)
    dx = (t[f] - X[win, seg])[:, None]
    e = ((c[:, 3] * dx + c[:, 2]) * dx + c[:, 1]) * dx + c[:, 0] - Y[f]
    mx = np.maximum.reduceat(np.abs(e), starts, axis=0)
    dsse = np.add.reduceat(e * e - st.err[f] ** 2, starts, axis=0)
    return mx, dsse


def _gap_of(keys: np.ndarray, n: int) -> np.ndarray:
    return np.clip(np.searchsorted(keys, np.arange(n), side="right") - 1, 0, len(keys) - 2)


def _insert_round(t, Y, st: _State, rms_tol, max_tol) -> np.ndarray | None:
    """New keys for one insertion round, or None when both bounds hold."""
    n = len(t)
    ae = np.abs(st.err)
    worst = ae.max(axis=1)
    budget = n * rms_tol ** 2
    over_rms = st.sse > budget
    if worst.max() <= max_tol and not over_rms.any():
        return None
    keys = st.keys
    gap = _gap_of(keys, n)
    G = len(keys) - 1
    new = set()
    if worst.max() > max_tol:
        # the worst frame of each gap with a frame over the max bound
        order = np.lexsort((-worst, gap))
        first = np.ones(n, dtype=bool)
        first[1:] = gap[order][1:] != gap[order][:-1]
        f = order[first]
        new.update(f[worst[f] > max_tol].tolist())
    for j in (np.flatnonzero(over_rms) if not new else ()):     # the max bound first: its keys lower the RMS
        g_sse = np.bincount(gap, weights=ae[:, j] ** 2, minlength=G)
        excess = st.sse[j] - budget
        rank = np.argsort(-g_sse, kind="stable")
        # a key in a gap removes most of its error: take gaps until they hold the excess
        take = rank[:int(np.searchsorted(np.cumsum(g_sse[rank]), excess)) + 1]
        for g in take.tolist():
            lo, hi = keys[g] + 1, keys[g + 1]
            if hi > lo:
                new.add(int(lo + np.argmax(ae[lo:hi, j])))
    new -= set(keys.tolist())
    if not new:     # every worst frame is a key already: the playback misses a key posture (a dense
        return None  # posture outside the position limits, clipped); more keys cannot help
    return np.union1d(keys, np.fromiter(new, dtype=np.intp))


def _insert(t, Y, st: _State, rms_tol, max_tol) -> _State:
    """Insertion rounds (module docstring, stage 1) until both bounds hold (or nothing can be added)."""
    for _ in range(len(t)):
        keys = _insert_round(t, Y, st, rms_tol, max_tol)
        if keys is None:
            return st
        st = _State(t, Y, keys, st.playback)
    return st


def _ok(st: _State, n, rms_tol, max_tol) -> bool:
    return bool(np.abs(st.err).max(initial=0.0) <= max_tol and (st.sse <= n * rms_tol ** 2).all())


def _pick(cost: np.ndarray, centre: np.ndarray, dsse: np.ndarray, room: np.ndarray, spacing: int) -> list[int]:
    """Candidates (all feasible) to apply at once: cheapest first, centres (key positions) at least
    ``spacing`` apart, their summed squared-error increases within ``room`` ``(j,)``."""
    chosen: list[int] = []
    taken = np.zeros(int(centre.max(initial=0)) + spacing + 2, dtype=bool)
    used = np.zeros_like(room)
    grow = np.maximum(dsse, 0.0)
    for c in np.argsort(cost, kind="stable").tolist():
        k = int(centre[c])
        if taken[max(k - spacing + 1, 0):k + spacing].any() or np.any(used + grow[c] > room):
            continue
        used += grow[c]
        taken[k] = True
        chosen.append(c)
    return chosen


def _windows(centre: np.ndarray, K: int, width: int, reach: int = WINDOW) -> tuple[np.ndarray, int]:
    """Key-position ranges ``(R, 2)`` of ``width + 2 * w`` keys around ``centre .. centre + width - 1``
    (shifted inside ``0 .. K-1`` at the clip's ends), and the ``w`` used (``reach``, less for few keys)."""
    w = max(min(reach, (K - width) // 2), 1)
    size = width + 2 * w                           # keys in the window, ends included
    a = np.clip(centre - w, 0, max(K - size, 0))
    b = np.minimum(a + size - 1, K - 1)
    return np.column_stack([a, b]), w


def _dirty(new_keys: np.ndarray, changed_frames: np.ndarray, reach: int) -> set[int]:
    """Frames of the keys within ``reach`` positions of where ``changed_frames`` were or are."""
    pos = np.searchsorted(new_keys, changed_frames)
    near = (pos[:, None] + np.arange(-reach - 1, reach + 1)[None, :]).ravel()
    near = near[(near >= 0) & (near < len(new_keys))]
    return set(new_keys[near].tolist())


def _apply(t, Y, st: _State, drop: np.ndarray, add: np.ndarray, w: int, rms_tol, max_tol):
    """Apply a batch of changes: change ``c`` removes the keys at positions ``drop[c]`` (``(C, d)``) and adds the
    frames ``add[c]`` (``(C, a)``, possibly ``a = 0``). Checked on the exact spline; a change near a frame that
    breaks the max bound is reverted (twice at most), then keys are re-inserted if a bound is still broken.

    Returns ``(state, applied)`` (``applied``: ``(C,)`` bool), or ``None`` when no fewer keys result."""
    keys = st.keys
    K = len(keys)
    lo = keys[np.maximum(drop.min(axis=1) - w - 1, 0)]
    hi = keys[np.minimum(drop.max(axis=1) + w + 1, K - 1)]
    applied = np.ones(len(drop), dtype=bool)
    for attempt in range(3):
        new = np.union1d(np.delete(keys, drop[applied].ravel()), add[applied].ravel())
        trial = _State(t, Y, new, st.playback)
        if _ok(trial, len(t), rms_tol, max_tol):
            return trial, applied
        bad = np.flatnonzero(np.abs(trial.err).max(axis=1) > max_tol)
        if attempt == 2 or not len(bad):
            break
        near = np.searchsorted(bad, hi, side="right") > np.searchsorted(bad, lo, side="left")
        if not (near & applied).any():
            break
        applied &= ~near
        if not applied.any():
            return None
    trial = _insert(t, Y, trial, rms_tol, max_tol)
    if len(trial.keys) >= K:
        return None
    return trial, applied


def _accept(out, st: _State, keys: np.ndarray, rows: np.ndarray, hopeless: set[int], other: set[int],
            w: int) -> _State:
    """The state after :func:`_apply`'s result ``out`` for the changes at key rows ``rows``: the
    rows it could not apply become hopeless (all of them if ``out`` is None, and ``st`` is kept);
    frames near what changed are worth another try (removed from ``hopeless`` and ``other``, in place)."""
    if out is None:
        hopeless.update(keys[rows].tolist())
        return st
    nxt, applied = out
    hopeless.update(keys[rows[~applied]].tolist())
    dirty = _dirty(nxt.keys, np.setxor1d(nxt.keys, keys), w + 1)
    hopeless -= dirty
    other -= dirty
    return nxt


def _prune(t, Y, st: _State, rms_tol, max_tol, hopeless: set[int], other: set[int]) -> _State:
    """Remove keys while both bounds hold (module docstring, stage 2).

    ``hopeless``: key frames whose removal failed and whose window has not changed since (updated);
    ``other``: the merge stage's, whose entries near a change are dropped."""
    n = len(t)
    budget = n * rms_tol ** 2
    for _ in range(MAX_ROUNDS):
        keys = st.keys
        K = len(keys)
        if K <= 2:
            return st
        r = np.arange(1, K - 1)
        r = r[~np.isin(keys[r], np.fromiter(hopeless, dtype=np.intp, count=len(hopeless)))]
        if not len(r):
            return st
        windows, w = _windows(r, K, 1)
        pos = windows[:, :1] + np.arange(1, windows[0, 1] - windows[0, 0])[None, :]
        inner = keys[pos[pos != r[:, None]].reshape(len(r), -1)]
        mx, dsse = _window_errors(t, Y, st, windows, inner)
        feasible = (mx.max(axis=1) <= SAFETY * max_tol) & (st.sse + dsse <= SAFETY ** 2 * budget).all(axis=1)
        hopeless.update(keys[r[~feasible]].tolist())
        if not feasible.any():
            return st
        r, mx, dsse = r[feasible], mx[feasible], dsse[feasible]
        chosen = np.array(_pick(mx.max(axis=1), r, dsse, SAFETY ** 2 * budget - st.sse, w + 1), dtype=np.intp)
        out = _apply(t, Y, st, r[chosen][:, None], np.zeros((len(chosen), 0), dtype=np.intp), w, rms_tol, max_tol)
        st = _accept(out, st, keys, r[chosen], hopeless, other, w)
    return st


def _merge_trials(t, Y, st: _State, p: np.ndarray, trials: int, reach: int = WINDOW):
    """Scores of replacing keys ``p, p + 1`` by one frame strictly between them (their removals alone
    were tried by the pruning), at ``trials`` evenly spaced frames (fewer where they are closer).

    Returns ``(pair, frame, pp, mx, dsse, w)``: per trial, its pair (index into ``p``), frame, first key
    position, and :func:`_window_errors`' ``(max_abs, sse_change)``; the window half-width."""
    keys = st.keys
    lo, hi = keys[p], keys[p + 1]
    span = np.minimum(hi - lo - 1, trials)
    pair = np.repeat(np.arange(len(p)), np.maximum(span, 0))
    starts = np.concatenate([[0], np.cumsum(np.maximum(span, 0))[:-1]])
    frac = (np.arange(len(pair)) - starts[pair] + 1) / (span[pair] + 1)
    frame = np.clip(np.rint(lo[pair] + frac * (hi - lo)[pair]).astype(np.intp), lo[pair] + 1, hi[pair] - 1)
    pp = p[pair]
    windows, w = _windows(pp, len(keys), 2, reach)
    if not len(pp):
        return pair, frame, pp, np.zeros((0, Y.shape[1])), np.zeros((0, Y.shape[1])), w
    pos = windows[:, :1] + np.arange(1, windows[0, 1] - windows[0, 0])[None, :]
    keep = (pos != pp[:, None]) & (pos != pp[:, None] + 1)
    inner = np.sort(np.column_stack([keys[pos[keep].reshape(len(pp), -1)], frame]), axis=1)
    mx, dsse = _window_errors(t, Y, st, windows, inner)
    return pair, frame, pp, mx, dsse, w


def _merge(t, Y, st: _State, rms_tol, max_tol, hopeless: set[int], other: set[int]) -> _State:
    """Replace two neighbouring keys by one between them while both bounds hold (module docstring, stage 3).

    ``hopeless``: first frames of pairs that cannot merge, windows unchanged since (updated);
    ``other``: the pruning stage's, whose entries near a change are dropped."""
    n = len(t)
    budget = n * rms_tol ** 2
    for _ in range(MAX_ROUNDS):
        keys = st.keys
        K = len(keys)
        if K <= 3:
            return st
        p = np.arange(1, K - 2)                           # pairs (p, p + 1), both interior
        p = p[~np.isin(keys[p], np.fromiter(hopeless, dtype=np.intp, count=len(hopeless)))]
        if not len(p):
            return st
        # screen: the middle frame of each pair, on a window of one key each side; only pairs that come
        # near the bounds get all the trials
        pair, frame, pp, mx, dsse, w = _merge_trials(t, Y, st, p, 1, reach=1)
        near = (mx.max(axis=1) <= MERGE_SCREEN * max_tol) & (st.sse + dsse <= MERGE_SCREEN ** 2 * budget).all(axis=1)
        hopeless.update(keys[p[~np.isin(np.arange(len(p)), pair[near])]].tolist())
        p = p[np.unique(pair[near])]
        if not len(p):
            return st
        pair, frame, pp, mx, dsse, w = _merge_trials(t, Y, st, p, MERGE_TRIALS)
        feasible = (mx.max(axis=1) <= SAFETY * max_tol) & (st.sse + dsse <= SAFETY ** 2 * budget).all(axis=1)
        can = np.zeros(len(p), dtype=bool)
        np.logical_or.at(can, pair, feasible)
        hopeless.update(keys[p[~can]].tolist())
        if not feasible.any():
            return st
        sel = np.flatnonzero(feasible)
        chosen = sel[_pick(mx[sel].max(axis=1), pp[sel], dsse[sel], SAFETY ** 2 * budget - st.sse, w + 2)]
        drop = np.column_stack([pp[chosen], pp[chosen] + 1])
        out = _apply(t, Y, st, drop, frame[chosen][:, None], w, rms_tol, max_tol)
        st = _accept(out, st, keys, pp[chosen], hopeless, other, w)
    return st


def refine_spline_keys(times: np.ndarray, q_deg: np.ndarray, keys: np.ndarray, rms_tolerance: float,
                       max_tolerance: float, prune: bool = True, playback: Playback | None = None) -> np.ndarray:
    """Key indices ``(k,)`` whose playback is within both tolerances on every column (module docstring).

    Args:
        times: ``(n,)`` s, increasing. q_deg: ``(n, j)`` degrees.
        keys: ``(k0,)`` starting key indices (the ends are added).
        rms_tolerance, max_tolerance: deg, per column.
        prune: after inserting, remove and merge keys while both bounds hold.
        playback: the curve the keys are really played as, if not the plain
            clamped spline: ``playback(keys)`` gives ``(n, j)`` degrees at every
            frame (e.g. the timing stage's path, which flattens the spline
            where it would leave the position limits); or a pair ``(fast,
            exact)`` of such functions, ``fast`` used while refining and
            ``exact`` for the last check (keys are inserted until it holds). The
            keys are refined on the spline first; then, if the playback breaks
            a bound, keys are inserted and pruned with every change checked on
            it (the local estimates stay the spline's).
    """
    t = np.asarray(times, dtype=float)
    Y = np.asarray(q_deg, dtype=float)
    n = len(t)
    keys = np.union1d(np.asarray(keys, dtype=np.intp), [0, n - 1])
    if Y.shape[1] == 0 or n <= 2:
        return keys
    # first on the spline alone (cheap to check); then, if the playback differs, again on the playback
    st = _refine(t, Y, _State(t, Y, keys), rms_tolerance, max_tolerance, prune)
    if playback is not None:
        fast, exact = playback if isinstance(playback, tuple) else (playback, playback)
        on_fast = _State(t, Y, st.keys, fast)
        if not _ok(on_fast, n, rms_tolerance, max_tolerance):
            grown = _insert(t, Y, on_fast, rms_tolerance, max_tolerance)
            st = grown
            if prune and PLAYBACK_PRUNE:
                # removals the spline refused stay refused: try only the new keys and their neighbours
                near = _dirty(grown.keys, np.setdiff1d(grown.keys, on_fast.keys), WINDOW)
                st = _prune(t, Y, grown, rms_tolerance, max_tolerance, set(grown.keys.tolist()) - near, set())
        if exact is not fast:
            st = _insert(t, Y, _State(t, Y, st.keys, exact), rms_tolerance, max_tolerance)
    return st.keys.astype(int)


def _refine(t, Y, st: _State, rms_tol, max_tol, prune: bool, merge: bool = True) -> _State:
    st = _insert(t, Y, st, rms_tol, max_tol)
    if prune:
        no_removal: set[int] = set()
        no_merge: set[int] = set()
        for _ in range(MAX_ROUNDS):
            before = len(st.keys)
            st = _prune(t, Y, st, rms_tol, max_tol, no_removal, no_merge)
            after_prune = len(st.keys)
            if not merge:
                break
            st = _merge(t, Y, st, rms_tol, max_tol, no_merge, no_removal)
            if len(st.keys) >= after_prune or len(st.keys) >= before:
                break
    return _insert(t, Y, st, rms_tol, max_tol)
