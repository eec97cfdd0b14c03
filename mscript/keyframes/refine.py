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

5. **fitted values** (:func:`refine_fitted`): the key values become free
   (:mod:`mscript.keyframes.fit`). From the keys of stages 1-4 (on the plain
   spline), with the least-squares values as a start: every interior key's
   removal is scored with the values of the ``FIT_REACH`` keys each side
   refitted (a tiny least squares per window, all windows and joints at
   once: :func:`_local_fit`), and the removable ones applied as in stage 2;
   then merges likewise, the new key's value refitted too; then all values
   are fitted at once (least RMS within the max bound). The playback is
   checked, and keys inserted (values refitted) where it breaks a bound.
6. **exact search** (:func:`_exact_prune`, on clips of at most
   ``EXACT_FRAMES`` frames, ``EXACT_BUDGET // frames`` tries): one key fewer
   at a time, each try with every value refitted on the whole clip and
   checked on the playback; the changes tried are the best locally scored
   removals and merges (a penalized local refit that sees the max bound);
   when none holds, keys near the worst frame of the nearest misses are
   slid a frame or two (:func:`_slide`) until one does.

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
    x0 = x[i]
    h = (x[i + 1] - x0)[:, None]
    u = (t - x0)[:, None] / h
    return _hermite_rows(y, m, i, u, h)


def _hermite_rows(y, m, i, u, h):
    """``_hermite(u, h, y[i], y[i + 1], m[i], m[i + 1])`` for row indices ``i``, without the temporaries:
    the same operations in the same order (a product of two factors commutes exactly), so the same bits."""
    u2 = u * u
    u3 = u2 * u
    out = y.take(i, axis=0).astype(float, copy=False)
    out *= 2 * u3 - 3 * u2 + 1
    part = m.take(i, axis=0).astype(float, copy=False)
    part *= (u3 - 2 * u2 + u) * h
    out += part
    np.multiply(y.take(i + 1, axis=0), 3 * u2 - 2 * u3, out=part)
    out += part
    np.multiply(m.take(i + 1, axis=0), (u3 - u2) * h, out=part)
    out += part
    return out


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


def _union(*arrays) -> np.ndarray:
    """``np.union1d`` of integer arrays (the sorted distinct values of them all), without its hashing."""
    c = np.concatenate([np.asarray(a, dtype=np.intp).ravel() for a in arrays])
    c.sort()
    keep = np.empty(len(c), dtype=bool)
    keep[:1] = True
    np.not_equal(c[1:], c[:-1], out=keep[1:])
    return c[keep]


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The frames in exactly one of two key arrays (each sorted and distinct): ``np.setxor1d``."""
    return np.setxor1d(a, b, assume_unique=True)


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
    J = V.shape[2]
    # the four coefficient arrays, each (R * (P - 1), j) and contiguous (gathered per frame below)
    c0 = V[:, :-1].reshape(-1, J)
    c1 = m0.reshape(-1, J)
    c2 = ((3 * delta - 2 * m0 - m1) / h).reshape(-1, J)
    c3 = ((m0 + m1 - 2 * delta) / h ** 2).reshape(-1, J)
    # the frames strictly inside each window, laid end to end, and each one's interval
    starts, win, f, seg = _frames_of(knots)
    piece = win * (q + 1) + seg
    dx = (t[f] - X.reshape(-1).take(piece + win))[:, None]                 # X[win, seg]
    # ((c3 dx + c2) dx + c1) dx + c0 - y, in place (the same operations in the same order)
    e = c3.take(piece, axis=0)
    e *= dx
    e += c2.take(piece, axis=0)
    e *= dx
    e += c1.take(piece, axis=0)
    e *= dx
    e += c0.take(piece, axis=0)
    e -= Y.take(f, axis=0)
    mx = np.maximum.reduceat(np.abs(e), starts, axis=0)
    old = st.err.take(f, axis=0)
    np.multiply(old, old, out=old)
    e *= e
    e -= old
    dsse = np.add.reduceat(e, starts, axis=0)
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
    return _union(keys, np.fromiter(new, dtype=np.intp))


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


def _pick(cost: np.ndarray, centre: np.ndarray, dsse: np.ndarray, room: np.ndarray, spacing: int,
          signed: bool = False) -> list[int]:
    """Candidates (all feasible) to apply at once: cheapest first, centres (key positions) at least
    ``spacing`` apart, their summed squared-error increases within ``room`` ``(j,)`` (``signed``: the
    decreases count too)."""
    chosen: list[int] = []
    taken = np.zeros(int(centre.max(initial=0)) + spacing + 2, dtype=bool)
    used = np.zeros_like(room)
    grow = dsse if signed else np.maximum(dsse, 0.0)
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


def _batch(build, drop: np.ndarray, keys: np.ndarray, reach: int, n: int, rms_tol, max_tol):
    """Try the changes whose key positions ``drop`` ``(C, d)`` removes, all at once: ``build(applied)``
    makes the state with the ``applied`` ``(C,)`` ones. A change near a frame that breaks the max bound
    (within ``reach`` keys of what it drops) is reverted, twice at most. Returns ``(state, applied,
    trial)``: ``state`` is the trial when both bounds hold (else None); ``trial`` the last one tried,
    None when every change was reverted."""
    K = len(keys)
    lo = keys[np.maximum(drop.min(axis=1) - reach - 1, 0)]
    hi = keys[np.minimum(drop.max(axis=1) + reach + 1, K - 1)]
    applied = np.ones(len(drop), dtype=bool)
    for attempt in range(3):
        trial = build(applied)
        if _ok(trial, n, rms_tol, max_tol):
            return trial, applied, trial
        bad = np.flatnonzero(np.abs(trial.err).max(axis=1) > max_tol)
        if attempt == 2 or not len(bad):
            break
        near = np.searchsorted(bad, hi, side="right") > np.searchsorted(bad, lo, side="left")
        if not (near & applied).any():
            break
        applied &= ~near
        if not applied.any():
            return None, applied, None
    return None, applied, trial


def _apply(t, Y, st: _State, drop: np.ndarray, add: np.ndarray, w: int, rms_tol, max_tol):
    """Apply a batch of changes: change ``c`` removes the keys at positions ``drop[c]`` (``(C, d)``) and adds the
    frames ``add[c]`` (``(C, a)``, possibly ``a = 0``). Checked on the exact spline; a change near a frame that
    breaks the max bound is reverted (twice at most), then keys are re-inserted if a bound is still broken.

    Returns ``(state, applied)`` (``applied``: ``(C,)`` bool), or ``None`` when no fewer keys result."""
    keys = st.keys
    K = len(keys)

    def build(applied):
        return _State(t, Y, _union(np.delete(keys, drop[applied].ravel()), add[applied]), st.playback)

    good, applied, trial = _batch(build, drop, keys, w, len(t), rms_tol, max_tol)
    if good is not None:
        return good, applied
    if trial is None:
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
    dirty = _dirty(nxt.keys, _changed(nxt.keys, keys), w + 1)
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


# ------------------------------------------------------------------ fitted key values (stage 5)

#: Keys each side of a removal (or merge) whose values are refitted when it is scored.
FIT_REACH = 2
#: Keys beyond a change's window (each side) whose failed removal or merge is tried again.
FIT_DIRTY = 1
#: deg: how far a local refit may leave its frame bounds (the max bound less the fit's margin, the
#: position limits less theirs) and still be tried.
FIT_EXCESS = 0.1
#: Frames tried for the one key that replaces two neighbours, with fitted values.
FIT_MERGE_TRIALS = 1
#: Largest number of rounds of the fitted merge.
FIT_MERGE_ROUNDS = 1
#: Largest number of rounds of the fitted prune.
FIT_ROUNDS = 2
#: The exact search (:func:`_exact_prune`, after the batched stages) tries changes with every value refitted
#: on the whole clip, so a try costs about the clip's length: it gets ``EXACT_BUDGET // max(frames,
#: EXACT_MIN_COST)`` tries (53 on a 224-frame clip, 120 on a 59-frame one), and none on clips of more than
#: ``EXACT_FRAMES`` frames (the 63 s clip: its 100 ms go to the batched stages).
EXACT_BUDGET = 12000
EXACT_MIN_COST = 100
EXACT_FRAMES = 600
#: Newton rounds of each exact try's refit (:func:`mscript.keyframes.fit.fit_key_values`, warm-started
#: from the current curve; a refit that has not converged may fail a try, never break a bound).
EXACT_ROUNDS = 4
#: Changes tried exactly per step (the best-scored by the local estimate; the best that holds is kept).
EXACT_TRIES = 2
#: A change is tried exactly only when its local estimate is within this multiple of the bounds.
EXACT_SCREEN = 1.2
#: Frames tried for the key replacing two neighbours in the exact search.
EXACT_MERGE_TRIALS = 3
#: Penalized (max-bound) Newton rounds of the exact search's local estimates (0: plain least squares).
EXACT_LOCAL_NEWTON = 3
#: Penalty weight on a frame over its bound in those local estimates (a frame's own weight is 1).
LOCAL_PENALTY = 1e3
#: A change the exact search tried that breaks the bounds by at most this ratio is repaired by sliding
#: keys (:func:`_slide`) when no change of the step holds as it is.
SLIDE_SCREEN = 1.1
#: Keys each side of the worst frame's interval that :func:`_slide` moves, and by how many frames each way.
SLIDE_REACH = 1
SLIDE_SHIFT = 2

#: ``playback(keys, values) -> (n, j)`` degrees: the curve key values ``(k, j)`` (degrees) at the key
#: frames are played as, at every frame.
ValuePlayback = Callable[[np.ndarray, np.ndarray], np.ndarray]


class _FState:
    """Keys, their values ``(k, j)`` degrees (fitted, not the dense postures), the spline's knot slopes, and
    the playback's errors ``(n, j)`` at every frame."""

    def __init__(self, t, Y, keys, values, playback: ValuePlayback | None = None):
        self.keys = np.asarray(keys, dtype=np.intp)
        self.values = np.asarray(values, dtype=float)
        self.playback = playback
        self.m = spline_slopes(t[self.keys], self.values)
        if playback is None:
            self.err = spline_values(t[self.keys], self.values, self.m, t) - Y
        else:
            self.err = playback(self.keys, self.values) - Y
        self.sse = (self.err ** 2).sum(axis=0)


def _frames_of(knots: np.ndarray):
    """The frames strictly inside each window (``knots`` ``(R, P)`` frames, sorted), laid end to end:
    ``(starts (R,), win (total,), f (total,), seg (total,))``: each frame's window, frame number and
    interval (index of the knot at or before it)."""
    R, P = knots.shape
    lo, hi = knots[:, 0] + 1, knots[:, -1]
    length = hi - lo
    starts = np.concatenate([[0], np.cumsum(length)[:-1]])
    total = int(length.sum())
    win = np.repeat(np.arange(R), length)
    f = np.arange(total) - np.repeat(starts - lo, length)
    # the number of inner knots at or before each frame: a running count of the knots' places
    if P > 2 and total:
        count = np.bincount((starts[:, None] + (knots[:, 1:-1] - lo[:, None])).ravel(), minlength=total + 1)
    else:
        count = np.zeros(total + 1, dtype=np.intp)
    run = np.cumsum(count[:-1])
    seg = run - np.repeat(run[np.minimum(starts, max(total - 1, 0))] - count[starts], length) if total else run
    return starts, win, f, seg


def _local_fit(t, Y, st: _FState, windows: np.ndarray, inner: np.ndarray, fb, max_tol, newton: int = 0):
    """Local effect of replacing the keys strictly inside each of ``R`` windows (``(R, 2)`` key positions
    ``[a, b]``) by the frames ``inner`` ``(R, q)`` (sorted, strictly between ``keys[a]`` and ``keys[b]``)
    with their values refitted: the spline through the window's knots, the current values and slopes at its
    two ends, and the ``q`` inner values of least squared error over the window's frames (a ``q x q``
    least squares per window, all joints and windows at once), clipped to the key box.

    Returns ``(max_abs (R, j), sse_change (R, j), values (R, q, j), excess (R,))``: ``excess`` is the
    largest amount by which a window frame leaves its bounds ``fb.lo .. fb.hi`` (the max bound less the
    fit's margin, and the position limits less theirs), degrees."""
    keys = st.keys
    a, b = windows[:, 0], windows[:, 1]
    R, q = inner.shape
    J = Y.shape[1]
    knots = np.column_stack([keys[a], inner, keys[b]])
    P = q + 2
    X = t[knots]
    C = P + 2                                                  # unit columns: P values, 2 end slopes
    V = np.zeros((R, P, C))
    V[:, np.arange(P), np.arange(P)] = 1.0
    s0 = np.zeros((R, C))
    s1 = np.zeros((R, C))
    s0[:, P] = 1.0
    s1[:, P + 1] = 1.0
    M = _window_slopes(X, V, s0, s1)                           # (R, P, C)
    starts, win, f, seg = _frames_of(knots)
    if not len(f):
        return np.zeros((R, J)), np.zeros((R, J)), np.zeros((R, q, J)), np.full(R, -np.inf)
    rs = np.minimum(starts, len(f) - 1)                      # reduceat start indices (an empty window's is masked)
    here = win * P + seg
    Xr = X.reshape(-1)
    x0 = Xr.take(here)                                         # X[win, seg]
    h = (Xr.take(here + 1) - x0)[:, None]
    u = (t[f] - x0)[:, None] / h
    # _hermite(u, h, V[win, seg], V[win, seg + 1], M[win, seg], M[win, seg + 1])
    B = _hermite_rows(V.reshape(R * P, C), M.reshape(R * P, C), here, u, h)          # (total, C)
    # the window ends' values and slopes: B[:, :1] va + B[:, P-1:P] vb + B[:, P:P+1] ma + B[:, P+1:] mb
    aw, bw = a[win], b[win]
    fixed = st.values.take(aw, axis=0)
    fixed *= B[:, :1]
    part = st.values.take(bw, axis=0)
    part *= B[:, P - 1:P]
    fixed += part
    np.multiply(st.m.take(aw, axis=0), B[:, P:P + 1], out=part)
    fixed += part
    np.multiply(st.m.take(bw, axis=0), B[:, P + 1:], out=part)
    fixed += part                                                                       # (total, j)
    Bf = B[:, 1:P - 1]                                                                  # (total, q)
    g = Y.take(f, axis=0)
    g -= fixed
    ehi, elo = fb.ehi.take(f, axis=0), fb.elo.take(f, axis=0)   # bounds on the error e = curve - Y at the frames
    empty = np.diff(np.append(starts, len(f))) == 0          # no frame inside (reduceat gives a neighbour's)
    e = -g
    vals = np.zeros((R, q, J))
    if q:
        G = np.add.reduceat(Bf[:, :, None] * Bf[:, None, :], rs, axis=0)           # (R, q, q)
        rhs = np.add.reduceat(Bf[:, :, None] * g[:, None, :], rs, axis=0)          # (R, q, j)
        G = G + 1e-9 * np.eye(q)
        vals = np.linalg.solve(G, rhs)                                               # (R, q, j)
        a_hi = a_lo = None
        for _ in range(newton):
            # penalty (LOCAL_PENALTY) on the frames over their bounds, pulled to the bound they broke: a
            # weighted q x q least squares per window and joint; a frame stays in the set once in
            ev = -g + np.einsum("fc,fcj->fj", Bf, vals[win])
            o_hi, o_lo = ev > ehi, ev < elo
            if a_hi is None:
                a_hi, a_lo = o_hi, o_lo
            else:
                if not (o_hi & ~a_hi).any() and not (o_lo & ~a_lo).any():
                    break
                a_hi, a_lo = a_hi | (o_hi & ~a_lo), a_lo | (o_lo & ~a_hi)
            if not (a_hi.any() or a_lo.any()):
                break
            wgt = LOCAL_PENALTY * (a_hi | a_lo)                                       # (total, j)
            tgt = g + np.where(a_hi, ehi, elo)
            Gw = np.add.reduceat((Bf[:, :, None] * Bf[:, None, :])[..., None] * wgt[:, None, None, :], rs, axis=0)
            rw = np.add.reduceat(Bf[:, :, None] * (wgt * tgt)[:, None, :], rs, axis=0)   # (R, q, j)
            Gj = np.moveaxis(G[..., None] + Gw, -1, 1)                                 # (R, j, q, q)
            vals = np.moveaxis(np.linalg.solve(Gj, np.moveaxis(rhs + rw, -1, 1)[..., None])[..., 0], 1, -1)
        vals = np.clip(vals, fb.klo, fb.khi)
        vals[empty] = 0.0
        vw = vals.reshape(R, -1).take(win, axis=0)                                  # (total, q * j)
        for c in range(q):
            np.multiply(vw[:, c * J:(c + 1) * J], Bf[:, c:c + 1], out=part)
            e += part
    mx = np.maximum.reduceat(np.abs(e), rs, axis=0)
    # the largest of max(e - ehi, elo - e) over each window's frames and joints (a max in any grouping)
    over = e - ehi
    np.subtract(elo, e, out=part)
    np.maximum(over, part, out=over)
    excess = np.maximum.reduceat(over, rs, axis=0).max(axis=1)
    old = st.err.take(f, axis=0)
    np.multiply(old, old, out=old)
    e *= e
    e -= old
    dsse = np.add.reduceat(e, rs, axis=0)
    if empty.any():
        mx[empty], dsse[empty], excess[empty] = 0.0, 0.0, -np.inf
    return mx, dsse, vals, excess


def _apply_fitted(t, Y, st: _FState, drop: np.ndarray, add: np.ndarray, inner: np.ndarray, vals: np.ndarray,
                  rms_tol, max_tol):
    """Apply a batch of changes: change ``c`` removes the keys at positions ``drop[c]``, adds the frames
    ``add[c]`` and sets the values of the frames ``inner[c]`` ``(q,)`` (keys after the change) to
    ``vals[c]`` ``(q, j)``. Checked on the playback; changes near a frame that breaks the max bound are
    reverted (twice at most). Returns ``(state, applied)`` or ``None`` (nothing kept)."""
    keys = st.keys
    K = len(keys)

    def build(applied):
        new = _union(np.delete(keys, drop[applied].ravel()), add[applied])
        values = np.empty((len(new), Y.shape[1]))
        kept = np.searchsorted(keys, new)
        old = (kept < K) & (keys[np.minimum(kept, K - 1)] == new)
        values[old] = st.values[kept[old]]
        values[~old] = Y[new[~old]]
        pos = np.searchsorted(new, inner[applied])
        values[pos.ravel()] = vals[applied].reshape(-1, Y.shape[1])
        return _FState(t, Y, new, values, st.playback)

    good, applied, _ = _batch(build, drop, keys, FIT_REACH, len(t), rms_tol, max_tol)
    return None if good is None else (good, applied)


def _fit_prune(t, Y, st: _FState, fb, rms_tol, max_tol, hopeless: set[int]) -> _FState:
    """Remove keys, refitting the values of the ``FIT_REACH`` keys each side, while both bounds hold."""
    n = len(t)
    budget = n * rms_tol ** 2
    for _ in range(FIT_ROUNDS):
        keys, K, r = _open_keys(st, hopeless, 1)
        if not len(r):
            return st
        windows, w = _windows(r, K, 1, FIT_REACH)
        pos = windows[:, :1] + np.arange(1, windows[0, 1] - windows[0, 0])[None, :]
        inner = keys[pos[pos != r[:, None]].reshape(len(r), -1)]
        fit = _local_fit(t, Y, st, windows, inner, fb, max_tol)
        feasible = _fit_feasible(st, fit, budget, max_tol)
        hopeless.update(keys[r[~feasible]].tolist())
        if not feasible.any():
            return st
        nxt = _fit_take(t, Y, st, fit, feasible, r, 2 * w, r[:, None], np.zeros((len(r), 0), dtype=np.intp),
                        inner, FIT_DIRTY + w, hopeless, budget, rms_tol, max_tol)
        st = st if nxt is None else nxt
    return st


def _open_keys(st: _FState, hopeless: set[int], width: int) -> tuple[np.ndarray, int, np.ndarray]:
    """``(keys, K, positions)``: the inner key positions where a change of ``width`` neighbouring keys
    starts (the ends stay), less those whose frame is ``hopeless``."""
    keys = st.keys
    K = len(keys)
    r = np.arange(1, max(K - width, 1))
    return keys, K, r[~np.isin(keys[r], np.fromiter(hopeless, dtype=np.intp, count=len(hopeless)))]


def _fit_feasible(st: _FState, fit: tuple, budget: float, max_tol: float) -> np.ndarray:
    """``(C,)`` bool: which local refits (``fit``, from :func:`_local_fit`) keep both bounds, with ``SAFETY``."""
    mx, dsse, _, excess = fit
    return ((mx.max(axis=1) <= SAFETY * max_tol) & (st.sse + dsse <= SAFETY ** 2 * budget).all(axis=1)
            & (excess <= FIT_EXCESS))


def _fit_take(t, Y, st: _FState, fit: tuple, feasible: np.ndarray, centre: np.ndarray, spacing: int,
              drop: np.ndarray, add: np.ndarray, inner: np.ndarray, reach: int, hopeless: set[int],
              budget: float, rms_tol, max_tol) -> "_FState | None":
    """Apply the cheapest feasible candidate changes, ``spacing`` key positions apart (:func:`_pick`,
    :func:`_apply_fitted`): candidate ``c`` centred on key position ``centre[c]`` drops the key positions
    ``drop[c]``, adds the frames ``add[c]`` and refits ``inner[c]``. The frames of keys whose change
    did not hold join ``hopeless``; those within ``reach`` of a change leave it. ``None``: nothing kept."""
    mx, dsse, vals, _ = fit
    keys = st.keys
    sel = np.flatnonzero(feasible)
    chosen = sel[_pick(mx[sel].max(axis=1), centre[sel], dsse[sel], SAFETY ** 2 * budget - st.sse, spacing, True)]
    out = _apply_fitted(t, Y, st, drop[chosen], add[chosen], inner[chosen], vals[chosen], rms_tol, max_tol)
    if out is None:
        hopeless.update(keys[centre[chosen]].tolist())
        return None
    nxt, applied = out
    hopeless.update(keys[centre[chosen][~applied]].tolist())
    hopeless -= _dirty(nxt.keys, _changed(nxt.keys, keys), reach)
    return nxt


def _fit_merge(t, Y, st: _FState, fb, rms_tol, max_tol, hopeless: set[int]) -> _FState:
    """Replace two neighbouring keys by one between them (``FIT_MERGE_TRIALS`` frames), refitting values."""
    n = len(t)
    budget = n * rms_tol ** 2
    for _ in range(FIT_MERGE_ROUNDS):
        keys, K, p = _open_keys(st, hopeless, 2)
        p = p[keys[p + 1] - keys[p] >= 2]
        if not len(p):
            return st
        lo, hi = keys[p], keys[p + 1]
        span = np.minimum(hi - lo - 1, FIT_MERGE_TRIALS)
        pair = np.repeat(np.arange(len(p)), np.maximum(span, 0))
        if not len(pair):
            return st
        first = np.concatenate([[0], np.cumsum(np.maximum(span, 0))[:-1]])
        frac = (np.arange(len(pair)) - first[pair] + 1) / (span[pair] + 1)
        frame = np.clip(np.rint(lo[pair] + frac * (hi - lo)[pair]).astype(np.intp), lo[pair] + 1, hi[pair] - 1)
        pp = p[pair]
        windows, w = _windows(pp, K, 2, FIT_REACH)
        pos = windows[:, :1] + np.arange(1, windows[0, 1] - windows[0, 0])[None, :]
        keep = (pos != pp[:, None]) & (pos != pp[:, None] + 1)
        inner = np.sort(np.column_stack([keys[pos[keep].reshape(len(pp), -1)], frame]), axis=1)
        fit = _local_fit(t, Y, st, windows, inner, fb, max_tol)
        feasible = _fit_feasible(st, fit, budget, max_tol)
        can = np.zeros(len(p), dtype=bool)
        np.logical_or.at(can, pair, feasible)
        hopeless.update(keys[p[~can]].tolist())
        if not feasible.any():
            return st
        nxt = _fit_take(t, Y, st, fit, feasible, pp, 2 * w + 1, np.column_stack([pp, pp + 1]), frame[:, None],
                        inner, FIT_DIRTY + w + 1, hopeless, budget, rms_tol, max_tol)
        st = st if nxt is None else nxt
    return st


def _fit_all(t, Y, st: _FState, fb, rms_tol, max_tol, warm: bool = False, rounds: int | None = None) -> _FState:
    """All values fitted at once (:func:`mscript.keyframes.fit.fit_key_values`); taken joint by joint where
    they keep both bounds on the state's playback or do better than the current values (joints are
    independent in it)."""
    from mscript.keyframes.fit import fit_key_values

    glob = _FState(t, Y, st.keys, fit_key_values(t, st.keys, fb, st.err + Y if warm else None, rounds)[0], st.playback)
    n = len(t)
    over_g = np.maximum(np.abs(glob.err).max(axis=0) / max_tol, np.sqrt(glob.sse / n) / rms_tol)
    over_s = np.maximum(np.abs(st.err).max(axis=0) / max_tol, np.sqrt(st.sse / n) / rms_tol)
    ok = (over_g <= 1) | (over_g <= over_s)
    if ok.all():
        return glob
    out = _FState.__new__(_FState)
    out.keys, out.playback = st.keys, st.playback
    out.values = np.where(ok, glob.values, st.values)
    out.m = np.where(ok, glob.m, st.m)
    out.err = np.where(ok, glob.err, st.err)
    out.sse = np.where(ok, glob.sse, st.sse)
    return out


def _ratio(err: np.ndarray, sse: np.ndarray, n: int, rms_tol, max_tol) -> float:
    """How far errors ``(n, j)`` (with their squared sums ``(j,)``) are from the bounds: the worst joint's
    ``max(max / max_tol, rms / rms_tol)`` (<= 1: both bounds hold)."""
    return float(max(np.abs(err).max(initial=0.0) / max_tol, np.sqrt(sse.max(initial=0.0) / n) / rms_tol))


def _exact_candidates(keys: np.ndarray, trials: int) -> tuple[np.ndarray, np.ndarray]:
    """Every one-key-fewer change of the key frames ``keys``: the removal of each interior key, and the
    replacement of each pair of neighbouring interior keys ``p, p + 1`` by one key at ``trials`` evenly
    spaced frames strictly between keys ``p - 1`` and ``p + 2`` (a merge that may also slide the key).

    Returns ``(drop (C, 2), add (C,))``: the key positions dropped (``-1``: none) and the frame added
    (``-1``: none)."""
    K = len(keys)
    r = np.arange(1, K - 1)
    drops = [np.column_stack([r, np.full(len(r), -1)])]
    adds = [np.full(len(r), -1)]
    p = np.arange(2, K - 3)                  # both neighbours interior, and room for a window each side
    if len(p) and trials:
        lo, hi = keys[p - 1], keys[p + 2]
        span = np.minimum(hi - lo - 1, trials)
        pair = np.repeat(np.arange(len(p)), span)
        first = np.concatenate([[0], np.cumsum(span)[:-1]])
        frac = (np.arange(len(pair)) - first[pair] + 1) / (span[pair] + 1)
        frame = np.clip(np.rint(lo[pair] + frac * (hi - lo)[pair]).astype(np.intp), lo[pair] + 1, hi[pair] - 1)
        drops.append(np.column_stack([p[pair], p[pair] + 1]))
        adds.append(frame)
    return np.concatenate(drops).astype(np.intp), np.concatenate(adds).astype(np.intp)


def _exact_scores(t, Y, st: _FState, fb, rms_tol, max_tol, drop: np.ndarray, add: np.ndarray) -> np.ndarray:
    """``(C,)`` local estimates (:func:`_local_fit`, :data:`EXACT_LOCAL_NEWTON` penalized rounds) of the
    ratio to the bounds (:func:`_ratio`'s measure) after the changes ``drop``, ``add``
    (:func:`_exact_candidates`)."""
    keys = st.keys
    K = len(keys)
    n = len(t)
    est = np.full(len(drop), np.inf)
    for merge in (False, True):
        sel = np.flatnonzero((drop[:, 1] >= 0) == merge)
        if not len(sel):
            continue
        c = drop[sel, 0]
        windows, _ = _windows(c, K, 2 if merge else 1, FIT_REACH)
        pos = windows[:, :1] + np.arange(1, windows[0, 1] - windows[0, 0])[None, :]
        keep = (pos != c[:, None]) & ((pos != c[:, None] + 1) if merge else True)
        inner = keys[pos[keep].reshape(len(c), -1)]
        if merge:
            ok = (windows[:, 0] <= c - 1) & (windows[:, 1] >= c + 2)        # the new frame lies inside
            inner = np.sort(np.column_stack([inner, add[sel]]), axis=1)
            sel, windows, inner = sel[ok], windows[ok], inner[ok]
            if not len(sel):
                continue
        mx, dsse, _, _ = _local_fit(t, Y, st, windows, inner, fb, max_tol, EXACT_LOCAL_NEWTON)
        est[sel] = np.maximum(mx.max(axis=1) / max_tol,
                              np.sqrt(np.maximum(st.sse + dsse, 0).max(axis=1) / n) / rms_tol)
    return est


def _slide(t, Y, st: _FState, ratio: float, fb, rms_tol, max_tol, tries: int,
           playback: ValuePlayback | None = None) -> tuple["_FState | None", int]:
    """Make ``st`` (one key fewer, its values refitted, ``ratio`` > 1 of the bounds) keep both bounds by
    moving keys: each round finds the worst frame (of the joint furthest over a bound: its largest error,
    or, when its RMS is what breaks, its largest squared error), and tries every interior key within
    :data:`SLIDE_REACH` keys of it at every frame up to :data:`SLIDE_SHIFT` away (between its neighbours),
    all values refitted (exact, as :func:`_exact_prune`); the best move is kept while it lowers the ratio.

    Returns ``(state or None, tries left)``: the state once both bounds hold, None when no move lowers the
    ratio or the tries run out."""
    from mscript.keyframes.fit import fit_key_values

    n = len(t)
    while tries > 0:
        keys = st.keys
        K = len(keys)
        over_max = np.abs(st.err).max(axis=0) / max_tol
        over_rms = np.sqrt(st.sse / n) / rms_tol
        j = int(np.argmax(np.maximum(over_max, over_rms)))
        f = int(np.argmax(np.abs(st.err[:, j])))
        g = int(np.clip(np.searchsorted(keys, f, side="right") - 1, 0, K - 2))
        moves = []
        for i in range(max(g - SLIDE_REACH + 1, 1), min(g + SLIDE_REACH + 1, K - 1)):
            for dlt in range(1, SLIDE_SHIFT + 1):
                for fr in (keys[i] - dlt, keys[i] + dlt):
                    if keys[i - 1] < fr < keys[i + 1]:
                        moves.append((i, int(fr)))
        moves = moves[:tries]
        if not moves:
            return None, tries
        best = None
        for i, fr in moves:
            trial = keys.copy()
            trial[i] = fr
            cand = _FState(t, Y, trial, fit_key_values(t, trial, fb, st.err + Y, EXACT_ROUNDS)[0], playback)
            r = _ratio(cand.err, cand.sse, n, rms_tol, max_tol)
            if best is None or r < best[0]:
                best = (r, cand)
        tries -= len(moves)
        if best[0] >= ratio - 1e-9:
            return None, tries
        ratio, st = best
        if ratio <= 1.0:
            return st, tries
    return None, tries


def _exact_prune(t, Y, st: _FState, fb, rms_tol, max_tol, playback: ValuePlayback | None = None) -> _FState:
    """One key fewer at a time, each try checked with all values refitted (least RMS within the max
    bound, :func:`mscript.keyframes.fit.fit_key_values`, on the whole clip), while the effort budget
    (:data:`EXACT_BUDGET` frames x tries, on clips of at most :data:`EXACT_FRAMES` frames) lasts.

    Each step scores every removal and every replacement of two neighbours by one key
    (:func:`_exact_candidates`, :data:`EXACT_MERGE_TRIALS` frames per pair) locally, tries the
    :data:`EXACT_TRIES` best-scored (estimated within :data:`EXACT_SCREEN` of the bounds) exactly, and
    keeps the one of least error whose refit keeps both bounds (the change a greedy search with whole
    refits would make, when the local score ranks it among the first). A change whose exact try failed is
    not tried again until a change comes within ``FIT_REACH + 1`` keys of what it drops. Stops when no try
    holds. Deterministic: stable orders, ties to the first candidate."""
    from mscript.keyframes.fit import fit_key_values

    n = len(t)
    tries_left = EXACT_BUDGET // max(n, EXACT_MIN_COST) if n <= EXACT_FRAMES else 0
    failed: set[tuple[int, int, int]] = set()
    scores: dict[tuple[int, int, int], float] = {}          # local estimates, kept until a change comes near
    while tries_left > 0 and len(st.keys) > 2:
        keys = st.keys
        drop, add = _exact_candidates(keys, EXACT_MERGE_TRIALS)
        fr = np.where(drop >= 0, keys[np.maximum(drop, 0)], -1)
        sig = [(int(a), int(b), int(c)) for (a, b), c in zip(fr.tolist(), add.tolist())]
        open_ = np.array([x not in failed for x in sig], dtype=bool)
        new = np.flatnonzero(open_ & np.array([x not in scores for x in sig], dtype=bool))
        if len(new):
            for c, e in zip(new.tolist(), _exact_scores(t, Y, st, fb, rms_tol, max_tol, drop[new], add[new]).tolist()):
                scores[sig[c]] = e
        est = np.array([scores.get(x, np.inf) for x in sig])
        order = np.flatnonzero(open_ & (est <= EXACT_SCREEN))
        order = order[np.argsort(est[order], kind="stable")][:min(EXACT_TRIES, tries_left)]
        if not len(order):
            break
        best = None
        near_miss = []
        for c in order.tolist():
            trial = np.delete(keys, drop[c][drop[c] >= 0])
            if add[c] >= 0:
                trial = np.union1d(trial, [add[c]])
            cand = _FState(t, Y, trial, fit_key_values(t, trial, fb, st.err + Y, EXACT_ROUNDS)[0], playback)
            ratio = _ratio(cand.err, cand.sse, n, rms_tol, max_tol)
            if ratio <= 1.0:
                if best is None or ratio < best[0]:
                    best = (ratio, cand)
            else:
                failed.add(sig[c])
                if ratio <= SLIDE_SCREEN:
                    near_miss.append((ratio, c, cand))
        tries_left -= len(order)
        if best is None:
            # no change holds as it is: slide the keys around the worst frame of the nearest misses
            for ratio, _, cand in sorted(near_miss, key=lambda x: (x[0], x[1])):
                fixed, tries_left = _slide(t, Y, cand, ratio, fb, rms_tol, max_tol, tries_left, playback)
                if fixed is not None:
                    best = (0.0, fixed)
                    break
                if tries_left <= 0:
                    break
        if best is None:
            continue
        nxt = best[1]
        dirty = _dirty(nxt.keys, _changed(nxt.keys, keys), FIT_REACH + 1)
        failed = {x for x in failed if x[0] not in dirty and x[1] not in dirty}
        scores = {x: e for x, e in scores.items() if x[0] not in dirty and x[1] not in dirty}
        st = nxt
    return st


def _with_keys(t, Y, st: _FState, keys: np.ndarray, playback) -> _FState:
    """``st`` with the key frames ``keys`` (a superset): new keys take the current curve's value."""
    pos = np.searchsorted(st.keys, keys)
    old = (pos < len(st.keys)) & (st.keys[np.minimum(pos, len(st.keys) - 1)] == keys)
    values = np.empty((len(keys), Y.shape[1]))
    values[old] = st.values[pos[old]]
    values[~old] = (st.err + Y)[keys[~old]]
    return _FState(t, Y, keys, values, playback)


#: Rounds of key insertion (with a refit) when fitted values chosen on the spline break a bound on the
#: playback; if they are not enough, the dense postures at the keys of stages 1-4 are kept.
PLAYBACK_ROUNDS = 4


def refine_fitted(times: np.ndarray, q_deg: np.ndarray, keys: np.ndarray, rms_tolerance: float,
                  max_tolerance: float, fb, playback: ValuePlayback | None = None):
    """Fewer keys with fitted key values (stage 5), from ``keys`` whose dense postures keep both bounds on
    the plain spline. On the plain spline: the values of least squares (:func:`_fit_all`, no max bound) as
    a start; then keys removed (``FIT_ROUNDS`` rounds) and pairs merged (``FIT_MERGE_ROUNDS``) where the
    values refitted around each change keep both bounds (:func:`_local_fit`, checked on the whole clip);
    then the values of least RMS within the max bound (:func:`mscript.keyframes.fit.fit_key_values`,
    bounds ``fb``), joint by joint where they keep both bounds. Then ``playback`` is checked; where it
    breaks a bound, keys are inserted and the values refitted (``PLAYBACK_ROUNDS``). Last, on clips short
    enough, the exact search (:func:`_exact_prune`: one key fewer at a time, every try refitted on the
    whole clip and checked on ``playback``).

    Returns ``(keys (k,), values (k, j) degrees)`` that keep both bounds on ``playback`` (checked), or
    ``None`` if the fitted values could not be made to (the caller then keeps the dense postures)."""
    t = np.asarray(times, dtype=float)
    Y = np.asarray(q_deg, dtype=float)
    n = len(t)
    keys = np.asarray(keys, dtype=np.intp)
    if Y.shape[1] == 0 or n <= 2:
        return None
    # start: the values of least squares (no max bound), joint by joint where they do no worse
    st = _fit_all(t, Y, _FState(t, Y, keys, Y[keys]), fb, rms_tolerance, max_tolerance, rounds=0)
    st = _fit_prune(t, Y, st, fb, rms_tolerance, max_tolerance, set())
    st = _fit_merge(t, Y, st, fb, rms_tolerance, max_tolerance, set())
    # the answer: the values of least RMS within the max bound for these keys (:mod:`mscript.keyframes.fit`)
    st = _fit_all(t, Y, st, fb, rms_tolerance, max_tolerance, warm=True)
    if playback is not None:
        st = _FState(t, Y, st.keys, st.values, playback)
        for _ in range(PLAYBACK_ROUNDS):
            if _ok(st, n, rms_tolerance, max_tolerance):
                break
            new = _insert_round(t, Y, st, rms_tolerance, max_tolerance)
            if new is None:
                break
            st = _fit_all(t, Y, _with_keys(t, Y, st, new, playback), fb, rms_tolerance, max_tolerance)
    if not _ok(st, n, rms_tolerance, max_tolerance):
        return None
    # then fewer keys where the clip is short enough, every try checked on the playback; the values of
    # the keys it leaves fitted to convergence (joint by joint where they keep both bounds)
    searched = _exact_prune(t, Y, st, fb, rms_tolerance, max_tolerance, playback)
    if searched is not st:
        st = _fit_all(t, Y, searched, fb, rms_tolerance, max_tolerance, warm=True)
    return st.keys, st.values
