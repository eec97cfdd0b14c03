"""Path-following, jerk-limited timing of one path (pure numpy).

The pieces, in the order :func:`mscript.timing.time_segment` uses them:

* :class:`QuinticPath` -- the geometric path ``q(s)``: the C2 cubic spline
  through the postures (clamped: at rest at both ends), stored as piecewise
  quintics so that, for a joint whose spline would leave its position limits
  (postures clipped at a limit by retargeting make the spline overshoot),
  the knots around the overshoot can be flattened (zero slope and
  curvature): the path still passes through every posture, stays C2 and
  inside the limits everywhere (checked on Bernstein coefficients, not
  samples). Derivatives up to the third (the jerk needs ``q'''``).
* :func:`reachability` -- time-optimal ``x(s) = (ds/dt)^2`` on a grid under
  joint velocity and acceleration limits, a tempo bound and a bound on
  ``ds2/dt2``, each per grid point: TOPP-RA's reachability analysis (a
  backward pass of controllable sets, then a greedy forward pass), exact
  for the discretization, vectorized over joints.
* :class:`SmoothTiming` -- ``s(t)``: the constant-``sdd`` reference from the
  grid profile, averaged over a sliding window of width ``w`` (a box filter
  in time). The average of a monotone ``s_ref`` is monotone; its jerk
  ``sddd(t) = (sdd_ref(t) - sdd_ref(t - w)) / w`` is bounded. The joints are
  ``q(s(t))``: exactly on the path. Joint jerk is
  ``q''' sd^3 + 3 q'' sd sdd + q' sddd``.
* :class:`PathTimer` -- the loop: solve, check the samples at the control
  rate (as :func:`mscript.timing.check_limits` does, plus their exact
  jerk), lower the local bounds (``ds/dt`` and ``|d2s/dt2|`` on the grid
  points the failing window averages) and solve again -- only the stretch
  the change reaches, and check only the samples it moved -- until every
  sample passes. Lowering is always towards a slower, feasible profile, so
  it terminates. Joints that do not move are left out.
* :func:`refine_grid` -- fastest mode's grid: intervals split where the
  reachability pass would miss acceleration between grid points.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["QuinticPath", "reachability", "SmoothTiming", "PathTimer", "refine_grid"]


# ---------------------------------------------------------------- the path


def _clamped_spline(s: np.ndarray, y: np.ndarray):
    """Slopes and second derivatives at the knots of the clamped (zero end
    slopes) C2 cubic spline through ``y`` ``(N+1, n)`` at ``s`` ``(N+1,)``."""
    h = np.diff(s)
    N = len(h)
    delta = np.diff(y, axis=0) / h[:, None]
    sub = np.zeros(N + 1)
    diag = np.zeros(N + 1)
    sup = np.zeros(N + 1)
    rhs = np.zeros_like(y)
    diag[0], sup[0] = 2 * h[0], h[0]
    rhs[0] = 6 * delta[0]
    if N > 1:
        sub[1:N] = h[:-1]
        diag[1:N] = 2 * (h[:-1] + h[1:])
        sup[1:N] = h[1:]
        rhs[1:N] = 6 * (delta[1:] - delta[:-1])
    sub[N], diag[N] = h[-1], 2 * h[-1]
    rhs[N] = -6 * delta[-1]
    # Thomas algorithm: scalar coefficients, vector right-hand sides
    cp = np.zeros(N + 1)
    dp = np.empty_like(y)
    den = diag[0]
    cp[0] = sup[0] / den
    dp[0] = rhs[0] / den
    for i in range(1, N + 1):
        den = diag[i] - sub[i] * cp[i - 1]
        cp[i] = sup[i] / den
        dp[i] = (rhs[i] - sub[i] * dp[i - 1]) / den
    M = np.empty_like(y)
    M[N] = dp[N]
    for i in range(N - 1, -1, -1):
        M[i] = dp[i] - cp[i] * M[i + 1]
    slope = np.empty_like(y)
    slope[:N] = delta - h[:, None] * (2 * M[:-1] + M[1:]) / 6
    slope[N] = 0.0
    slope[0] = 0.0
    return slope, M


def _quintic_coefficients(h, y0, v0, a0, y1, v1, a1):
    """``(N, 6, n)`` coefficients (ascending powers of the local parameter) of
    the quintic Hermite interpolants on intervals of length ``h`` ``(N,)``."""
    hh = h[:, None]
    dy = y1 - y0
    c = np.empty((len(h), 6, y0.shape[1]))
    c[:, 0] = y0
    c[:, 1] = v0
    c[:, 2] = 0.5 * a0
    c[:, 3] = (20 * dy - (8 * v1 + 12 * v0) * hh - (3 * a0 - a1) * hh ** 2) / (2 * hh ** 3)
    c[:, 4] = (-30 * dy + (14 * v1 + 16 * v0) * hh + (3 * a0 - 2 * a1) * hh ** 2) / (2 * hh ** 4)
    c[:, 5] = (12 * dy - 6 * (v1 + v0) * hh - (a0 - a1) * hh ** 2) / (2 * hh ** 5)
    return c


#: Pieces per interval on which a path is checked for position-limit overshoot.
_OVERSHOOT_SAMPLES = 24
#: An interval that rises above both its end postures and gets this close to
#: a limit (rad) has its knots flattened.
_OVERSHOOT_MARGIN = 1e-5
#: An interval whose convex hull (below) goes past a limit by more than this
#: (rad) has its knots flattened too: well under :func:`check_limits`' 1e-12.
_HULL_TOLERANCE = 1e-13


def _bernstein_matrices(pieces: int) -> np.ndarray:
    """``(pieces, 6, 6)``: row ``r`` of matrix ``k`` gives the ``r``-th Bernstein
    coefficient of a quintic on piece ``k`` of ``[0, h]`` (``[k d, (k + 1) d]``,
    ``d = h / pieces``) from its power coefficients scaled by ``d^i``."""
    T = np.zeros((pieces, 6, 6))
    for k in range(pieces):
        for r in range(6):
            for i in range(6):
                T[k, r, i] = sum(math.comb(r, m) / math.comb(5, m) * math.comb(i, m) * float(k) ** (i - m)
                                 for m in range(min(r, i) + 1))
    return T


_BERNSTEIN_WHOLE = _bernstein_matrices(1)
_BERNSTEIN_PIECES = _bernstein_matrices(_OVERSHOOT_SAMPLES)


def _bernstein(c: np.ndarray, h: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Bernstein coefficients ``(M, P, 6)`` of quintics ``c`` ``(M, 6)`` (ascending
    powers of the local parameter) on ``P`` equal pieces of ``[0, h]`` ``(M,)``.
    Each piece of the curve lies within the range of its six coefficients (the
    convex hull property), and the first and last are its end values."""
    P = T.shape[0]
    d = (h / P)[:, None] ** np.arange(6)[None, :]
    return np.einsum("pri,mi->mpr", T, c * d)


class QuinticPath:
    """``q(s)`` through postures ``q`` ``(N+1, n)`` at parameters ``s`` (seconds
    of demonstrated time), inside ``[lo, hi]`` when given.

    ``path(s, order)`` -> ``(m, n)`` for ``s`` ``(m,)``; also toppra's path
    protocol (``eval``, ``evald``, ``evaldd``, ``path_interval``, ``dof``) so
    toppra can time the same path for reference.

    Attributes:
        flattened: ``(N+1, n)`` bool, knots whose slope and curvature were set
            to zero to keep the joint inside its limits.
        spline_overshoot: ``(n,)`` rad, how far the plain cubic spline would
            have gone past the limits (0 where it stays inside).
    """

    def __init__(self, s: np.ndarray, q: np.ndarray, lo: np.ndarray | None = None,
                 hi: np.ndarray | None = None):
        s = np.asarray(s, dtype=np.float64)
        q = np.asarray(q, dtype=np.float64)
        self._s = s
        self._q = q
        self.dof = q.shape[1]
        self._h = np.diff(s)
        v, a = _clamped_spline(s, q)
        self.flattened = np.zeros(q.shape, dtype=bool)
        self.spline_overshoot = np.zeros(self.dof)
        self._set(v, a)
        if lo is not None and hi is not None:
            self._keep_inside(np.asarray(lo, float), np.asarray(hi, float), v, a)

    def _set(self, v, a):
        q = self._q
        self._c = _quintic_coefficients(self._h, q[:-1], v[:-1], a[:-1], q[1:], v[1:], a[1:])

    def _keep_inside(self, lo, hi, v0, a0):
        """Flatten knots until no interval leaves ``[lo, hi]``: first a knot gets
        zero slope and its curvature clipped to point away from the nearer
        limit; if its interval still overshoots, zero curvature too (then an
        interval between two such knots is monotone, so this ends).

        An interval is flattened where it rises above both its end postures
        and comes within :data:`_OVERSHOOT_MARGIN` of a limit at one of
        :data:`_OVERSHOOT_SAMPLES` points, or where the convex hull of its
        Bernstein coefficients on as many pieces goes past a limit: the hull
        contains the curve, so a path that passes is inside its limits
        everywhere, not only at sample points (key frames far apart make
        sharp turns that samples can miss). Only (interval, joint) pairs whose
        hull on the whole interval gets near a limit are looked at closely."""
        q = self._q
        N = len(q) - 1
        kmax = np.maximum(q[:-1], q[1:])
        kmin = np.minimum(q[:-1], q[1:])
        upper = (hi - q) < (q - lo)  # nearer the upper limit
        a_in = np.where(upper, np.minimum(a0, 0.0), np.maximum(a0, 0.0))
        level = np.zeros(q.shape, dtype=np.int8)
        first = True
        # a joint that does not move is a constant (inside: the postures are)
        moving = np.flatnonzero(np.ptp(q, axis=0) > 0) if N else np.zeros(0, dtype=np.int64)
        h_all = np.repeat(self._h, len(moving))
        for _ in range(2 * len(q) + 2):
            # coarse: the hull of each interval as a whole, every moving joint
            c_all = np.moveaxis(self._c[:, :, moving], 2, 1).reshape(N * len(moving), 6)
            whole = _bernstein(c_all, h_all, _BERNSTEIN_WHOLE)[:, 0, :]
            wmax = whole.max(axis=1).reshape(N, len(moving))
            wmin = whole.min(axis=1).reshape(N, len(moving))
            cand = np.zeros((N, self.dof), dtype=bool)
            cand[:, moving] = (wmax > hi[moving] - _OVERSHOOT_MARGIN) | (wmin < lo[moving] + _OVERSHOOT_MARGIN)
            vmax = np.full((N, self.dof), -np.inf)  # largest sample (interior and ends)
            vmin = np.full((N, self.dof), np.inf)
            bmax = np.full((N, self.dof), -np.inf)  # hull on the pieces
            bmin = np.full((N, self.dof), np.inf)
            ii, jj = np.nonzero(cand)
            if len(ii):
                b = _bernstein(self._c[ii, :, jj], self._h[ii], _BERNSTEIN_PIECES)  # (M, P, 6)
                ends = b[:, :, 0]
                vmax[ii, jj] = ends.max(axis=1)
                vmin[ii, jj] = ends.min(axis=1)
                bmax[ii, jj] = b.max(axis=(1, 2))
                bmin[ii, jj] = b.min(axis=(1, 2))
            if first:
                self.spline_overshoot = np.maximum(np.maximum(vmax - hi, lo - vmin).max(axis=0), 0.0)
                first = False
            bad = ((vmax > kmax) & (vmax > hi - _OVERSHOOT_MARGIN)) | \
                  ((vmin < kmin) & (vmin < lo + _OVERSHOOT_MARGIN))
            bad |= (bmax > hi + _HULL_TOLERANCE) | (bmin < lo - _HULL_TOLERANCE)
            bad &= ~((level[:-1] == 2) & (level[1:] == 2))
            # a knot at a limit with a slope crosses it on one side
            at = ((q > hi - _OVERSHOOT_MARGIN) | (q < lo + _OVERSHOOT_MARGIN)) & (level == 0)
            if not bad.any() and not at.any():
                break
            up = at.astype(np.int8)
            up[:-1] |= bad
            up[1:] |= bad
            level = np.minimum(level + up, 2).astype(np.int8)
            v = np.where(level > 0, 0.0, v0)
            a = np.where(level == 1, a_in, np.where(level == 2, 0.0, a0))
            self._set(v, a)
        self.flattened = level > 0

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self._s[0], self._s[-1]])

    @property
    def waypoints(self):
        return self._s, self._q

    def _columns(self, cols):
        """The coefficients of joints ``cols`` (None: all) as six contiguous
        ``(N, k)`` arrays, one per power (cached: the path does not change)."""
        key = None if cols is None else tuple(int(c) for c in cols)
        cache = self.__dict__.setdefault("_col_cache", {})
        if cache.get("_c") is not self._c:  # flattening replaced the coefficients
            cache.clear()
            cache["_c"] = self._c
        if key not in cache:
            c = self._c if cols is None else self._c[:, :, list(key)]
            cache[key] = [np.ascontiguousarray(c[:, p]) for p in range(6)]
        return cache[key]

    def derivatives(self, s, orders=(0, 1, 2, 3), cols=None):
        """``[q^(k)(s) for k in orders]``, each ``(m, n)`` (``(m, len(cols))`` for the
        joints ``cols`` only)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        i = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._h) - 1)
        x = s - self._s[i]
        C = self._columns(cols)
        lo = min(orders)
        G = [None] * lo + [C[p][i] for p in range(lo, 6)]  # (m, k) each
        xp = [np.ones_like(x)]
        for _ in range(5 - lo):
            xp.append(xp[-1] * x)
        out = []
        for k in orders:
            # d^k/dx^k of sum c_p x^p = sum_{p >= k} perm(p, k) x^(p-k) c_p
            r = G[k] * float(math.factorial(k)) if k else G[0].copy()
            for p in range(k + 1, 6):
                r += G[p] * (math.perm(p, k) * xp[p - k])[:, None]
            out.append(r)
        return out

    def __call__(self, s, order: int = 0):
        scalar = np.ndim(s) == 0
        r = self.derivatives(s, (order,))[0]
        return r[0] if scalar else r

    def eval(self, s):
        return self(s, 0)

    def evald(self, s):
        return self(s, 1)

    def evaldd(self, s):
        return self(s, 2)


# ---------------------------------------------------------------- the profile


def reachability(grid, d1, d2, v_max, a_lim, sd_cap, u_cap, cache: dict | None = None, prev=None):
    """Time-optimal rest-to-rest ``x = sd^2`` at grid points.

    Args:
        grid: ``(N+1,)`` path parameters.
        d1, d2: ``(N+1, n)`` ``q'`` and ``q''`` at the grid points.
        v_max: ``(N+1, n)`` joint velocity limits per grid point.
        a_lim: ``(N+1, n)`` joint acceleration limits per grid point.
        sd_cap: ``(N+1,)`` bound on ``ds/dt`` per grid point.
        u_cap: ``(N+1,)`` bound on ``|d2s/dt2|`` on the interval starting there.
        cache: a dict kept between calls with the same ``grid``, ``d1``, ``d2``,
            ``v_max`` and ``a_lim`` (what depends only on them is computed once).
        prev: ``(X, x, touched)`` of a previous call with the same cache whose
            ``sd_cap`` and ``u_cap`` differed only at the grid points
            ``touched`` ``(N+1,)`` bool and were nowhere lower: the passes
            then redo only the stretches the change reaches (the result is
            the same as a full solve).

    The acceleration constraint on interval ``i`` (constant ``u``) is enforced
    at both its ends (toppra's "interpolation" discretization). Returns ``x``
    ``(N+1,)``, ``x[0] = x[N] = 0``; with a cache, the backward pass's
    controllable ``X`` is kept in ``cache["X"]``.
    """
    ds = np.diff(grid)
    N = len(ds)
    cache = {} if cache is None else cache
    if "K" not in cache:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xv = np.min(np.where(np.abs(d1) > 0, (v_max / np.abs(d1)) ** 2, np.inf), axis=1)
        K0, W0, xb, xpair = _acceleration_rows(ds, d1, d2, a_lim)
        inv = 1.0 / (2 * ds)
        with np.errstate(divide="ignore", invalid="ignore"):
            c_pos = -inv[:, None] - K0  # coefficient of x in: -x/(2ds) <= k x + w
            lim0 = np.where(c_pos > 1e-12, W0 / c_pos, np.inf).min(axis=1)
            absk = np.abs(K0)
            kpos = absk > 1e-12
        C = K0 + inv[:, None]
        Cpos = C > 1e-12
        Cs = np.where(Cpos, C, 1.0)
        Wf0 = np.where(np.isfinite(W0), W0, 1e300)
        slope_b = np.where(Cpos, inv[:, None] / Cs, 0.0)
        icpt_b = np.where(Cpos, Wf0 / Cs, np.inf)
        cache.update(K=K0, W=W0, Wf=Wf0, xb=xb, xpair=xpair, xv=xv, lim0=lim0, absk=absk, kpos=kpos,
                     slope_b=slope_b, icpt_b=icpt_b, inv=inv)
    K0, W0, Wf0 = cache["K"], cache["W"], cache["Wf"]
    # the u cap as one more row (k = 0): pairs with it bound x by (w + U) / |k|
    U = u_cap[:-1]
    Uf = np.where(np.isfinite(U), U, 1e300)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        xu = np.where(cache["kpos"], (W0 + U[:, None]) / cache["absk"], np.inf).min(axis=1)
    xmax = np.minimum(cache["xv"], sd_cap ** 2)
    xs = np.minimum(np.minimum(xmax[:-1], cache["xb"]), np.minimum(cache["xpair"], xu))
    xs = np.maximum(np.minimum(xs, cache["lim0"]), 0.0)
    if "bw" not in cache:
        # rows that can bind at all on the first (widest) ranges: the later
        # calls only narrow the ranges (the u cap row is handled apart)
        x_next_max = np.concatenate([xs[1:], [0.0]])
        sb, cb, _ = _envelope(cache["slope_b"], cache["icpt_b"], x_next_max)
        sf, cf, _ = _envelope(K0, Wf0, xs)
        cache["bw"] = _row_lists(sb, cb)
        cache["fw"] = _row_lists(sf, cf)
    two_ds = 2 * ds
    tds = two_ds.tolist()
    bu = (two_ds * Uf).tolist()  # backward, the u row: X_i <= X_{i+1} + 2 ds U
    xs_l = xs.tolist()
    Ul = Uf.tolist()
    if prev is not None and "X" in cache:
        X_old, x_old, touched = prev
        dirty = touched[:-1].copy()
        X = _backward_rows(cache["bw"], bu, xs_l, X_old.tolist(), dirty)
        Xa = np.array(X)
        dirty |= Xa[1:] != X_old[1:]
        x = _forward_rows(cache["fw"], Ul, X, tds, x_old.tolist(), dirty)
    else:
        X = _backward_rows(cache["bw"], bu, xs_l, [0.0] * (N + 1))
        Xa = np.array(X)
        x = _forward_rows(cache["fw"], Ul, X, tds, [0.0] * (N + 1))
    x = np.array(x)
    # the passes above use only the rows that bind somewhere on a sample of
    # their range; verify every row, redo both passes exactly if one fails
    K = np.concatenate([K0, np.zeros((N, 1))], axis=1)
    W = np.concatenate([W0, U[:, None]], axis=1)
    Wf = np.concatenate([Wf0, Uf[:, None]], axis=1)
    u = (x[1:] - x[:-1]) / two_ds
    xi = x[:-1, None]
    tol = 1e-9 * (1.0 + np.abs(K * xi) + np.where(np.isfinite(W), W, 0.0))
    ok = np.all((u[:, None] <= K * xi + Wf + tol) & (u[:, None] >= K * xi - Wf - tol))
    if not ok:
        inv = cache["inv"]
        slope_b = np.concatenate([cache["slope_b"], np.ones((N, 1))], axis=1)
        icpt_b = np.concatenate([cache["icpt_b"], (Uf / inv)[:, None]], axis=1)
        X = _backward_exact(slope_b, icpt_b, xs)
        x = _forward_exact(K, Wf, X, two_ds)
        Xa = X
    cache["X"] = Xa
    return x


def _row_lists(slope: np.ndarray, icpt: np.ndarray):
    """Per interval, the rows of an envelope (:func:`_envelope`: the rows that
    can bind first, then padding with an infinite intercept) as Python lists,
    the padding left out."""
    n = np.isfinite(icpt).sum(axis=1).tolist()
    return ([r[:k] for r, k in zip(slope.tolist(), n)], [r[:k] for r, k in zip(icpt.tolist(), n)])


def _backward_rows(rows, bu, xs, X, dirty=None):
    """The backward pass (controllable sets) on the binding rows (lists). With
    ``dirty`` ``(N,)`` bool (intervals whose bounds changed since the result
    ``X``), only the stretches a change reaches are redone: below a clean
    interval whose value comes out as before, everything down to the next
    dirty one is as before."""
    sl, ic = rows
    N = len(xs)
    X = list(X)
    if dirty is None:
        nxt = None
        i = N - 1
    else:
        d = np.flatnonzero(dirty)
        if len(d) == 0:
            return X
        # below i, the nearest dirty interval (-1: none)
        below = np.full(N + 1, -1, dtype=np.int64)
        below[d + 1] = d
        nxt = np.maximum.accumulate(below).tolist()
        dl = dirty.tolist()
        i = int(d[-1])
    Xn = X[i + 1]
    while i >= 0:
        m = xs[i]
        v = Xn + bu[i]
        if v < m:
            m = v
        for a, b in zip(sl[i], ic[i]):
            v = a * Xn + b
            if v < m:
                m = v
        Xn = m if m > 0.0 else 0.0
        if nxt is not None and not dl[i] and Xn == X[i]:
            i = nxt[i]
            if i < 0:
                break
            Xn = X[i + 1]
            continue
        X[i] = Xn
        i -= 1
    return X


def _forward_rows(rows, U, X, tds, x, dirty=None):
    """The greedy forward pass: the largest ``u`` every binding row (lists) and
    the u cap allow, clipped to the controllable ``X``. With ``dirty`` ``(N,)``
    bool (intervals whose bounds or ``X`` at their end changed since the
    result ``x``), only the stretches a change reaches are redone."""
    sl, ic = rows
    N = len(tds)
    x = list(x)
    if dirty is None:
        nxt = None
        i = 0
    else:
        d = np.flatnonzero(dirty)
        if len(d) == 0:
            return x
        # from i on, the nearest dirty interval (N: none)
        above = np.full(N + 1, N, dtype=np.int64)
        above[d] = d
        nxt = np.minimum.accumulate(above[::-1])[::-1].tolist()
        dl = dirty.tolist()
        i = int(d[0])
    xc = x[i]
    while i < N:
        u_hi = U[i]
        for a, b in zip(sl[i], ic[i]):
            v = a * xc + b
            if v < u_hi:
                u_hi = v
        xn = xc + tds[i] * u_hi
        if xn > X[i + 1]:
            xn = X[i + 1]
        if xn < 0.0:
            xn = 0.0
        if nxt is not None and not dl[i] and xn == x[i + 1]:
            i = nxt[i + 1] if i + 1 <= N else N
            if i >= N:
                break
            xc = x[i]
            continue
        x[i + 1] = xn
        xc = xn
        i += 1
    x[N] = 0.0
    return x


def _acceleration_rows(ds, d1, d2, a_lim):
    """The acceleration constraints of every interval as rows ``u in [k x - w,
    k x + w]`` ``(N, 2n)`` (at both ends of the interval), the bound on ``x`` of
    rows without ``u`` and the bound from every pair of rows (``u_lo <= u_hi``)."""
    N = len(ds)
    # |alpha u + beta x| <= A  ->  u in [k x - w, k x + w], k = -beta/alpha, w = A/|alpha|
    al1 = d1[1:] + 2 * ds[:, None] * d2[1:]
    alpha = np.concatenate([d1[:-1], al1], axis=1)
    beta = np.concatenate([d2[:-1], d2[1:]], axis=1)
    A = np.concatenate([a_lim[:-1], a_lim[1:]], axis=1)
    tiny = np.abs(alpha) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        xb = np.where(tiny & (np.abs(beta) > 0), A / np.abs(beta), np.inf).min(axis=1)
        K = np.where(tiny, 0.0, -beta / np.where(tiny, 1.0, alpha))
        W = np.where(tiny, np.inf, A / np.abs(np.where(tiny, 1.0, alpha)))
    xpair = np.full(N, np.inf)
    chunk = max(1, 200000 // (K.shape[1] ** 2))
    for c0 in range(0, N, chunk):
        k = K[c0:c0 + chunk]
        w = W[c0:c0 + chunk]
        dk = k[:, :, None] - k[:, None, :]
        sw = w[:, :, None] + w[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            lim = np.where(dk > 1e-12, sw / dk, np.inf)
        xpair[c0:c0 + chunk] = lim.reshape(len(k), -1).min(axis=1)
    return K, W, xb, xpair


#: Sample points per interval's range on which the binding rows are found.
_ENVELOPE_SAMPLES = 8


def _envelope(slope: np.ndarray, icpt: np.ndarray, xmax: np.ndarray):
    """The lines ``slope * X + icpt`` ``(N, R)`` that can be the smallest somewhere
    in ``[0, xmax]``: ``(N, P)`` each, padded with lines that never bind.

    Exact: a line is dropped only if one of the lines that are smallest at
    :data:`_ENVELOPE_SAMPLES` points is no larger at both ends of the range
    (then it is no larger anywhere in between)."""
    N, R = slope.shape
    xm = np.where(np.isfinite(xmax), xmax, 1e6)
    xm = np.minimum(np.maximum(xm, 0.0), 1e6)
    f = np.linspace(0.0, 1.0, _ENVELOPE_SAMPLES)
    pts = xm[:, None] * f[None, :]  # (N, K)
    vals = slope[:, :, None] * pts[:, None, :] + icpt[:, :, None]  # (N, R, K)
    am = np.argmin(vals, axis=1)  # (N, K)
    v0 = icpt  # values at 0
    v1 = slope * xm[:, None] + icpt  # values at xmax
    p0 = np.take_along_axis(v0, am, axis=1)  # (N, K)
    p1 = np.take_along_axis(v1, am, axis=1)
    dom = (p0[:, None, :] <= v0[:, :, None]) & (p1[:, None, :] <= v1[:, :, None])  # (N, R, K)
    dom &= am[:, None, :] != np.arange(R)[None, :, None]
    keep = ~dom.any(axis=2)
    keep &= np.isfinite(v0) | np.isfinite(v1)
    np.put_along_axis(keep, am, True, axis=1)
    P = max(int(keep.sum(axis=1).max()), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :P]
    s = np.take_along_axis(slope, order, axis=1)
    c = np.take_along_axis(icpt, order, axis=1)
    k = np.take_along_axis(keep, order, axis=1)
    return np.where(k, s, 0.0), np.where(k, c, np.inf), N


def _backward_exact(slope, icpt, xs):
    """The backward pass of controllable sets on every row ``(N, R)`` (no
    envelope): ``X[i] = max(0, min(xs[i], min_r slope[i, r] X[i + 1] + icpt[i, r]))``
    from ``X[N] = 0``; the reference the fast row passes are verified against."""
    N = len(xs)
    X = [0.0] * (N + 1)
    Xn = 0.0
    xs_l = xs.tolist()
    for i in range(N - 1, -1, -1):
        m = min(xs_l[i], float(np.min(slope[i] * Xn + icpt[i])))
        Xn = m if m > 0.0 else 0.0
        X[i] = Xn
    return np.array(X)


def _forward_exact(K, Wf, X, two_ds):
    """The greedy forward pass on every row ``(N, R)`` (no envelope): the largest
    ``u = min_r K[i, r] x + Wf[i, r]``, clipped to the controllable ``X``."""
    N = len(two_ds)
    Xl = X.tolist()
    tds = two_ds.tolist()
    x = [0.0] * (N + 1)
    xc = 0.0
    for i in range(N):
        u_hi = float(np.min(K[i] * xc + Wf[i]))
        xn = min(xc + tds[i] * u_hi, Xl[i + 1])
        xn = xn if xn > 0.0 else 0.0
        x[i + 1] = xn
        xc = xn
    x[N] = 0.0
    return np.array(x)


def const_accel_times(grid: np.ndarray, sd: np.ndarray):
    """Grid times and per-interval ``sdd`` of the constant-``sdd`` profile."""
    ds = np.diff(grid)
    x = sd * sd
    u = 0.5 * np.diff(x) / ds
    with np.errstate(divide="ignore"):
        dt = 2.0 * ds / (sd[:-1] + sd[1:])
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t, u


class SmoothTiming:
    """``s(t)`` = the constant-``sdd`` reference averaged over a window ``w``.

    Output time ``t`` runs over ``[0, T + w]`` (``T`` the reference's
    duration); ``s(t) = (I(t) - I(t - w)) / w`` with ``I`` the integral of the
    reference ``s_ref`` (0 before it starts, the path's end after).
    """

    def __init__(self, grid, sd, t, u, w: float):
        self.grid, self.sd, self.t, self.u, self.w = grid, sd, t, u, float(w)
        self.T = float(t[-1])
        self.S = float(grid[-1] - grid[0])
        self.s0 = float(grid[0])
        h = np.diff(t)
        ds = grid[:-1] - self.s0
        inc = ds * h + 0.5 * sd[:-1] * h * h + u * h ** 3 / 6.0
        self.I = np.concatenate([[0.0], np.cumsum(inc)])
        self.duration = self.T + self.w

    def _ref(self, tau):
        """``(I, s - s0, sd, sdd)`` of the reference at times ``tau``."""
        T = self.T
        tc = np.clip(tau, 0.0, T)
        i = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, len(self.u) - 1)
        h = tc - self.t[i]
        u = self.u[i]
        sd0 = self.sd[i]
        s_rel = self.grid[i] - self.s0
        s = s_rel + sd0 * h + 0.5 * u * h * h
        I = self.I[i] + s_rel * h + 0.5 * sd0 * h * h + u * h ** 3 / 6.0
        sd = sd0 + u * h
        before = tau < 0
        after = tau > T
        s = np.where(before, 0.0, np.where(after, self.S, s))
        I = np.where(before, 0.0, np.where(after, self.I[-1] + self.S * (tau - T), I))
        sd = np.where(before | after, 0.0, sd)
        u = np.where(before | after, 0.0, u)
        return I, s, sd, u

    def state(self, t):
        """``(s, sd, sdd, sddd)`` at output times ``t`` ``(m,)``."""
        t = np.asarray(t, dtype=np.float64)
        w = self.w
        I1, s1, v1, a1 = self._ref(t)
        I0, s0, v0, a0 = self._ref(t - w)
        s = np.clip((I1 - I0) / w, 0.0, self.S)
        s = np.where(t >= self.duration, self.S, np.where(t <= 0, 0.0, s))
        return self.s0 + s, (s1 - s0) / w, (v1 - v0) / w, (a1 - a0) / w

    def time_of(self, s):
        """Output time at which the path reaches ``s`` (bisection on ``s(t)``)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        lo = np.zeros_like(s)
        hi = np.full_like(s, self.duration)
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            below = self.state(mid)[0] < s
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        return 0.5 * (lo + hi)


# ---------------------------------------------------------------- the loop


def _range_min(a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``min(a[lo[i]:hi[i] + 1])`` for every ``i`` (a sparse table)."""
    table = [np.asarray(a, dtype=np.float64)]
    n = len(a)
    k = 1
    while 2 * k <= n:
        prev = table[-1]
        table.append(np.minimum(prev[:-k], prev[k:]))
        k *= 2
    length = hi - lo + 1
    lev = np.floor(np.log2(np.maximum(length, 1))).astype(np.int64)
    out = np.empty(len(lo))
    for L in np.unique(lev):
        sel = lev == L
        t = table[int(L)]
        out[sel] = np.minimum(t[lo[sel]], t[hi[sel] - (1 << int(L)) + 1])
    return out


#: Where a check fails, the local bounds are lowered so that the failing ratio
#: would come down to this fraction of the limit (the rest is headroom for
#: what the averaging window mixes in from the neighbourhood).
CHECK_TARGET = 0.995

#: A check passes at this fraction of each limit (only rounding below 1).
HARD_TARGET = 1.0 - 1e-9

#: Share of the jerk limit the path's own jerk (``q''' sd^3``) may take
#: before any check: the rest is left to the terms with ``sdd`` and ``sddd``.
JERK_SHARE = 1.0

#: Share of the jerk limit for the ``q' sddd`` term: ``|sdd|`` is bounded so
#: that a full swing of it over the window stays within it.
U_SHARE = 1.0

#: The speed caps are spread over this times half a window of path.
REACH_FACTOR = 0.3

#: The u cap is spread over this times half a window of path.
U_REACH_FACTOR = 2.0

#: Times the caps are spread over the reach measured on the last profile.
SPREAD_ROUNDS = 1

#: Each round lowers a failing window by at least this factor.
LOWER_STEP = 0.97

#: Most rounds of lowering local bounds before giving up.
MAX_ROUNDS = 60

#: Gentle lowering (fastest mode): each round takes only this power of the
#: factor a failing ratio asks for, and at least :data:`GENTLE_STEP`. The
#: factor assumes every term of the failing limit scales with ``ds/dt``; a
#: sample's window also mixes in stretches that did not cause the failure, so
#: the full factor over-lowers. Halfway steps need more rounds (fastest mode
#: on the demos: 3-33 instead of 1-13) and leave the demos 0-2.1% shorter.
GENTLE_POWER = 0.5
GENTLE_STEP = 0.99

#: Rounds of gentle lowering in one :meth:`PathTimer.refine`; then the full
#: factors, with :data:`MAX_ROUNDS` more rounds (so it ends as before).
GENTLE_ROUNDS = 30

#: Samples either side of a changed stretch that a local re-check includes
#: (the finite-difference stencils reach three samples).
_STENCIL = 3


class PathTimer:
    """Solve, check, lower the local bounds, solve again.

    Args:
        path: a :class:`QuinticPath`.
        grid: ``(N+1,)`` grid of path parameters.
        v_max, a_max, j_max: ``(n,)`` hard joint limits (every joint of the path).
        v_share, a_share: fractions of ``v_max`` / ``a_max`` the profile is
            planned with (the box filter averages, so a little headroom
            saves rounds of the loop).
        sd_cap: the tempo bound on ``ds/dt``.
        window: the box filter's width ``w``, seconds.
        cols: the joints that move (None: all); the others are constant along
            the path, so they can bind no limit and are left out of the
            profile and of the checks (:meth:`full` puts them back).
        gentle: lower in smaller steps (:data:`GENTLE_POWER`): a shorter
            timing for more rounds (fastest mode).
    """

    def __init__(self, path: QuinticPath, grid, v_max, a_max, j_max, *, v_share: float, a_share: float,
                 sd_cap: float, window: float, cols=None, gentle: bool = False):
        self.path = path
        self.gentle = bool(gentle)
        self.grid = np.asarray(grid, float)
        cols = np.arange(path.dof) if cols is None else np.asarray(cols, dtype=np.int64)
        self.cols = cols
        self.v_max, self.a_max, self.j_max = (np.asarray(x, float)[cols] for x in (v_max, a_max, j_max))
        self.w = float(window)
        d1, d2 = path.derivatives(self.grid, (1, 2), cols)
        self.d1, self.d2 = d1, d2
        n1 = len(self.grid)
        self._cache: dict = {}
        self._verified = None
        self.v_lim = np.tile(self.v_max * v_share, (n1, 1))
        self.a_lim = np.tile(self.a_max * a_share, (n1, 1))
        # speed caps: tempo, velocity limits, the path's own jerk (q3 sd^3 within
        # JERK_SHARE of the limit, q3 on both sides of a point)
        with np.errstate(divide="ignore", over="ignore"):
            sd_v = np.min(np.where(np.abs(d1) > 0, self.v_max * v_share / np.abs(d1), np.inf), axis=1)
        g0, g1 = self.grid[:-1], self.grid[1:]
        f = np.array([1e-9, 0.25, 0.5, 0.75, 1 - 1e-9])  # q3 of a quintic varies within an interval
        sq = (g0[:, None] + f[None, :] * (g1 - g0)[:, None]).ravel()
        q3 = np.abs(path.derivatives(sq, (3,), cols)[0]) / self.j_max
        d3 = q3.max(axis=1).reshape(len(g0), len(f)).max(axis=1)
        d3p = np.maximum(np.concatenate([d3[:1], d3]), np.concatenate([d3, d3[-1:]]))
        with np.errstate(divide="ignore"):
            sd_j = np.where(d3p > 0, np.cbrt(JERK_SHARE / d3p), np.inf)
        cap0 = np.minimum(np.minimum(sd_v, sd_j), float(sd_cap))
        # |q' sddd| ~ |q'| |delta u| / w: |u| <= U_SHARE j w / (2 |q'|)
        with np.errstate(divide="ignore"):
            r = np.max(np.abs(d1) / self.j_max, axis=1)
            u0 = np.where(r > 0, U_SHARE * 0.5 * self.w / r, np.inf)
        # the window averages the profile over about sd * w of path around each
        # point: every point gets the smallest cap within that reach (its
        # edges sweep a ramp over twice that: the u cap likewise). The reach
        # is measured on a first profile with the caps as they are.
        self.sd_cap, self.u_cap = cap0, u0
        self.lowered = np.zeros(n1, dtype=bool)
        self.solve()
        for _ in range(SPREAD_ROUNDS):
            lo_i, hi_i = self._reach()
            lo_u, hi_u = self._reach(U_REACH_FACTOR)
            self.sd_cap = _range_min(cap0, lo_i, hi_i)
            self.u_cap = _range_min(u0, lo_u, hi_u)
            self.solve()
        self.lowered = np.zeros(n1, dtype=bool)  # by the checks, for jerk
        self.rounds = 0

    def _reach(self, factor: float | None = None):
        """Grid index range within ``factor * w / 2`` of time of each point on the
        current profile (``factor`` default :data:`REACH_FACTOR`)."""
        factor = REACH_FACTOR if factor is None else factor
        r = 0.5 * self.w * factor
        t = self.t
        lo_i = np.searchsorted(t, t - r, side="left")
        hi_i = np.searchsorted(t, t + r, side="right") - 1
        idx = np.arange(len(t))
        return np.clip(np.minimum(lo_i, idx), 0, len(idx) - 1), np.clip(np.maximum(hi_i, idx), 0, len(idx) - 1)

    def copy(self) -> "PathTimer":
        """An independent copy (the bounds are arrays that :meth:`lower` replaces)."""
        other = object.__new__(PathTimer)
        other.__dict__.update(self.__dict__)
        other._cache = dict(self._cache)
        return other

    def solve(self) -> SmoothTiming:
        """Solve the profile under the current bounds; after :meth:`lower`, only
        the stretch its change reaches is solved again (same result)."""
        touched = getattr(self, "_touched", None)
        prev = None if touched is None else (self.X, self.x, touched)
        x = reachability(self.grid, self.d1, self.d2, self.v_lim, self.a_lim, self.sd_cap, self.u_cap,
                         self._cache, prev)
        self.X = self._cache["X"]
        self._touched = None
        sd = np.sqrt(np.maximum(x, 0.0))
        t, u = const_accel_times(self.grid, sd)
        if not np.all(np.isfinite(t)):
            raise ArithmeticError("the profile stops on the path")
        self.x, self.sd, self.t, self.u = x, sd, t, u
        self.timing = SmoothTiming(self.grid, sd, t, u, self.w)
        return self.timing

    # -- evaluation

    def analytic(self, times):
        """``(q, qd, qdd, qddd)`` of the moving joints (``(m, len(cols))`` each) at
        output times, from the exact derivatives."""
        s, sd, sdd, sddd = self.timing.state(times)
        q, q1, q2, q3 = self.path.derivatives(s, (0, 1, 2, 3), self.cols)
        qd = q1 * sd[:, None]
        qdd = q2 * (sd * sd)[:, None] + q1 * sdd[:, None]
        qddd = q3 * (sd ** 3)[:, None] + q2 * (3.0 * sd * sdd)[:, None] + q1 * sddd[:, None]
        return q, qd, qdd, qddd

    def expand(self, q, qd, qdd):
        """Reduced ``(m, len(cols))`` states to every joint of the path: the
        joints left out hold their (constant) posture, at rest."""
        n = self.path.dof
        if len(self.cols) == n:
            return q, qd, qdd
        m = len(q)
        Q = np.tile(self.path.waypoints[1][0], (m, 1))
        Qd = np.zeros((m, n))
        Qdd = np.zeros((m, n))
        Q[:, self.cols] = q
        Qd[:, self.cols] = qd
        Qdd[:, self.cols] = qdd
        return Q, Qd, Qdd

    def full(self, times):
        """``(q, qd, qdd)`` of every joint at output times ``(m,)``."""
        q, qd, qdd, _ = self.analytic(times)
        return self.expand(q, qd, qdd)

    def n_samples(self, dt: float) -> int:
        """Index of the last sample at ``dt`` (the first at or after the end)."""
        return int(math.ceil(self.timing.duration / dt - 1e-9))

    def ratios_at(self, dt: float, idx: np.ndarray):
        """Worst ratios of the samples ``idx * dt`` (sorted indices): their exact
        velocity, acceleration and jerk and the finite differences among
        consecutive ones, as :func:`mscript.timing.check_limits` sees them,
        each attributed to a sample of its stencil. Returns ``((3, m),
        (q, qd, qdd))`` (the states of the moving joints)."""
        times = idx * dt
        q, qd, qdd, qddd = self.analytic(times)
        iv, ia, ij = 1.0 / self.v_max, 1.0 / self.a_max, 1.0 / self.j_max

        def worst(x, scale):  # max over joints of |x| * scale; x is overwritten
            np.abs(x, out=x)
            x *= scale
            return x.max(axis=1)

        r = np.zeros((3, len(times)))
        r[2] = worst(qddd, ij)
        r[0] = worst(np.abs(qd, out=qddd), iv)  # qddd's buffer reused
        r[1] = worst(np.abs(qdd, out=qddd), ia)
        gap = np.diff(idx)
        if len(q) >= 2:
            ok1 = gap == 1
            r[0, :-1] = np.maximum(r[0, :-1], np.where(ok1, worst(np.diff(q, axis=0), iv / dt), 0.0))
            r[1, :-1] = np.maximum(r[1, :-1], np.where(ok1, worst(np.diff(qd, axis=0), ia / dt), 0.0))
            r[2, :-1] = np.maximum(r[2, :-1], np.where(ok1, worst(np.diff(qdd, axis=0), ij / dt), 0.0))
        if len(q) >= 3:
            ok2 = (gap[:-1] == 1) & (gap[1:] == 1)
            r[1, 1:-1] = np.maximum(r[1, 1:-1], np.where(ok2, worst(np.diff(q, 2, axis=0), ia / dt ** 2), 0.0))
        if len(q) >= 4:
            ok3 = (gap[:-2] == 1) & (gap[1:-1] == 1) & (gap[2:] == 1)
            r[2, 1:-2] = np.maximum(r[2, 1:-2], np.where(ok3, worst(np.diff(q, 3, axis=0), ij / dt ** 3), 0.0))
        return r, (q, qd, qdd)

    def sampled(self, dt: float):
        """``(times, (q, qd, qdd))`` of every joint at ``k * dt`` once
        :meth:`refine` has passed at ``dt`` (from its last, full check)."""
        v = self._verified
        if v is None or v[0] != dt or v[1] is not self.timing:
            raise ArithmeticError("internal: the timing was not checked at this rate")
        q, qd, qdd = v[3]
        return v[2], self.expand(q, qd, qdd)

    # -- lowering

    def lower(self, times, ratios, pad: float, detect: float = HARD_TARGET,
              target: float = CHECK_TARGET, power: float = 1.0, step: float = LOWER_STEP) -> bool:
        """Lower the bounds on the grid points under the windows of the samples
        above ``detect``, towards ``target`` (``power`` of the factor that
        would get there, at least ``step``); False if none is."""
        bad = ratios > detect
        cols = np.flatnonzero(bad.any(axis=0))
        if len(cols) == 0:
            return False
        tg = self.t
        n1 = len(tg)
        sd, u = self.sd, self.u
        u_pt = np.abs(np.concatenate([u, [0.0]]))
        u_pt = np.maximum(u_pt, np.abs(np.concatenate([[0.0], u])))
        tt = times[cols]
        i0 = np.clip(np.searchsorted(tg, tt - self.w - pad, side="left") - 1, 0, n1 - 1)
        i1 = np.clip(np.searchsorted(tg, tt + pad, side="right"), 0, n1 - 1)
        rv, ra, rj = np.maximum(ratios[:, cols], 1e-300)
        fv = np.where(rv > detect, np.minimum(step, target / rv), 1.0)
        fa = np.where(ra > detect, np.minimum(step, target / ra), 1.0)
        fj = np.where(rj > detect, np.minimum(step, target / rj), 1.0)
        fs = np.minimum(np.minimum(fv, np.sqrt(fa)), np.cbrt(fj)) ** power
        fu = np.minimum(fa, fj ** (2.0 / 3.0)) ** power
        # every grid point of each failing sample's range gets the smallest factor
        length = i1 - i0 + 1
        start = np.repeat(np.cumsum(length) - length, length)
        pts = np.repeat(i0, length) + (np.arange(int(length.sum())) - start)
        f_sd = np.ones(n1)
        f_u = np.ones(n1)
        np.minimum.at(f_sd, pts, np.repeat(fs, length))
        np.minimum.at(f_u, pts, np.repeat(fu, length))
        jerk = np.zeros(n1, dtype=bool)
        jerk[pts[np.repeat(rj > detect, length)]] = True
        touched = (f_sd < 1) | (f_u < 1)
        prev = getattr(self, "_touched", None)
        self._touched = touched if prev is None else (prev | touched)
        # lower the bound to the factor times what the profile uses there
        # (a bound that was not binding would otherwise not change anything)
        new_sd = np.where(f_sd < 1, f_sd * sd, self.sd_cap)
        self.sd_cap = np.where(touched, np.minimum(self.sd_cap, np.maximum(new_sd, 1e-9)), self.sd_cap)
        new_u = np.where(f_u < 1, f_u * u_pt, self.u_cap)
        # only where the profile does accelerate: a cap of f * 0 would pin sd
        self.u_cap = np.where((f_u < 1) & (u_pt > 1e-6), np.minimum(self.u_cap, new_u), self.u_cap)
        self.lowered = self.lowered | jerk
        self.rounds += 1
        return True

    def _changed_samples(self, x_old, dt: float) -> np.ndarray:
        """Indices of the samples at ``dt`` whose window sees a grid interval whose
        profile changed in the last solve (plus the stencils around them)."""
        cg = self.x != x_old
        ci = np.flatnonzero(cg[:-1] | cg[1:])
        m = self.n_samples(dt)
        if len(ci) == 0:
            return np.zeros(0, dtype=np.int64)
        lo = np.clip(np.floor(self.t[ci] / dt).astype(np.int64) - _STENCIL, 0, m)
        hi = np.clip(np.ceil((self.t[ci + 1] + self.w) / dt).astype(np.int64) + _STENCIL, 0, m)
        mark = np.zeros(m + 2, dtype=np.int64)
        np.add.at(mark, lo, 1)
        np.add.at(mark, hi + 1, -1)
        return np.flatnonzero(np.cumsum(mark)[:m + 1] > 0)

    def refine(self, dt: float) -> None:
        """Check the samples at ``dt`` and lower the bounds where one fails, until
        every sample passes: a full check, then, after each lowering, only the
        samples whose window the new solve changed, until they pass; then a
        full check again (the samples after a changed stretch have moved in
        time), and so on. The last, passing full check is kept for
        :meth:`sampled`."""
        v = self._verified
        if v is not None and v[0] == dt and v[1] is self.timing:
            return
        idx = None
        r0 = self.rounds
        gentle_rounds = GENTLE_ROUNDS if self.gentle else 0
        while self.rounds - r0 < MAX_ROUNDS + gentle_rounds:
            full = idx is None
            if full:
                idx = np.arange(self.n_samples(dt) + 1)
            r, states = self.ratios_at(dt, idx)
            gentle = self.rounds - r0 < gentle_rounds
            step = (GENTLE_POWER, GENTLE_STEP) if gentle else (1.0, LOWER_STEP)
            if not self.lower(idx * dt, r, 2 * dt, power=step[0], step=step[1]):
                if full:
                    self._verified = (dt, self.timing, idx * dt, states)
                    return
                idx = None  # the changed stretches pass: check everything again
                continue
            x_old = self.x
            self.solve()
            idx = self._changed_samples(x_old, dt)
            if len(idx) == 0:
                idx = None
        self._slow_all()

    def _slow_all(self) -> None:
        raise ArithmeticError(f"the limit checks still fail after {self.rounds} rounds")


#: Grid intervals are split until the acceleration the reachability pass
#: cannot see (between grid points) is estimated below this share of the limit.
GRID_TOLERANCE = 0.01

#: At most this many pieces per grid interval.
GRID_MAX_SPLIT = 8


def refine_grid(path: QuinticPath, grid: np.ndarray, cols, v_lim, a_lim, sd_cap: float) -> np.ndarray:
    """The grid with intervals split where the discretization misses acceleration.

    The reachability pass holds the acceleration ``q'' x + q' u`` at the grid
    points; between them ``q''`` of a sharply turning path (a posture clipped
    at a limit, mocap at 30 Hz) can change several times over while ``x``
    changes too, and their product peaks inside the interval. Then the
    checks fail there and the loop lowers the profile over whole windows.
    On a first profile (velocity and acceleration only), each interval's
    hidden excess is estimated as ``|dq''| |dx| / 4`` (the most a product of
    two linear functions exceeds its ends) plus how far ``q''`` at the middle
    is off the chord times ``x``, relative to ``a_max``; an interval above
    :data:`GRID_TOLERANCE` is split in ``ceil(sqrt(excess / tolerance))``
    pieces (the excess falls with the square of the step), at most
    :data:`GRID_MAX_SPLIT`.

    Args:
        path: the path; ``grid`` ``(N+1,)`` its grid; ``cols`` the moving joints.
        v_lim, a_lim: ``(len(cols),)`` the limits the profile is planned with.
        sd_cap: the tempo bound on ``ds/dt``.
    """
    n1 = len(grid)
    d1, d2 = path.derivatives(grid, (1, 2), cols)
    x = reachability(grid, d1, d2, np.tile(v_lim, (n1, 1)), np.tile(a_lim, (n1, 1)), np.full(n1, float(sd_cap)),
                     np.full(n1, np.inf))
    mid = 0.5 * (grid[:-1] + grid[1:])
    d2m = path.derivatives(mid, (2,), cols)[0]
    xm = np.maximum(x[:-1], x[1:])[:, None]
    ia = 1.0 / np.asarray(a_lim, float)
    excess = (np.abs(np.diff(d2, axis=0)) * np.abs(np.diff(x))[:, None] / 4.0
              + np.abs(d2m - 0.5 * (d2[:-1] + d2[1:])) * xm) * ia
    e = excess.max(axis=1)
    k = np.where(e > GRID_TOLERANCE, np.ceil(np.sqrt(e / GRID_TOLERANCE)), 1.0)
    k = np.minimum(k, GRID_MAX_SPLIT).astype(np.int64)
    if np.all(k == 1):
        return grid
    d = np.diff(grid)
    idx = np.repeat(np.arange(len(d)), k)
    offs = np.arange(len(idx)) - np.repeat(np.cumsum(k) - k, k)
    return np.concatenate([grid[idx] + d[idx] * offs / k[idx], grid[-1:]])
