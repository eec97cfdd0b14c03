"""The best step-bounded joint path: a banded convex QP, solved by interior point.

Given an *ideal* path ``y`` ``(n, k)`` (what the IK does with no velocity
limit) find the path ``x = y + d`` minimizing

    sum_t  1/2 d_t^T H_t d_t - g_t^T d_t

subject to ``lower <= x_t <= upper`` and ``|x_{t+1} - x_t| <= step_t`` for
every joint. ``H_t`` is either a ``(k,)`` diagonal per frame (identity: the
plain least-squares projection of each joint's path, separable per joint) or
a ``(k, k)`` positive definite block (``J^T J + mu I``: the wrist/elbow
residual linearized at the ideal path, which couples the joints of a frame,
so that the error goes to the joints that matter least for the wrist).

Optionally (``smooth``, block ``H`` only) the objective also has
``1/2 sum_t s (x_t - 2 x_{t+1} + x_{t+2})^2`` per joint: second differences of
the path itself, which couple each frame with the next two.

The constraint matrix only couples consecutive frames, so each Newton step of
a Mehrotra predictor-corrector primal-dual interior point method is one
banded ``L D L^T`` solve (bandwidth k in frame-major order, 2k with the
smoothing): O(n k^3) per step, ~10-20 steps, compiled with numba
(:func:`mscript.retarget._jit.interior_point`).

Only frames near a step the ideal path cannot take are optimized
(:func:`best_bounded_path` grows windows around them until each is
reachable and its ends are free); elsewhere the ideal path is kept, which is
what the optimum does too once the bound is slack long enough.

Whatever the solver returns is finally made *exactly* feasible: clipped to
the limits and, should any step still exceed the bound (solver tolerance),
forward-clamped; the QP itself uses the bound shrunk by a relative 1e-9.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bounded_qp", "best_bounded_path", "bounded_windows", "clamp_forward", "clamp_zero_phase", "MARGIN"]

#: The QP's step bound is ``step * (1 - MARGIN)``: a safety margin against round-off.
MARGIN = 1e-9

#: The interior-point iterations also stop (complementarity and primal residual within the
#: tolerance) once a step moves no joint by more than this (rad): late in the iterations the
#: Newton matrix is too ill-conditioned for the dual residual to fall much further, and the
#: steps only shrink (1e-5 .. 1e-9 rad on the dance's QPs).
STEP_TOL = 1e-6

#: Initial interior-point multipliers (all equal). 0.1 rather than 1: 8-15% fewer iterations
#: on the benchmark clips (G1 dance, punch, kick, bow, wave, raise; Talos punch, wave, guide;
#: Talos dance +1%).
Z0 = 0.1

#: Frames a window around a too-fast step starts with on each side.
WINDOW = 6

#: How many times a window whose end is held by the fixed frame beyond it is grown and re-solved.
REGROW = 1


def clamp_forward(x: np.ndarray, lower, upper, step: np.ndarray) -> np.ndarray:
    """Causal rate limiter: clip ``(n, k)`` to the limits, then each step to ``|x[t] - x[t-1]| <= step[t-1]``.

    Exactly feasible: each frame lies between the previous (in-limit) frame
    and its own in-limit target, and steps at most ``step * (1 - MARGIN)``.
    Lags wherever ``x`` is faster than the bound.
    """
    x = np.clip(x, lower, upper)
    out = np.empty_like(x)
    if len(x) == 0:
        return out
    q = out[0] = x[0]
    step = step * (1.0 - MARGIN)        # so that round-off in q +- step cannot exceed the bound
    neg = -step
    for t in range(1, len(x)):
        q = out[t] = np.minimum(np.maximum(x[t], q + neg[t - 1]), q + step[t - 1])
    return out


def clamp_zero_phase(x: np.ndarray, lower, upper, step: np.ndarray) -> np.ndarray:
    """Mean of the forward and the backward rate-limited paths: feasible, as a convex combination of two."""
    f = clamp_forward(x, lower, upper, step)
    b = clamp_forward(x[::-1], lower, upper, step[::-1])[::-1]
    return 0.5 * (f + b)


def _second_difference(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``S v`` for ``S = D2^T diag(w) D2`` along axis 0 of ``(n, k)`` ``v``; ``w`` ``(n - 2, k)``
    (0 where a triple of rows is not three consecutive frames)."""
    e = (v[:-2] - 2.0 * v[1:-1] + v[2:]) * w
    out = np.zeros_like(v)
    out[:-2] += e
    out[1:-1] -= 2.0 * e
    out[2:] += e
    return out


def bounded_qp(H: np.ndarray, g: np.ndarray, y: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               step: np.ndarray, *, smooth: np.ndarray | None = None, rows: tuple | None = None,
               tol: float = 1e-10, max_iter: int = 50, pieces: np.ndarray | None = None) -> np.ndarray:
    """``d`` minimizing ``sum 1/2 d_t^T H_t d_t - g_t^T d_t`` (plus the smoothing term) with
    ``x = y + d`` in the limits and step bound.

    Args:
        H: ``(n, k)`` positive diagonals or ``(n, k, k)`` positive definite blocks.
        g: ``(n, k)`` linear term (zeros: the H-weighted projection of ``y``).
        y: ``(n, k)`` reference path.
        lower, upper: position limits, broadcastable to ``(n, k)`` (per-frame boxes allowed).
        step: ``(n - 1, k)`` step bounds, > 0.
        smooth: ``(n - 2, k)`` weights ``w`` of ``1/2 sum_t w_t (x_t - 2 x_{t+1} + x_{t+2})^2``
            per joint (second differences of the path itself), or None. With it the
            Newton matrix has bandwidth 2k (block ``H`` is then required).
        rows: ``(A, b)``, ``A`` ``(n, m, k)``, ``b`` ``(n, m)``: more constraints
            ``A_t d_t <= b_t`` per frame (block ``H``; a zero row with ``b > 0`` is inert).
        pieces: ``(p + 1,)`` frame boundaries ``0 = e_0 < ... < e_p = n`` of independent
            problems: nothing couples frames ``e_i - 1`` and ``e_i`` (``H`` is per frame, the
            smoothing weights of the triples across are 0, the step bound there is never
            binding), so each piece is solved on its own (its own iterations and stop), or
            None for one problem.
    Returns:
        ``(n, k)`` the (approximately optimal, approximately feasible) offset ``d``.

    All slacks and multipliers live in one flat vector each (``[step+, step-, upper, lower,
    rows]``); the rows' terms are computed only on the frames where ``A`` is not zero
    (elsewhere they are exactly zero). The iterations are compiled
    (:func:`mscript.retarget._jit.interior_point`, numba): the Newton matrix (a diagonal ``H``
    as a block one), bandwidth k or 2k in frame-major order, is factored as ``L D L^T``.
    """
    n, k = y.shape
    if smooth is not None and (n < 3 or not np.any(smooth)):
        smooth = None
    if rows is not None and rows[0].shape[1] == 0:
        rows = None
    if H.ndim == 2:
        H = H[:, :, None] * np.eye(k)
    if smooth is not None:
        g = g - _second_difference(y, smooth)
    lower = np.broadcast_to(lower, (n, k))
    upper = np.broadcast_to(upper, (n, k))
    N = n * k
    dy = y[1:] - y[:-1]
    parts = [(step - dy).ravel(), (step + dy).ravel(), (upper - y).ravel(), (y - lower).ravel()]
    if rows is not None:
        A, b = rows
        act = np.flatnonzero(np.any(A != 0.0, axis=(1, 2)))  # frames whose rows are not all zero
        A_act = np.ascontiguousarray(A[act], dtype=float)
        # only those frames' rows get slacks (the others are inert: 0 <= b)
        parts.append(np.asarray(b, dtype=float)[act].ravel())
    else:
        act = np.zeros(0, dtype=np.intp)
        A_act = np.zeros((0, 1, k))
    h = np.concatenate(parts)
    M = h.size
    bw = k if smooth is None else 2 * k                      # bandwidth of the Newton matrix
    base = np.zeros((bw + 1, N))                             # H (+ S) in (LAPACK's) lower band storage
    bv = base[:k].reshape(k, n, k)                           # base[o, t k + j] = H_t[j + o, j]
    for o in range(k):
        bv[o, :, : k - o] = np.diagonal(H, offset=-o, axis1=1, axis2=2)
    if smooth is not None:
        # S = D2^T W D2 per joint: diagonal, offset k (next frame) and 2k (frame after)
        w = smooth
        s_diag = np.zeros((n, k))
        s_diag[:-2] += w
        s_diag[1:-1] += 4.0 * w
        s_diag[2:] += w
        s_off1 = np.zeros((n, k))
        s_off1[:-2] -= 2.0 * w
        s_off1[1:-1] -= 2.0 * w
        bv[0] += s_diag
        base[k] = s_off1.reshape(N)
        base[2 * k].reshape(n, k)[:-2] = w
    base = np.ascontiguousarray(base.T)                      # the kernels' layout: (N, bw + 1)
    from mscript.retarget import _jit                        # numba, only when a QP is solved
    d = (np.clip(y, lower, upper) - y).reshape(N)
    Gd = np.empty(M)
    _jit.apply_g(d, n, k, A_act, act, Gd)
    scale = 0.1 * max(float(np.max(step)) if step.size else 0.1, 1e-9)
    s = np.maximum(h - Gd, scale)
    g_flat = np.ascontiguousarray(g, dtype=float).reshape(N)
    if pieces is None or len(pieces) <= 2:
        z = np.full(M, Z0)
        _jit.interior_point(base, bw, n, k, g_flat, h, A_act, act, d, s, z, float(tol), int(max_iter), STEP_TOL)
        return d.reshape(n, k)
    # the pieces' slacks, each piece's contiguous in the order [step+, step-, upper, lower,
    # rows] (the step rows between pieces are dropped: never binding)
    a_edges, slack_edges, order = _jit.piece_layout(n, k, A_act.shape[1], np.asarray(pieces, dtype=np.intp),
                                                    np.asarray(act, dtype=np.intp))
    z = np.full(order.size, Z0)
    _jit.interior_points(base, bw, k, g_flat, h[order], A_act, act, d, s[order], z, pieces, slack_edges, a_edges,
                         float(tol), int(max_iter), STEP_TOL)
    return d.reshape(n, k)


def _runs(mask: np.ndarray) -> np.ndarray:
    """``(r, 2)`` [start, stop) of the True runs of a 1-D bool array."""
    edges = np.diff(np.concatenate(([0], mask.view(np.int8), [0])))
    return np.stack((np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)), axis=1)


def best_bounded_path(y: np.ndarray, lower: np.ndarray, upper: np.ndarray, step: np.ndarray,
                      hessian=None, gradient: np.ndarray | None = None, *, also: np.ndarray | None = None,
                      margin: int | None = None, smooth: np.ndarray | None = None,
                      mask: np.ndarray | None = None, start: np.ndarray | None = None,
                      rows: tuple | None = None, tol: float = 1e-7) -> np.ndarray:
    """The bounded path closest to ``y`` ``(n, k)`` in the metric ``H`` (see the module docstring).

    Args:
        y: ``(n, k)`` ideal path (frames outside ``[lower, upper]`` are first clipped, where not optimized).
        lower, upper: ``(k,)`` position limits (with ``mask``, also ``(n, k)`` per-frame boxes,
            e.g. a trust region).
        step: ``(n - 1, k)`` per-frame step bounds, > 0.
        hessian: None (identity: plain per-joint least squares), or a function
            ``frames -> (m, k)`` diagonals or ``(m, k, k)`` blocks for those frames
            (called only for the frames being optimized).
        gradient: ``(n, k)`` linear term, or None for zero.
        also: ``(n,)`` bool, frames to optimize besides those next to a too-fast step
            (where ``gradient`` says the ideal path itself can be improved on).
        margin: frames added on each side of a too-fast step at first.
        smooth: ``(k,)`` weights of the second differences of the path (see
            :func:`bounded_qp`), applied on the optimized frames and across the ends
            of their windows (the two fixed frames beyond each end are part of the QP,
            pinned), or None.
        mask: ``(n,)`` bool, exactly the frames to optimize (then ``also``/``margin``
            are ignored and no window is grown: the caller's earlier
            :func:`bounded_windows` result, for Gauss-Newton rounds on the same windows).
        start: ``(n, k)`` the path the frames not optimized keep (default ``y``
            clipped); it must be step-feasible around the windows.
        rows: with ``mask``: ``(A, b)``, ``(n, m, k)`` and ``(n, m)``, more linear
            constraints ``A_t (x_t - y_t) <= b_t`` per frame (see :func:`bounded_qp`).
    Returns:
        ``(n, k)`` path with ``lower <= x <= upper`` and ``|x[t+1] - x[t]| <= step[t]`` exactly.
    """
    y = np.asarray(y, dtype=float)
    n, k = y.shape
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    x = np.clip(y, lower, upper)
    if n < 2:
        return x
    step = np.asarray(step, dtype=float)
    inner = step * (1.0 - MARGIN)
    if start is not None:
        x = np.clip(np.asarray(start, dtype=float), lower, upper)
    if mask is not None:
        if np.any(mask):
            x = _solve_windows(x, y, lower, upper, inner, _runs(mask), mask, hessian, gradient, tol, smooth,
                               rows)
        return _exactly_feasible(x, lower, upper, step)
    too_fast = np.any(np.abs(np.diff(x, axis=0)) > inner, axis=1)
    if np.any(too_fast) or (also is not None and np.any(also)):
        cum = np.concatenate((np.zeros((1, k)), np.cumsum(inner, axis=0)))  # reach from frame 0
        seed = np.zeros(n, dtype=bool)
        seed[:-1] |= too_fast
        seed[1:] |= too_fast
        if also is not None:
            seed |= also
        grow = WINDOW if margin is None else margin
        while True:
            mask = _dilate(seed, grow)
            runs = _runs(mask)
            # each run must be able to get from the fixed frame before it to the fixed frame after it
            a = np.maximum(runs[:, 0] - 1, 0)
            b = np.minimum(runs[:, 1], n - 1)
            ok = np.all(np.abs(x[b] - x[a]) <= cum[b] - cum[a], axis=1) | (runs[:, 0] == 0) | (runs[:, 1] == n)
            if np.all(ok):
                break
            for r0, r1 in runs[~ok]:
                seed[r0:r1] = True
            grow *= 2
        xs = _solve_windows(x, y, lower, upper, inner, runs, mask, hessian, gradient, tol, smooth, rows)
        # a window whose end is held by the fixed frame beyond it was too short: grow it, keep the rest
        for _ in range(REGROW):
            held = _held_ends(xs, inner, runs, n)
            if not np.any(held):
                break
            grow *= 2
            seed = np.zeros(n, dtype=bool)
            for r0, r1 in runs[held]:
                seed[r0:r1] = True
            mask = _dilate(seed, grow)
            runs = _runs(mask)
            xs = _solve_windows(xs, y, lower, upper, inner, runs, mask, hessian, gradient, tol, smooth, rows)
        x = xs
    return _exactly_feasible(x, lower, upper, step)


def bounded_windows(y: np.ndarray, lower: np.ndarray, upper: np.ndarray, step: np.ndarray,
                    hessian=None, gradient: np.ndarray | None = None, *, also: np.ndarray | None = None,
                    smooth: np.ndarray | None = None, rows: tuple | None = None,
                    tol: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """:func:`best_bounded_path` and ``(n,)`` bool the frames it optimized (its grown
    windows), for later rounds on the same frames (its ``mask`` argument)."""
    y = np.asarray(y, dtype=float)
    n = len(y)
    seen: list[np.ndarray] = []

    def hess(idx):
        seen.append(idx)
        return np.ones((len(idx), y.shape[1])) if hessian is None else hessian(idx)

    x = best_bounded_path(y, lower, upper, step, hess, gradient, also=also, smooth=smooth, rows=rows, tol=tol)
    mask = np.zeros(n, dtype=bool)
    if seen:
        mask[seen[-1]] = True
        for idx in seen[:-1]:
            mask[idx] = True
    return x, mask


def _exactly_feasible(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Exact feasibility, whatever the solver's tolerance: clip, then forward-clamp if needed."""
    x = np.clip(x, lower, upper)
    if len(x) > 1 and np.any(np.abs(np.diff(x, axis=0)) > step):
        x = clamp_forward(x, lower, upper, step)
    return x


def _dilate(seed: np.ndarray, grow: int) -> np.ndarray:
    mask = seed.copy()
    for s in range(1, min(grow, len(seed)) + 1):
        mask[s:] |= seed[:-s]
        mask[:-s] |= seed[s:]
    return mask


def _held_ends(xs: np.ndarray, inner: np.ndarray, runs: np.ndarray, n: int) -> np.ndarray:
    """Which runs have an end whose step to the fixed frame beyond is (nearly) at the bound."""
    held = np.zeros(len(runs), dtype=bool)
    for i, (r0, r1) in enumerate(runs):
        if r0 > 0 and np.any(np.abs(xs[r0] - xs[r0 - 1]) > inner[r0 - 1] * (1 - 1e-6)):
            held[i] = True
        if r1 < n and np.any(np.abs(xs[r1] - xs[r1 - 1]) > inner[r1 - 1] * (1 - 1e-6)):
            held[i] = True
    return held


#: Diagonal weight that pins the fixed frames a smoothed window's ends see (rad^-2).
_PIN = 1e6


def _solve_windows(x, ref, lower, upper, inner, runs, mask, hessian, gradient, tol, smooth=None, rows=None,
                   compiled=True):
    """Optimize the frames in ``mask`` (one compressed QP, objective about ``ref``), the others fixed at ``x``.

    With ``smooth``, the two fixed frames beyond each window end join the QP pinned (a large
    diagonal ``H`` about their fixed value), so that the second differences across the end
    are counted; they keep their value in the result. With the smoothing, a Hessian and a
    gradient (every round of the arms' IK) the QP is assembled in compiled code
    (:func:`_solve_windows_compiled`, the same result bit for bit; ``compiled=False``: in numpy)."""
    n, k = x.shape
    pinned = np.zeros(n, dtype=bool)
    if smooth is not None:
        pinned = _dilate(mask, 2) & ~mask
    both = mask | pinned
    idx = np.flatnonzero(both)
    free = mask[idx]
    if compiled and smooth is not None and hessian is not None and gradient is not None:
        return _solve_windows_compiled(x, ref, lower, upper, inner, runs, idx, free, hessian, gradient, tol,
                                       smooth, rows)
    y = ref[idx]
    if np.ndim(lower) == 2:                                  # per-frame boxes
        lo, hi = lower[idx].copy(), upper[idx].copy()
        span = (upper - lower).max(axis=0) * 2 + 1.0
    else:
        lo = np.broadcast_to(lower, y.shape).copy()
        hi = np.broadcast_to(upper, y.shape).copy()
        span = (upper - lower) * 2 + 1.0
    pos = np.cumsum(both) - 1                               # frame -> row in the compressed problem
    # each run's first frame reachable from the fixed frame before, then its last frame
    # reaching the fixed frame after (in that order: a one-frame run gets both)
    r0 = runs[:, 0][runs[:, 0] > 0]
    if r0.size:
        lo[pos[r0]] = np.maximum(lo[pos[r0]], x[r0 - 1] - inner[r0 - 1])
        hi[pos[r0]] = np.minimum(hi[pos[r0]], x[r0 - 1] + inner[r0 - 1])
    r1 = runs[:, 1][runs[:, 1] < n]
    if r1.size:
        lo[pos[r1 - 1]] = np.maximum(lo[pos[r1 - 1]], x[r1] - inner[r1 - 1])
        hi[pos[r1 - 1]] = np.minimum(hi[pos[r1 - 1]], x[r1] + inner[r1 - 1])
    # steps inside a run are bounded; between runs (not adjacent frames) never binding;
    # steps touching a pinned frame are held by the boxes above instead
    adjacent = np.diff(idx) == 1
    bounded = adjacent & free[:-1] & free[1:]
    st = np.where(bounded[:, None], inner[np.minimum(idx[:-1], n - 2)], span)
    g = np.zeros_like(y)
    if gradient is not None:
        g[free] = gradient[idx[free]]
    fidx = idx[free]
    if hessian is None:
        Hf = np.ones((len(fidx), k))
    else:
        Hf = hessian(fidx)
    if smooth is None:
        H = Hf
        w = None
    else:
        H = np.zeros((len(idx), k, k))
        H[free] = Hf if Hf.ndim == 3 else Hf[:, :, None] * np.eye(k)
        H[~free] = _PIN * np.eye(k)
        g[~free] = _PIN * (x[idx[~free]] - y[~free])
        w = np.where((adjacent[:-1] & adjacent[1:])[:, None], np.broadcast_to(smooth, (len(idx) - 2, k)), 0.0) \
            if len(idx) > 2 else None
    rows_c = None
    if rows is not None:
        A = np.zeros((len(idx),) + rows[0].shape[1:])
        b = np.ones((len(idx), rows[1].shape[1]))
        A[free] = rows[0][fidx]
        b[free] = rows[1][fidx]
        rows_c = (A, b)
    # independent pieces: the runs of consecutive frames (a window with its pinned frames;
    # windows that share pinned frames are one piece)
    pieces = np.concatenate(([0], np.flatnonzero(~adjacent) + 1, [len(idx)]))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        d = bounded_qp(H, g, y, lo, hi, st, smooth=w, rows=rows_c, tol=tol, pieces=pieces)
    if not np.isfinite(d).all():                             # (cannot happen: the solver keeps finite iterates)
        d = np.where(np.isfinite(d), d, x[idx] - y)
    xs = x.copy()
    xs[fidx] = np.clip(y[free] + d[free], lo[free], hi[free])
    return xs


def _solve_windows_compiled(x, ref, lower, upper, inner, runs, idx, free, hessian, gradient, tol, smooth, rows):
    """:func:`_solve_windows` with the smoothing, a Hessian and a gradient (every round of the
    arms' IK): the same compressed QP, assembled in compiled code
    (:func:`mscript.retarget._jit.window_qp`, the same values as the numpy assembly, bit for
    bit), its pieces solved by :func:`mscript.retarget._jit.interior_points`."""
    from mscript.retarget import _jit                        # numba, only when a QP is solved
    n, k = x.shape
    fidx = idx[free]
    Hf = np.asarray(hessian(fidx), dtype=float)
    if Hf.ndim == 2:
        Hf = Hf[:, :, None] * np.eye(k)
    if np.ndim(lower) == 2:                                  # per-frame boxes
        span = (upper - lower).max(axis=0) * 2 + 1.0
    else:
        span = (upper - lower) * 2 + 1.0
    c = np.ascontiguousarray
    lo2 = c(np.broadcast_to(lower, (n, k)), dtype=float)
    hi2 = c(np.broadcast_to(upper, (n, k)), dtype=float)
    if rows is None:
        A_rows, b_rows = np.zeros((n, 0, k)), np.zeros((n, 0))
    else:
        A_rows, b_rows = c(rows[0], dtype=float), c(rows[1], dtype=float)
    y, lo, hi, base, bw, g, h, A_act, act, d, s, z, pieces, slack_edges, a_edges = _jit.window_qp(
        c(x, dtype=float), c(ref, dtype=float), lo2, hi2, c(span, dtype=float), c(inner, dtype=float),
        c(idx, dtype=np.intp), c(free), c(runs, dtype=np.intp), c(gradient, dtype=float), c(Hf),
        c(np.broadcast_to(smooth, (k,)), dtype=float), A_rows, b_rows, _PIN, Z0)
    _jit.interior_points(base, bw, k, g, h, A_act, act, d, s, z, pieces, slack_edges, a_edges, float(tol), 50,
                         STEP_TOL)
    d = d.reshape(len(idx), k)
    if not np.isfinite(d).all():                             # (cannot happen: the solver keeps finite iterates)
        d = np.where(np.isfinite(d), d, x[idx] - y)
    xs = x.copy()
    xs[fidx] = np.clip(y[free] + d[free], lo[free], hi[free])
    return xs
