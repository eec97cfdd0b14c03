"""Compiled (numba) kernels of the arm IK and of the bounded path's QP.

* chain forward kinematics and point Jacobians (:class:`mscript.retarget.ik._Chain`'s numpy
  arithmetic, per frame), the residual and Jacobian with the keep-out rows
  (:meth:`~mscript.retarget.ik.ArmProblem.augmented`) for many frames
  (:func:`linearize_rows`), control point clearances (:func:`min_clearance`);
* Levenberg-Marquardt polishing from many starts (:func:`polish_rows`: the multi-start
  searches and the keep-out re-solve) and the ideal path's sequential per-frame loop
  (:func:`ideal_run`);
* the interior-point iterations of :func:`mscript.retarget.bounded.bounded_qp`
  (:func:`interior_point`), each Newton step a banded ``L D L^T`` solve.

The same algorithms as the numpy / Pinocchio / LAPACK code they replace, equal to round-off
(sums in another order, an ``L D L^T`` instead of a Cholesky factor): the work per frame is
a few hundred flops on 4-7 joint chains, far below what one numpy call costs, the ideal path
is sequential over frames, and LAPACK's band factorization calls BLAS once per column. The
rounding differences are not bit-identical to retarget-9 (hence retarget-10): on long clips
they are amplified by the solver's discrete decisions (accept / reject, stopping tests) to
~1e-5 rad (docs/retargeting.md, "Speed, retarget-10").

Imported only when something is solved (a cached run never imports numba); ``cache=True``
keeps the machine code in numba's cache (``__pycache__`` beside this file, or
``$NUMBA_CACHE_DIR``), so the compilation (~17 s) happens once per install.

A chain is the tuple ``(parent, rot0, rot0 K, rot0 K^2, [pos0, rot0 axis], frame_joint,
frame_pos, supports)`` of :attr:`mscript.retarget.ik._Chain.arrays`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np


def _compiled_before() -> bool:
    """Whether numba's cache already holds this module's machine code (an index
    file beside it, or under ``$NUMBA_CACHE_DIR``)."""
    places = [Path(__file__).with_name("__pycache__")]
    if os.environ.get("NUMBA_CACHE_DIR"):
        places.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    return any(next(p.rglob("_jit.*.nbi"), None) is not None for p in places if p.is_dir())


if sys.stderr is not None and sys.stderr.isatty() and not _compiled_before():
    # the first solve after an install: say why it takes a while (on a terminal, like the progress bars)
    print("mscript: compiling the retargeting kernels (once per install, about 20 s)", file=sys.stderr)

from numba import njit  # noqa: E402 - after the notice, which must come before the wait

__all__ = ["ideal_run", "polish_rows", "linearize_rows", "kinematics", "min_clearance", "interior_point", "apply_g"]


@njit(cache=True, nogil=True)
def _placements(ch, q, R, P, W, pos):
    """Joint rotations ``R`` ``(k+1, 3, 3)``, origins ``P`` and world axes ``W`` ``(k+1, 3)``
    and frame positions ``pos`` ``(F, 3)`` for angles ``q`` ``(k,)`` (into the workspaces)."""
    parent, rot0, rk, rkk, pa, frame_joint, frame_pos, supports = ch
    k = q.shape[0]
    for a in range(3):
        for b in range(3):
            R[0, a, b] = 1.0 if a == b else 0.0
        P[0, a] = 0.0
        W[0, a] = 0.0
    local = np.empty((3, 3))
    for j in range(1, k + 1):
        p = parent[j]
        s = np.sin(q[j - 1])
        c = 1.0 - np.cos(q[j - 1])
        for a in range(3):
            for b in range(3):
                local[a, b] = rot0[j, a, b] + s * rk[j, a, b] + c * rkk[j, a, b]
        for a in range(3):
            for b in range(3):
                R[j, a, b] = R[p, a, 0] * local[0, b] + R[p, a, 1] * local[1, b] + R[p, a, 2] * local[2, b]
            P[j, a] = P[p, a] + (R[p, a, 0] * pa[j, 0, 0] + R[p, a, 1] * pa[j, 1, 0] + R[p, a, 2] * pa[j, 2, 0])
            W[j, a] = R[p, a, 0] * pa[j, 0, 1] + R[p, a, 1] * pa[j, 1, 1] + R[p, a, 2] * pa[j, 2, 1]
    for f in range(frame_joint.shape[0]):
        j = frame_joint[f]
        for a in range(3):
            pos[f, a] = P[j, a] + (R[j, a, 0] * frame_pos[f, 0] + R[j, a, 1] * frame_pos[f, 1]
                                   + R[j, a, 2] * frame_pos[f, 2])


@njit(cache=True, nogil=True)
def _jacobian(ch, f, P, W, pf, scale, out, row):
    """Rows ``row:row+3`` of ``out`` = ``scale`` x the linear Jacobian (LOCAL_WORLD_ALIGNED) of
    a point ``pf`` ``(3,)`` on frame ``f``'s joint: column i is ``w_i x (p - o_i)`` where
    joint i supports frame f."""
    supports = ch[7]
    k = out.shape[1]
    for i in range(k):
        if supports[f, i + 1]:
            r0 = pf[0] - P[i + 1, 0]
            r1 = pf[1] - P[i + 1, 1]
            r2 = pf[2] - P[i + 1, 2]
            w0, w1, w2 = W[i + 1, 0], W[i + 1, 1], W[i + 1, 2]
            out[row, i] = (w1 * r2 - w2 * r1) * scale
            out[row + 1, i] = (w2 * r0 - w0 * r2) * scale
            out[row + 2, i] = (w0 * r1 - w1 * r0) * scale
        else:
            out[row, i] = 0.0
            out[row + 1, i] = 0.0
            out[row + 2, i] = 0.0


@njit(cache=True, nogil=True)
def kinematics(ch, q, pos_out):
    """``pos_out`` ``(m, F, 3)``: frame positions for ``(m, k)`` angles ``q``."""
    k = q.shape[1]
    R = np.empty((k + 1, 3, 3))
    P = np.empty((k + 1, 3))
    W = np.empty((k + 1, 3))
    for t in range(q.shape[0]):
        _placements(ch, q[t], R, P, W, pos_out[t])


@njit(cache=True, nogil=True)
def _chol_solve(A, b, x):
    """``x = A^-1 b`` for a small symmetric positive definite ``A`` (Cholesky, in place on
    ``A``); False if ``A`` is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for i in range(j):
            d -= A[j, i] * A[j, i]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for m in range(j):
                v -= A[i, m] * A[j, m]
            A[i, j] = v / d
    for i in range(n):
        v = b[i]
        for m in range(i):
            v -= A[i, m] * x[m]
        x[i] = v / A[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for m in range(i + 1, n):
            v -= A[m, i] * x[m]
        x[i] = v / A[i, i]
    return True


@njit(cache=True, nogil=True)
def _rows(ch, q, pt, et, length, we, ko, va, ab, den, within, force, use_force, r, J, pos, R, P, W, known, pq, jc):
    """One frame's residual ``r`` ``(R,)`` and Jacobian ``J`` ``(R, k)`` (wrist, elbow and, where
    ``ko`` holds control points, the one-sided keep-out rows), and its points ``pos``
    ``(F, 3)`` (unless ``known``: then ``pos`` holds them already and the kinematics only
    serve the Jacobians): :meth:`~mscript.retarget.ik.ArmProblem.augmented`. ``pq`` ``(F, 3)``,
    ``jc`` ``(3, k)``: workspaces."""
    cp_off, vrad, wk = ko
    npts = cp_off.shape[0]
    F = 3 + npts
    _placements(ch, q, R, P, W, pq)
    if not known:
        for f in range(F):
            for a in range(3):
                pos[f, a] = pq[f, a]
    for a in range(3):
        r[a] = (pt[a] - pos[2, a]) / length
        r[3 + a] = (et[a] - pos[1, a]) * we
    _jacobian(ch, 2, P, W, pq[2], 1.0, J, 0)
    for a in range(3):
        for i in range(J.shape[1]):
            J[a, i] /= length
    _jacobian(ch, 1, P, W, pq[1], we, J, 3)
    if npts == 0:
        return
    V = va.shape[0]
    for p in range(npts):
        best = np.inf
        bj = 0
        bd = 0.0
        b0 = b1 = b2 = 0.0
        for v in range(V):
            d0 = pos[3 + p, 0] - va[v, 0]
            d1 = pos[3 + p, 1] - va[v, 1]
            d2 = pos[3 + p, 2] - va[v, 2]
            sc = (d0 * ab[v, 0] + d1 * ab[v, 1] + d2 * ab[v, 2]) / den[v]
            sc = min(max(sc, 0.0), 1.0)
            d0 -= sc * ab[v, 0]
            d1 -= sc * ab[v, 1]
            d2 -= sc * ab[v, 2]
            sq = d0 * d0 + d1 * d1 + d2 * d2
            reach = best + (vrad[v] + cp_off[p])         # only a point closer than this can win
            if reach > 0.0 and sq > reach * reach * (1.0 + 1e-9):
                continue                                 # (exactly the same winner, no square root)
            dist = np.sqrt(sq)
            c = dist - (vrad[v] + cp_off[p])
            if c < best:
                best, bj, bd, b0, b1, b2 = c, v, dist, d0, d1, d2
        on = best < within or (use_force and force[p])
        if on:
            r[6 + p] = -wk * best
            m = max(bd, 1e-12)
            n0, n1, n2 = b0 / m, b1 / m, b2 / m
            _jacobian(ch, 3 + p, P, W, pq[3 + p], 1.0, jc, 0)
            for i in range(J.shape[1]):
                J[6 + p, i] = wk * (n0 * jc[0, i] + n1 * jc[1, i] + n2 * jc[2, i])
        else:
            r[6 + p] = 0.0
            for i in range(J.shape[1]):
                J[6 + p, i] = 0.0


@njit(cache=True, nogil=True)
def linearize_rows(ch, q, frames, wrist, elbow_pts, length, we, ko, segs, per_frame, within, force, use_force,
                   r, J, pts, want_pts, known, use_known):
    """:func:`~mscript.retarget.ik._linearize` over ``frames``: ``r`` ``(n, R)``, ``J``
    ``(n, R, k)``, ``pts`` ``(n, F, 3)`` (if ``want_pts``) at those rows; ``segs``
    ``(va, ab, den)``: ``(1, V, 3)`` x 2 and ``(1, V)`` (the same for every frame), or with
    ``per_frame`` ``(n, V, 3)`` x 2 and ``(n, V)``; ``known`` ``(n, F, 3)``: the frames' points when ``use_known``."""
    va, ab, den = segs
    k = q.shape[1]
    R = np.empty((k + 1, 3, 3))
    P = np.empty((k + 1, 3))
    W = np.empty((k + 1, 3))
    F = 3 + ko[0].shape[0]
    pos = np.empty((F, 3))
    pq = np.empty((F, 3))
    jc = np.empty((3, k))
    for i in range(frames.shape[0]):
        t = frames[i]
        if use_known:
            for f in range(F):
                for a in range(3):
                    pos[f, a] = known[t, f, a]
        v = t if per_frame else 0
        _rows(ch, q[t], wrist[t], elbow_pts[t], length, we, ko, va[v], ab[v], den[v], within,
              force[t if use_force else 0], use_force, r[t], J[t], pos, R, P, W, use_known, pq, jc)
        if want_pts:
            for f in range(F):
                for a in range(3):
                    pts[t, f, a] = pos[f, a]


@njit(cache=True, nogil=True)
def min_clearance(pts, frames, ko, segs, per_frame, out):
    """``out[i]``: the smallest clearance (metres, margin subtracted) of frame ``frames[i]``'s
    control points ``pts[t, 3:]`` (``(n, F, 3)``) to the keep-out segments (``segs`` as in
    :func:`linearize_rows`): :func:`mscript.retarget.ik._min_clearance`."""
    va, ab, den = segs
    cp_off, vrad, wk = ko
    for i in range(frames.shape[0]):
        t = frames[i]
        v = t if per_frame else 0
        best = np.inf
        for p in range(cp_off.shape[0]):
            for u in range(va.shape[1]):
                d0 = pts[t, 3 + p, 0] - va[v, u, 0]
                d1 = pts[t, 3 + p, 1] - va[v, u, 1]
                d2 = pts[t, 3 + p, 2] - va[v, u, 2]
                sc = (d0 * ab[v, u, 0] + d1 * ab[v, u, 1] + d2 * ab[v, u, 2]) / den[v, u]
                sc = min(max(sc, 0.0), 1.0)
                d0 -= sc * ab[v, u, 0]
                d1 -= sc * ab[v, u, 1]
                d2 -= sc * ab[v, u, 2]
                c = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - (vrad[u] + cp_off[p])
                if c < best:
                    best = c
        out[i] = best


@njit(cache=True, nogil=True)
def _polish_one(ch, q0, pt, et, length, we, ko, va, ab, den, lo, hi, lam0, iterations, q_out):
    """:func:`~mscript.retarget.ik._polish` from ``q0``: Levenberg-Marquardt with accept/reject,
    clipped to ``lo``/``hi``, on the residual with the keep-out rows; ``q_out`` gets the
    posture, returns its cost."""
    k = q0.shape[0]
    nr = 6 + ko[0].shape[0]
    R = np.empty((k + 1, 3, 3))
    P = np.empty((k + 1, 3))
    W = np.empty((k + 1, 3))
    pos = np.empty((3 + ko[0].shape[0], 3))
    force = np.zeros(ko[0].shape[0], dtype=np.bool_)
    pq = np.empty((3 + ko[0].shape[0], 3))
    jc = np.empty((3, k))
    r = np.empty(nr)
    J = np.empty((nr, k))
    r2 = np.empty(nr)
    J2 = np.empty((nr, k))
    q = q0.copy()
    cand = np.empty(k)
    A = np.empty((k, k))
    g = np.empty(k)
    step = np.empty(k)
    _rows(ch, q, pt, et, length, we, ko, va, ab, den, 0.0, force, False, r, J, pos, R, P, W, False, pq, jc)
    cost = 0.0
    for i in range(nr):
        cost += r[i] * r[i]
    lam = lam0
    for _ in range(iterations):
        for a in range(k):
            for b in range(k):
                v = 0.0
                for i in range(nr):
                    v += J[i, a] * J[i, b]
                A[a, b] = v + lam if a == b else v
            v = 0.0
            for i in range(nr):
                v += J[i, a] * r[i]
            g[a] = v
        if not _chol_solve(A, g, step):
            break
        for a in range(k):
            cand[a] = min(max(q[a] + step[a], lo[a]), hi[a])
        _rows(ch, cand, pt, et, length, we, ko, va, ab, den, 0.0, force, False, r2, J2, pos, R, P, W, False, pq, jc)
        c2 = 0.0
        for i in range(nr):
            c2 += r2[i] * r2[i]
        if c2 < cost:
            done = cost - c2 < 1e-10
            q[:] = cand
            r[:] = r2
            J[:, :] = J2
            cost = c2
            lam = max(lam * 0.3, 1e-7)
            if done:
                break
        else:
            lam *= 10.0
            if lam > 1e3:
                break
    q_out[:] = q
    return cost


@njit(cache=True, nogil=True)
def polish_rows(ch, q, wrist, elbow_pts, length, we, ko, segs, per_frame, lo, hi, lam0, iterations, q_out,
                cost_out):
    """:func:`_polish_one` for each row of ``q`` ``(m, k)`` (targets ``(m, 3)``; ``segs`` as in
    :func:`linearize_rows`)."""
    va, ab, den = segs
    for i in range(q.shape[0]):
        if per_frame:                                 # (row i's segments)
            cost_out[i] = _polish_one(ch, q[i], wrist[i], elbow_pts[i], length, we, ko, va[i], ab[i], den[i],
                                      lo, hi, lam0, iterations, q_out[i])
        else:
            cost_out[i] = _polish_one(ch, q[i], wrist[i], elbow_pts[i], length, we, ko, va[0], ab[0], den[0],
                                      lo, hi, lam0, iterations, q_out[i])


@njit(cache=True, nogil=True)
def ideal_run(ch, wrist, elbow_pts, lower, upper, standing, inv_len, we, rho, sigma, lam, iterations, tol,
              threshold, t0, t1, next_search, ideal, ideal_prev, out, Js, rs):
    """The per-frame loop of :func:`~mscript.retarget.ik._ideal_arm` over frames ``t0 .. t1-1``
    (``ideal``, ``ideal_prev`` ``(k,)``: the last two frames' postures, updated in place;
    ``out``, ``Js``, ``rs`` filled). Stops early at a frame whose cost exceeds ``threshold``
    at or after ``next_search`` (a search is due: the caller does it); returns
    ``(frame reached, its cost)``, with ``out[frame]`` its posture, not yet committed."""
    k = lower.shape[0]
    R = np.empty((k + 1, 3, 3))
    P = np.empty((k + 1, 3))
    W = np.empty((k + 1, 3))
    F = ch[5].shape[0]
    pos = np.empty((F, 3))
    J = np.empty((6, k))
    r = np.empty(6)
    A = np.empty((k, k))
    rhs = np.empty(k)
    dq = np.empty(k)
    qi = np.empty(k)
    q0 = np.empty(k)
    pull = np.empty(k)
    lam_d = lam + rho + sigma
    rho_sigma = rho + sigma
    for t in range(t0, t1):
        for a in range(k):
            qi[a] = min(max(ideal[a] + ideal[a] - ideal_prev[a], lower[a]), upper[a])
            pull[a] = rho * ideal[a] + sigma * standing[a]
        cost = 0.0
        for a in range(k):
            q0[a] = qi[a]
        for _ in range(iterations):
            for a in range(k):
                q0[a] = qi[a]
            _placements(ch, qi, R, P, W, pos)
            _jacobian(ch, 2, P, W, pos[2], inv_len, J, 0)
            _jacobian(ch, 1, P, W, pos[1], we, J, 3)
            for a in range(3):
                r[a] = (wrist[t, a] - pos[2, a]) * inv_len
                r[3 + a] = (elbow_pts[t, a] - pos[1, a]) * we
            cost = 0.0
            for i in range(6):
                cost += r[i] * r[i]
            for a in range(k):
                v = 0.0
                for i in range(6):
                    v += J[i, a] * r[i]
                rhs[a] = v + (pull[a] - rho_sigma * qi[a])
                for b in range(k):
                    v = 0.0
                    for i in range(6):
                        v += J[i, a] * J[i, b]
                    A[a, b] = v + lam_d if a == b else v
            if not _chol_solve(A, rhs, dq):
                for a in range(k):                             # (cannot happen: A is positive definite)
                    dq[a] = 0.0
            big = 0.0
            for a in range(k):
                qi[a] = min(max(qi[a] + dq[a], lower[a]), upper[a])
                big = max(big, abs(dq[a]))
            if big < tol:
                break
        for i in range(6):
            v = 0.0
            for a in range(k):
                Js[t, i, a] = J[i, a]
                v += J[i, a] * (qi[a] - q0[a])
            rs[t, i] = r[i] - v
        for a in range(k):
            out[t, a] = qi[a]
        if cost > threshold and t >= next_search:
            return t, cost
        for a in range(k):
            ideal_prev[a] = ideal[a]
            ideal[a] = qi[a]
    return t1, 0.0


# --------------------------------------------------------------------------- the bounded QP


@njit(cache=True, nogil=True)
def _band_ldl(B, bw, u):
    """In place: ``A = L D L^T`` of the symmetric band matrix ``B`` ``(N, bw + 1)``
    (``B[j, o] = A[j + o, j]``, LAPACK's lower band storage transposed): ``B[j, o]`` becomes
    ``L[j + o, j]`` (unit diagonal) and ``B[j, 0]`` ``1 / D[j]``; False if ``A`` is not
    positive definite. ``u`` ``(bw + 1,)``: workspace. (No square roots, and no division in
    the solves' sequential chains: :func:`_band_solve`.)"""
    N = B.shape[0]
    for j in range(N):
        dj = B[j, 0]
        if not dj > 0.0:
            return False
        inv = 1.0 / dj
        B[j, 0] = inv
        kn = min(bw, N - 1 - j)
        for o in range(1, kn + 1):
            u[o] = B[j, o]
            B[j, o] = u[o] * inv
        for a in range(1, kn + 1):
            la = B[j, a]
            if la != 0.0:
                for b in range(a, kn + 1):
                    B[j + a, b - a] -= la * u[b]
    return True


@njit(cache=True, nogil=True)
def _band_solve(L, bw, x):
    """In place ``x <- A^-1 x`` for :func:`_band_ldl`'s factors."""
    N = L.shape[0]
    for j in range(N):
        v = x[j]
        kn = min(bw, N - 1 - j)
        for o in range(1, kn + 1):
            x[j + o] -= L[j, o] * v
    for j in range(N):
        x[j] *= L[j, 0]
    for j in range(N - 1, -1, -1):
        v = x[j]
        kn = min(bw, N - 1 - j)
        for o in range(1, kn + 1):
            v -= L[j, o] * x[j + o]
        x[j] = v


@njit(cache=True, nogil=True)
def _g(v, n, k, A, act, out):
    """``out = G v`` (flat, ``[D v; -D v; v; -v; A v]``) for flat ``(n k,)`` ``v``."""
    P = (n - 1) * k
    N = n * k
    for i in range(P):
        e = v[i + k] - v[i]
        out[i] = e
        out[P + i] = -e
    o = 2 * P
    for i in range(N):
        out[o + i] = v[i]
        out[o + N + i] = -v[i]
    o = 2 * P + 2 * N
    mr = A.shape[1]
    for a in range(act.shape[0]):
        t = act[a]
        for m in range(mr):
            acc = 0.0
            for j in range(k):
                acc += A[a, m, j] * v[t * k + j]
            out[o + a * mr + m] = acc


@njit(cache=True, nogil=True)
def _gt(t_, n, k, A, act, out):
    """``out = G^T t`` (flat ``(n k,)``) for flat ``t``."""
    P = (n - 1) * k
    N = n * k
    o = 2 * P
    for i in range(N):
        out[i] = t_[o + i] - t_[o + N + i]
    for i in range(P):
        w = t_[i] - t_[P + i]
        out[i + k] += w
        out[i] -= w
    o = 2 * P + 2 * N
    mr = A.shape[1]
    for a in range(act.shape[0]):
        t = act[a]
        for j in range(k):
            acc = 0.0
            for m in range(mr):
                acc += A[a, m, j] * t_[o + a * mr + m]
            out[t * k + j] += acc


@njit(cache=True, nogil=True)
def _ratio(s, ds):
    """``max(0, max(-ds / s))`` (``s > 0``), four running maxima. A NaN in ``ds`` is skipped
    here: the caller's finiteness test of ``ds . dz`` catches it."""
    m0 = m1 = m2 = m3 = 0.0
    n4 = s.shape[0] - s.shape[0] % 4
    for i in range(0, n4, 4):
        q0 = -ds[i] / s[i]
        q1 = -ds[i + 1] / s[i + 1]
        q2 = -ds[i + 2] / s[i + 2]
        q3 = -ds[i + 3] / s[i + 3]
        m0 = q0 if q0 > m0 else m0
        m1 = q1 if q1 > m1 else m1
        m2 = q2 if q2 > m2 else m2
        m3 = q3 if q3 > m3 else m3
    for i in range(n4, s.shape[0]):
        q0 = -ds[i] / s[i]
        m0 = q0 if q0 > m0 else m0
    return max(max(m0, m1), max(m2, m3))


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _dotv(a, b):
    """``a . b`` (summed in any order: vectorized)."""
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@njit(cache=True, nogil=True)
def _absmax(a):
    """``max |a|`` (0 for an empty ``a``), four running maxima (no loop-carried select chain)."""
    m0 = m1 = m2 = m3 = 0.0
    n4 = a.shape[0] - a.shape[0] % 4
    for i in range(0, n4, 4):
        v0, v1, v2, v3 = abs(a[i]), abs(a[i + 1]), abs(a[i + 2]), abs(a[i + 3])
        m0 = v0 if v0 > m0 else m0
        m1 = v1 if v1 > m1 else m1
        m2 = v2 if v2 > m2 else m2
        m3 = v3 if v3 > m3 else m3
    for i in range(n4, a.shape[0]):
        v0 = abs(a[i])
        m0 = v0 if v0 > m0 else m0
    return max(max(m0, m1), max(m2, m3))


@njit(cache=True, nogil=True)
def _step_of(r):
    """The largest ``a <= 1`` with ``s + a ds >= 0`` for ``r`` = :func:`_ratio` (NaN stays NaN)."""
    return 1.0 if r <= 1.0 else 1.0 / r


@njit(cache=True, nogil=True)
def _newton_tail(dx, n, k, A, act, nrp, nrc, wv, ds, dz):
    """``ds = nrp - G dx``, ``dz = nrc - W ds`` (into ``ds``, ``dz``), ``G dx`` formed on the fly."""
    P = (n - 1) * k
    N = n * k
    for i in range(P):
        e = dx[i + k] - dx[i]
        v = nrp[i] - e
        ds[i] = v
        dz[i] = nrc[i] - wv[i] * v
        v = nrp[P + i] + e
        ds[P + i] = v
        dz[P + i] = nrc[P + i] - wv[P + i] * v
    o = 2 * P
    for i in range(N):
        e = dx[i]
        v = nrp[o + i] - e
        ds[o + i] = v
        dz[o + i] = nrc[o + i] - wv[o + i] * v
        v = nrp[o + N + i] + e
        ds[o + N + i] = v
        dz[o + N + i] = nrc[o + N + i] - wv[o + N + i] * v
    o = 2 * P + 2 * N
    mr = A.shape[1]
    for a in range(act.shape[0]):
        t = act[a]
        for m in range(mr):
            acc = 0.0
            for j in range(k):
                acc += A[a, m, j] * dx[t * k + j]
            r = o + a * mr + m
            v = nrp[r] - acc
            ds[r] = v
            dz[r] = nrc[r] - wv[r] * v


@njit(cache=True, nogil=True)
def _gt_rhs(n, k, A, act, wv, nrp, nrc, rd, out):
    """``out = G^T (W nrp - nrc) - rd``, the Newton right-hand side, without forming the
    ``(M,)`` vector."""
    P = (n - 1) * k
    N = n * k
    o = 2 * P
    for i in range(N):
        out[i] = ((wv[o + i] * nrp[o + i] - nrc[o + i]) - (wv[o + N + i] * nrp[o + N + i] - nrc[o + N + i]))
    for i in range(P):
        w = (wv[i] * nrp[i] - nrc[i]) - (wv[P + i] * nrp[P + i] - nrc[P + i])
        out[i + k] += w
        out[i] -= w
    o = 2 * P + 2 * N
    mr = A.shape[1]
    for a in range(act.shape[0]):
        t = act[a]
        for j in range(k):
            acc = 0.0
            for m in range(mr):
                r = o + a * mr + m
                acc += A[a, m, j] * (wv[r] * nrp[r] - nrc[r])
            out[t * k + j] += acc
    for i in range(N):
        out[i] -= rd[i]


@njit(cache=True, nogil=True)
def interior_point(base, bw, n, k, g, h, A, act, d, s, z, tol, max_iter, step_tol):
    """The Mehrotra predictor-corrector iterations of
    :func:`mscript.retarget.bounded.bounded_qp` (flat ``d`` ``(n k,)``, slacks ``s`` and
    multipliers ``z`` ``(M,)``, updated in place): ``base`` ``(n k, bw + 1)`` is ``H`` (+ the
    smoothing) in transposed lower band storage, ``g`` the linear term, ``h`` the constraints'
    right-hand sides ``[step+, step-, upper, lower, rows]``, ``A`` ``(na, m, k)`` the rows of
    frames ``act`` ``(na,)``. Each Newton step is one banded ``L D L^T`` solve. Returns the
    number of iterations."""
    N = n * k
    M = h.shape[0]
    P = (n - 1) * k
    o_q = 2 * P
    o_a = 2 * P + 2 * N
    mr = A.shape[1]
    rd = np.empty(N)
    nrp = np.empty(M)
    wv = np.empty(M)
    inv_s = np.empty(M)
    gz = np.empty(N)
    dx = np.empty(N)
    ds = np.empty(M)
    dz = np.empty(M)
    nrc = np.empty(M)
    L = np.empty_like(base)
    u = np.empty(bw + 1)
    moved = np.inf
    it = 0
    while it < max_iter:
        it += 1
        # rd = H d - g + G^T z
        _gt(z, n, k, A, act, gz)
        for j in range(N):                           # row j of the band: a gather, no stores between
            acc = base[j, 0] * d[j]
            for o in range(1, min(bw, N - 1 - j) + 1):
                acc += base[j, o] * d[j + o]
            for o in range(1, min(bw, j) + 1):
                acc += base[j - o, o] * d[j - o]
            rd[j] = acc - g[j] + gz[j]
        # -rp = h - s - G d
        _g(d, n, k, A, act, nrp)
        for i in range(M):
            nrp[i] = (h[i] - s[i]) - nrp[i]
        mu = _dotv(s, z) / M
        if mu < tol * 1e-2 and _absmax(nrp) < tol and (moved < step_tol or _absmax(rd) < tol):
            break
        for i in range(M):
            v = 1.0 / s[i]
            inv_s[i] = v
            wv[i] = z[i] * v
        # the Newton matrix: H + G^T W G, banded
        for j in range(N):
            for o in range(bw + 1):
                L[j, o] = base[j, o]
        for i in range(N):
            L[i, 0] += wv[o_q + i] + wv[o_q + N + i]
        for i in range(P):
            a = wv[i] + wv[P + i]
            L[i, 0] += a
            L[i + k, 0] += a
            L[i, k] -= a
        for aa in range(act.shape[0]):
            t = act[aa]
            for j in range(k):
                for i in range(j, k):
                    v = 0.0
                    for m in range(mr):
                        v += A[aa, m, i] * A[aa, m, j] * wv[o_a + aa * mr + m]
                    L[t * k + j, i - j] += v
        if not _band_ldl(L, bw, u):
            break
        # predictor (affine scaling: -rc / s = -z), then Mehrotra's corrector; each
        # dx = K^-1 (G^T (W nrp - nrc) - rd), ds = nrp - G dx, dz = nrc - W ds
        for i in range(M):
            nrc[i] = -z[i]
        _gt_rhs(n, k, A, act, wv, nrp, nrc, rd, dx)
        _band_solve(L, bw, dx)
        _newton_tail(dx, n, k, A, act, nrp, nrc, wv, ds, dz)
        ap = _step_of(_ratio(s, ds))
        ad = _step_of(_ratio(z, dz))
        mu_aff = (mu * M + ad * _dotv(s, dz) + ap * _dotv(ds, z) + ap * ad * _dotv(ds, dz)) / M
        sm = (mu_aff / mu) ** 3 * mu
        for i in range(M):
            nrc[i] = (sm - ds[i] * dz[i]) * inv_s[i] - z[i]
        _gt_rhs(n, k, A, act, wv, nrp, nrc, rd, dx)
        _band_solve(L, bw, dx)
        _newton_tail(dx, n, k, A, act, nrp, nrc, wv, ds, dz)
        ap = min(1.0, 0.995 * _step_of(_ratio(s, ds)))
        ad = min(1.0, 0.995 * _step_of(_ratio(z, dz)))
        dd = _dotv(ds, dz)
        if not (np.isfinite(ap) and np.isfinite(ad) and np.isfinite(dd)):
            break                                    # numerical breakdown: keep the last iterate
        for j in range(N):
            d[j] += ap * dx[j]
        moved = ap * _absmax(dx)                     # (= max |ap dx|: rounding is monotonic)
        for i in range(M):
            s[i] += ap * ds[i]
            z[i] += ad * dz[i]
    return it


@njit(cache=True, nogil=True)
def apply_g(v, n, k, A, act, out):
    """``out = G v``: see :func:`interior_point`."""
    _g(v, n, k, A, act, out)
