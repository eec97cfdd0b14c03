"""Compiled (numba) kernels of the arm IK and of the bounded path's QP.

* chain forward kinematics and point Jacobians (:class:`mscript.retarget.ik._Chain`'s numpy
  arithmetic, per frame), the residual and Jacobian with the keep-out rows
  (:meth:`~mscript.retarget.ik.ArmProblem.augmented`) for many frames
  (:func:`linearize_rows`), control point clearances (:func:`min_clearance`);
* Levenberg-Marquardt polishing from many starts (:func:`polish_rows`: the multi-start
  searches and the keep-out re-solve) and the ideal path's sequential per-frame loop
  (:func:`ideal_run`);
* the bounded path's rounds: their gradient and Gauss-Newton blocks (:func:`gn_gradient`,
  :func:`gn_hessian`), the windows' objective (:func:`run_objective`), the keep-out
  volumes' end points per frame (:func:`volume_points`);
* the interior-point iterations of :func:`mscript.retarget.bounded.bounded_qp`
  (:func:`interior_point`), each Newton step a banded ``L D L^T`` solve (written out for
  bandwidth 8, every 4-joint arm's: :func:`_band_ldl`).

The same algorithms as the numpy / Pinocchio / LAPACK code they replace, equal to round-off
(sums in another order, an ``L D L^T`` instead of a Cholesky factor): the work per frame is
a few hundred flops on 4-7 joint chains, far below what one numpy call costs, the ideal path
is sequential over frames, and LAPACK's band factorization calls BLAS once per column. The
rounding differences are not bit-identical to retarget-9 (hence retarget-10): on long clips
they are amplified by the solver's discrete decisions (accept / reject, stopping tests) to
~1e-5 rad (docs/retargeting.md, "Speed, retarget-10"); retarget-11 rearranged the QP's
arithmetic again (docs/retargeting.md, "Speed, retarget-11").

Imported only when something is solved (a cached run never imports numba); ``cache=True``
keeps the machine code in numba's cache (``__pycache__`` beside this file, or
``$NUMBA_CACHE_DIR``), so the compilation (~40 s) happens once per install.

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
    print("mscript: compiling the retargeting kernels (once per install, about 40 s)", file=sys.stderr)

from numba import njit  # noqa: E402 - after the notice, which must come before the wait

__all__ = ["ideal_run", "polish_rows", "linearize_rows", "kinematics", "min_clearance", "gn_gradient",
           "gn_hessian", "rows_on", "volume_points",
           "run_objective", "interior_point", "interior_points", "piece_layout", "window_qp", "apply_g"]


@njit(cache=True, nogil=True, inline="always")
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
    for j in range(1, k + 1):
        p = parent[j]
        s = np.sin(q[j - 1])
        c = 1.0 - np.cos(q[j - 1])
        # the joint's local rotation, in registers (no workspace: an allocation per call cost
        # more than the arithmetic)
        l00 = rot0[j, 0, 0] + s * rk[j, 0, 0] + c * rkk[j, 0, 0]
        l01 = rot0[j, 0, 1] + s * rk[j, 0, 1] + c * rkk[j, 0, 1]
        l02 = rot0[j, 0, 2] + s * rk[j, 0, 2] + c * rkk[j, 0, 2]
        l10 = rot0[j, 1, 0] + s * rk[j, 1, 0] + c * rkk[j, 1, 0]
        l11 = rot0[j, 1, 1] + s * rk[j, 1, 1] + c * rkk[j, 1, 1]
        l12 = rot0[j, 1, 2] + s * rk[j, 1, 2] + c * rkk[j, 1, 2]
        l20 = rot0[j, 2, 0] + s * rk[j, 2, 0] + c * rkk[j, 2, 0]
        l21 = rot0[j, 2, 1] + s * rk[j, 2, 1] + c * rkk[j, 2, 1]
        l22 = rot0[j, 2, 2] + s * rk[j, 2, 2] + c * rkk[j, 2, 2]
        for a in range(3):
            p0, p1, p2 = R[p, a, 0], R[p, a, 1], R[p, a, 2]
            R[j, a, 0] = p0 * l00 + p1 * l10 + p2 * l20
            R[j, a, 1] = p0 * l01 + p1 * l11 + p2 * l21
            R[j, a, 2] = p0 * l02 + p1 * l12 + p2 * l22
            P[j, a] = P[p, a] + (p0 * pa[j, 0, 0] + p1 * pa[j, 1, 0] + p2 * pa[j, 2, 0])
            W[j, a] = p0 * pa[j, 0, 1] + p1 * pa[j, 1, 1] + p2 * pa[j, 2, 1]
    for f in range(frame_joint.shape[0]):
        j = frame_joint[f]
        for a in range(3):
            pos[f, a] = P[j, a] + (R[j, a, 0] * frame_pos[f, 0] + R[j, a, 1] * frame_pos[f, 1]
                                   + R[j, a, 2] * frame_pos[f, 2])


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def _rows(ch, q, pt, et, length, we, ko, va, ab, den, within, force, use_force, r, J, pos, R, P, W, known, pq, jc,
          hv):
    """One frame's residual ``r`` ``(R,)`` and Jacobian ``J`` ``(R, k)`` (wrist, elbow and, where
    ``ko`` holds control points, the one-sided keep-out rows), and its points ``pos``
    ``(F, 3)`` (unless ``known``: then ``pos`` holds them already and the kinematics only
    serve the Jacobians): :meth:`~mscript.retarget.ik.ArmProblem.augmented`. ``pq`` ``(F, 3)``,
    ``jc`` ``(3, k)``, ``hv`` ``(V, 5)``: workspaces.

    A volume is skipped, before its projection, where the bound ``|p - centre| - half length``
    on its distance shows it can neither beat the nearest so far nor bring the point within
    ``within`` (a row that stays off needs no exact distance): the same rows, fewer flops."""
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
    # per volume: half length, centre, and whether a sphere around all the control points shows
    # every point that is not forced farther than ``within`` from it (then each point's own
    # test below would skip it too, or it could not win: the same rows, V tests instead of V P)
    m0 = m1 = m2 = 0.0
    for p in range(npts):
        m0 += pos[3 + p, 0]
        m1 += pos[3 + p, 1]
        m2 += pos[3 + p, 2]
    m0 /= npts
    m1 /= npts
    m2 /= npts
    rad = 0.0
    for p in range(npts):
        e0 = pos[3 + p, 0] - m0
        e1 = pos[3 + p, 1] - m1
        e2 = pos[3 + p, 2] - m2
        rad = max(rad, np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + cp_off[p])
    for v in range(V):
        h_ = 0.5 * np.sqrt(den[v])
        c0 = va[v, 0] + 0.5 * ab[v, 0]
        c1 = va[v, 1] + 0.5 * ab[v, 1]
        c2 = va[v, 2] + 0.5 * ab[v, 2]
        hv[v, 0] = h_
        hv[v, 1] = c0
        hv[v, 2] = c1
        hv[v, 3] = c2
        e0 = m0 - c0
        e1 = m1 - c1
        e2 = m2 - c2
        gap = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - rad
        hv[v, 4] = 1.0 if gap > (within + vrad[v] + h_) * (1.0 + 1e-6) + 1e-6 else 0.0
    for p in range(npts):
        best = np.inf
        bj = 0
        bd = 0.0
        b0 = b1 = b2 = 0.0
        forced = use_force and force[p]
        cut = np.inf if forced else within
        for v in range(V):
            if hv[v, 4] != 0.0 and not forced:
                continue
            lim = min(best, cut) + (vrad[v] + cp_off[p]) + hv[v, 0]
            if lim > 0.0:
                c0 = pos[3 + p, 0] - hv[v, 1]
                c1 = pos[3 + p, 1] - hv[v, 2]
                c2 = pos[3 + p, 2] - hv[v, 3]
                if c0 * c0 + c1 * c1 + c2 * c2 > lim * lim * (1.0 + 1e-9):
                    continue                             # (farther than both: the rows are the same)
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
    hv = np.empty((segs[0].shape[1], 5))
    for i in range(frames.shape[0]):
        t = frames[i]
        if use_known:
            for f in range(F):
                for a in range(3):
                    pos[f, a] = known[t, f, a]
        v = t if per_frame else 0
        _rows(ch, q[t], wrist[t], elbow_pts[t], length, we, ko, va[v], ab[v], den[v], within,
              force[t if use_force else 0], use_force, r[t], J[t], pos, R, P, W, use_known, pq, jc, hv)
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
    V = va.shape[1]
    hv = np.empty((V, 4))
    for i in range(frames.shape[0]):
        t = frames[i]
        v = t if per_frame else 0
        for u in range(V):                              # half lengths and centres
            hv[u, 0] = 0.5 * np.sqrt(den[v, u])
            hv[u, 1] = va[v, u, 0] + 0.5 * ab[v, u, 0]
            hv[u, 2] = va[v, u, 1] + 0.5 * ab[v, u, 1]
            hv[u, 3] = va[v, u, 2] + 0.5 * ab[v, u, 2]
        best = np.inf
        for p in range(cp_off.shape[0]):
            for u in range(V):
                # a segment whose centre is farther than the best so far plus its reach cannot win
                lim = best + (vrad[u] + cp_off[p]) + hv[u, 0]
                if lim > 0.0:
                    c0 = pts[t, 3 + p, 0] - hv[u, 1]
                    c1 = pts[t, 3 + p, 1] - hv[u, 2]
                    c2 = pts[t, 3 + p, 2] - hv[u, 3]
                    if c0 * c0 + c1 * c1 + c2 * c2 > lim * lim * (1.0 + 1e-9):
                        continue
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
    hv = np.empty((va.shape[0], 5))
    r = np.empty(nr)
    J = np.empty((nr, k))
    r2 = np.empty(nr)
    J2 = np.empty((nr, k))
    q = q0.copy()
    cand = np.empty(k)
    A = np.empty((k, k))
    g = np.empty(k)
    step = np.empty(k)
    cost = 0.0
    lam = lam0
    # pass 0 evaluates the start, each later pass a candidate step: one call site of the
    # (inlined) residual, so it is compiled once here
    for it in range(iterations + 1):
        if it > 0:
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
        xe = q if it == 0 else cand
        re = r if it == 0 else r2
        Je = J if it == 0 else J2
        _rows(ch, xe, pt, et, length, we, ko, va, ab, den, 0.0, force, False, re, Je, pos, R, P, W, False, pq, jc, hv)
        if it == 0:
            for i in range(nr):
                cost += r[i] * r[i]
            continue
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


@njit(cache=True, nogil=True)
def gn_gradient(J, r, delta, lam, active, use_active, out):
    """The bounded path's round gradient ``out[t] = Ja_t^T (ra_t + Ja_t delta_t) + lam_t
    delta_t`` for every frame (``J`` ``(n, R, k)``, ``r`` ``(n, R)``, ``delta`` ``(n, k)``,
    ``lam`` ``(n,)``): ``Ja``, ``ra`` are ``J``, ``r`` with the keep-out row ``6 + p`` of
    frame t kept only where ``active[t, p]`` (``use_active``; else all rows count)."""
    n, R, k = J.shape
    e = np.empty(R)
    for t in range(n):
        for a in range(R):
            on = a < 6 or not use_active or active[t, a - 6]
            if on:
                v = r[t, a]
                for j in range(k):
                    v += J[t, a, j] * delta[t, j]
                e[a] = v
            else:
                e[a] = 0.0
        for i in range(k):
            v = 0.0
            for a in range(R):
                v += J[t, a, i] * e[a]
            out[t, i] = v + lam[t] * delta[t, i]


@njit(cache=True, nogil=True)
def gn_hessian(J, active, use_active, diag, frames, out):
    """``out[m] = Ja_t^T Ja_t + diag_t I`` for ``t = frames[m]`` (``Ja`` as in
    :func:`gn_gradient`, ``diag`` ``(n,)``): the round's Gauss-Newton blocks."""
    R = J.shape[1]
    k = J.shape[2]
    for m in range(frames.shape[0]):
        t = frames[m]
        for i in range(k):
            for j in range(i, k):
                v = 0.0
                for a in range(R):
                    if a < 6 or not use_active or active[t, a - 6]:
                        v += J[t, a, i] * J[t, a, j]
                out[m, i, j] = v
                out[m, j, i] = v
            out[m, i, i] += diag[t]


@njit(cache=True, nogil=True)
def rows_on(J, out):
    """``out[t, p]``: row ``6 + p`` of ``J[t]`` ``(R, k)`` is not all zero."""
    for t in range(J.shape[0]):
        for p in range(J.shape[1] - 6):
            on = False
            for j in range(J.shape[2]):
                if J[t, 6 + p, j] != 0.0:
                    on = True
            out[t, p] = on


@njit(cache=True, nogil=True)
def volume_points(R0, t0, Rr, tr, Rj, tj, vj, local_a, local_b, a_out, b_out):
    """:func:`~mscript.retarget.ik.keepout_volumes`' end points: ``a_out[n, v] = R0 Rr_n^T
    (Rj[n, vj[v]] local_a[v] + tj[n, vj[v]] - tr_n) + t0`` (and ``b`` alike) for the
    standing root placement ``R0``, ``t0``, the root's ``Rr``, ``tr`` ``(n, 3, 3)``, ``(n, 3)``
    and the volumes' joints ``Rj``, ``tj`` ``(n, J, 3, 3)``, ``(n, J, 3)``."""
    n = Rr.shape[0]
    M = np.empty((3, 3))
    w = np.empty(3)
    for i in range(n):
        for a in range(3):
            for b in range(3):
                M[a, b] = R0[a, 0] * Rr[i, b, 0] + R0[a, 1] * Rr[i, b, 1] + R0[a, 2] * Rr[i, b, 2]
        for v in range(vj.shape[0]):
            j = vj[v]
            for e in range(2):
                loc = local_a[v] if e == 0 else local_b[v]
                out = a_out if e == 0 else b_out
                for a in range(3):
                    w[a] = (Rj[i, j, a, 0] * loc[0] + Rj[i, j, a, 1] * loc[1] + Rj[i, j, a, 2] * loc[2]
                            + tj[i, j, a] - tr[i, a])
                for a in range(3):
                    out[i, v, a] = M[a, 0] * w[0] + M[a, 1] * w[1] + M[a, 2] * w[2] + t0[a]


@njit(cache=True, nogil=True)
def run_objective(x, r, ideal, frames, run_of, mid, smooth, n_rows, reg, out):
    """``out`` ``(n_runs,)``: each window's objective, ``1/2 sum`` over its frames of
    ``|r_t[:6]|^2 + |max(r_t[6:n_rows], 0)|^2 + reg |x_t - ideal_t|^2`` and over the
    second differences of ``x`` that belong to it (``mid[t]`` for the triple
    ``t, t+1, t+2``; -1: none) of ``sum_j smooth_j e_j^2``
    (:func:`~mscript.retarget.ik._solve_arm`'s ``run_objective``)."""
    k = x.shape[1]
    for i in range(out.shape[0]):
        out[i] = 0.0
    for i in range(frames.shape[0]):
        t = frames[i]
        c = 0.0
        for a in range(6):
            c += r[t, a] * r[t, a]
        v = 0.0
        for j in range(k):
            e = x[t, j] - ideal[t, j]
            v += e * e
        c += reg * v
        for a in range(6, n_rows):
            e = max(r[t, a], 0.0)
            c += e * e
        out[run_of[t]] += c
    for t in range(x.shape[0] - 2):
        m = mid[t]
        if m >= 0:
            v = 0.0
            for j in range(k):
                e = x[t, j] - 2.0 * x[t + 1, j] + x[t + 2, j]
                v += smooth[j] * e * e
            out[m] += v
    for i in range(out.shape[0]):
        out[i] *= 0.5


# --------------------------------------------------------------------------- the bounded QP


#: numba's fast-math flags for the reductions of :func:`_newton_tail`: reassociation (its sums
#: in any order, so that they vectorize), no signed zeros, reciprocals and fused multiply-add,
#: but NaN and infinity kept (the caller detects a breakdown by them).
_REASSOC = {"reassoc", "nsz", "arcp", "contract"}

#: Fused multiply-add only (each ``a - b c`` one rounding): for the band factor and solves,
#: whose sequential chains (one pivot to the next, one row to the next) it shortens from a
#: multiply and a subtraction to one instruction. The operations keep their order.
_CONTRACT = {"contract"}


@njit(cache=True, nogil=True)
def _band_ldl_any(B, bw, u):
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
def _band_solve_any(L, bw, x):
    """In place ``x <- A^-1 x`` for :func:`_band_ldl`'s factors (any bandwidth)."""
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


@njit(cache=True, nogil=True, fastmath=_CONTRACT)
def _band_ldl(B, bw, u):
    """:func:`_band_ldl_any` for bandwidth 8 (a 4-joint arm with the smoothing: the common
    case), the same factors in the same storage, computed row by row (Crout's order) instead
    of column by column: row ``i``'s multipliers come from the 8 rows above it, kept in
    registers (``u_c = L[i, c] D[c]``, ``u_c = A[i, c] - sum_m u_m L[c, m]``, ``L[i, c] = u_c /
    D[c]``, ``D[i] = A[i, i] - sum_c u_c L[i, c]``), so a row costs 9 stores instead of the
    column form's ~45 read-modify-writes (that form was store-bound), and the chain from one
    pivot to the next is a multiply, a fused multiply-add and the reciprocal. The sums'
    order differs from the column form's: the factors agree to round-off."""
    N = B.shape[0]
    if bw != 8 or N < 10:
        return _band_ldl_any(B, bw, u)
    for i in range(8):                                  # the first rows: fewer columns
        for c in range(i):
            v = B[c, i - c]                             # A[i, c]
            for m in range(c):
                v -= u[m] * B[m, c - m]                 # u_m L[c, m]
            u[c] = v
            B[c, i - c] = v * B[c, 0]                   # L[i, c]
        dj = B[i, 0]
        for c in range(i):
            dj -= u[c] * B[c, i - c]
        if not dj > 0.0:
            return False
        B[i, 0] = 1.0 / dj
    for i in range(8, N):
        b = i - 8
        u0 = B[b, 8]
        l0 = u0 * B[b, 0]
        B[b, 8] = l0
        u1 = B[b + 1, 7] - u0 * B[b, 1]
        l1 = u1 * B[b + 1, 0]
        B[b + 1, 7] = l1
        u2 = (B[b + 2, 6] - u0 * B[b, 2]) - u1 * B[b + 1, 1]
        l2 = u2 * B[b + 2, 0]
        B[b + 2, 6] = l2
        u3 = ((B[b + 3, 5] - u0 * B[b, 3]) - u1 * B[b + 1, 2]) - u2 * B[b + 2, 1]
        l3 = u3 * B[b + 3, 0]
        B[b + 3, 5] = l3
        u4 = (((B[b + 4, 4] - u0 * B[b, 4]) - u1 * B[b + 1, 3]) - u2 * B[b + 2, 2]) - u3 * B[b + 3, 1]
        l4 = u4 * B[b + 4, 0]
        B[b + 4, 4] = l4
        u5 = ((((B[b + 5, 3] - u0 * B[b, 5]) - u1 * B[b + 1, 4]) - u2 * B[b + 2, 3]) - u3 * B[b + 3, 2]) - u4 * B[b + 4, 1]
        l5 = u5 * B[b + 5, 0]
        B[b + 5, 3] = l5
        u6 = (((((B[b + 6, 2] - u0 * B[b, 6]) - u1 * B[b + 1, 5]) - u2 * B[b + 2, 4]) - u3 * B[b + 3, 3]) - u4 * B[b + 4, 2]) - u5 * B[b + 5, 1]
        l6 = u6 * B[b + 6, 0]
        B[b + 6, 2] = l6
        u7 = ((((((B[b + 7, 1] - u0 * B[b, 7]) - u1 * B[b + 1, 6]) - u2 * B[b + 2, 5]) - u3 * B[b + 3, 4]) - u4 * B[b + 4, 3]) - u5 * B[b + 5, 2]) - u6 * B[b + 6, 1]
        l7 = u7 * B[b + 7, 0]
        B[b + 7, 1] = l7
        dj = (((((((B[i, 0] - u0 * l0) - u1 * l1) - u2 * l2) - u3 * l3) - u4 * l4) - u5 * l5) - u6 * l6) - u7 * l7
        if not dj > 0.0:
            return False
        B[i, 0] = 1.0 / dj
    return True


@njit(cache=True, nogil=True, fastmath=_CONTRACT)
def _band_solve(L, bw, x):
    """:func:`_band_solve_any`, written out for bandwidth 8: the forward substitution as a
    gather over the 8 previous rows, their unscaled values kept in registers (the same
    subtractions in the same order as the scatter form, no store-to-load chain), scaled by
    ``1 / D`` in the same pass; the back substitution's row sum in pairs with the newest
    term ``L[j, 1] x[j + 1]`` subtracted last, the 8 later values also in registers (the
    chain between rows is one multiply and one subtraction; round-off apart from the plain
    loop)."""
    N = L.shape[0]
    if bw != 8 or N < 9:
        _band_solve_any(L, bw, x)
        return
    # forward: y_j = x_j - sum_{o=8..1} L[j-o, o] y_{j-o}; x_j <- y_j / D_j
    y1 = y2 = y3 = y4 = y5 = y6 = y7 = y8 = 0.0    # y_{j-1} .. y_{j-8}
    for j in range(N):
        v = x[j]
        if j >= 8:
            v -= L[j - 8, 8] * y8
            v -= L[j - 7, 7] * y7
            v -= L[j - 6, 6] * y6
            v -= L[j - 5, 5] * y5
            v -= L[j - 4, 4] * y4
            v -= L[j - 3, 3] * y3
            v -= L[j - 2, 2] * y2
            v -= L[j - 1, 1] * y1
        else:
            for o in range(j, 0, -1):
                yo = y1 if o == 1 else y2 if o == 2 else y3 if o == 3 else y4 if o == 4 else \
                    y5 if o == 5 else y6 if o == 6 else y7
                v -= L[j - o, o] * yo
        y8 = y7
        y7 = y6
        y6 = y5
        y5 = y4
        y4 = y3
        y3 = y2
        y2 = y1
        y1 = v
        x[j] = v * L[j, 0]
    last = N - 1 - 8
    for j in range(N - 1, last, -1):
        v = x[j]
        for o in range(1, N - j):
            v -= L[j, o] * x[j + o]
        x[j] = v
    x1, x2, x3, x4, x5, x6, x7, x8 = x[last + 1], x[last + 2], x[last + 3], x[last + 4], x[last + 5], \
        x[last + 6], x[last + 7], x[last + 8]                  # x[j + 1] .. x[j + 8], in registers
    for j in range(last, -1, -1):
        v = (x[j] - ((L[j, 2] * x2 + L[j, 3] * x3) + (L[j, 4] * x4 + L[j, 5] * x5) +
                     ((L[j, 6] * x6 + L[j, 7] * x7) + L[j, 8] * x8))) - L[j, 1] * x1
        x[j] = v
        x8 = x7
        x7 = x6
        x6 = x5
        x5 = x4
        x4 = x3
        x3 = x2
        x2 = x1
        x1 = v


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
    """The largest ``a <= 1`` with ``s + a ds >= 0`` for ``r = max(0, max(-ds / s))`` (NaN stays NaN)."""
    return 1.0 if r <= 1.0 else 1.0 / r




@njit(cache=True, nogil=True, fastmath=_REASSOC)
def _newton_tail(dx, n, k, A, act, nrp, nrc, predictor, wv, inv_s, s, z, ds, dz, acc):
    """``ds = nrp - G dx``, ``dz = nrc - W ds`` (into ``ds``, ``dz``; ``nrc = -z`` for the
    ``predictor``, then not read), and in the same pass ``acc`` ``(5,)`` = ``[max(0, max(-ds /
    s)), max(0, max(-dz / z)), s . dz, ds . z, ds . dz]`` (a NaN is skipped by the maxima, not
    by the products: the caller tests them). ``-dz / z`` is divided out only where it beats the
    running maximum (``-dz > r z``, ``z > 0``: a rarely taken branch, where ``dz < 0`` was
    tested for every slack before), and the products are summed over even and odd indices
    apart (two independent chains of additions instead of one), which the compiler may
    reorder further (:data:`_REASSOC`)."""
    _g(dx, n, k, A, act, ds)
    r0 = r1 = 0.0
    a2 = a3 = a4 = 0.0
    b2 = b3 = b4 = 0.0
    M = ds.shape[0]
    M2 = M - M % 2
    for i in range(0, M2, 2):
        zi = z[i]
        v = nrp[i] - ds[i]
        w = (-zi if predictor else nrc[i]) - wv[i] * v
        ds[i] = v
        dz[i] = w
        q = -v * inv_s[i]
        r0 = q if q > r0 else r0
        if -w > r1 * zi:
            r1 = -w / zi
        a2 += s[i] * w
        a3 += v * zi
        a4 += v * w
        i1 = i + 1
        zi = z[i1]
        v = nrp[i1] - ds[i1]
        w = (-zi if predictor else nrc[i1]) - wv[i1] * v
        ds[i1] = v
        dz[i1] = w
        q = -v * inv_s[i1]
        r0 = q if q > r0 else r0
        if -w > r1 * zi:
            r1 = -w / zi
        b2 += s[i1] * w
        b3 += v * zi
        b4 += v * w
    for i in range(M2, M):
        zi = z[i]
        v = nrp[i] - ds[i]
        w = (-zi if predictor else nrc[i]) - wv[i] * v
        ds[i] = v
        dz[i] = w
        q = -v * inv_s[i]
        r0 = q if q > r0 else r0
        if -w > r1 * zi:
            r1 = -w / zi
        a2 += s[i] * w
        a3 += v * zi
        a4 += v * w
    acc[0] = r0
    acc[1] = r1
    acc[2] = a2 + b2
    acc[3] = a3 + b3
    acc[4] = a4 + b4


@njit(cache=True, nogil=True)
def _residual_p(d, h, s, n, k, A, act, out):
    """``out = h - s - G d`` (the negated primal residual), ``G d`` formed on the fly."""
    P = (n - 1) * k
    N = n * k
    for i in range(P):
        e = d[i + k] - d[i]
        out[i] = (h[i] - s[i]) - e
        out[P + i] = (h[P + i] - s[P + i]) + e
    o = 2 * P
    for i in range(N):
        out[o + i] = (h[o + i] - s[o + i]) - d[i]
        out[o + N + i] = (h[o + N + i] - s[o + N + i]) + d[i]
    o = 2 * P + 2 * N
    mr = A.shape[1]
    for a in range(act.shape[0]):
        t = act[a]
        for m in range(mr):
            e = 0.0
            for j in range(k):
                e += A[a, m, j] * d[t * k + j]
            r = o + a * mr + m
            out[r] = (h[r] - s[r]) - e


@njit(cache=True, nogil=True)
def _gt_rhs(n, k, A, act, wv, nrp, nrc, rd, out):
    """``out = G^T (W nrp - nrc) - rd``, the Newton right-hand side, without forming the
    ``(M,)`` vector (the predictor's, ``nrc = -z``: :func:`_gt_rhs_p`)."""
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
def _gt_rhs_p(n, k, A, act, wv, nrp, z, rd, out):
    """:func:`_gt_rhs` for the predictor, ``nrc = -z``: ``G^T (W nrp + z) - rd``."""
    P = (n - 1) * k
    N = n * k
    o = 2 * P
    for i in range(N):
        out[i] = ((wv[o + i] * nrp[o + i] + z[o + i]) - (wv[o + N + i] * nrp[o + N + i] + z[o + N + i]))
    for i in range(P):
        w = (wv[i] * nrp[i] + z[i]) - (wv[P + i] * nrp[P + i] + z[P + i])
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
                acc += A[a, m, j] * (wv[r] * nrp[r] + z[r])
            out[t * k + j] += acc
    for i in range(N):
        out[i] -= rd[i]


@njit(cache=True, nogil=True)
def _band_gather_rows(base, bw, d, g, gz, rd, j0, j1):
    """Rows ``j0 .. j1 - 1`` of :func:`_band_gather`, any bandwidth."""
    N = base.shape[0]
    for j in range(j0, j1):
        a_ = base[j, 0] * d[j]
        for o in range(1, min(bw, N - 1 - j) + 1):
            a_ += base[j, o] * d[j + o]
        for o in range(1, min(bw, j) + 1):
            a_ += base[j - o, o] * d[j - o]
        rd[j] = a_ - g[j] + gz[j]


@njit(cache=True, nogil=True)
def _band_gather(base, bw, d, g, gz, rd):
    """``rd = B d - g + gz`` for the symmetric band ``B`` in ``base`` (transposed lower band
    storage): row by row, a gather (no stores between rows); for bandwidth 8 the inner rows
    written out, their 17 products summed as a tree (three partial sums)."""
    N = base.shape[0]
    if bw != 8 or N < 17:
        _band_gather_rows(base, bw, d, g, gz, rd, 0, N)
        return
    _band_gather_rows(base, bw, d, g, gz, rd, 0, 8)
    for j in range(8, N - 8):
        a_ = (base[j, 0] * d[j] + (base[j, 1] * d[j + 1] + base[j, 2] * d[j + 2])) + \
             ((base[j, 3] * d[j + 3] + base[j, 4] * d[j + 4]) + (base[j, 5] * d[j + 5] + base[j, 6] * d[j + 6]))
        b_ = (base[j, 7] * d[j + 7] + base[j, 8] * d[j + 8]) + \
             ((base[j - 1, 1] * d[j - 1] + base[j - 2, 2] * d[j - 2]) +
              (base[j - 3, 3] * d[j - 3] + base[j - 4, 4] * d[j - 4]))
        c_ = (base[j - 5, 5] * d[j - 5] + base[j - 6, 6] * d[j - 6]) + \
             (base[j - 7, 7] * d[j - 7] + base[j - 8, 8] * d[j - 8])
        rd[j] = (a_ + (b_ + c_)) - g[j] + gz[j]
    _band_gather_rows(base, bw, d, g, gz, rd, N - 8, N)


@njit(cache=True, nogil=True)
def _newton_band(base, bw, n, k, wv, L):
    """``L = base + G^T W G`` for the step and box rows (the keep-out rows' blocks are added by
    the caller), row by row (a gather: no stores between rows); bandwidth 8 written out."""
    N = n * k
    P = (n - 1) * k
    o_q = 2 * P
    for i in range(N):
        if bw == 8:
            L[i, 1] = base[i, 1]
            L[i, 2] = base[i, 2]
            L[i, 3] = base[i, 3]
            L[i, 4] = base[i, 4]
            L[i, 5] = base[i, 5]
            L[i, 6] = base[i, 6]
            L[i, 7] = base[i, 7]
            L[i, 8] = base[i, 8]
        else:
            for o in range(1, bw + 1):
                L[i, o] = base[i, o]
        v = base[i, 0] + (wv[o_q + i] + wv[o_q + N + i])
        if i >= k:
            v += wv[i - k] + wv[P + i - k]
        if i < P:
            a = wv[i] + wv[P + i]
            v += a
            L[i, k] = base[i, k] - a
        L[i, 0] = v




@njit(cache=True, nogil=True, fastmath=_REASSOC)
def _take_step(s, z, ds, dz, ap, ad):
    """``s += ap ds``, ``z += ad dz`` (in place); returns the new ``s . z``, summed in any order
    (:data:`_REASSOC`: it vectorizes)."""
    sz = 0.0
    for i in range(s.shape[0]):
        a_ = s[i] + ap * ds[i]
        b_ = z[i] + ad * dz[i]
        s[i] = a_
        z[i] = b_
        sz += a_ * b_
    return sz


@njit(cache=True, nogil=True)
def interior_point(base, bw, n, k, g, h, A, act, d, s, z, tol, max_iter, step_tol):
    """The Mehrotra predictor-corrector iterations of
    :func:`mscript.retarget.bounded.bounded_qp` (flat ``d`` ``(n k,)``, slacks ``s`` and
    multipliers ``z`` ``(M,)``, updated in place): ``base`` ``(n k, bw + 1)`` is ``H`` (+ the
    smoothing) in transposed lower band storage, ``g`` the linear term, ``h`` the constraints'
    right-hand sides ``[step+, step-, upper, lower, rows]``, ``A`` ``(na, m, k)`` the rows of
    frames ``act`` ``(na,)``. Each Newton step is one banded ``L D L^T`` solve; the
    elementwise work on the ``(M,)`` vectors is fused into few passes (the step ratios in the
    tails: :func:`_newton_tail`). Returns the number of iterations."""
    N = n * k
    M = h.shape[0]
    P = (n - 1) * k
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
    acc = np.empty(5)
    L = np.empty_like(base)
    u = np.empty(bw + 1)
    moved = np.inf
    sz = 0.0
    for i in range(M):
        sz += s[i] * z[i]
    it = 0
    while it < max_iter:
        it += 1
        _gt(z, n, k, A, act, gz)
        _band_gather(base, bw, d, g, gz, rd)          # rd = H d - g + G^T z
        # -rp = h - s - G d
        _residual_p(d, h, s, n, k, A, act, nrp)
        mu = sz / M
        if mu < tol * 1e-2 and _absmax(nrp) < tol and (moved < step_tol or _absmax(rd) < tol):
            break
        for i in range(M):
            v = 1.0 / s[i]
            inv_s[i] = v
            wv[i] = z[i] * v
        # the Newton matrix: H + G^T W G, banded
        _newton_band(base, bw, n, k, wv, L)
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
        # predictor, then Mehrotra's corrector; each
        # dx = K^-1 (G^T (W nrp - nrc) - rd), ds = nrp - G dx, dz = nrc - W ds
        _gt_rhs_p(n, k, A, act, wv, nrp, z, rd, dx)   # the predictor's nrc = -rc / s = -z
        _band_solve(L, bw, dx)
        _newton_tail(dx, n, k, A, act, nrp, nrc, True, wv, inv_s, s, z, ds, dz, acc)
        ap = _step_of(acc[0])
        ad = _step_of(acc[1])
        mu_aff = (mu * M + ad * acc[2] + ap * acc[3] + ap * ad * acc[4]) / M
        sm = (mu_aff / mu) ** 3 * mu
        for i in range(M):
            nrc[i] = (sm - ds[i] * dz[i]) * inv_s[i] - z[i]
        _gt_rhs(n, k, A, act, wv, nrp, nrc, rd, dx)
        _band_solve(L, bw, dx)
        _newton_tail(dx, n, k, A, act, nrp, nrc, False, wv, inv_s, s, z, ds, dz, acc)
        ap = min(1.0, 0.995 * _step_of(acc[0]))
        ad = min(1.0, 0.995 * _step_of(acc[1]))
        if not (np.isfinite(ap) and np.isfinite(ad) and np.isfinite(acc[4])):
            break                                    # numerical breakdown: keep the last iterate
        big = 0.0
        for j in range(N):
            v = ap * dx[j]
            d[j] += v
            big = max(big, abs(v))
        moved = big
        sz = _take_step(s, z, ds, dz, ap, ad)
    return it


@njit(cache=True, nogil=True)
def piece_layout(n, k, mr, pieces, act):
    """How :func:`interior_points` takes :func:`interior_point`'s slacks (``[step+, step-, upper,
    lower, rows]`` of all ``n`` frames, keep-out rows ``mr`` per frame of ``act``) for the
    frame boundaries ``pieces``: ``(a_edges, slack_edges, order)``, each piece's keep-out frames
    and slacks, and the slacks' indices piece by piece (each piece's own ``[step+, step-, upper,
    lower, rows]``; the step rows between pieces are left out)."""
    N = n * k
    P = (n - 1) * k
    npc = pieces.shape[0] - 1
    a_edges = np.searchsorted(act, pieces)
    slack_edges = np.empty(npc + 1, dtype=np.intp)
    slack_edges[0] = 0
    for p in range(npc):
        slack_edges[p + 1] = slack_edges[p] + (pieces[p + 1] - pieces[p]) * 4 * k - 2 * k + \
            (a_edges[p + 1] - a_edges[p]) * mr
    order = np.empty(slack_edges[npc], dtype=np.intp)
    o = 0
    for p in range(npc):
        v0 = pieces[p] * k
        v1 = pieces[p + 1] * k
        for base, a, b in ((0, v0, v1 - k), (P, v0, v1 - k), (2 * P, v0, v1), (2 * P + N, v0, v1),
                           (2 * P + 2 * N, a_edges[p] * mr, a_edges[p + 1] * mr)):
            for i in range(a, b):
                order[o] = base + i
                o += 1
    return a_edges, slack_edges, order


@njit(cache=True, nogil=True)
def window_qp(x, ref, lower, upper, span, inner, idx, free, runs, gradient, Hf, smooth, A_rows, b_rows, pin, z0):
    """The compressed QP of :func:`mscript.retarget.bounded._solve_windows` (windows ``runs`` of
    frames, with the smoothing, a block Hessian ``Hf`` ``(F, k, k)`` of the ``F`` free frames,
    the ``gradient`` and keep-out rows ``A_rows`` ``(n, m, k)``, ``b_rows`` ``(n, m)``; ``m``
    may be 0), assembled as that function and :func:`~mscript.retarget.bounded.bounded_qp`
    assemble it in numpy (the same values, bit for bit), in :func:`interior_points`' layout:
    frames ``idx`` (the windows' and their pinned frames), ``free`` which of them are optimized.

    Returns ``(y, lo, hi, base, bw, g, h, A_act, act, d, s, z, pieces, slack_edges, a_edges)``:
    the reference ``y`` and boxes ``lo``, ``hi`` ``(c, k)`` of the compressed frames, then
    :func:`interior_points`' arguments."""
    n, k = x.shape
    c = idx.shape[0]
    mr = A_rows.shape[1]
    y = np.empty((c, k))
    lo = np.empty((c, k))
    hi = np.empty((c, k))
    pos = np.full(n, -1)
    for i in range(c):
        t = idx[i]
        pos[t] = i
        for j in range(k):
            y[i, j] = ref[t, j]
            lo[i, j] = lower[t, j]
            hi[i, j] = upper[t, j]
    # each run's first frame reachable from the fixed frame before, then (all runs) its last
    # frame reaching the fixed frame after
    for r in range(runs.shape[0]):
        r0 = runs[r, 0]
        if r0 > 0:
            i = pos[r0]
            for j in range(k):
                lo[i, j] = max(lo[i, j], x[r0 - 1, j] - inner[r0 - 1, j])
                hi[i, j] = min(hi[i, j], x[r0 - 1, j] + inner[r0 - 1, j])
    for r in range(runs.shape[0]):
        r1 = runs[r, 1]
        if r1 < n:
            i = pos[r1 - 1]
            for j in range(k):
                lo[i, j] = max(lo[i, j], x[r1, j] - inner[r1 - 1, j])
                hi[i, j] = min(hi[i, j], x[r1, j] + inner[r1 - 1, j])
    adjacent = np.empty(max(c - 1, 0), dtype=np.bool_)
    st = np.empty((max(c - 1, 0), k))
    for i in range(c - 1):
        adjacent[i] = idx[i + 1] - idx[i] == 1
        if adjacent[i] and free[i] and free[i + 1]:
            tt = min(idx[i], n - 2)
            for j in range(k):
                st[i, j] = inner[tt, j]
        else:
            for j in range(k):
                st[i, j] = span[j]
    g = np.zeros((c, k))
    H = np.zeros((c, k, k))
    A = np.zeros((c, mr, k))
    b = np.ones((c, mr))
    f = 0
    for i in range(c):
        t = idx[i]
        if free[i]:
            for j in range(k):
                g[i, j] = gradient[t, j]
                for jj in range(k):
                    H[i, j, jj] = Hf[f, j, jj]
            for m in range(mr):
                b[i, m] = b_rows[t, m]
                for j in range(k):
                    A[i, m, j] = A_rows[t, m, j]
            f += 1
        else:
            for j in range(k):
                g[i, j] = pin * (x[t, j] - y[i, j])
                H[i, j, j] = pin
    nw = max(c - 2, 0)
    w = np.zeros((nw, k))
    use_smooth = False
    for i in range(nw):
        if adjacent[i] and adjacent[i + 1]:
            for j in range(k):
                w[i, j] = smooth[j]
                if smooth[j] != 0.0:
                    use_smooth = True
    use_smooth = use_smooth and c >= 3
    # bounded_qp: the smoothing's linear term, the constraints, the band, the start
    if use_smooth:
        for j in range(k):
            for t in range(c):
                v = 0.0
                if t <= c - 3:
                    v += (y[t, j] - 2.0 * y[t + 1, j] + y[t + 2, j]) * w[t, j]
                if 1 <= t <= c - 2:
                    v -= 2.0 * ((y[t - 1, j] - 2.0 * y[t, j] + y[t + 1, j]) * w[t - 1, j])
                if t >= 2:
                    v += (y[t - 2, j] - 2.0 * y[t - 1, j] + y[t, j]) * w[t - 2, j]
                g[t, j] = g[t, j] - v
    na = 0
    is_act = np.zeros(c, dtype=np.bool_)
    for i in range(c):
        for m in range(mr):
            for j in range(k):
                if A[i, m, j] != 0.0:
                    is_act[i] = True
        if is_act[i]:
            na += 1
    act = np.empty(na, dtype=np.intp)
    A_act = np.empty((na, mr, k)) if mr > 0 else np.zeros((0, 1, k))
    a = 0
    for i in range(c):
        if is_act[i]:
            act[a] = i
            for m in range(mr):
                for j in range(k):
                    A_act[a, m, j] = A[i, m, j]
            a += 1
    N = c * k
    P = (c - 1) * k
    M = 2 * P + 2 * N + na * mr
    h = np.empty(M)
    for i in range(c - 1):
        for j in range(k):
            dy = y[i + 1, j] - y[i, j]
            h[i * k + j] = st[i, j] - dy
            h[P + i * k + j] = st[i, j] + dy
    for i in range(c):
        for j in range(k):
            h[2 * P + i * k + j] = hi[i, j] - y[i, j]
            h[2 * P + N + i * k + j] = y[i, j] - lo[i, j]
    for a in range(na):
        for m in range(mr):
            h[2 * P + 2 * N + a * mr + m] = b[act[a], m]
    bw = 2 * k if use_smooth else k
    base = np.zeros((N, bw + 1))
    for t in range(c):
        for o in range(k):
            for j in range(k - o):
                base[t * k + j, o] = H[t, j + o, j]
    if use_smooth:
        for t in range(c):
            for j in range(k):
                sd = 0.0
                so = 0.0
                if t <= c - 3:
                    sd += w[t, j]
                    so -= 2.0 * w[t, j]
                if 1 <= t <= c - 2:
                    sd += 4.0 * w[t - 1, j]
                    so -= 2.0 * w[t - 1, j]
                if t >= 2:
                    sd += w[t - 2, j]
                base[t * k + j, 0] += sd
                base[t * k + j, k] = so
                if t < c - 2:
                    base[t * k + j, 2 * k] = w[t, j]
    d = np.empty(N)
    for i in range(c):
        for j in range(k):
            d[i * k + j] = min(max(y[i, j], lo[i, j]), hi[i, j]) - y[i, j]
    Gd = np.empty(M)
    _g(d, c, k, A_act, act, Gd)
    big = -np.inf
    for i in range(c - 1):
        for j in range(k):
            big = max(big, st[i, j])
    scale = 0.1 * max(big if c > 1 else 0.1, 1e-9)
    s_ = np.empty(M)
    for i in range(M):
        s_[i] = max(h[i] - Gd[i], scale)
    # the pieces: runs of consecutive frames (nothing couples two of them)
    npc = 1
    for i in range(c - 1):
        if not adjacent[i]:
            npc += 1
    pieces = np.empty(npc + 1, dtype=np.intp)
    pieces[0] = 0
    e = 1
    for i in range(c - 1):
        if not adjacent[i]:
            pieces[e] = i + 1
            e += 1
    pieces[npc] = c
    a_edges, slack_edges, order = piece_layout(c, k, mr, pieces, act)
    hp = np.empty(order.shape[0])
    sp = np.empty(order.shape[0])
    for i in range(order.shape[0]):
        hp[i] = h[order[i]]
        sp[i] = s_[order[i]]
    z = np.full(order.shape[0], z0)
    return y, lo, hi, base, bw, g.reshape(N), hp, A_act, act, d, sp, z, pieces, slack_edges, a_edges


@njit(cache=True, nogil=True)
def interior_points(base, bw, k, g, h, A, act, d, s, z, pieces, slack_edges, a_edges, tol, max_iter, step_tol):
    """:func:`interior_point` on each of independent pieces: frames ``pieces[p] ..
    pieces[p + 1] - 1`` (``d``, ``g``, ``base`` rows of those frames), slacks ``slack_edges[p]
    .. slack_edges[p + 1] - 1`` of ``h``, ``s``, ``z`` (each piece's ``[step+, step-, upper,
    lower, rows]``), keep-out frames ``a_edges[p] .. a_edges[p + 1] - 1`` of ``A``, ``act``.
    Returns the iterations summed over the pieces."""
    total = 0
    for p in range(pieces.shape[0] - 1):
        f0 = pieces[p]
        m = pieces[p + 1] - f0
        v0 = f0 * k
        v1 = v0 + m * k
        s0 = slack_edges[p]
        s1 = slack_edges[p + 1]
        a0 = a_edges[p]
        a1 = a_edges[p + 1]
        total += interior_point(base[v0:v1], bw, m, k, g[v0:v1], h[s0:s1], A[a0:a1], act[a0:a1] - f0, d[v0:v1],
                                s[s0:s1], z[s0:s1], tol, max_iter, step_tol)
    return total


@njit(cache=True, nogil=True)
def apply_g(v, n, k, A, act, out):
    """``out = G v``: see :func:`interior_point`."""
    _g(v, n, k, A, act, out)
