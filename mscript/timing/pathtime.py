"""Path-following, jerk-limited timing of one path (pure numpy).

The pieces, in the order :func:`mscript.timing.time_segment` uses them:

* :class:`QuinticPath` -- the geometric path ``q(s)``: the C2 cubic spline
  through the postures (clamped: at rest at both ends), stored as piecewise
  quintics so that, for a joint whose spline would leave its position limits
  (postures clipped at a limit by retargeting make the spline overshoot),
  the knots around the overshoot can be flattened (zero slope and
  curvature): the path still passes through every posture, stays C2 and
  inside the limits. Derivatives up to the third (the jerk needs ``q'''``).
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
* :class:`PathTimer` -- the loop: solve, check the four limits, lower the
  local bounds (``ds/dt`` and ``|d2s/dt2|`` on the grid points the failing
  window averages) and solve again until every check passes. Lowering is
  always towards a slower, feasible profile, so it terminates.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["QuinticPath", "reachability", "SmoothTiming", "PathTimer"]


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


#: Samples per interval when checking a path for position-limit overshoot.
_OVERSHOOT_SAMPLES = 24
#: An interval that rises above both its end postures and gets this close to
#: a limit (rad) has its knots flattened.
_OVERSHOOT_MARGIN = 1e-5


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
            lo = np.asarray(lo, float)
            hi = np.asarray(hi, float)
            # a joint far from its limits (compared with its largest step
            # between postures, which bounds the spline's excursions) cannot
            # reach them: only the others are checked
            step = np.abs(np.diff(q, axis=0)).max(axis=0) if len(q) > 1 else np.zeros(self.dof)
            room = np.minimum(q.min(axis=0) - lo, hi - q.max(axis=0))
            near = room < 2.0 * step + _OVERSHOOT_MARGIN
            if near.any():
                self._keep_inside(lo, hi, v, a, near)

    def _set(self, v, a):
        q = self._q
        self._c = _quintic_coefficients(self._h, q[:-1], v[:-1], a[:-1], q[1:], v[1:], a[1:])

    def _keep_inside(self, lo, hi, v0, a0, near):
        """Flatten knots until no interval leaves ``[lo, hi]``: first a knot gets
        zero slope and its curvature clipped to point away from the nearer
        limit; if its interval still overshoots, zero curvature too (then an
        interval between two such knots is monotone, so this ends)."""
        u = np.linspace(0.0, 1.0, _OVERSHOOT_SAMPLES + 1)[1:-1]
        q = self._q
        kmax = np.maximum(q[:-1], q[1:])
        kmin = np.minimum(q[:-1], q[1:])
        upper = (hi - q) < (q - lo)  # nearer the upper limit
        a_in = np.where(upper, np.minimum(a0, 0.0), np.maximum(a0, 0.0))
        level = np.zeros(q.shape, dtype=np.int8)
        first = True
        for _ in range(2 * len(q) + 2):
            vals = self._dense(u, near)  # (N, m, n_near)
            vmax = np.full((len(q) - 1, self.dof), -np.inf)
            vmin = np.full((len(q) - 1, self.dof), np.inf)
            vmax[:, near] = vals.max(axis=1)
            vmin[:, near] = vals.min(axis=1)
            if first:
                self.spline_overshoot = np.maximum(np.maximum(vmax - hi, lo - vmin).max(axis=0), 0.0)
                first = False
            bad = ((vmax > kmax) & (vmax > hi - _OVERSHOOT_MARGIN)) | \
                  ((vmin < kmin) & (vmin < lo + _OVERSHOOT_MARGIN))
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

    def _dense(self, u: np.ndarray, joints=None) -> np.ndarray:
        """Values at fractions ``u`` ``(m,)`` of every interval: ``(N, m, n)``
        (only the ``joints`` selected, if given)."""
        hl = self._h[:, None] * u[None, :]  # (N, m)
        c = self._c if joints is None else self._c[:, :, joints]
        out = c[:, 5][:, None, :]
        for k in range(4, -1, -1):
            out = out * hl[:, :, None] + c[:, k][:, None, :]
        return out

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self._s[0], self._s[-1]])

    @property
    def waypoints(self):
        return self._s, self._q

    def derivatives(self, s, orders=(0, 1, 2, 3)):
        """``[q^(k)(s) for k in orders]``, each ``(m, n)``."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        i = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._h) - 1)
        x = (s - self._s[i])[:, None]
        c = self._c[i]  # (m, 6, n)
        out = []
        for k in orders:
            # d^k/dx^k of sum c_p x^p
            r = np.zeros((len(s), self.dof))
            for p in range(5, k - 1, -1):
                coef = math.perm(p, k)
                r = r * x + coef * c[:, p]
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


def reachability(grid, d1, d2, v_max, a_lim, sd_cap, u_cap, cache: dict | None = None):
    """Time-optimal rest-to-rest ``x = sd^2`` at grid points.

    Args:
        grid: ``(N+1,)`` path parameters.
        d1, d2: ``(N+1, n)`` ``q'`` and ``q''`` at the grid points.
        v_max: ``(N+1, n)`` joint velocity limits per grid point.
        a_lim: ``(N+1, n)`` joint acceleration limits per grid point.
        sd_cap: ``(N+1,)`` bound on ``ds/dt`` per grid point.
        u_cap: ``(N+1,)`` bound on ``|d2s/dt2|`` on the interval starting there.
        cache: a dict kept between calls with the same ``grid``, ``d1``, ``d2``
            and ``a_lim`` (what depends only on them is computed once).

    The acceleration constraint on interval ``i`` (constant ``u``) is enforced
    at both its ends (toppra's "interpolation" discretization). Returns ``x``
    ``(N+1,)``, ``x[0] = x[N] = 0``.
    """
    ds = np.diff(grid)
    N = len(ds)
    with np.errstate(divide="ignore", invalid="ignore"):
        xv = np.min(np.where(np.abs(d1) > 0, (v_max / np.abs(d1)) ** 2, np.inf), axis=1)
    xmax = np.minimum(xv, sd_cap ** 2)
    if cache is not None and "K" in cache:
        K0, W0, xb, xpair = cache["K"], cache["W"], cache["xb"], cache["xpair"]
    else:
        K0, W0, xb, xpair = _acceleration_rows(ds, d1, d2, a_lim)
        if cache is not None:
            cache.update(K=K0, W=W0, xb=xb, xpair=xpair)
    # the u cap as one more row (k = 0): pairs with it bound x by (w + U) / |k|
    U = u_cap[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        xu = np.where(np.abs(K0) > 1e-12, (W0 + U[:, None]) / np.abs(K0), np.inf).min(axis=1)
    K = np.concatenate([K0, np.zeros((N, 1))], axis=1)
    W = np.concatenate([W0, U[:, None]], axis=1)
    xs = np.minimum(np.minimum(xmax[:-1], xb), np.minimum(xpair, xu))
    inv = 1.0 / (2 * ds)
    with np.errstate(divide="ignore", invalid="ignore"):
        c_pos = -inv[:, None] - K  # coefficient of x in: -x/(2ds) <= k x + w
        lim0 = np.where(c_pos > 1e-12, W / c_pos, np.inf).min(axis=1)
    xs = np.minimum(xs, lim0)
    xs = np.maximum(xs, 0.0)
    # backward pass: largest x_i from which x_{i+1} <= X_{i+1} is reachable:
    # -w + k x <= (X - x)/(2 ds)  ->  x <= (X inv + w) / (k + inv) for k + inv > 0
    C = K + inv[:, None]
    Cpos = C > 1e-12
    Cs = np.where(Cpos, C, 1.0)
    Wf = np.where(np.isfinite(W), W, 1e300)
    slope_b = np.where(Cpos, inv[:, None] / Cs, 0.0)
    icpt_b = np.where(Cpos, Wf / Cs, np.inf)
    x_next_max = np.concatenate([xs[1:], [0.0]])
    if cache is not None:
        if "bw" not in cache:
            # rows that can bind at all on the first (widest) ranges, the u cap
            # row left out: the later calls only narrow the ranges
            n0 = K0.shape[1]
            cache["bw"] = _envelope(slope_b[:, :n0], icpt_b[:, :n0], x_next_max)[:2]
            cache["fw"] = _envelope(K[:, :n0], Wf[:, :n0], xs)[:2]
        sb, cb = cache["bw"]
        sf, cf = cache["fw"]
        sb = np.concatenate([sb, slope_b[:, -1:]], axis=1)
        cb = np.concatenate([cb, icpt_b[:, -1:]], axis=1)
        sf = np.concatenate([sf, K[:, -1:]], axis=1)
        cf = np.concatenate([cf, Wf[:, -1:]], axis=1)
    else:
        sb, cb, sf, cf = slope_b, icpt_b, K, Wf
    X = _backward(sb, cb, xs, x_next_max, exact=False)
    x = _forward(sf, cf, X, 2 * ds, exact=False)
    # the passes above use only the rows that bind somewhere on a sample of
    # their range; verify every row, redo both passes exactly if one fails
    u = (x[1:] - x[:-1]) / (2 * ds)
    xi = x[:-1, None]
    tol = 1e-9 * (1.0 + np.abs(K * xi) + np.where(np.isfinite(W), W, 0.0))
    ok = np.all((u[:, None] <= K * xi + Wf + tol) & (u[:, None] >= K * xi - Wf - tol))
    if not ok:
        X = _backward(slope_b, icpt_b, xs, x_next_max, exact=True)
        x = _forward(K, Wf, X, 2 * ds, exact=True)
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


def _backward(slope, icpt, xs, x_next_max, exact: bool):
    N = len(xs)
    if not exact and slope.shape[1] > 16:
        slope, icpt, _ = _envelope(slope, icpt, x_next_max)
    X = [0.0] * (N + 1)
    Xn = 0.0
    xs_l = xs.tolist()
    if slope.shape[1] <= 16 and not exact:
        sl = slope.tolist()
        ic = icpt.tolist()
        for i in range(N - 1, -1, -1):
            m = xs_l[i]
            for a, b in zip(sl[i], ic[i]):
                v = a * Xn + b
                if v < m:
                    m = v
            Xn = m if m > 0.0 else 0.0
            X[i] = Xn
    else:
        for i in range(N - 1, -1, -1):
            m = min(xs_l[i], float(np.min(slope[i] * Xn + icpt[i])))
            Xn = m if m > 0.0 else 0.0
            X[i] = Xn
    return np.array(X)


def _forward(K, Wf, X, two_ds, exact: bool):
    N = len(two_ds)
    slope, icpt = K, Wf
    if not exact and slope.shape[1] > 16:
        slope, icpt, _ = _envelope(K, Wf, X[:-1])
    Xl = X.tolist()
    tds = two_ds.tolist()
    x = [0.0] * (N + 1)
    xc = 0.0
    if slope.shape[1] <= 16 and not exact:
        sl = slope.tolist()
        ic = icpt.tolist()
        for i in range(N):
            u_hi = math.inf
            for a, b in zip(sl[i], ic[i]):
                v = a * xc + b
                if v < u_hi:
                    u_hi = v
            xn = xc + tds[i] * u_hi
            if xn > Xl[i + 1]:
                xn = Xl[i + 1]
            if xn < 0.0:
                xn = 0.0
            x[i + 1] = xn
            xc = xn
    else:
        for i in range(N):
            u_hi = float(np.min(slope[i] * xc + icpt[i]))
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


#: Checks pass at this fraction of each limit in the planning loop (the rest
#: covers what the check rate can miss between its samples).
CHECK_TARGET = 0.995

#: Share of the jerk limit the path's own jerk (``q''' sd^3``) may take
#: before any check: the rest is left to the terms with ``sdd`` and ``sddd``.
JERK_SHARE = 0.9

#: Share of the jerk limit for the ``q' sddd`` term: ``|sdd|`` is bounded so
#: that a full swing of it over the window stays within it.
U_SHARE = 0.8

#: The speed caps are spread over this times half a window of path.
REACH_FACTOR = 0.3

#: The u cap is spread over this times half a window of path.
U_REACH_FACTOR = 2.0

#: Each round lowers a failing window by at least this factor.
LOWER_STEP = 0.97

#: Most rounds of lowering local bounds before giving up on this window and
#: slowing the whole path.
MAX_ROUNDS = 60


class PathTimer:
    """Solve, check, lower the local bounds, solve again.

    Args:
        path: a :class:`QuinticPath`.
        grid: ``(N+1,)`` grid of path parameters.
        v_max, a_max, j_max: ``(n,)`` hard joint limits.
        v_share, a_share: fractions of ``v_max`` / ``a_max`` the profile is
            planned with (the box filter averages, so a little headroom
            saves rounds).
        sd_cap: the tempo bound on ``ds/dt``.
        window: the box filter's width ``w``, seconds.
    """

    def __init__(self, path: QuinticPath, grid, v_max, a_max, j_max, *, v_share: float, a_share: float,
                 sd_cap: float, window: float):
        self.path = path
        self.grid = np.asarray(grid, float)
        self.v_max, self.a_max, self.j_max = (np.asarray(x, float) for x in (v_max, a_max, j_max))
        self.w = float(window)
        d1, d2 = path.derivatives(self.grid, (1, 2))
        self.d1, self.d2 = d1, d2
        n1 = len(self.grid)
        self._cache: dict = {}
        self.v_lim = np.tile(self.v_max * v_share, (n1, 1))
        self.a_lim = np.tile(self.a_max * a_share, (n1, 1))
        # speed caps: tempo, velocity limits, the path's own jerk (q3 sd^3 within
        # JERK_SHARE of the limit, q3 on both sides of a point)
        with np.errstate(divide="ignore"):
            sd_v = np.min(np.where(np.abs(d1) > 0, self.v_max * v_share / np.abs(d1), np.inf), axis=1)
        g0, g1 = self.grid[:-1], self.grid[1:]
        d3 = np.zeros(len(g0))
        for f in (1e-9, 0.25, 0.5, 0.75, 1 - 1e-9):  # q3 of a quintic varies within an interval
            sq = g0 + f * (g1 - g0)
            d3 = np.maximum(d3, np.max(np.abs(path.derivatives(sq, (3,))[0]) / self.j_max, axis=1))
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
        cap0 = np.minimum(cap0, float(sd_cap))
        self.sd_cap, self.u_cap = cap0, u0
        self.lowered = np.zeros(n1, dtype=bool)
        self.solve()
        for _ in range(2):
            lo_i, hi_i = self._reach()
            lo_u, hi_u = self._reach(U_REACH_FACTOR)
            self.sd_cap = _range_min(cap0, lo_i, hi_i)
            self.u_cap = _range_min(u0, lo_u, hi_u)
            self.solve()
        self.lowered = np.zeros(n1, dtype=bool)  # by the jerk checks
        self.rounds = 0
        self.solve()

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
        return other

    def solve(self) -> SmoothTiming:
        x = reachability(self.grid, self.d1, self.d2, self.v_lim, self.a_lim, self.sd_cap, self.u_cap,
                         self._cache)
        sd = np.sqrt(np.maximum(x, 0.0))
        t, u = const_accel_times(self.grid, sd)
        if not np.all(np.isfinite(t)):
            raise ArithmeticError("the profile stops on the path")
        self.x, self.sd, self.t, self.u = x, sd, t, u
        self.timing = SmoothTiming(self.grid, sd, t, u, self.w)
        return self.timing

    # -- checks

    def analytic(self, times):
        """``(q, qd, qdd, qddd)`` at output times, from the exact derivatives."""
        s, sd, sdd, sddd = self.timing.state(times)
        q, q1, q2, q3 = self.path.derivatives(s)
        sd_, sdd_, sddd_ = sd[:, None], sdd[:, None], sddd[:, None]
        qd = q1 * sd_
        qdd = q2 * sd_ ** 2 + q1 * sdd_
        qddd = q3 * sd_ ** 3 + 3 * q2 * sd_ * sdd_ + q1 * sddd_
        return q, qd, qdd, qddd

    def ratios_analytic(self, times):
        """Per time, the worst ``|value| / limit`` of velocity, acceleration, jerk: ``(3, m)``."""
        _, qd, qdd, qddd = self.analytic(times)
        return np.stack([np.max(np.abs(qd) / self.v_max, axis=1),
                         np.max(np.abs(qdd) / self.a_max, axis=1),
                         np.max(np.abs(qddd) / self.j_max, axis=1)])

    def ratios_sampled(self, dt: float):
        """Worst ratios of the samples at ``k * dt`` (reported states and finite
        differences, as :func:`mscript.timing.check_limits` sees them), each
        attributed to the time of its stencil's middle: ``(times, (3, m))``."""
        m = int(math.ceil(self.timing.duration / dt - 1e-9))
        times = np.arange(m + 1) * dt
        q, qd, qdd, _ = self.analytic(times)
        r = np.zeros((3, len(times)))
        r[0] = np.max(np.abs(qd) / self.v_max, axis=1)
        r[1] = np.max(np.abs(qdd) / self.a_max, axis=1)
        if len(q) >= 2:
            v1 = np.max(np.abs(np.diff(q, axis=0) / dt) / self.v_max, axis=1)
            r[0, :-1] = np.maximum(r[0, :-1], v1)
            a1 = np.max(np.abs(np.diff(qd, axis=0) / dt) / self.a_max, axis=1)
            r[1, :-1] = np.maximum(r[1, :-1], a1)
            j1 = np.max(np.abs(np.diff(qdd, axis=0) / dt) / self.j_max, axis=1)
            r[2, :-1] = np.maximum(r[2, :-1], j1)
        if len(q) >= 3:
            a2 = np.max(np.abs(np.diff(q, 2, axis=0) / dt ** 2) / self.a_max, axis=1)
            r[1, 1:-1] = np.maximum(r[1, 1:-1], a2)
        if len(q) >= 4:
            j3 = np.max(np.abs(np.diff(q, 3, axis=0) / dt ** 3) / self.j_max, axis=1)
            r[2, 1:-2] = np.maximum(r[2, 1:-2], j3)
        return times, r

    # -- lowering

    def lower(self, times, ratios, target: float, pad: float) -> bool:
        """Lower the bounds on the grid points under the windows of the failing
        samples; False if nothing fails."""
        bad = ratios > target
        cols = np.flatnonzero(bad.any(axis=0))
        if len(cols) == 0:
            return False
        tg = self.t
        n1 = len(tg)
        sd, u = self.sd, self.u
        u_pt = np.abs(np.concatenate([u, [0.0]]))
        u_pt = np.maximum(u_pt, np.abs(np.concatenate([[0.0], u])))
        f_sd = np.ones(n1)
        f_u = np.ones(n1)
        jerk = np.zeros(n1, dtype=bool)
        tt = times[cols]
        i0 = np.clip(np.searchsorted(tg, tt - self.w - pad, side="left") - 1, 0, n1 - 1)
        i1 = np.clip(np.searchsorted(tg, tt + pad, side="right"), 0, n1 - 1)
        rr = ratios[:, cols]
        for k in range(len(cols)):
            a, b = int(i0[k]), int(i1[k]) + 1
            rv, ra, rj = rr[0, k], rr[1, k], rr[2, k]
            fs, fu = 1.0, 1.0
            if rv > target:
                fs = min(fs, min(LOWER_STEP, target / rv))
            if ra > target:
                f = min(LOWER_STEP, target / ra)
                fs = min(fs, math.sqrt(f))
                fu = min(fu, f)
            if rj > target:
                f = min(LOWER_STEP, target / rj)
                fs = min(fs, f ** (1.0 / 3.0))
                fu = min(fu, f ** (2.0 / 3.0))
                jerk[a:b] = True
            f_sd[a:b] = np.minimum(f_sd[a:b], fs)
            f_u[a:b] = np.minimum(f_u[a:b], fu)
        touched = (f_sd < 1) | (f_u < 1)
        # lower the bound to the factor times what the profile uses there
        # (a bound that was not binding would otherwise not change anything)
        sd_use = sd
        new_sd = np.where(f_sd < 1, f_sd * sd_use, self.sd_cap)
        self.sd_cap = np.where(touched, np.minimum(self.sd_cap, np.maximum(new_sd, 1e-9)), self.sd_cap)
        new_u = np.where(f_u < 1, f_u * u_pt, self.u_cap)
        # only where the profile does accelerate: a cap of f * 0 would pin sd
        self.u_cap = np.where((f_u < 1) & (u_pt > 1e-6), np.minimum(self.u_cap, new_u), self.u_cap)
        self.lowered = self.lowered | jerk
        self.rounds += 1
        return True

    def refine_analytic(self, check_dt: float, target: float = CHECK_TARGET) -> None:
        for _ in range(MAX_ROUNDS):
            m = int(math.ceil(self.timing.duration / check_dt - 1e-9))
            times = np.arange(m + 1) * check_dt
            r = self.ratios_analytic(times)
            if not self.lower(times, r, target, check_dt):
                return
            self.solve()
        self._slow_all()

    def refine_sampled(self, dt: float, target: float = 1.0 - 1e-9) -> None:
        for _ in range(MAX_ROUNDS):
            times, r = self.ratios_sampled(dt)
            if not self.lower(times, r, target, 2 * dt):
                return
            self.solve()
        self._slow_all()

    def _slow_all(self) -> None:
        raise ArithmeticError(f"the limit checks still fail after {MAX_ROUNDS} rounds")
