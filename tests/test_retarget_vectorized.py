"""The retargeting solver's vectorized pieces against the per-frame Pinocchio code they
replace (real robot models), and the interior-point QP's bookkeeping."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mscript.retarget.bounded import bounded_qp
from mscript.retarget.ik import (
    _linearize, _min_clearance, _windows_touching, arm_problem, keepout_volumes,
)
from mscript.robots import load_robot


def _torso_head_configs(robot, n: int, seed: int) -> np.ndarray:
    """``(n, n_joints)`` standing configurations with the torso and head joints spread over
    their limits (what :func:`keepout_volumes` sees)."""
    rng = np.random.default_rng(seed)
    q = np.tile(np.asarray(robot.standing_q, dtype=float), (n, 1))
    moving = sorted(i for limb in ("torso", "head") for i in robot.limbs[limb])
    lo, hi = robot.lower[moving], robot.upper[moving]
    q[:, moving] = lo + (hi - lo) * rng.random((n, len(moving)))
    return q


@pytest.mark.parametrize("robot_name", ("g1", "romeo"))
def test_keepout_volumes_match_per_frame_forward_kinematics(robot_name):
    """The keep-out volumes brought into the arms' frame, vectorized over frames, are
    Pinocchio's per-frame ``T_root(standing) T_root(q)^-1 oMf(q)``."""
    robot = load_robot(robot_name)
    ko = robot.keepout
    q = _torso_head_configs(robot, 12, 5)
    a, b = keepout_volumes(robot, q)
    model = robot.model
    data = model.createData()
    arm_first = min(model.getJointId(robot.joint_names[i]) for i in robot.limbs["left_arm"])
    root = int(model.parents[arm_first])
    pin.forwardKinematics(model, data, np.asarray(robot.standing_q, dtype=float))
    T0 = data.oMi[root].copy()
    for t in range(len(q)):
        pin.framesForwardKinematics(model, data, q[t])
        to_arms = T0 * data.oMi[root].inverse()
        for v, f in enumerate(ko.volume_frames):
            M = to_arms * data.oMf[int(f)]
            assert np.allclose(a[t, v], M.act(ko.volume_a[v]), atol=1e-12)
            assert np.allclose(b[t, v], M.act(ko.volume_b[v]), atol=1e-12)


def test_linearize_matches_the_per_frame_residual_with_keepout_rows():
    """The vectorized linearization (control point Jacobians only on the frames that have a
    keep-out row) equals :meth:`ArmProblem.augmented` frame by frame, rows on and off, with
    moving volumes; the clearance it reports is the per-frame minimum."""
    robot = load_robot("g1")
    problem = arm_problem(robot, "left")
    n = 60
    rng = np.random.default_rng(7)
    qa = problem.lower + (problem.upper - problem.lower) * rng.random((n, len(problem.joints)))
    full = _torso_head_configs(robot, n, 8)
    volumes = keepout_volumes(robot, full)
    wrist = problem.shoulder + rng.normal(0.0, 0.2, (n, 3))
    elbow = problem.shoulder + rng.normal(0.0, 0.1, (n, 3))
    r = np.zeros((n, problem.n_rows))
    J = np.zeros((n, problem.n_rows, len(problem.joints)))
    pts = np.zeros((n, 3 + len(problem.cp_frames), 3))
    within = 0.03
    _linearize(problem, qa, np.arange(n), wrist, elbow, 0.3, volumes, r, J, within=within, pts=pts)
    on = off = 0
    clear = _min_clearance(problem, pts, volumes)
    for t in range(n):
        rt, Jt = problem.augmented(qa[t], wrist[t], elbow[t], 0.3, volumes[0][t], volumes[1][t], within=within)
        assert np.allclose(r[t], rt, atol=1e-10) and np.allclose(J[t], Jt, atol=1e-10)
        rows = np.any(Jt[6:] != 0.0, axis=1)
        on += int(rows.any())
        off += int(not rows.all())
        c, _ = problem.clearance(pts[t, 3:], volumes[0][t], volumes[1][t])
        assert abs(clear[t] - c.min()) < 1e-12
    assert on >= 5 and off >= 5                          # both kinds of frame took part


def test_windows_touching_picks_the_runs_with_a_changed_frame():
    mask = np.zeros(20, dtype=bool)
    mask[2:6] = mask[9:14] = mask[16:19] = True
    changed = np.zeros(20, dtype=bool)
    changed[10] = True
    out = _windows_touching(mask, changed)
    assert out[9:14].all() and out.sum() == 5
    changed[17] = True
    assert _windows_touching(mask, changed).sum() == 8
    changed[7] = True                                    # outside every run: all of them
    assert np.array_equal(_windows_touching(mask, changed), mask)
    assert not _windows_touching(mask, np.zeros(20, dtype=bool)).any()


def test_bounded_qp_stops_on_a_converged_iterate():
    """The interior-point method's stop on a vanishing step (the dual residual stalls late)
    still leaves an optimal, feasible offset: the same as a tight solve to 1e-6 rad."""
    rng = np.random.default_rng(3)
    n, k = 80, 3
    B = rng.normal(size=(n, k, k))
    H = np.einsum("tij,tkj->tik", B, B) + 0.1 * np.eye(k)
    g = rng.normal(size=(n, k))
    y = np.cumsum(rng.normal(0.0, 0.3, (n, k)), axis=0)
    step = np.full((n - 1, k), 0.05)
    lo, hi = np.full(k, -1.0), np.full(k, 1.0)
    w = np.full((n - 2, k), 0.5)
    d = bounded_qp(H, g, y, lo, hi, step, smooth=w, tol=1e-7)
    tight = bounded_qp(H, g, y, lo, hi, step, smooth=w, tol=1e-12, max_iter=200)
    x = y + d
    assert np.abs(d - tight).max() < 1e-5
    assert np.all(np.abs(np.diff(x, axis=0)) <= step + 1e-7) and np.all(x >= lo - 1e-7) and np.all(x <= hi + 1e-7)


def test_bounded_qp_solves_independent_pieces_each_on_its_own():
    """Pieces (runs of frames nothing couples: per-frame H and rows, no smoothing or binding
    step across) are solved one by one, each with its own iterations and stop: every piece
    agrees with that piece's QP solved alone, and the whole with the joint solve, to the
    solver's tolerance (they start from other slacks: the initial slack scale comes from the
    largest step bound, which the never-binding ones set in the whole problem)."""
    rng = np.random.default_rng(5)
    k = 4
    edges = np.array([0, 23, 24, 61, 90])                # a one-frame piece too
    n = edges[-1]
    B = rng.normal(size=(n, k, k))
    H = np.einsum("tij,tkj->tik", B, B) + 0.1 * np.eye(k)
    g = rng.normal(size=(n, k))
    y = np.cumsum(rng.normal(0.0, 0.3, (n, k)), axis=0)
    step = np.full((n - 1, k), 0.05)
    step[edges[1:-1] - 1] = 10.0                         # never binding across the pieces
    lo, hi = np.full(k, -1.0), np.full(k, 1.0)
    w = np.full((n - 2, k), 0.5)
    for e in edges[1:-1]:
        w[max(e - 2, 0):e] = 0.0                         # no triple across a piece's end
    A = np.zeros((n, 2, k))
    b = np.ones((n, 2))
    A[30:40] = rng.normal(size=(10, 2, k))               # keep-out-like rows in one piece,
    b[30:40] = np.einsum("tmk,tk->tm", A[30:40], -y[30:40]) + 0.02   # feasible (x = 0 is)
    d = bounded_qp(H, g, y, lo, hi, step, smooth=w, rows=(A, b), tol=1e-9, pieces=edges)
    joint = bounded_qp(H, g, y, lo, hi, step, smooth=w, rows=(A, b), tol=1e-9)
    assert np.abs(d - joint).max() < 1e-5
    for e0, e1 in zip(edges[:-1], edges[1:]):
        sl = slice(e0, e1)
        alone = bounded_qp(H[sl], g[sl], y[sl], lo, hi, step[e0:e1 - 1], smooth=w[e0:max(e1 - 2, e0)],
                           rows=(A[sl], b[sl]), tol=1e-9)
        assert np.abs(d[sl] - alone).max() < 1e-5
    x = y + d
    inner = np.abs(np.diff(x, axis=0)) <= step + 1e-7
    assert inner.all() and np.all(x >= lo - 1e-7) and np.all(x <= hi + 1e-7)
    assert np.all(np.einsum("tmk,tk->tm", A, d) <= b + 1e-7)


@pytest.mark.parametrize("per_frame_box", (False, True))
def test_compiled_window_assembly_gives_the_numpy_result_bit_for_bit(per_frame_box):
    """The rounds' compressed QP assembled in compiled code (``_jit.window_qp``) is the numpy
    assembly's, bit for bit: windows with pinned frames, runs that share pinned frames (one
    piece), a one-frame run, keep-out rows on some frames, per-frame boxes or joint limits."""
    from mscript.retarget.bounded import _runs, _solve_windows

    rng = np.random.default_rng(7)
    n, k = 120, 4
    mask = np.zeros(n, dtype=bool)
    mask[3:30] = mask[33:50] = mask[70] = mask[90:118] = True
    x = np.cumsum(rng.normal(0.0, 0.01, (n, k)), axis=0)
    ref = x + rng.normal(0.0, 0.05, (n, k))
    inner = np.full((n - 1, k), 0.02)
    lower, upper = np.full(k, -1.0), np.full(k, 1.0)
    if per_frame_box:
        lower, upper = np.maximum(lower, x - 0.2), np.minimum(upper, x + 0.2)
    B = rng.normal(size=(n, k, k))
    Hall = np.einsum("tij,tkj->tik", B, B) + 0.1 * np.eye(k)
    grad = rng.normal(size=(n, k))
    A = np.zeros((n, 2, k))
    b = np.ones((n, 2))
    A[10:20] = rng.normal(size=(10, 2, k))
    b[10:20] = 0.05
    args = (x, ref, lower, upper, inner, _runs(mask), mask, lambda idx: Hall[idx], grad, 1e-7)
    kw = dict(smooth=np.full(k, 0.5), rows=(A, b))
    fast = _solve_windows(*args, **kw)
    slow = _solve_windows(*args, **kw, compiled=False)
    assert np.array_equal(fast, slow)
    assert not np.array_equal(fast, x)                  # (the windows moved)


@pytest.mark.parametrize("N", (5, 9, 10, 17, 200))
def test_band_factor_written_out_for_bandwidth_8_matches_the_general_one(N):
    """The bandwidth-8 factorization (a 4-joint arm with the smoothing: every G1 and Talos QP)
    gives the general loop's factors exactly, and its solve solves the system, also on
    matrices too short for the written-out columns."""
    from mscript.retarget import _jit

    rng = np.random.default_rng(11)
    bw = 8
    A = np.zeros((N, N))
    for o in range(min(bw, N - 1) + 1):
        v = rng.normal(size=N - o) if o else rng.random(N) + 2.0 * bw
        A += np.diag(v, -o) + (np.diag(v, o) if o else 0.0)
    band = np.zeros((N, bw + 1))                      # band[j, o] = A[j + o, j]
    for o in range(min(bw, N - 1) + 1):
        band[: N - o, o] = np.diagonal(A, -o)
    fast, slow = band.copy(), band.copy()
    u = np.empty(bw + 1)
    assert _jit._band_ldl(fast, bw, u) and _jit._band_ldl_any(slow, bw, u)
    assert np.array_equal(fast, slow)
    b = rng.normal(size=N)
    x = b.copy()
    _jit._band_solve(fast, bw, x)
    assert np.abs(A @ x - b).max() < 1e-10
    not_pd = band.copy()
    not_pd[N // 2, 0] = -1.0
    assert not _jit._band_ldl(not_pd, bw, u)


@pytest.mark.parametrize("n", (2, 3, 5, 60))
def test_newton_band_and_band_product_match_the_dense_matrices(n):
    """The interior point's Newton matrix ``H + G^T W G`` (step and box rows, built row by row
    into band storage) and its band product ``H d - g + gz`` equal the dense formulas, for
    bandwidth 8 (written out) and 4 (the general loop)."""
    from mscript.retarget import _jit

    rng = np.random.default_rng(5)
    k = 4
    N = n * k
    P = (n - 1) * k
    D = np.zeros((P, N))                              # (D v)_i = v_{i + k} - v_i
    D[np.arange(P), np.arange(P) + k] = 1.0
    D[np.arange(P), np.arange(P)] = -1.0
    G = np.vstack((D, -D, np.eye(N), -np.eye(N)))
    wv = rng.random(G.shape[0]) + 0.1
    for bw in (8, 4):
        Hd = np.zeros((N, N))
        for o in range(min(bw, N - 1) + 1):
            v = rng.normal(size=N - o) if o else rng.random(N) + 2.0 * bw
            Hd += np.diag(v, -o) + (np.diag(v, o) if o else 0.0)
        base = np.zeros((N, bw + 1))
        for o in range(min(bw, N - 1) + 1):
            base[: N - o, o] = np.diagonal(Hd, -o)
        L = np.empty_like(base)
        _jit._newton_band(base, bw, n, k, wv, L)
        K = Hd + G.T @ (wv[:, None] * G)
        for o in range(min(bw, N - 1) + 1):
            assert np.allclose(L[: N - o, o], np.diagonal(K, -o), rtol=0, atol=1e-12)
        d, g, gz = rng.normal(size=(3, N))
        rd = np.empty(N)
        _jit._band_gather(base, bw, d, g, gz, rd)
        assert np.allclose(rd, Hd @ d - g + gz, rtol=0, atol=1e-12)


def test_round_gradient_and_hessian_kernels_match_the_formula():
    """The compiled Gauss-Newton terms of the bounded path's rounds: ``Ja^T (ra + Ja delta) +
    lam delta`` and ``Ja^T Ja + (reg + lam) I``, with keep-out rows counted only where active."""
    from mscript.retarget import _jit

    rng = np.random.default_rng(4)
    n, P, k = 30, 5, 4
    J = rng.normal(size=(n, 6 + P, k))
    r = rng.normal(size=(n, 6 + P))
    delta = rng.normal(size=(n, k))
    lam = rng.random(n)
    active = rng.random((n, P)) < 0.3
    Ja, ra = J.copy(), r.copy()
    Ja[:, 6:] *= active[:, :, None]
    ra[:, 6:] *= active
    grad = np.empty((n, k))
    _jit.gn_gradient(J, r, delta, lam, active, True, grad)
    ref = np.einsum("tri,tr->ti", Ja, ra + np.einsum("tri,ti->tr", Ja, delta)) + lam[:, None] * delta
    assert np.abs(grad - ref).max() < 1e-12
    frames = np.array([0, 7, 29], dtype=np.intp)
    H = np.empty((3, k, k))
    _jit.gn_hessian(J, active, True, 1e-3 + lam, frames, H)
    refH = np.einsum("tri,trj->tij", Ja[frames], Ja[frames]) + (1e-3 + lam[frames])[:, None, None] * np.eye(k)
    assert np.abs(H - refH).max() < 1e-12
    on = np.empty((n, P), dtype=bool)
    J[3, 6 + 2] = 0.0
    _jit.rows_on(J, on)
    assert np.array_equal(on, J[:, 6:].any(axis=2)) and not on[3, 2]
