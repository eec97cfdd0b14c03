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
* :class:`CenteredTiming` -- fastest mode's ``s(t)``: the same average over a
  centred window whose width ramps from 0 at both ends, so the segment
  lasts the reference's duration (the trailing box adds ``w``).
* :class:`PathTimer` -- the loop: solve, check the samples at the control
  rate (as :func:`mscript.timing.check_limits` does, plus their exact
  jerk), lower the local bounds (``ds/dt`` and ``|d2s/dt2|`` on the grid
  points the failing window averages) and solve again -- only the stretch
  the change reaches, and check only the samples it moved -- until every
  sample passes. Lowering is always towards a slower, feasible profile, so
  it terminates. Joints that do not move are left out. In default mode the
  first caps already hold the acceleration inside the grid intervals
  (evaluated at interior points), so the first check mostly passes.
* :func:`refine_grid` -- fastest mode's grid: intervals split where the
  reachability pass would miss acceleration between grid points.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["QuinticPath", "reachability", "SmoothTiming", "CenteredTiming", "PathTimer", "refine_grid"]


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


def _overshoots(c: np.ndarray, h: np.ndarray, kmax: np.ndarray, kmin: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, margin: float = _OVERSHOOT_MARGIN,
                tol: float = _HULL_TOLERANCE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The flattening rule of :meth:`QuinticPath._keep_inside`, for ``M`` quintic pieces ``c``
    ``(M, 6)`` (ascending powers) on ``[0, h]`` ``(M,)`` with their end postures' larger and smaller
    ``kmax``, ``kmin`` and limits ``lo``, ``hi`` (each ``(M,)``, one unit throughout): ``(bad (M,),
    vmax (M,), vmin (M,))``. A piece is bad where its largest (smallest) value at the
    :data:`_OVERSHOOT_SAMPLES` piece ends is above (below) both end postures and within ``margin``
    of the upper (lower) limit, or where its Bernstein hull on as many pieces is more than ``tol``
    past a limit. Only pieces whose hull on the whole interval comes within ``margin`` of a limit
    are looked at closely; the others are not bad and have ``vmax = -inf``, ``vmin = inf``."""
    M = len(c)
    whole = _bernstein(c, h, _BERNSTEIN_WHOLE)[:, 0, :]
    near = np.flatnonzero((whole.max(axis=1) > hi - margin) | (whole.min(axis=1) < lo + margin))
    vmax = np.full(M, -np.inf)  # largest sample (interior and ends)
    vmin = np.full(M, np.inf)
    bmax = np.full(M, -np.inf)  # hull on the pieces
    bmin = np.full(M, np.inf)
    if len(near):
        b = _bernstein(c[near], h[near], _BERNSTEIN_PIECES)  # (m, P, 6)
        ends = b[:, :, 0]
        vmax[near] = ends.max(axis=1)
        vmin[near] = ends.min(axis=1)
        bmax[near] = b.max(axis=(1, 2))
        bmin[near] = b.min(axis=(1, 2))
    bad = ((vmax > kmax) & (vmax > hi - margin)) | ((vmin < kmin) & (vmin < lo + margin))
    bad |= (bmax > hi + tol) | (bmin < lo - tol)
    return bad, vmax, vmin


class QuinticPath:
    """``q(s)`` through postures ``q`` ``(N+1, n)`` at parameters ``s`` (seconds
    of demonstrated time), inside ``[lo, hi]`` when given.

    The knot velocities ``v`` and accelerations ``a`` ``(N+1, n)`` (rad/s and
    rad/s^2 of demonstrated time) are the clamped C2 cubic spline's unless
    given: key frames that carry their tangents
    (:mod:`mscript.keyframes.tangent`) give them, and each interval is then
    the quintic Hermite curve through its two knots' posture, velocity and
    acceleration (``a`` defaults to zero).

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
                 hi: np.ndarray | None = None, v: np.ndarray | None = None, a: np.ndarray | None = None):
        s = np.asarray(s, dtype=np.float64)
        q = np.asarray(q, dtype=np.float64)
        self._s = s
        self._q = q
        self.dof = q.shape[1]
        self._h = np.diff(s)
        if v is None:
            v, a = _clamped_spline(s, q)
        else:
            v = np.asarray(v, dtype=np.float64).reshape(q.shape)
            a = np.zeros_like(q) if a is None else np.asarray(a, dtype=np.float64).reshape(q.shape)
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
        moving = np.flatnonzero((np.ptp(q, axis=0) > 0) | np.any(v0 != 0, axis=0) | np.any(a0 != 0, axis=0)) \
            if N else np.zeros(0, dtype=np.int64)
        J = len(moving)
        h_all = np.repeat(self._h, J)
        # per (interval, moving joint), interval-major: the end postures' range and the limits
        kmax_all, kmin_all = kmax[:, moving].reshape(-1), kmin[:, moving].reshape(-1)
        hi_all, lo_all = np.tile(hi[moving], N), np.tile(lo[moving], N)
        for _ in range(2 * len(q) + 2):
            c_all = np.moveaxis(self._c[:, :, moving], 2, 1).reshape(N * J, 6)
            bad_m, vmax_m, vmin_m = _overshoots(c_all, h_all, kmax_all, kmin_all, lo_all, hi_all)
            bad = np.zeros((N, self.dof), dtype=bool)
            bad[:, moving] = bad_m.reshape(N, J)
            if first:
                vmax = np.full((N, self.dof), -np.inf)
                vmin = np.full((N, self.dof), np.inf)
                vmax[:, moving], vmin[:, moving] = vmax_m.reshape(N, J), vmin_m.reshape(N, J)
                self.spline_overshoot = np.maximum(np.maximum(vmax - hi, lo - vmin).max(axis=0), 0.0)
                first = False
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

    def _columns_t(self, cols):
        """The coefficients of joints ``cols`` as one ``(6 k, N)`` array, power-major
        (row ``p k + j``: power ``p`` of joint ``cols[j]``; cached)."""
        key = ("t",) + tuple(int(c) for c in cols)
        cache = self.__dict__.setdefault("_col_cache", {})
        if cache.get("_c") is not self._c:
            cache.clear()
            cache["_c"] = self._c
        if key not in cache:
            c = self._c[:, :, np.asarray(cols, dtype=np.int64)]
            cache[key] = np.ascontiguousarray(c.reshape(len(c), -1).T)
        return cache[key]

    def states_t(self, s, cols, position: bool = True):
        """``(q, q', q'', q''')`` of joints ``cols`` at ``s`` ``(m,)``, each ``(k, m)``
        (joint-major: reductions over joints run along whole rows), by Horner's
        rule on each interval's quintic; ``q`` is None unless ``position``."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        i = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._h) - 1)
        x = s - self._s[i]
        k = len(cols)
        G = np.take(self._columns_t(cols), i, axis=1).reshape(6, k, len(s))
        g0, g1, g2, g3, g4, g5 = G
        q3 = g5 * (60.0 * x)
        q3 += 24.0 * g4
        q3 *= x
        q3 += 6.0 * g3
        q2 = g5 * (20.0 * x)
        q2 += 12.0 * g4
        q2 *= x
        q2 += 6.0 * g3
        q2 *= x
        q2 += 2.0 * g2
        q1 = g5 * (5.0 * x)
        q1 += 4.0 * g4
        q1 *= x
        q1 += 3.0 * g3
        q1 *= x
        q1 += 2.0 * g2
        q1 *= x
        q1 += g1
        if not position:
            return None, q1, q2, q3
        q = g5 * x
        q += g4
        q *= x
        q += g3
        q *= x
        q += g2
        q *= x
        q += g1
        q *= x
        q += g0
        return q, q1, q2, q3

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
        # rows joint-major, (R, N): N contiguous, reductions over rows are cheap
        K0, W0, xb, xpair = _acceleration_rows(ds, d1, d2, a_lim)
        inv = 1.0 / (2 * ds)
        with np.errstate(divide="ignore", invalid="ignore"):
            c_pos = -inv - K0  # coefficient of x in: -x/(2ds) <= k x + w
            lim0 = np.where(c_pos > 1e-12, W0 / c_pos, np.inf).min(axis=0)
            absk = np.abs(K0)
            kpos = absk > 1e-12
        C = K0 + inv
        Cpos = C > 1e-12
        Cs = np.where(Cpos, C, 1.0)
        finite = np.isfinite(W0)
        Wf0 = np.where(finite, W0, 1e300)
        slope_b = np.where(Cpos, inv / Cs, 0.0)
        icpt_b = np.where(Cpos, Wf0 / Cs, np.inf)
        cache.update(K=K0, W=W0, Wf=Wf0, Wz=np.where(finite, W0, 0.0), xb=xb, xpair=xpair, xv=xv, lim0=lim0,
                     absk=absk, kpos=kpos, slope_b=slope_b, icpt_b=icpt_b, inv=inv,
                     two_ds=2 * ds, tds=(2 * ds).tolist())
    K0, W0, Wf0 = cache["K"], cache["W"], cache["Wf"]
    # the u cap as one more row (k = 0): pairs with it bound x by (w + U) / |k|
    U = u_cap[:-1]
    finite_u = np.isfinite(U)
    Uf = np.where(finite_u, U, 1e300)
    incremental = prev is not None and "X" in cache and "xu" in cache
    if incremental:
        # only the columns whose u cap changed (the rest as in the last call)
        U_last = cache["U"]
        cu = np.flatnonzero(U != U_last)
        xu = cache["xu"].copy()
        if len(cu):
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                xu[cu] = np.where(cache["kpos"][:, cu], (W0[:, cu] + U[cu]) / cache["absk"][:, cu],
                                  np.inf).min(axis=0)
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xu = np.where(cache["kpos"], (W0 + U) / cache["absk"], np.inf).min(axis=0)
    xmax = np.minimum(cache["xv"], sd_cap ** 2)
    xs = np.minimum(np.minimum(xmax[:-1], cache["xb"]), np.minimum(cache["xpair"], xu))
    xs = np.maximum(np.minimum(xs, cache["lim0"]), 0.0)
    if "bw" not in cache:
        # rows that can bind at all on the first (widest) ranges: the later
        # calls only narrow the ranges (the u cap row is handled apart)
        x_next_max = np.concatenate([xs[1:], [0.0]])
        cache["bw"] = _envelope(cache["slope_b"], cache["icpt_b"], x_next_max)
        cache["fw"] = _envelope(K0, Wf0, xs)
    two_ds = cache["two_ds"]
    tds = cache["tds"]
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
    # their range; verify every row (and the u cap's), redo both passes
    # exactly if one fails. After a change, only the intervals whose ends or
    # u cap changed: the others are the last call's, verified then.
    u = (x[1:] - x[:-1]) / two_ds
    if incremental:
        x_last = prev[1]
        cv = np.flatnonzero((x[:-1] != x_last[:-1]) | (x[1:] != x_last[1:]) | (U != U_last))
        Kv, Wfv, Wzv, uv, xv0, Uv, Ufv = (K0[:, cv], Wf0[:, cv], cache["Wz"][:, cv], u[cv], x[:-1][cv], U[cv],
                                           Uf[cv])
    else:
        Kv, Wfv, Wzv, uv, xv0, Uv, Ufv = K0, Wf0, cache["Wz"], u, x[:-1], U, Uf
    kx = Kv * xv0
    tol = np.abs(kx)
    tol += 1.0
    tol += Wzv
    tol *= 1e-9
    hi = kx + Wfv
    hi += tol
    lo = kx - Wfv
    lo -= tol
    tol_u = 1e-9 * (1.0 + np.where(np.isfinite(Uv), Uv, 0.0))
    ok = bool(np.all(uv <= hi) and np.all(uv >= lo) and np.all(uv <= Ufv + tol_u) and np.all(uv >= -Ufv - tol_u))
    if not ok:
        inv = cache["inv"]
        slope_b = np.concatenate([cache["slope_b"].T, np.ones((N, 1))], axis=1)
        icpt_b = np.concatenate([cache["icpt_b"].T, (Uf / inv)[:, None]], axis=1)
        X = _backward_exact(slope_b, icpt_b, xs)
        K = np.concatenate([K0.T, np.zeros((N, 1))], axis=1)
        Wf = np.concatenate([Wf0.T, Uf[:, None]], axis=1)
        x = _forward_exact(K, Wf, X, two_ds)
        Xa = X
    cache["X"] = Xa
    cache["xu"], cache["U"] = xu, U
    return x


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
    k x + w]`` (at both ends of the interval), joint-major: ``K``, ``W``
    ``(2n, N)``; the bound on ``x`` of rows without ``u`` and the bound from
    every pair of rows (``u_lo <= u_hi``), ``(N,)`` each."""
    N = len(ds)
    # |alpha u + beta x| <= A  ->  u in [k x - w, k x + w], k = -beta/alpha, w = A/|alpha|
    al1 = d1[1:] + 2 * ds[:, None] * d2[1:]
    alpha = np.concatenate([d1[:-1].T, al1.T], axis=0)
    beta = np.concatenate([d2[:-1].T, d2[1:].T], axis=0)
    A = np.concatenate([a_lim[:-1].T, a_lim[1:].T], axis=0)
    tiny = np.abs(alpha) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        xb = np.where(tiny & (np.abs(beta) > 0), A / np.abs(beta), np.inf).min(axis=0)
        K = np.where(tiny, 0.0, -beta / np.where(tiny, 1.0, alpha))
        W = np.where(tiny, np.inf, A / np.abs(np.where(tiny, 1.0, alpha)))
    # every unordered pair once: the pair bounds x by (w_a + w_b) / |k_a - k_b|;
    # row a against all the rows after it, on blocks of columns that stay in
    # cache (contiguous slices, no gathers)
    R = K.shape[0]
    xpair = np.full(N, np.inf)
    for c0 in range(0, N, _PAIR_COLUMNS):
        Kc = K[:, c0:c0 + _PAIR_COLUMNS]
        Wc = W[:, c0:c0 + _PAIR_COLUMNS]
        n = Kc.shape[1]
        dk = np.empty((R, n))
        sw = np.empty((R, n))
        lim = np.empty((R, n))
        ok = np.empty((R, n), dtype=bool)
        out = xpair[c0:c0 + _PAIR_COLUMNS]
        for a in range(R - 1):
            m = R - a - 1
            d = dk[:m]
            np.subtract(Kc[a], Kc[a + 1:], out=d)
            np.abs(d, out=d)
            sa = sw[:m]
            np.add(Wc[a], Wc[a + 1:], out=sa)
            la = lim[:m]
            la.fill(np.inf)
            oa = ok[:m]
            np.greater(d, 1e-12, out=oa)
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                np.divide(sa, d, out=la, where=oa)
            np.minimum(out, la.min(axis=0), out=out)
    return K, W, xb, xpair


#: Columns (intervals) per block of the pair bounds in :func:`_acceleration_rows`.
_PAIR_COLUMNS = 2048


#: Sample points per interval's range on which the binding rows are found.
_ENVELOPE_SAMPLES = 4


def _envelope(slope: np.ndarray, icpt: np.ndarray, xmax: np.ndarray):
    """Per interval, the lines ``slope * X + icpt`` (rows of ``(R, N)``) that can
    be the smallest somewhere in ``[0, xmax]`` ``(N,)``, as Python lists
    (slopes, intercepts; rows in their order), for the passes.

    Exact: a line is dropped only if one of the lines that are smallest at
    :data:`_ENVELOPE_SAMPLES` points is no larger at both ends of the range
    (then it is no larger anywhere in between), or if it is infinite at both."""
    R, N = slope.shape
    xm = np.where(np.isfinite(xmax), xmax, 1e6)
    xm = np.minimum(np.maximum(xm, 0.0), 1e6)
    f = np.linspace(0.0, 1.0, _ENVELOPE_SAMPLES)
    v0 = icpt  # values at 0
    v1 = slope * xm + v0  # values at xmax
    cols = np.arange(N)
    rows = np.arange(R)[:, None]
    dom = np.zeros((R, N), dtype=bool)
    hit = np.zeros((R, N), dtype=bool)
    for fk in f.tolist():
        am = np.argmin(slope * (xm * fk) + v0, axis=0)  # (N,) the smallest line there
        own = rows == am
        dom |= (v0[am, cols] <= v0) & (v1[am, cols] <= v1) & ~own
        hit |= own
    keep = ~dom
    keep &= np.isfinite(v0) | np.isfinite(v1)
    keep |= hit
    keep = keep.T  # (N, R): interval-major, rows in order
    ends = np.cumsum(keep.sum(axis=1)).tolist()
    fs = slope.T[keep].tolist()
    fc = icpt.T[keep].tolist()
    starts = [0] + ends[:-1]
    return [fs[a:b] for a, b in zip(starts, ends)], [fc[a:b] for a, b in zip(starts, ends)]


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


#: Fastest mode's window (:class:`CenteredTiming`): the half-width ramps from
#: 0 at either end of the segment to ``w / 2`` over this many windows ``w``
#: (1-4 measured: within 0.3% of each other on the demos).
CENTERED_RAMP = 2.0

#: With :class:`CenteredTiming`, the ``|d2s/dt2|`` cap of a grid point is
#: scaled by this power of the window's half-width there (over ``w / 2``, at
#: least :data:`RAMP_U_FLOOR`), on the first profile: where the window
#: narrows, the same swing of ``sdd`` makes more jerk (``q' delta_u / (2 h)``).
#: The checks hold the samples either way; this holds the jerk *between*
#: them in the ramps, where the samples do not see it: on the demos, in the
#: first and last 50 ms at 4 kHz, at most 1.4-1.7x the limit (the trailing
#: window: 1.4-2.1x; the centred window without this: 1.9-5.5x, for 0-0.4%
#: shorter motions). Floors 0.2 / 0.5 and power 0.5 / 0.75 measured: within
#: 0.3% either way, higher peaks.
RAMP_U_POWER = 1.0
RAMP_U_FLOOR = 0.3

#: With fastest mode's looser first caps (:data:`FASTEST_JERK_SHARE`,
#: :data:`FASTEST_U_SHARE`), ease both shares back to 1 in the ramps (with
#: the half-width). Off: the samples pass either way, and heart is inside 5%
#: only without it (1.048 against 1.056 of the refined-grid optimum), but
#: the jerk *between* the samples in the first and last 50 ms reaches
#: 3.2-5.0x the limit on the demos (4 kHz; with it 1.4-2.3x, default shares
#: 1.4-1.5x); in the body 1.5-2.4x either way (default shares 1.3-1.9x).
RAMP_SHARE_BLEND = False

#: Points per ramp at which :class:`CenteredTiming` verifies that ``ds/dt``
#: does not go negative (in the ramps only: elsewhere it is a mean of the
#: reference's, which is not negative).
_MONOTONE_POINTS = 64


def _ramp(x: np.ndarray):
    """``rho(x) = 1 - (1 - x)^3`` on ``[0, 1]`` (1 beyond) and its first three
    derivatives in ``x``: 0 at 0, 1 at 1 with zero slope and curvature there
    (so the half-width below is C2)."""
    x = np.clip(x, 0.0, 1.0)
    y = 1.0 - x
    return 1.0 - y ** 3, 3.0 * y * y, -6.0 * y, np.where(x < 1.0, 6.0, 0.0)


class CenteredTiming(SmoothTiming):
    """``s(t)`` = the reference averaged over a *centred* window whose half-width
    ``h(t)`` ramps from 0 at both ends of the segment (fastest mode).

    ``s(t) = (I(t + h) - I(t - h)) / (2 h)``, ``h(t) = (w / 2) rho(t / r)
    rho((T - t) / r)`` with ``r = CENTERED_RAMP w`` and ``rho`` of
    :func:`_ramp` (C2, so ``s`` has a bounded third derivative). Where ``h =
    w / 2`` (the body of the segment) this is :class:`SmoothTiming`'s box,
    ``w / 2`` earlier; the difference is at the ends: the output starts and
    ends with the reference, so the segment lasts ``T``, not ``T + w``. At
    ``t -> 0`` the path parameter accelerates at once (``sdd`` jumps), which
    the joints do not feel: the path is clamped (``q' = 0`` at both ends), so
    joint velocity ``q' sd`` and acceleration ``q'' sd^2 + q' sdd`` start
    from 0 continuously. Output times are reference times (no shift).

    :meth:`check_monotone` verifies that ``ds/dt`` does not go negative in
    the ramps (:meth:`PathTimer.refine` calls it on the timing it keeps; not
    seen on the demos; :func:`mscript.timing.time_segment` would then fall
    back to :class:`SmoothTiming`).
    """

    def __init__(self, grid, sd, t, u, w: float, ramp: float | None = None):
        super().__init__(grid, sd, t, u, w)
        self.duration = self.T
        self.ramp = float(CENTERED_RAMP if ramp is None else ramp) * self.w

    def check_monotone(self) -> None:
        """Raise ArithmeticError if ``ds/dt`` goes negative in a ramp (checked at
        :data:`_MONOTONE_POINTS` points per ramp; elsewhere it is a mean of the
        reference's ``ds/dt``, which is not negative)."""
        edge = np.linspace(0.0, min(self.ramp, self.T), _MONOTONE_POINTS)
        sd_edges = self.state(np.concatenate([edge, self.T - edge]))[1]
        if np.any(sd_edges < -1e-9 * max(1.0, float(np.max(self.sd)))):
            raise ArithmeticError("the centred window runs backwards at an end of the segment")

    def half_width(self, t):
        """``(h, dh/dt, d2h/dt2, d3h/dt3)`` at output times ``t`` (in ``[0, T]``), seconds."""
        t = np.asarray(t, dtype=np.float64)
        T, r, H = self.T, self.ramp, 0.5 * self.w
        h = np.full(t.shape, H)
        h1, h2, h3 = np.zeros(t.shape), np.zeros(t.shape), np.zeros(t.shape)
        k = np.flatnonzero((t < r) | (t > T - r))  # in a ramp
        if len(k):
            tk = t[k]
            a0, a1, a2, a3 = _ramp(tk / r)
            b0, b1, b2, b3 = _ramp((T - tk) / r)
            a1, a2, a3 = a1 / r, a2 / r ** 2, a3 / r ** 3
            b1, b2, b3 = -b1 / r, b2 / r ** 2, -b3 / r ** 3
            h[k] = H * a0 * b0
            h1[k] = H * (a1 * b0 + a0 * b1)
            h2[k] = H * (a2 * b0 + 2.0 * a1 * b1 + a0 * b2)
            h3[k] = H * (a3 * b0 + 3.0 * a2 * b1 + 3.0 * a1 * b2 + a0 * b3)
        return h, h1, h2, h3

    def state(self, t):
        """``(s, sd, sdd, sddd)`` at output times ``t`` ``(m,)``."""
        t = np.asarray(t, dtype=np.float64)
        tc = np.clip(t, 0.0, self.T)
        h, h1, h2, h3 = self.half_width(tc)
        inside = (tc > 0.0) & (tc < self.T) & (h > 1e-12)
        h = np.where(inside, h, 1.0)
        m = len(tc)
        Iq, sq, vq, aq = self._ref(np.concatenate([tc + h, tc - h]))  # both edges in one pass
        Ip, sp, vp, ap = Iq[:m], sq[:m], vq[:m], aq[:m]
        Im, sm, vm, am = Iq[m:], sq[m:], vq[m:], aq[m:]
        # the box of width 2 h (exact where h is constant) ...
        g = 0.5 / h
        s = (Ip - Im) * g
        s1 = (sp - sm) * g
        s2 = (vp - vm) * g
        s3 = (ap - am) * g
        # ... plus the terms of h's derivatives, in the ramps
        k = np.flatnonzero(inside & ((tc < self.ramp) | (tc > self.T - self.ramp)))
        if len(k):
            gk, H1, H2, H3 = g[k], h1[k], h2[k], h3[k]
            spk, smk, vpk, vmk, apk, amk = sp[k], sm[k], vp[k], vm[k], ap[k], am[k]
            pp, mp = 1.0 + H1, 1.0 - H1  # d/dt of the window's edges t + h, t - h
            A = Ip[k] - Im[k]
            A1 = spk * pp - smk * mp
            A2 = vpk * pp * pp - vmk * mp * mp + (spk + smk) * H2
            A3 = apk * pp ** 3 - amk * mp ** 3 + 3.0 * H2 * (vpk * pp + vmk * mp) + (spk + smk) * H3
            D1, D2, D3 = 2.0 * H1, 2.0 * H2, 2.0 * H3  # of the width D = 2 h; g = 1 / D
            g1 = -D1 * gk * gk
            g2 = (2.0 * D1 * D1 * gk - D2) * gk * gk
            g3 = (-6.0 * D1 ** 3 * gk * gk + 6.0 * D1 * D2 * gk - D3) * gk * gk
            s[k] = A * gk
            s1[k] = A1 * gk + A * g1
            s2[k] = A2 * gk + 2.0 * A1 * g1 + A * g2
            s3[k] = A3 * gk + 3.0 * A2 * g1 + 3.0 * A1 * g2 + A * g3
        zero = np.zeros_like(s)
        s = np.where(inside, np.clip(s, 0.0, self.S), np.where(t >= self.T, self.S, 0.0))
        return (self.s0 + s, np.where(inside, s1, zero), np.where(inside, s2, zero),
                np.where(inside, s3, zero))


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

#: Fastest mode's :data:`JERK_SHARE` and :data:`U_SHARE`: both caps are
#: estimates made before any check, each as if its term alone took the jerk
#: limit (and over the worst of the two intervals beside a grid point), and
#: the loop only lowers, so a cap too low stays too low. Looser, they leave
#: more to the checks of the samples: on the demos 0.1-1.5% shorter (of the
#: refined-grid optimum, unrounded: heart 1.062 -> 1.046, infinity 1.051 ->
#: 1.035, handshake 1.033 -> 1.020, raise_left 1.056 -> 1.051); each alone
#: gains less (1.1-2 / 1: heart 1.054-1.059; 1 / 1.2-1.5: 1.061); without
#: the jerk cap (100 / 1) raise_left and introduce come out 0.5% longer (the
#: loop starts too far off); 1.3-3 / 1.5-4: within about 1%, not monotone.
#: Costs: the jerk between the samples (not checked, not written) goes to
#: 2.4-5.0x the limit (from 1.02-1.90x; :data:`RAMP_SHARE_BLEND`), and the
#: 60 s synthetic path comes out 1% longer, in 47 rounds instead of 38.
FASTEST_JERK_SHARE = 2.0
FASTEST_U_SHARE = 3.0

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

#: Where in each grid interval (fractions) the first caps look at the path:
#: velocity and the path's own jerk at all of them, acceleration inside.
INTERIOR_POINTS = np.concatenate([[1e-9], np.arange(1, 8) / 8.0, [1 - 1e-9]])


def split_points(split: int) -> np.ndarray:
    """:data:`INTERIOR_POINTS` for a grid whose intervals were split evenly in
    ``split`` (1, 2, 4 or 8): as many points per interval of the grid before
    the split (the interior ones at ``j / (8 / split)``, and both ends)."""
    n = 8 // int(split)
    if n * int(split) != 8:
        raise ValueError(f"split must be 1, 2, 4 or 8, got {split}")
    return np.concatenate([[1e-9], np.arange(1, n) / float(n), [1 - 1e-9]])


#: Default mode, before any check: rounds of lowering the caps at both ends of
#: the intervals whose acceleration inside (between the grid points, where the
#: passes do not hold it) goes over the limit, so that it would come down to
#: this share of the planned one (like :data:`CHECK_TARGET`). On 60 s of
#: stochastic key frames (dance, g1) the first check then passes on 9 seeds
#: out of 10 instead of none (17-56 samples over by up to 22% with the
#: interior velocity caps alone, 1200 by up to 2.2x with the grid points
#: alone; each failing check costs a full check more) and the motion is
#: 0.7-2.1% shorter; in fastest mode it made boxing 0.7% longer (the gentle
#: loop lowers less).
INTERIOR_ROUNDS = 2
INTERIOR_TARGET = 0.995

#: Where a sample fails by its exact values (not a finite difference), lower
#: only the reference under its own window ``[t - w, t]``, not a stencil's
#: reach more on both sides (the last :data:`MAX_ROUNDS` / 2 rounds widen
#: again, as before, so the loop still ends). Fastest mode on the demos:
#: 0.2-0.9% shorter.
PRECISE_WINDOWS = True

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
        interior: before any check, lower the caps where the acceleration
            inside a grid interval goes over the limit (:data:`INTERIOR_ROUNDS`;
            default mode: fewer rounds of the loop; in fastest mode, with
            ``gentle``, it makes the timing longer).
        points: where in each grid interval (fractions, increasing, the ends
            included) the caps look at the path (default
            :data:`INTERIOR_POINTS`; a grid split evenly in ``k`` can take
            ``k`` times fewer, :func:`split_points`).
        centered: average over :class:`CenteredTiming`'s centred window, whose
            width ramps from 0 at the ends (the segment lasts ``T`` instead of
            ``T + w``; fastest mode), instead of :class:`SmoothTiming`'s.
        jerk_share, u_share: shares of the jerk limit for the first caps on
            the path's own jerk and on ``|d2s/dt2|`` (default
            :data:`JERK_SHARE`, :data:`U_SHARE`; fastest mode
            :data:`FASTEST_JERK_SHARE`, :data:`FASTEST_U_SHARE`).
        ramp: with ``centered``, the ramp's length in windows (default
            :data:`CENTERED_RAMP`).
    """

    def __init__(self, path: QuinticPath, grid, v_max, a_max, j_max, *, v_share: float, a_share: float,
                 sd_cap: float, window: float, cols=None, gentle: bool = False, interior: bool = False,
                 points: np.ndarray | None = None, centered: bool = False,
                 jerk_share: float = JERK_SHARE, u_share: float = U_SHARE, ramp: float | None = None):
        self.path = path
        self.gentle = bool(gentle)
        self.centered = bool(centered)
        self.ramp = ramp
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
        # jerk_share of the limit), each from the path at INTERIOR_POINTS of the
        # intervals on both sides of a point (x is linear in s between grid
        # points, so caps at both ends hold the velocity on the whole interval)
        g0, g1 = self.grid[:-1], self.grid[1:]
        N = len(g0)
        f = INTERIOR_POINTS if points is None else np.asarray(points, dtype=np.float64)
        sq = (g0[None, :] + f[:, None] * (g1 - g0)[None, :]).ravel()  # (len(f) * N,), point-major
        _, p1, p2, p3 = path.states_t(sq, cols, position=False)  # (k, len(f) * N)
        iv, ia, ij = (1.0 / x[:, None] for x in (self.v_max, self.a_max, self.j_max))
        d1r = (np.abs(p1) * iv).max(axis=0).reshape(len(f), N)
        d3r = (np.abs(p3) * ij).max(axis=0).reshape(len(f), N).max(axis=0)

        def both_sides(a):
            return np.maximum(np.concatenate([a[:1], a]), np.concatenate([a, a[-1:]]))

        dv = both_sides(d1r.max(axis=0))
        with np.errstate(divide="ignore", over="ignore"):
            sd_v = np.where(dv > 0, v_share / dv, np.inf)
            d3p = both_sides(d3r)
            sd_j = np.where(d3p > 0, np.cbrt(float(jerk_share) / d3p), np.inf)
        cap0 = np.minimum(np.minimum(sd_v, sd_j), float(sd_cap))
        # |q' sddd| ~ |q'| |delta u| / w: |u| <= u_share j w / (2 |q'|)
        with np.errstate(divide="ignore"):
            r = np.max(np.abs(d1) / self.j_max, axis=1)
            u0 = np.where(r > 0, float(u_share) * 0.5 * self.w / r, np.inf)
        # the window averages the profile over about sd * w of path around each
        # point: every point gets the smallest cap within that reach (its
        # edges sweep a ramp over twice that: the u cap likewise). The reach
        # is measured on a first profile with the caps as they are.
        self.sd_cap, self.u_cap = cap0, u0
        self.lowered = np.zeros(n1, dtype=bool)
        self.solve()
        if self.centered:
            # the centred window narrows at the ends: the same swing of sdd
            # makes more jerk there (q' sddd ~ q' delta_u / (2 h)); the u cap
            # follows the half-width on the first profile, in part
            # (RAMP_U_POWER, at least RAMP_U_FLOOR of it)
            f = self.timing.half_width(np.clip(self.t, 0.0, self.timing.T))[0] / (0.5 * self.w)
            u0 = u0 * np.maximum(f, RAMP_U_FLOOR) ** RAMP_U_POWER
            fc = np.clip(f, 0.0, 1.0)
            if RAMP_SHARE_BLEND and u_share > 1.0:  # the shares ease to 1 towards the ends
                u0 = u0 * (1.0 + (float(u_share) - 1.0) * fc) / float(u_share)
            if RAMP_SHARE_BLEND and jerk_share > 1.0:
                cap0 = np.minimum(cap0, sd_j * np.cbrt((1.0 + (float(jerk_share) - 1.0) * fc) / float(jerk_share)))
            self._touched = (u0 != self.u_cap) | (cap0 != self.sd_cap)  # only lowered: incremental
            self.sd_cap, self.u_cap = cap0, u0
            self.solve()
        # the acceleration inside the intervals (the passes hold it at the grid
        # points only): q'' x + q' u at the interior points, x linear in s; where
        # it goes over the limit on the first profile, the caps there are lowered
        # before they are spread (and again, locally, on the spread profile)
        if interior:
            inner = slice(1, len(f) - 1)
            self._inner = (f[inner, None] * 2.0 * (g1 - g0)[None, :], p1.reshape(-1, len(f), N)[:, inner],
                           p2.reshape(-1, len(f), N)[:, inner], ia[:, :, None], a_share)
            fa = self._interior_factors()
            if fa is not None:
                cap0, u0 = self._lowered_caps(cap0, u0, fa)
        for _ in range(SPREAD_ROUNDS):
            lo_i, hi_i = self._reach()
            lo_u, hi_u = self._reach(U_REACH_FACTOR)
            sd_cap, u_cap = _range_min(cap0, lo_i, hi_i), _range_min(u0, lo_u, hi_u)
            if np.all(sd_cap <= self.sd_cap) and np.all(u_cap <= self.u_cap):  # only lower: incremental
                self._touched = (sd_cap != self.sd_cap) | (u_cap != self.u_cap)
            self.sd_cap, self.u_cap = sd_cap, u_cap
            self.solve()
        for _ in range(INTERIOR_ROUNDS if interior else 0):
            fa = self._interior_factors()
            if fa is None:
                break
            sd_cap, u_cap = self._lowered_caps(self.sd_cap, self.u_cap, fa)
            self._touched = (sd_cap != self.sd_cap) | (u_cap != self.u_cap)
            self.sd_cap, self.u_cap = sd_cap, u_cap
            self.solve()
        self.lowered = np.zeros(n1, dtype=bool)  # by the checks, for jerk
        self.rounds = 0

    def _interior_factors(self):
        """``(N+1,)`` acceleration factors for the grid points at either end of an
        interval whose acceleration inside, on the current profile, goes over the
        limit (to bring it to :data:`INTERIOR_TARGET` of the planned share; 1
        elsewhere), or None if none does."""
        fds, p1, p2, ia, a_share = self._inner
        u = self.u
        xm = self.x[:-1] + fds * u  # (n_inner, N)
        acc = p2 * xm
        acc += p1 * u
        np.abs(acc, out=acc)
        acc *= ia
        ra = acc.max(axis=0).max(axis=0) / a_share  # (N,)
        over = ra > 1.0 / a_share
        if not over.any():
            return None
        fa = np.where(over, INTERIOR_TARGET / ra, 1.0)
        return np.minimum(np.concatenate([fa, [1.0]]), np.concatenate([[1.0], fa]))

    def _lowered_caps(self, sd_cap, u_cap, fa):
        """The caps lowered to ``fa`` (acceleration factors per grid point) of what
        the profile uses there, as :meth:`lower` would."""
        low = fa < 1.0
        sd_cap = np.where(low, np.minimum(sd_cap, np.sqrt(fa) * self.sd), sd_cap)
        u_pt = np.maximum(np.abs(np.concatenate([self.u, [0.0]])), np.abs(np.concatenate([[0.0], self.u])))
        u_cap = np.where(low & (u_pt > 1e-6), np.minimum(u_cap, fa * u_pt), u_cap)
        return sd_cap, u_cap

    def _reach(self, factor: float | None = None):
        """Grid index range within ``factor * w / 2`` of time of each point on the
        current profile (``factor`` default :data:`REACH_FACTOR`; the same with
        the centred window: a reach of ``factor * h(t)``, narrower in its ramps,
        let the ``sdd`` caps jump where the window is narrow, 0-0.7% shorter
        motions for jerk up to 14x the limit between samples there)."""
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
        if self.centered:
            self.timing = CenteredTiming(self.grid, sd, t, u, self.w, self.ramp)
        else:
            self.timing = SmoothTiming(self.grid, sd, t, u, self.w)
        return self.timing

    # -- evaluation

    def analytic(self, times):
        """``(q, qd, qdd, qddd)`` of the moving joints (``(len(cols), m)`` each,
        joint-major) at output times ``(m,)``, from the exact derivatives."""
        s, sd, sdd, sddd = self.timing.state(times)
        q, q1, q2, q3 = self.path.states_t(s, self.cols)
        qd = q1 * sd
        qdd = q2 * (sd * sd)
        qdd += q1 * sdd
        qddd = q3 * (sd ** 3)
        qddd += q2 * (3.0 * sd * sdd)
        qddd += q1 * sddd
        return q, qd, qdd, qddd

    def expand(self, q, qd, qdd):
        """Reduced joint-major ``(len(cols), m)`` states to ``(m, n)`` states of
        every joint of the path: the joints left out hold their (constant)
        posture, at rest."""
        n = self.path.dof
        m = q.shape[1]
        Q = np.empty((m, n))
        Q[:] = self.path.waypoints[1][0]
        Qd = np.zeros((m, n))
        Qdd = np.zeros((m, n))
        Q[:, self.cols] = q.T
        Qd[:, self.cols] = qd.T
        Qdd[:, self.cols] = qdd.T
        return Q, Qd, Qdd

    def full(self, times):
        """``(q, qd, qdd)`` of every joint at output times ``(m,)``, ``(m, n)`` each."""
        q, qd, qdd, _ = self.analytic(times)
        return self.expand(q, qd, qdd)

    def n_samples(self, dt: float) -> int:
        """Index of the last sample at ``dt`` (the first at or after the end)."""
        return int(math.ceil(self.timing.duration / dt - 1e-9))

    def ratios_at(self, dt: float, idx: np.ndarray, exact: bool = False):
        """Worst ratios of the samples ``idx * dt`` (sorted indices): their exact
        velocity, acceleration and jerk and the finite differences among
        consecutive ones, as :func:`mscript.timing.check_limits` sees them,
        each attributed to a sample of its stencil (samples ``k - 1 .. k + 2``
        at most are attributed to ``k``). Returns ``((3, m), (q, qd, qdd))``
        (the states of the moving joints, ``(len(cols), m)``); with ``exact``,
        ``((3, m), (q, qd, qdd), (3, m))``, the last the ratios of the exact
        values alone (without the finite differences)."""
        times = idx * dt
        q, qd, qdd, qddd = self.analytic(times)
        iv, ia, ij = (1.0 / x[:, None] for x in (self.v_max, self.a_max, self.j_max))
        m = len(times)

        def worst(x, scale):  # max over joints of |x| * scale; x is overwritten
            np.abs(x, out=x)
            x *= scale
            return x.max(axis=0)

        r = np.empty((3, m))
        r[2] = worst(qddd, ij)
        r[0] = worst(np.abs(qd, out=qddd), iv)  # qddd's buffer reused
        r[1] = worst(np.abs(qdd, out=qddd), ia)
        r_exact = r.copy() if exact else None
        if m < 2:
            return (r, (q, qd, qdd), r_exact) if exact else (r, (q, qd, qdd))
        gap = np.diff(idx)
        whole = bool(np.all(gap == 1))

        def at_least(row, lo, hi, vals, ok):  # r[row, lo:m-hi] = max(itself, vals where ok)
            if not whole:
                vals = np.where(ok, vals, 0.0)
            np.maximum(r[row, lo:m - hi], vals, out=r[row, lo:m - hi])

        dq = q[:, 1:] - q[:, :-1]
        ok1 = None if whole else gap == 1
        d2q = dq[:, 1:] - dq[:, :-1] if m >= 3 else None
        at_least(0, 0, 1, worst(dq, iv / dt), ok1)  # dq's buffer reused
        at_least(1, 0, 1, worst(qd[:, 1:] - qd[:, :-1], ia / dt), ok1)
        at_least(2, 0, 1, worst(qdd[:, 1:] - qdd[:, :-1], ij / dt), ok1)
        if d2q is not None:
            ok2 = None if whole else (gap[:-1] == 1) & (gap[1:] == 1)
            if m >= 4:
                ok3 = None if whole else (gap[:-2] == 1) & (gap[1:-1] == 1) & (gap[2:] == 1)
                at_least(2, 1, 2, worst(d2q[:, 1:] - d2q[:, :-1], ij / dt ** 3), ok3)
            at_least(1, 1, 1, worst(d2q, ia / dt ** 2), ok2)
        return (r, (q, qd, qdd), r_exact) if exact else (r, (q, qd, qdd))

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
              target: float = CHECK_TARGET, power: float = 1.0, step: float = LOWER_STEP,
              exact=None) -> bool:
        """Lower the bounds on the grid points under the windows of the samples
        above ``detect``, towards ``target`` (``power`` of the factor that
        would get there, at least ``step``); False if none is.

        A sample at ``t`` depends on the reference over ``[t - w, t]`` (with
        ``centered``, over ``[t - h(t), t + h(t)]``). Without
        ``exact``, every failing sample's window is widened by ``pad`` on both
        sides (the finite-difference stencils). With ``exact`` (``(3, m)``, the
        ratios of the exact values alone, :meth:`ratios_at`), only a sample that
        fails by a finite difference (a ratio above ``detect`` that its exact
        value is not) gets the stencil's reach, ``pad / 2`` before and ``pad``
        after (stencils span samples ``k - 1 .. k + 2`` at ``pad = 2 dt``); one
        that fails by its exact values gets ``[t - w, t]`` alone (see
        :data:`PRECISE_WINDOWS`)."""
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
        if exact is None:
            before = after = pad
        else:
            by_fd = (bad[:, cols] & (exact[:, cols] <= detect)).any(axis=0)
            before = np.where(by_fd, 0.5 * pad, 0.0)
            after = np.where(by_fd, pad, 0.0)
        if self.centered:  # the reference under [t - h(t), t + h(t)]
            hw = self.timing.half_width(np.clip(tt, 0.0, self.timing.T))[0]
            i0 = np.clip(np.searchsorted(tg, tt - hw - before, side="left") - 1, 0, n1 - 1)
            i1 = np.clip(np.searchsorted(tg, tt + hw + after, side="right"), 0, n1 - 1)
        else:
            i0 = np.clip(np.searchsorted(tg, tt - self.w - before, side="left") - 1, 0, n1 - 1)
            i1 = np.clip(np.searchsorted(tg, tt + after, side="right"), 0, n1 - 1)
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
        if self.centered:  # samples at t see the reference over [t - w / 2, t + w / 2] at most
            lo = np.clip(np.floor((self.t[ci] - 0.5 * self.w) / dt).astype(np.int64) - _STENCIL, 0, m)
            hi = np.clip(np.ceil((self.t[ci + 1] + 0.5 * self.w) / dt).astype(np.int64) + _STENCIL, 0, m)
        else:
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
            r, states, r_exact = self.ratios_at(dt, idx, exact=True)
            gentle = self.rounds - r0 < gentle_rounds
            step = (GENTLE_POWER, GENTLE_STEP) if gentle else (1.0, LOWER_STEP)
            precise = PRECISE_WINDOWS and self.rounds - r0 < MAX_ROUNDS // 2 + gentle_rounds
            if not self.lower(idx * dt, r, 2 * dt, power=step[0], step=step[1],
                              exact=r_exact if precise else None):
                if full:
                    if self.centered:
                        self.timing.check_monotone()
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
