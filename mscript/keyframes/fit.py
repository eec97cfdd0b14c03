r"""Fitted key postures: for chosen key frames, the key values of least RMS error within the max bound.

The clamped C2 cubic spline through key values ``y`` ``(K,)`` at key times
``x`` ``(K,)`` (zero slope at both ends: the timing stage's spline) is linear
in ``y``. Its space is the cubic B-splines on the knots ``x`` (ends of
multiplicity 4) with the first two and the last two coefficients equal (zero
end slopes): ``K`` coefficients ``b``. Every frame's value is a combination of
at most 4 consecutive coefficients (:class:`SplineBasis`, rows ``N``), and so
is every key value (rows ``T``: the spline at the key times, ``y = T b``). So
the normal equations of any weighted fit are banded (bandwidth 3): one LAPACK
banded Cholesky solve (``dpbsv``) per joint, O(frames + keys).

**The problem, per joint** (``d``: the dense angles, degrees):

    minimize   sum_f (N b - d)_f^2
    subject to lo_f <= (N b)_f <= hi_f   at every frame f
               klo <= (T b)_k <= khi     at every key k
               (T b)_0 = d_0, (T b)_last = d_last (``pin_ends``: the motion starts
               and ends where the demonstration does, so pieces still chain)

with ``lo_f = max(d_f - M, lower + m)``, ``hi_f = min(d_f + M, upper - m)``
and ``[klo, khi] = [lower + m, upper - m] ∩ [min d, max d]``
(:func:`mscript.keyframes.motion.fit_bounds`: ``M`` the max bound less
``FIT_MARGIN``, ``lower``/``upper`` the joint's position limits, ``m =
LIMIT_MARGIN``, so that the timing stage, which flattens the spline only where
it comes within 1e-5 rad of a limit, plays the fitted spline unchanged; the key
values stay in the range the demonstration covers). It is convex: least
squares under linear inequalities.

**How it is solved.** By a quadratic penalty ``mu/2 * sum (violation)^2``
(``mu = PENALTY = 1e3``) on every constraint, minimized by a damped
semi-smooth Newton (active-set) iteration. The penalized objective is
piecewise quadratic; on a set of violated constraints it is a weighted least
squares (weight ``1 + mu`` and target moved to the bound on those frames,
weight ``mu`` and target the bound on those keys): one banded solve. The
first solve is the plain least squares (the same matrix for every joint). A
violated frame then enters the set only at the peak of its run of violated
frames (the constrained optimum touches the bound at isolated frames; taking
whole runs overshoots), a frame in the set leaves it when it is no longer
violated, and each step is the best of ``STEPS`` along the Newton direction
(the full step when it descends). A joint is done when a full step leaves
its set unchanged (then it is the penalized optimum, by convexity), when no
step descends, or after ``NEWTON_ROUNDS``. A constraint the least squares
breaks by ``v`` is left broken by about ``v / mu`` (0.03 deg on the 63 s
clip); the margin ``FIT_MARGIN`` (0.05 deg) absorbs that, the key values are
clipped to their box at the end (that bound is exact), and the caller checks
the result on the played path. So this is the constrained optimum to about
``1 / mu`` of the violations, within the round cap, not a certified one
(``tests/test_keyframes.py`` compares it with SLSQP).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["SplineBasis", "spline_basis", "FitBounds", "fit_key_values", "PENALTY", "NEWTON_ROUNDS"]

#: Quadratic penalty weight on a violated constraint (relative to a frame's weight of 1).
PENALTY = 1e3
#: The penalty weights used in turn (a continuation, each level starting from the previous; one is enough).
PENALTIES = (PENALTY,)
#: deg: with a starting curve, the frames it brings this near a bound start in the violated set.
START_NEAR = 0.5
#: Largest number of active-set (semi-smooth Newton) rounds of one fit.
NEWTON_ROUNDS = 8



@dataclass(frozen=True, eq=False)
class SplineBasis:
    """The clamped cubic spline with knots at the key times, as banded rows.

    Attributes:
        K: number of keys (and of coefficients).
        start: ``(r,)`` first coefficient of each row.
        vals: ``(r, w)`` row values on coefficients ``start .. start + w - 1`` (``w = min(4, K)``).
    """

    K: int
    start: np.ndarray
    vals: np.ndarray

    def apply(self, b: np.ndarray) -> np.ndarray:
        """``(r, j)`` row values for coefficients ``b`` ``(K, j)``."""
        b = np.asarray(b, dtype=float)
        out = b.take(self.start, axis=0)
        out *= self.vals[:, :1]
        part = np.empty_like(out)
        for a in range(1, self.vals.shape[1]):
            np.multiply(b.take(self.start + a, axis=0), self.vals[:, a:a + 1], out=part)
            out += part
        return out


def spline_basis(x: np.ndarray, t: np.ndarray) -> SplineBasis:
    """The rows of the clamped C2 cubic spline through values at key times ``x`` ``(K,)`` (strictly
    increasing, ``K >= 2``), at times ``t`` ``(r,)`` inside ``[x[0], x[-1]]``: B-splines on the knots
    ``x`` (the ends of multiplicity 4), evaluated by de Boor's recurrence vectorized over the rows, with the
    first two and the last two coefficients merged (zero end slopes)."""
    x = np.asarray(x, dtype=float)
    t = np.clip(np.asarray(t, dtype=float), x[0], x[-1])
    K = len(x)
    tau = np.concatenate([[x[0]] * 3, x, [x[-1]] * 3])           # K + 6 knots, K + 2 B-splines
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, K - 2)
    mu = i + 3                                                    # knot span: tau[mu] <= t < tau[mu + 1]
    N = [np.ones_like(t)]
    left, right = [None], [None]
    for j in range(1, 4):
        left.append(t - tau[mu + 1 - j])
        right.append(tau[mu + j] - t)
        saved = np.zeros_like(t)
        new = []
        for r in range(j):
            temp = N[r] / (right[r + 1] + left[j - r])
            new.append(saved + right[r + 1] * temp)
            saved = left[j - r] * temp
        new.append(saved)
        N = new
    full = np.column_stack(N)                                      # B-splines mu - 3 .. mu = i .. i + 3
    reduced = np.clip(i[:, None] + np.arange(4)[None, :] - 1, 0, K - 1)
    w = min(4, K)
    start = np.clip(i - 1, 0, K - w)
    vals = np.zeros((len(t), w))
    off = reduced - start[:, None]
    rows = np.repeat(np.arange(len(t)), 4)
    np.add.at(vals, (rows, off.ravel()), full.ravel())
    return SplineBasis(K, start, vals)


def _pairs(basis: SplineBasis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every row's contributions to the banded Gram matrix: ``(diag (p,), col offset (p,), products (r, p))``
    for the ``p = w (w + 1) / 2`` coefficient pairs ``a <= b`` of a row (``band[b - a, start + a]``)."""
    w = basis.vals.shape[1]
    a, b = np.triu_indices(w)
    return b - a, a, basis.vals[:, a] * basis.vals[:, b]


def _band_add(band: np.ndarray, basis: SplineBasis, diag, off, prod, rows: np.ndarray, cols: np.ndarray,
              weight: np.ndarray) -> None:
    """``band[..., col] += weight * n_row n_row^T`` (lower banded form, ``band`` ``(w, K, j)``) for each
    (row, col) pair, in place."""
    if not len(rows):
        return
    w, K, c = band.shape
    flat = (diag[None, :] * K + basis.start[rows][:, None] + off[None, :]) * c + cols[:, None]
    band += np.bincount(flat.ravel(), (weight[:, None] * prod[rows]).ravel(), minlength=band.size).reshape(band.shape)


def _rhs_add(rhs: np.ndarray, basis: SplineBasis, rows: np.ndarray, cols: np.ndarray, g: np.ndarray) -> None:
    """``rhs[:, col] += g * n_row`` for each (row, col) pair, in place."""
    if not len(rows):
        return
    w = basis.vals.shape[1]
    flat = (basis.start[rows][:, None] + np.arange(w)[None, :]) * rhs.shape[1] + cols[:, None]
    rhs += np.bincount(flat.ravel(), (g[:, None] * basis.vals[rows]).ravel(), minlength=rhs.size).reshape(rhs.shape)


def _objective(val: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int, mu: float) -> np.ndarray:
    """The penalized objective per column for row values ``val`` ``(r, j)`` (frames first)."""
    e = val[:n] - d
    viol = np.maximum(val - hi, 0) + np.maximum(lo - val, 0)
    return 0.5 * (e * e).sum(axis=0) + 0.5 * mu * (viol * viol).sum(axis=0)


def _line_search(val, dval, d, lo, hi, n, mu, steps=None) -> np.ndarray:
    """The penalized objective ``(steps, j)`` at ``val + alpha dval`` for every ``alpha`` of :data:`STEPS`:
    the least-squares part in closed form (a quadratic in ``alpha``), the penalty only on the entries that
    can be violated somewhere on the segment."""
    steps = STEPS if steps is None else steps
    e, de = val[:n] - d, dval[:n]
    a = steps[:, None]
    out = 0.5 * (e * e).sum(0) + a * (e * de).sum(0) + 0.5 * a * a * (de * de).sum(0)
    end = val + dval
    r, c = np.nonzero((np.maximum(val, end) > hi) | (np.minimum(val, end) < lo))
    if len(r):
        v = val[r, c] + a * dval[r, c]                                    # (steps, entries)
        viol = np.maximum(v - hi[r, c], 0) + np.maximum(lo[r, c] - v, 0)
        J = val.shape[1]
        pen = np.bincount((c[None, :] + J * np.arange(len(steps))[:, None]).ravel(), (viol * viol).ravel(),
                          minlength=J * len(steps)).reshape(len(steps), J)
        out = out + 0.5 * mu * pen
    return out


#: Step lengths tried by the line search of each Newton round (the best is taken).
STEPS = np.array([1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.0])


@dataclass(frozen=True)
class FitBounds:
    """Bounds of one fit, degrees, per column (joint).

    Attributes:
        d: ``(n, j)`` dense angles at the frames.
        lo, hi: ``(n, j)`` frame bounds on the fitted curve.
        klo, khi: ``(j,)`` bounds on every key value.
        pin_ends: the first and last key values are the dense angles at their
            frames (the motion starts and ends where the demonstration does).
    """

    d: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    klo: np.ndarray
    khi: np.ndarray
    pin_ends: bool = True

    @cached_property
    def ehi(self) -> np.ndarray:
        """``(n, j)``: the bound on the error ``curve - d`` from above."""
        return self.hi - self.d

    @cached_property
    def elo(self) -> np.ndarray:
        """``(n, j)``: the bound on the error ``curve - d`` from below."""
        return self.lo - self.d


def fit_key_values(t: np.ndarray, keys: np.ndarray, fb: FitBounds, start: np.ndarray | None = None,
                   rounds: int | None = None):
    """The fitted key values (module docstring) at key frames ``keys`` ``(K,)`` of frames at ``t`` ``(n,)``.

    ``start``: ``(n, j)`` degrees, a curve near the answer (the current playback through nearby keys): the
    first Newton round then takes as violated the frames where it comes within :data:`START_NEAR` of a
    bound, which saves most of the rounds (the answer does not depend on it).

    ``rounds``: at most this many Newton rounds (default :data:`NEWTON_ROUNDS`).

    Returns ``(y, values)``: key values ``(K, j)`` (clipped to ``[klo, khi]``) and the fitted curve at
    every frame ``(n, j)`` (before that clipping, which moves it by at most the penalty's residual).
    """
    keys = np.asarray(keys, dtype=np.intp)
    n, J = fb.d.shape
    K = len(keys)
    basis = spline_basis(t[keys], np.concatenate([t, t[keys]]))
    lo = np.concatenate([fb.lo, np.broadcast_to(fb.klo, (K, J))])
    hi = np.concatenate([fb.hi, np.broadcast_to(fb.khi, (K, J))])
    if fb.pin_ends:                 # the first and last keys keep the dense postures (where the motion starts
        for r, k in ((n, keys[0]), (n + K - 1, keys[-1])):              # and ends, for what comes next)
            lo[r] = hi[r] = fb.d[k]
    diag, off, prod = _pairs(basis)
    w = basis.vals.shape[1]
    # the plain least squares: frames weighted 1, keys 0; one matrix for every joint
    band0 = np.zeros((w, K))
    rhs0 = np.zeros((K, J))
    st = basis.start[:n]                                   # nondecreasing over the frames (t increasing)
    seg = np.concatenate([[0], np.flatnonzero(np.diff(st)) + 1])
    su = st[seg]
    for p in range(len(diag)):
        band0[diag[p], su + off[p]] += np.add.reduceat(prod[:n, p], seg)
    for a in range(w):
        rhs0[su + a] += np.add.reduceat(basis.vals[:n, a, None] * fb.d, seg, axis=0)
    b = _solve(band0, rhs0)
    val = basis.apply(b)
    if start is not None:
        # the first round's violated set from the curve near the answer (a pseudo-value just past the bound)
        near_hi = np.concatenate([start > fb.hi - START_NEAR, np.zeros((K, J), dtype=bool)]) | (val > hi)
        near_lo = np.concatenate([start < fb.lo + START_NEAR, np.zeros((K, J), dtype=bool)]) | (val < lo)
        near_lo &= ~near_hi
    for mu in PENALTIES:
        warm = start is not None and mu == PENALTIES[0]
        f = np.full(J, np.inf) if warm else _objective(val, fb.d, lo, hi, n, mu)
        act_hi = np.zeros((n + K, J), dtype=bool)
        act_lo = np.zeros((n + K, J), dtype=bool)
        full_step = np.zeros(J, dtype=bool)
        live = np.arange(J)                                  # the columns not converged yet
        for rnd in range(NEWTON_ROUNDS if rounds is None else rounds):
            c = live
            if rnd == 0 and warm:
                new_hi, new_lo = near_hi[:, c], near_lo[:, c]
            else:
                old_hi, old_lo = (None, None) if rnd == 0 else (act_hi[:, c], act_lo[:, c])
                vc, hic, loc = (val, hi, lo) if len(c) == J else (val[:, c], hi[:, c], lo[:, c])   # all: no copies
                new_hi, new_lo = _grow(old_hi, vc - hic, n), _grow(old_lo, loc - vc, n)
            keep = (new_hi | new_lo).any(axis=0)
            if rnd > 0:
                # a full Newton step that leaves the violated set as it was is the minimizer (convexity)
                keep &= ~(full_step[c] & ~((new_hi != act_hi[:, c]) | (new_lo != act_lo[:, c])).any(axis=0))
            cols = c[keep]
            if not len(cols):
                break
            new_hi, new_lo = new_hi[:, keep], new_lo[:, keep]
            act_hi[:, cols], act_lo[:, cols] = new_hi, new_lo
            # the Newton step of the penalized objective on the violated set: a weighted least squares
            r_hi, c_hi = np.nonzero(new_hi)
            r_lo, c_lo = np.nonzero(new_lo)
            rows, cc = np.concatenate([r_hi, r_lo]), np.concatenate([c_hi, c_lo])
            bound = np.concatenate([hi[r_hi, cols[c_hi]], lo[r_lo, cols[c_lo]]])
            band = np.repeat(band0[:, :, None], len(cols), axis=2)
            rhs = rhs0[:, cols].copy()
            _band_add(band, basis, diag, off, prod, rows, cc, np.full(len(rows), mu))
            _rhs_add(rhs, basis, rows, cc, mu * bound)
            step = np.empty((K, len(cols)))
            for k in range(len(cols)):
                step[:, k] = _solve(band[:, :, k], rhs[:, k:k + 1])[:, 0] - b[:, cols[k]]
            dval = basis.apply(step)
            if len(cols) == J:                                  # every column (the first round): no copies
                vc, dc, loc, hic = val, fb.d, lo, hi
            else:
                vc, dc, loc, hic = val[:, cols], fb.d[:, cols], lo[:, cols], hi[:, cols]
            ft = _line_search(vc, dval, dc, loc, hic, n, mu)                # (steps, cols)
            # the full step where it descends, else the best of the shorter ones
            best = np.where(ft[0] <= f[cols], 0, np.argmin(ft, axis=0))
            alpha = STEPS[best]
            fnew = ft[best, np.arange(len(cols))]
            b[:, cols] += alpha * step
            val[:, cols] += alpha * dval
            f[cols] = fnew
            full_step[cols] = alpha == 1.0
            live = cols[alpha > 0]                              # no step length descends: as good as it gets
    y = np.clip(val[n:], fb.klo, fb.khi)
    if fb.pin_ends:
        y[0], y[-1] = fb.d[keys[0]], fb.d[keys[-1]]
    return y, val[:n]


def _grow(prev: np.ndarray | None, over: np.ndarray, n: int) -> np.ndarray:
    """The next violated set for one side: ``over`` ``(r, j)`` is the amount by which each row passes its
    bound (frames first, then keys). The rows of ``prev`` still over it stay; of the frames over it that
    were not in the set, only the peaks of each run join (the constrained optimum touches its bound at
    isolated frames, and taking whole runs makes the Newton step overshoot); keys over it all join."""
    v = over > 0
    fr = v[:n]
    a = np.where(fr, over[:n], -np.inf)
    # a peak: at least its predecessor and above its successor (-inf beyond the ends: the first frame
    # passes the first test, the last one the second where it is over the bound)
    peak = fr.copy()
    peak[1:] &= a[1:] >= a[:-1]
    peak[:-1] &= a[:-1] > a[1:]
    new = np.concatenate([peak, v[n:]])
    return new if prev is None else (prev & v) | new


def _solve(band: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the symmetric positive definite banded system (lower form ``(w, K)``) for ``rhs`` ``(K, c)``."""
    from scipy.linalg.lapack import dpbsv

    _, x, info = dpbsv(band, rhs, lower=1)
    if info != 0:                      # cannot happen: every key interval holds frames (weight >= 1)
        raise ArithmeticError(f"banded fit failed (LAPACK dpbsv info {info})")
    return x
