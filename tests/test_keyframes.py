"""Key frames: Lowe and DP on hand-made curves, Fuzzy ART on hand-made indices, the refinement's spline
against the timing stage's, the error bounds on real clips (spline and timing path), the command."""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

from types import SimpleNamespace

import numpy as np
import pytest

from mscript.demos import read_demo
from mscript.errors import MscriptError
from mscript.keyframes import (KeyframeMotion, KeyframeOptions, as_curve, douglas_peucker, extract_keyframes,
                               fuzzy_art, interpolate, lowe, lowe_columns, select_keyframes, timing_path)
from mscript.keyframes import command
from mscript.keyframes.refine import refine_spline_keys, spline_slopes, spline_values
from mscript.retarget import Cache, retarget
from mscript.robots import load_robot

REPO = Path(__file__).resolve().parents[1]
DEMOS = REPO.parent / "shared" / "demos"
CLIPS = (
    "bandai1/dataset-1_bye_normal_001.bvh",
    "bandai1/dataset-1_bow_normal_001.bvh",
    "bandai1/dataset-1_guide_normal_001.bvh",
    "bandai2/dataset-2_wave-left-hand_normal_001.bvh",
    "bandai1/dataset-1_punch_normal_001.bvh",
    "deepmotionediting-xia/depressed_18_000.bvh",
    "xsens-blender-mvnx-io/test_mocap.bvh",
)


# ------------------------------------------------------------------ simplification


def test_lowe_straight_line_gives_two_points():
    t = np.linspace(0, 3, 91)
    for slope in (0.0, 5.0, -40.0, 300.0):
        x, y = as_curve(t, np.radians(slope * t))
        assert lowe(x, y).tolist() == [0, 90]
        assert douglas_peucker(x, y, 0.1).tolist() == [0, 90]


@pytest.mark.parametrize("apex", [0.3, 1.0, 10.0, 60.0])
def test_lowe_triangle_keeps_its_apex(apex):
    t = np.linspace(0, 2, 61)
    # a clean triangle: up to frame 39 (t = 1.3), down to frame 60
    y = np.where(t <= 1.3, apex * t / 1.3, apex * (2 - t) / 0.7)
    x = t * 90
    kept = lowe(x, y, floor=0.01)
    assert kept.tolist() == [0, 39, 60]


def test_noisy_line_lowe_keeps_few_dp_at_small_tolerance_many():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 4, 121)
    y = 20 * t + rng.normal(0, 0.5, t.size)         # degrees: a ramp with half a degree of noise
    x = t * 90
    lw = lowe(x, y, floor=1.0)
    dp = douglas_peucker(x, y, 0.5)
    assert len(lw) <= 4
    assert len(dp) >= 5 * len(lw)


def test_lowe_is_not_dp_with_a_fixed_tolerance():
    """Lowe keeps a small sharp corner on a long line but drops larger smooth noise."""
    t = np.linspace(0, 4, 401)
    x = t * 90
    y = np.where(np.abs(t - 2) < 0.02, 3.0 * (1 - np.abs(t - 2) / 0.02), 0.0)   # a 3 deg spike
    kept = lowe(x, y, floor=0.2)
    assert 200 in kept


def test_simplification_handles_short_curves():
    assert lowe(np.array([0.0]), np.array([1.0])).tolist() == [0]
    assert lowe(np.array([0.0, 1.0]), np.array([1.0, 2.0])).tolist() == [0, 1]
    assert douglas_peucker(np.array([0.0, 1.0, 2.0]), np.array([0.0, 5.0, 0.0]), 1.0).tolist() == [0, 1, 2]


def test_lowe_long_curve_no_recursion_limit():
    t = np.linspace(0, 60, 20001)
    x, y = as_curve(t, np.sin(3 * t) + 0.01 * np.sin(97 * t))
    kept = lowe(x, y)
    assert kept[0] == 0 and kept[-1] == 20000 and np.all(np.diff(kept) > 0)


def test_lowe_columns_is_lowe_on_each_column():
    t = np.linspace(0, 3, 91)
    x = t * 90
    rng = np.random.default_rng(5)
    cols = np.column_stack([
        np.where(t <= 1.3, 30 * t / 1.3, 30 * (3 - t) / 1.7),      # a triangle: its apex, frame 39
        np.zeros_like(t),                                          # still: its ends
        20 * np.sin(2 * np.pi * t) + rng.normal(0, 0.3, t.size),   # a noisy wave
        np.round(5 * np.sin(7 * t)),                               # plateaus: ties in the deviations
    ])
    for floor in (0.05, 1.0, 4.0):
        got = lowe_columns(x, cols, floor)
        assert got[0].tolist() == lowe(x, cols[:, 0], floor).tolist()
        assert got[1].tolist() == [0, 90]
        for j in range(cols.shape[1]):
            assert got[j].tolist() == lowe(x, cols[:, j], floor).tolist()
    assert lowe_columns(x, cols, 0.05)[0].tolist() == [0, 39, 90]


# -------------------------------------------------------------------------- ART


def _textbook_art(x, rho, alpha=1e-3, beta=1.0, epochs=10):
    """Fuzzy ART written straight from its definition: every category's choice, for every input."""
    W, labels = [], [-1] * len(x)
    for _ in range(epochs):
        changed = False
        for i in np.argsort(x, kind="stable"):
            inp = np.array([x[i], 1 - x[i]])
            scores = [(np.minimum(inp, w).sum() / (alpha + w.sum()), -j) for j, w in enumerate(W)
                      if np.minimum(inp, w).sum() >= rho - 1e-12]
            if scores:
                j = -max(scores)[1]
                W[j] = beta * np.minimum(inp, W[j]) + (1 - beta) * W[j]
            else:
                W.append(inp)
                j = len(W) - 1
            changed |= labels[i] != j
            labels[i] = j
        if not changed:
            break
    return labels, W


@pytest.mark.parametrize("rho", [0.0, 0.6, 0.9, 0.97, 0.995, 1.0])
def test_art_matches_the_textbook_algorithm(rho):
    rng = np.random.default_rng(int(rho * 1000))
    for n in (1, 7, 60, 300):
        x = rng.uniform(0, 1, n)
        x[: n // 3] = np.round(x[: n // 3] * 20) / 20          # repeated values too
        for beta in (1.0, 0.4):
            labels, W = _textbook_art(x, rho, beta=beta)
            art = fuzzy_art(x, rho, beta=beta)
            # the same partition (numbering aside) and the same category intervals
            pairs = {(a, b) for a, b in zip(labels, art.labels.tolist())}
            assert len(pairs) == len(set(labels)) == art.n_categories
            used = [W[a] for a, _ in sorted(pairs, key=lambda p: p[1])]
            np.testing.assert_allclose(art.weights, np.array(used), atol=1e-12)


def test_art_well_separated_groups_one_cluster_each():
    rng = np.random.default_rng(0)
    centres = np.array([0.05, 0.3, 0.55, 0.8, 0.97])
    x = np.concatenate([c + rng.uniform(-0.01, 0.01, 7) for c in centres]).clip(0, 1)
    art = fuzzy_art(x, vigilance=0.9)
    assert art.n_categories == 5
    for c in range(5):
        members = x[art.labels == c]
        assert np.ptp(members) < 0.03
    # the vigilance bounds each cluster's width by 1 - rho
    assert np.all(np.diff(art.intervals, axis=1) <= 0.1 + 1e-12)


def test_art_vigilance_one_gives_one_cluster_per_distinct_value():
    x = np.array([0.1, 0.1, 0.2, 0.35, 0.35, 0.9, 0.91])
    art = fuzzy_art(x, vigilance=1.0)
    assert art.n_categories == len(np.unique(x))
    assert fuzzy_art(x, vigilance=0.0).n_categories == 1


def test_art_is_order_independent_by_construction_and_validates():
    x = np.array([0.9, 0.1, 0.5, 0.12, 0.52])
    a, b = fuzzy_art(x, 0.9), fuzzy_art(x[::-1], 0.9)
    assert a.n_categories == b.n_categories == 3
    with pytest.raises(ValueError):
        fuzzy_art(np.array([1.5]), 0.5)


def test_select_keyframes_one_per_cluster_at_its_centre_plus_ends():
    cands = np.array([0, 10, 11, 12, 50, 51, 99])
    keys = select_keyframes(cands, 100, vigilance=0.95)
    assert keys.tolist() == [0, 11, 50, 99]          # [10, 12] -> 11, [50, 51] -> 50 (a tie: the earlier)
    assert select_keyframes(cands, 100, vigilance=1.0).tolist() == cands.tolist()
    # the centre of the interval, not a member: two joints turning at 20 and 24 give frame 22
    assert select_keyframes(np.array([0, 20, 24, 99]), 100, vigilance=0.95).tolist() == [0, 22, 99]


# ------------------------------------------------------------------ refinement


def test_refinement_spline_is_the_timing_stage_spline():
    from mscript.timing.pathtime import QuinticPath, _clamped_spline

    rng = np.random.default_rng(2)
    for k in (2, 3, 4, 9, 60):
        x = np.cumsum(rng.uniform(0.02, 0.5, k))
        y = rng.normal(0, 1, (k, 3))
        m = spline_slopes(x, y)
        np.testing.assert_allclose(m, _clamped_spline(x, y)[0], atol=1e-10)
        t = np.linspace(x[0], x[-1], 301)
        np.testing.assert_allclose(spline_values(x, y, m, t), QuinticPath(x - x[0], y)(t - x[0]), atol=1e-10)
        np.testing.assert_allclose(spline_values(x, y, m, t), interpolate(x, y, t), atol=1e-10)



def test_refinement_kernels_are_their_plain_definitions():
    """The in-place arithmetic of the refinement's hot paths (issue 5's speed) against the plain
    expressions it replaced: the same numbers bit for bit where the operations are the same, and the
    local window errors against the spline through each window's knots evaluated frame by frame."""
    from mscript.keyframes import refine

    rng = np.random.default_rng(5)
    x = np.cumsum(rng.uniform(0.02, 0.5, 12))
    y, m = rng.normal(0, 1, (12, 4)), rng.normal(0, 1, (12, 4))
    t = np.linspace(x[0], x[-1], 257)
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2)
    h = (x[i + 1] - x[i])[:, None]
    plain = refine._hermite((t - x[i])[:, None] / h, h, y[i], y[i + 1], m[i], m[i + 1])
    assert np.array_equal(spline_values(x, y, m, t), plain)
    # the frames inside windows and their intervals: the count of inner knots at or before each frame,
    # including windows whose knots are neighbours (intervals without frames)
    for trial in range(50):
        P = int(rng.integers(2, 7))
        knots = np.sort(np.stack([rng.choice(60, P, replace=False) for _ in range(8)]), axis=1)
        if trial % 3 == 0:
            knots[:, 1:] = knots[:, :1] + np.arange(1, P)
        starts, win, f, seg = refine._frames_of(knots)
        assert np.array_equal(seg, (knots[win, 1:-1] <= f[:, None]).sum(axis=1))
    a = np.sort(rng.choice(500, 40, replace=False))
    b = np.sort(np.concatenate([a[::2], [501, 503]]))
    assert np.array_equal(refine._union(a, [7, 7, 600], np.zeros((2, 0), dtype=int)), np.union1d(a, [7, 600]))
    assert np.array_equal(refine._changed(a, b), np.setxor1d(a, b))
    # the local errors of replacing the keys inside windows by new frames
    n = 120
    tt = np.arange(n) / 30.0
    Y = np.cumsum(rng.normal(0, 2, (n, 3)), axis=0)
    st = refine._State(tt, Y, np.array([0, 9, 20, 31, 47, 60, 72, 88, 101, 119]))
    windows = np.array([[0, 3], [2, 6], [5, 9]])
    new = np.array([[5, 25], [30, 52], [70, 95]])
    mx, dsse = refine._window_errors(tt, Y, st, windows, new)
    for r, (wa, wb) in enumerate(windows):
        kn = np.concatenate([[st.keys[wa]], new[r], [st.keys[wb]]])
        M = refine._window_slopes(tt[kn][None], Y[kn][None], st.m[wa][None], st.m[wb][None])[0]
        fr = np.arange(st.keys[wa] + 1, st.keys[wb])
        e = spline_values(tt[kn], Y[kn], M, tt[fr]) - Y[fr]
        np.testing.assert_allclose(mx[r], np.abs(e).max(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dsse[r], (e * e - st.err[fr] ** 2).sum(axis=0), rtol=1e-9, atol=1e-9)

def test_refinement_bounds_a_hand_made_curve():
    t = np.linspace(0, 4, 121)
    y = np.column_stack([40 * np.sin(2 * np.pi * 0.75 * t), np.where(t < 2, 0.0, 30.0)])   # deg; a step
    keys = refine_spline_keys(t, y, np.array([0, 120]), 3.0, 8.0)
    e = np.abs(interpolate(t[keys], y[keys], t) - y)
    assert e.max() <= 8.0 + 1e-9 and np.sqrt((e ** 2).mean(axis=0)).max() <= 3.0 + 1e-9
    assert keys[0] == 0 and keys[-1] == 120 and len(keys) < 40
    # three cycles of a wave need a few keys per cycle
    assert len(keys) >= 7


# ------------------------------------------------------------------ real clips


@pytest.fixture(scope="module")
def robot():
    return load_robot("g1")


@pytest.fixture(scope="module")
def paths(robot, tmp_path_factory):
    cache = Cache(tmp_path_factory.mktemp("retarget"))
    out = {}
    for clip in CLIPS:
        f = DEMOS / clip
        assert f.is_file(), f"missing demo {f}"
        out[clip] = retarget(read_demo(f), robot, cache=cache)
    return out


#: The spline extraction with fitted postures (the default plays quintic keys that carry their tangents).
SPLINE = KeyframeOptions(interpolation="spline")


@pytest.mark.parametrize("clip", CLIPS)
def test_reconstruction_within_bounds_on_real_clips(clip, paths):
    path = paths[clip]
    opt = SPLINE
    motion = extract_keyframes(path, opt, source=clip)
    assert motion.lower is None
    err = motion.error(path)
    assert err.worst_rms_deg <= opt.rms_tolerance + 1e-9
    assert err.worst_max_deg <= opt.max_tolerance + 1e-9
    assert motion.compression >= 3.0
    assert motion.indices[0] == 0 and motion.indices[-1] == path.n_frames - 1
    # fitted key postures: inside the range the demonstration covers, joint by joint
    q = np.asarray(path.q)
    assert np.all(motion.q >= q.min(axis=0) - 1e-12) and np.all(motion.q <= q.max(axis=0) + 1e-12)
    dense = extract_keyframes(path, KeyframeOptions(interpolation="spline", fit_postures=False), source=clip)
    np.testing.assert_array_equal(dense.q, path.q[dense.indices])
    assert motion.n_keyframes <= dense.n_keyframes
    # playback passes through every key posture
    np.testing.assert_allclose(motion.reconstruct(motion.times), motion.q, atol=1e-12)
    assert not motion.q.flags.writeable


@pytest.mark.parametrize("interpolation", ("quintic", "spline"))
@pytest.mark.parametrize("clip", CLIPS)
def test_with_position_limits_the_error_is_the_timing_paths(clip, interpolation, paths, robot):
    """With the robot's limits the playback is the timing stage's path (clipped postures, QuinticPath,
    s from the first key, the keys' tangents: as time_segment builds it), and the bounds hold on it."""
    from mscript.timing.pathtime import QuinticPath

    path = paths[clip]
    lo, hi = np.array(robot.lower, float), np.array(robot.upper, float)
    writeable = np.asarray(robot.lower).flags.writeable
    motion = extract_keyframes(path, KeyframeOptions(interpolation=interpolation), source=clip,
                               position_limits=(robot.lower, robot.upper))
    assert np.asarray(robot.lower).flags.writeable == writeable          # the robot's own arrays untouched
    np.testing.assert_array_equal(motion.lower, lo)
    assert (motion.velocities is None) == (interpolation == "spline")
    s = np.asarray(path.times, float) - path.times[0]
    played = QuinticPath(motion.times - motion.times[0], np.clip(motion.q, lo, hi), lo, hi,
                         v=motion.velocities, a=motion.accelerations)(s)
    np.testing.assert_allclose(motion.reconstruct(s), played, atol=1e-12)
    d = np.degrees(played - path.q)
    assert np.abs(d).max() <= 8.0 + 1e-9
    assert np.sqrt((d ** 2).mean(axis=0)).max() <= 3.0 + 1e-9
    err = motion.error(path)
    assert err.worst_max_deg == pytest.approx(np.abs(d).max(), abs=1e-9)


def test_timing_path_flattens_at_a_limit_where_the_spline_would_overshoot():
    # a joint driven against its upper limit (1 rad), held there, and back: the spline overshoots
    t = np.linspace(0, 2, 61)
    q = np.clip(1.4 * np.sin(np.pi * t / 2), -1, 1)[:, None]
    keys = np.array([0, 10, 20, 40, 50, 60])
    lo, hi = np.array([-1.0]), np.array([1.0])
    spline = interpolate(t[keys], q[keys], t)
    played = timing_path(t[keys], q[keys], t, lo, hi)
    assert spline.max() > 1.0 + 1e-3                  # the plain spline leaves the limits
    assert played.max() <= 1.0 + 1e-9                 # the timing stage's path does not
    path = SimpleNamespace(times=t, q=q, joint_names=("j",), limbs=(), robot="r", n_frames=61, duration=2.0)
    m = extract_keyframes(path, position_limits=(lo, hi))
    d = np.degrees(m.reconstruct(t) - q)
    assert np.abs(d).max() <= 8.0 + 1e-9 and np.sqrt((d ** 2).mean()) <= 3.0 + 1e-9
    with pytest.raises(MscriptError):
        extract_keyframes(path, position_limits=(hi, lo))


def test_few_keys_are_left_removable(paths):
    """The batched pruning estimates removals locally; check exactly that it left little to remove."""
    path = paths["bandai2/dataset-2_wave-left-hand_normal_001.bvh"]
    m = extract_keyframes(path, KeyframeOptions(interpolation="spline", fit_postures=False))
    t = np.asarray(path.times, float)
    moving = np.ptp(path.q, axis=0) > 0
    y = np.degrees(path.q[:, moving])
    removable = 0
    for r in range(1, m.n_keyframes - 1):
        keys = np.delete(m.indices, r)
        e = np.abs(interpolate(t[keys], y[keys], t) - y)
        removable += e.max() <= 8.0 and np.sqrt((e ** 2).mean(axis=0)).max() <= 3.0
    assert removable <= 0.1 * m.n_keyframes


def test_compression_on_calm_clips(paths):
    for clip in ("bandai1/dataset-1_bye_normal_001.bvh", "bandai1/dataset-1_guide_normal_001.bvh",
                 "deepmotionediting-xia/depressed_18_000.bvh"):
        assert extract_keyframes(paths[clip]).compression >= 8.0, clip


def test_paper_method_and_dp(paths):
    path = paths["bandai2/dataset-2_wave-left-hand_normal_001.bvh"]
    paper = extract_keyframes(path, KeyframeOptions(refine=False))
    dp = extract_keyframes(path, KeyframeOptions(method="dp", floor=3.0, refine=False))
    for m in (paper, dp):
        assert 2 < m.n_keyframes < path.n_frames / 3
    pchip = extract_keyframes(path, KeyframeOptions(interpolation="pchip"))
    assert pchip.error(path).worst_max_deg <= 8.0 + 1e-9


def test_keyframe_motion_validates():
    with pytest.raises(MscriptError):
        KeyframeMotion(times=np.array([0.0, 0.0]), q=np.zeros((2, 1)), joint_names=("a",), limbs=(),
                       source="", robot="r", indices=np.array([0, 1]), frames=2)
    with pytest.raises(MscriptError):
        KeyframeOptions(floor=0.0)
    np.testing.assert_allclose(interpolate(np.array([0.0, 1.0]), np.array([[0.0], [2.0]]), np.array([-1, 0.5, 3])),
                               [[0.0], [1.0], [2.0]])


# --------------------------------------------------------------------- fitted key postures


def test_spline_basis_is_the_clamped_spline():
    """The B-spline rows of fit.py reproduce the timing stage's spline through any key values."""
    from mscript.keyframes.fit import spline_basis

    rng = np.random.default_rng(4)
    t = np.arange(100) / 30
    for K in (2, 3, 4, 5, 9, 40):
        keys = np.r_[0, np.sort(rng.choice(np.arange(1, 99), K - 2, replace=False)), 99]
        S = _dense_rows(spline_basis(t[keys], t))
        T = _dense_rows(spline_basis(t[keys], t[keys]))
        y = rng.normal(size=(K, 3))
        np.testing.assert_allclose(S @ np.linalg.solve(T, y), interpolate(t[keys], y, t), atol=1e-9)


def _dense_rows(basis):
    out = np.zeros((len(basis.start), basis.K))
    for r, (s, v) in enumerate(zip(basis.start, basis.vals)):
        out[r, s:s + len(v)] = v
    return out


def test_fit_is_least_squares_then_least_rms_within_the_max_bound(paths):
    """Without a binding bound the fit is the least-squares spline; with the max bound it keeps it and its
    RMS is the constrained optimum (SLSQP on the same convex problem, to 1e-3 deg)."""
    from scipy.optimize import linprog, minimize

    from mscript.keyframes.fit import FitBounds, fit_key_values, spline_basis
    from mscript.keyframes.motion import FIT_MARGIN

    path = paths["bandai1/dataset-1_bye_normal_001.bvh"]
    t = np.asarray(path.times, float)
    j = int(np.argmax(np.ptp(path.q, axis=0)))
    d = np.degrees(path.q[:, j:j + 1])
    keys = np.unique(np.rint(np.linspace(0, len(t) - 1, 7)).astype(int))
    S = _dense_rows(spline_basis(t[keys], t)) @ np.linalg.inv(_dense_rows(spline_basis(t[keys], t[keys])))
    free = FitBounds(d, d - 1e6, d + 1e6, np.array([-1e6]), np.array([1e6]), pin_ends=False)
    y, val = fit_key_values(t, keys, free)
    np.testing.assert_allclose(y[:, 0], np.linalg.lstsq(S, d[:, 0], rcond=None)[0], atol=1e-8)
    e_ls = np.abs(S @ y[:, 0] - d[:, 0]).max()
    # the least max error any key values give (an LP), and a bound between it and least squares' max
    n, K = S.shape
    lp = linprog(np.r_[np.zeros(K), 1.0], A_ub=np.block([[S, -np.ones((n, 1))], [-S, -np.ones((n, 1))]]),
                 b_ub=np.r_[d[:, 0], -d[:, 0]], bounds=[(None, None)] * K + [(0, None)], method="highs")
    assert lp.success and lp.x[-1] < e_ls - 0.5
    mx = 0.5 * (lp.x[-1] + e_ls)                                     # feasible and binding
    fb = FitBounds(d, d - mx, d + mx, np.array([-1e6]), np.array([1e6]), pin_ends=False)
    y, val = fit_key_values(t, keys, fb)
    e = S @ y[:, 0] - d[:, 0]
    assert np.abs(e).max() <= mx + FIT_MARGIN          # the penalty leaves a bound broken by ~v / mu
    res = minimize(lambda v: float(((S @ v - d[:, 0]) ** 2).sum()), y[:, 0], method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda v: mx - np.abs(S @ v - d[:, 0])}],
                   options={"ftol": 1e-12, "maxiter": 500})
    assert res.success
    assert np.sqrt((e ** 2).mean()) <= np.sqrt(((S @ res.x - d[:, 0]) ** 2).mean()) + 1e-3


def test_fitted_postures_need_fewer_keys_and_keep_the_bounds_when_played(robot):
    """byebye on G1: 18 keys with the dense postures, at most 15 (8x) with fitted ones, both bounds kept on
    the timing path, key postures within the limits and the demonstrated range."""
    path = retarget(read_demo(DEMOS / "bandai1/dataset-1_byebye_normal_001.bvh"), robot, cache=Cache.default())
    limits = (robot.lower, robot.upper)
    dense = extract_keyframes(path, KeyframeOptions(interpolation="spline", fit_postures=False),
                              position_limits=limits)
    fitted = extract_keyframes(path, SPLINE, position_limits=limits)
    assert fitted.compression >= 8.0 > dense.compression
    err = fitted.error(path)
    assert err.worst_rms_deg <= 3.0 + 1e-9 and err.worst_max_deg <= 8.0 + 1e-9
    q = np.asarray(path.q)
    assert np.all(fitted.q >= np.maximum(q.min(axis=0), robot.lower) - 1e-12)
    assert np.all(fitted.q <= np.minimum(q.max(axis=0), robot.upper) + 1e-12)
    assert not np.allclose(fitted.q, q[fitted.indices])
    # it starts and ends where the demonstration does (pieces chain)
    np.testing.assert_array_equal(fitted.q[[0, -1]], q[[0, -1]])


# --------------------------------------------------------------------- command


def test_command_writes_json(tmp_path, monkeypatch):
    monkeypatch.setenv("MSCRIPT_CACHE", str(tmp_path / "cache"))
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    out = tmp_path / "sub" / "wave.json"
    args = parser.parse_args([str(REPO / "library" / "demos" / "wave.bvh"), "--robot", "g1",
                              "--using", "left arm", "-o", str(out)])
    buf = io.StringIO()
    assert command.run(args, stdout=buf) == 0
    doc = json.loads(out.read_text())
    assert doc["robot"] == "g1" and len(doc["joint_names"]) == 29
    assert {"keyframes", "frames", "rms_error_deg", "max_error_deg"} <= set(doc)
    keys = doc["keyframes"]
    assert keys[0]["index"] == 0 and keys[-1]["index"] == doc["frames"] - 1
    assert all(len(k["q"]) == 29 for k in keys) and keys[0]["time"] == 0.0
    assert all(a["time"] < b["time"] for a, b in zip(keys, keys[1:]))
    assert doc["max_error_deg"] <= 8.0 and doc["rms_error_deg"] <= 3.0
    assert "key frames" in buf.getvalue() and not list(out.parent.glob("*.tmp"))
    # the keys carry their tangents; the motion starts and ends at rest
    assert doc["interpolation"] == "quintic"
    assert all(len(k["dq"]) == len(k["ddq"]) == 29 for k in keys)
    assert not any(keys[0]["dq"]) and not any(keys[-1]["dq"]) and any(any(k["dq"]) for k in keys)
    # postures only: the spline, more keys, no tangents
    spline = tmp_path / "spline.json"
    args = parser.parse_args([str(REPO / "library" / "demos" / "wave.bvh"), "--robot", "g1",
                              "--using", "left arm", "-o", str(spline), "--postures-only"])
    assert command.run(args, stdout=io.StringIO()) == 0
    other = json.loads(spline.read_text())
    assert other["interpolation"] == "spline" and "dq" not in other["keyframes"][0]
    assert len(other["keyframes"]) >= len(keys) and other["max_error_deg"] <= 8.0


def test_command_errors(tmp_path):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    args = parser.parse_args([str(REPO / "library" / "demos" / "wave.bvh"), "--robot", "g1",
                              "--using", "left amr", "-o", str(tmp_path / "x.json")])
    with pytest.raises(MscriptError):
        command.run(args, stdout=io.StringIO())
