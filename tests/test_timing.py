"""Timing: on-path, jerk-limited path timing + ruckig transitions, on the real g1 limits."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from mscript.errors import MscriptError, Span
from conftest import assert_inside
from mscript.timing import Limits, path_deviation, sample, time_segment, transition
from mscript.timing.parameterize import (jerk_bound_duration, toppra_optimal_duration,
                                         uniform_scaling_duration)

SPAN = Span("test.motion", 3, 5, 3, 12)


def smooth_walk(g1, limits, T=12.0, hz=30.0, amp=0.5, seed=0):
    """A smooth random walk through 29-joint postures, at rest at both ends,
    kept away from the position limits."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(T * hz) + 1) / hz
    q = np.tile(g1.standing_q, (len(t), 1)).astype(float)
    for j in range(limits.n_joints):
        for k in range(4):
            f = rng.uniform(0.05, 0.5)
            q[:, j] += amp * rng.uniform(0.02, 0.2) / (1 + k) * np.sin(2 * np.pi * f * t + rng.uniform(0, 6.3))
    w = np.clip(np.minimum(t, T - t) / 1.0, 0, 1)
    w = w * w * (3 - 2 * w)
    q = g1.standing_q + (q - g1.standing_q) * w[:, None]
    mid = 0.5 * (limits.q_min + limits.q_max)
    half = 0.5 * (limits.q_max - limits.q_min) * 0.9
    return np.clip(q, mid - half, mid + half), t


def jump_path(g1, limits):
    """Slow motion with a fast 1.2 rad jump of the left elbow in 0.1 s at 2 s."""
    t = np.arange(0, 4.0 + 1e-9, 1 / 30)
    q = np.tile(g1.standing_q, (len(t), 1)).astype(float)
    j = limits.index("left_elbow_joint")
    x = np.clip((t - 2.0) / 0.1, 0, 1)
    q[:, j] = 1.3 - 1.2 * (x * x * (3 - 2 * x))
    return q, t, j


def test_import_is_light():
    code = ("import sys, mscript.timing, mscript.timing.trajectory;"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('toppra','ruckig','matplotlib')"
            " or m.startswith('scipy.interpolate')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_limits_from_robot(g1):
    lim = Limits.from_robot(g1, velocity_scale=0.8)
    assert np.allclose(lim.v_max, 0.8 * g1.velocity)
    assert np.array_equal(lim.a_max, g1.acceleration) and np.array_equal(lim.j_max, g1.jerk)
    with pytest.raises(MscriptError):
        Limits.from_robot(g1, velocity_scale=1.5)
    with pytest.raises(MscriptError):
        Limits.from_robot(g1, velocity_scale=0)


def test_walk_inside_limits_and_tempo(g1, limits):
    q, t = smooth_walk(g1, limits)
    seg = time_segment(q, t, limits, label="walk", span=SPAN)
    assert seg.duration >= seg.demonstrated - 1e-9
    traj = sample([seg], limits, 100.0, robot_name="g1")
    assert_inside(traj, limits)
    assert traj.duration >= t[-1] - 1e-9
    # source map points at the script
    assert traj.source_at(traj.duration / 2).span == SPAN


def test_slow_path_keeps_demonstrated_duration(g1, limits):
    q, t = smooth_walk(g1, limits, T=8.0, amp=0.15, seed=3)
    seg = time_segment(q, t, limits, label="slow")
    assert not seg.warnings
    traj = sample([seg], limits, 100.0)
    assert_inside(traj, limits)
    # the jerk stage's averaging window costs its width once (half at each end)
    assert t[-1] - 1e-9 <= traj.duration <= t[-1] + seg.info["window"] + 0.01 + 1e-9


def test_speed_scales_tempo(g1, limits):
    q, t = smooth_walk(g1, limits, T=8.0, amp=0.15, seed=3)
    seg = time_segment(q, t, limits, speed=0.5)
    assert seg.duration >= 2 * t[-1] - 1e-9
    assert seg.duration <= 2 * t[-1] + seg.info["window"] + 0.01


def test_jump_is_slowed_with_warning(g1, limits):
    q, t, j = jump_path(g1, limits)
    seg = time_segment(q, t, limits, label="jump", span=SPAN)
    assert seg.duration > t[-1] + 0.1
    assert seg.warnings and all(w.severity == "warning" and w.span == SPAN for w in seg.warnings)
    sl = max(seg.slowdowns, key=lambda s: s.ratio)
    assert sl.joints[0] == "left_elbow_joint"
    assert 1.75 <= sl.demo_start <= 2.05 and 2.05 <= sl.demo_end <= 2.4
    assert "left elbow" in seg.warnings[0].message and "more time than demonstrated" in seg.warnings[0].message
    traj = sample([seg], limits, 100.0)
    assert_inside(traj, limits)


def test_fastest_vs_optimal_and_uniform(g1, limits):
    q, t, _ = jump_path(g1, limits)
    seg = time_segment(q, t, limits, fastest=True)
    traj = sample([seg], limits, 100.0)
    assert_inside(traj, limits)
    optimal = toppra_optimal_duration(q, t, limits)
    # the v/a optimum on the grid fastest mode plans on (split where the
    # coarse grid misses acceleration between its points): no shorter timing
    fine = toppra_optimal_duration(q, t, limits, solver="own", refined=True)
    uniform = uniform_scaling_duration(q, t, limits)
    jerk_bound = jerk_bound_duration(q, t, limits)
    assert traj.duration >= fine * 0.999
    # a 1.2 rad jump in 0.1 s: measured 1.01x toppra's optimum (on its default
    # grid), 1.06x the jerk bound, 15x shorter than uniform scaling: docs/timing.md
    assert traj.duration <= optimal * 1.05
    assert traj.duration <= jerk_bound * 1.12
    assert uniform >= 1.5 * traj.duration


def test_own_reachability_matches_toppra(g1, limits):
    q, t = smooth_walk(g1, limits, T=6.0, seed=4)
    own = toppra_optimal_duration(q, t, limits, solver="own")
    ref = toppra_optimal_duration(q, t, limits)
    assert own == pytest.approx(ref, rel=5e-3)


def test_converged_optimum_is_the_lowest_reference(g1, limits):
    # the v/a optimum falls as the grid gets finer (a coarse grid holds d2s/dt2
    # constant over each interval) and converges: 32 pieces per interval is
    # within 0.3% of 64; toppra agrees on the same finer grid; no timing of
    # fastest mode (nor toppra on its own grid) beats the converged optimum
    for q, t in (jump_path(g1, limits)[:2], smooth_walk(g1, limits, T=6.0, seed=4)):
        refined = toppra_optimal_duration(q, t, limits, solver="own", refined=True)
        conv = toppra_optimal_duration(q, t, limits, solver="own", subdivide=32)
        finer = toppra_optimal_duration(q, t, limits, solver="own", subdivide=64)
        assert finer <= conv * (1 + 1e-9) and conv <= refined * (1 + 1e-9)
        assert finer == pytest.approx(conv, rel=3e-3)
        assert toppra_optimal_duration(q, t, limits, subdivide=4) == pytest.approx(
            toppra_optimal_duration(q, t, limits, solver="own", subdivide=4), rel=5e-3)
        assert toppra_optimal_duration(q, t, limits, automatic_grid=True) >= conv * 0.999
        assert time_segment(q, t, limits, fastest=True).duration >= conv * 0.999
        assert jerk_bound_duration(q, t, limits, subdivide=32) >= conv * (1 - 1e-9)


def test_timing_imports_neither_toppra_nor_scipy_interpolate():
    code = ("import sys, numpy as np\n"
            "from mscript.robots import load_robot\n"
            "from mscript.timing import Limits, time_segment, sample, transition\n"
            "g1 = load_robot('g1'); lim = Limits.from_robot(g1)\n"
            "t = np.arange(31) / 30.0; q = np.tile(g1.standing_q, (31, 1))\n"
            "q[:, lim.index('left_elbow_joint')] -= 0.3 * np.sin(np.pi * t) ** 2\n"
            "seg = time_segment(q, t, lim)\n"
            "sample([transition(g1.standing_q, q[0], lim), seg], lim)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('toppra', 'matplotlib')"
            " or m.startswith('scipy.interpolate')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", ["boxing", "dance_a", "dance_b"])
def test_demos_stay_on_path(g1, limits, name):
    from scipy.interpolate import CubicSpline

    from mscript.demos import read_demo
    from mscript.retarget import Cache, retarget  # noqa: F401 - Cache: the retargeting cache

    from pathlib import Path
    demo = Path(__file__).resolve().parents[1] / "library" / "demos" / f"{name}.bvh"
    jp = retarget(read_demo(demo), g1)
    s = jp.times - jp.times[0]
    for fastest in (False, True):
        seg = time_segment(jp.q, jp.times, limits, fastest=fastest, label=name)
        traj = sample([seg], limits, 100.0)
        assert_inside(traj, limits)
        path = seg.evaluate.timer.path
        # the path passes through every posture ...
        assert np.abs(path(s) - np.clip(jp.q, limits.q_min, limits.q_max)).max() < 1e-9
        # ... and is scipy's clamped cubic spline except next to knots flattened
        # to keep a joint inside its limits
        cs = CubicSpline(s, jp.q, axis=0, bc_type="clamped")
        mid = 0.5 * (s[1:] + s[:-1])
        free = ~(path.flattened[:-1] | path.flattened[1:])
        assert np.abs(path(mid) - cs(mid))[free].max() < 1e-9
        # the output stays on that path
        dev = path_deviation(traj, seg, traj.meta["timing"]["segments"][0])
        assert dev <= 1e-3, dev
        if fastest:
            # measured 0.93-0.95x the optimum on the default grid, 1.02-1.09x
            # on the refined grid fastest mode plans on (docs/timing.md)
            opt = toppra_optimal_duration(jp.q, jp.times, limits, solver="own")
            fine = toppra_optimal_duration(jp.q, jp.times, limits, solver="own", refined=True)
            assert fine * 0.999 <= traj.duration <= fine * 1.15
            assert traj.duration <= opt * 1.05


def test_gentle_lowering_is_shorter_and_inside(g1, limits):
    # fastest mode lowers a failing window by half the factor each round
    # (more rounds): on heart shorter than full steps (2% with the retargeting
    # of Dec 12, 0.7% with that of Dec 13, 0.5% since failing samples lower
    # only their own window, with the trailing window; 0.2% with fastest
    # mode's centred one; with its looser first caps, FASTEST_JERK_SHARE and
    # FASTEST_U_SHARE, 1.0% and 1.3%), every 100 Hz sample still inside
    from pathlib import Path

    from mscript.demos import read_demo
    from mscript.retarget import retarget
    from mscript.timing.parameterize import (ACCELERATION_SHARE, END_REFINEMENT, FASTEST_ACCELERATION_SHARE,
                                             FASTEST_CENTERED, FASTEST_JERK_SHARE, FASTEST_SPLIT,
                                             FASTEST_TEMPO_CAP, FASTEST_U_SHARE, FASTEST_VELOCITY_SHARE,
                                             MAX_GRID_STEP, VELOCITY_SHARE, _grid, _Path, _subdivide,
                                             smoothing_window)
    from mscript.timing.pathtime import PathTimer, refine_grid, split_points

    folder = Path(__file__).resolve().parents[1] / "library" / "demos"
    jp = retarget(read_demo(folder / "heart.bvh"), g1)
    q = np.clip(jp.q, limits.q_min, limits.q_max)
    s = jp.times - jp.times[0]
    path = _Path(s, q, limits)
    cols = np.flatnonzero(np.ptp(q, axis=0) > 0)
    grid = refine_grid(path, _grid(s, MAX_GRID_STEP, END_REFINEMENT), cols, limits.v_max[cols] * VELOCITY_SHARE,
                       limits.a_max[cols] * ACCELERATION_SHARE, FASTEST_TEMPO_CAP)
    grid = _subdivide(grid, FASTEST_SPLIT)  # the grid fastest mode plans on
    out = {}
    for gentle in (False, True):
        for centered in (False, True):
            timer = PathTimer(path, grid, limits.v_max, limits.a_max, limits.j_max, v_share=FASTEST_VELOCITY_SHARE,
                              a_share=FASTEST_ACCELERATION_SHARE, sd_cap=FASTEST_TEMPO_CAP,
                              window=smoothing_window(limits), cols=cols, gentle=gentle,
                              points=split_points(FASTEST_SPLIT), centered=centered,
                              jerk_share=FASTEST_JERK_SHARE, u_share=FASTEST_U_SHARE)
            timer.refine(0.01)
            r, _ = timer.ratios_at(0.01, np.arange(timer.n_samples(0.01) + 1))
            assert r.max() <= 1.0
            out[gentle, centered] = timer.timing.duration
    assert out[True, False] <= 0.997 * out[False, False]
    assert out[True, True] <= 0.999 * out[False, True]
    seg = time_segment(jp.q, jp.times, limits, fastest=True)
    assert seg.duration == out[True, FASTEST_CENTERED]


def test_transition_rest_to_rest_shortest(g1, limits):
    import ruckig

    q0 = g1.standing_q.copy()
    q1 = q0.copy()
    q1[limits.index("left_shoulder_pitch_joint")] = -1.5
    q1[limits.index("waist_yaw_joint")] = 0.6
    seg = transition(q0, q1, limits, label="to wave")
    n = limits.n_joints
    inp = ruckig.InputParameter(n)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (limits.v_max.tolist(), limits.a_max.tolist(),
                                                           limits.j_max.tolist())
    tr = ruckig.Trajectory(n)
    ruckig.Ruckig(n).calculate(inp, tr)
    assert seg.duration == pytest.approx(tr.duration, rel=1e-12)
    traj = sample([seg], limits, 100.0)
    assert_inside(traj, limits)
    assert np.allclose(traj.q[0], q0) and np.allclose(traj.q[-1], q1, atol=1e-9)
    assert tr.duration <= traj.duration <= tr.duration + 0.01 + 1e-9


def test_sequence_source_map_and_at_time(g1, limits):
    q, t = smooth_walk(g1, limits, T=4.0, amp=0.2, seed=5)
    tr_in = transition(g1.standing_q, q[0], limits, label="into walk")
    seg = time_segment(q, t, limits, label="walk", span=SPAN)
    tr_out = transition(q[-1], g1.standing_q, limits, label="back")
    traj = sample([tr_in, seg, tr_out], limits, 100.0)
    assert_inside(traj, limits)
    labels = [iv.label for iv in traj.source_map]
    assert labels == ["into walk", "walk", "back"]
    mid = traj.source_map[1]
    assert traj.source_at(0.5 * (mid.start + mid.end)).span == SPAN
    for k in (0, 7, traj.n_samples // 2, traj.n_samples - 1):
        qa, va, aa = traj.at_time(float(traj.times[k]))
        assert np.allclose(qa, traj.q[k]) and np.allclose(va, traj.qd[k]) and np.allclose(aa, traj.qdd[k])


def test_rate_and_velocity_scale(g1):
    lim = Limits.from_robot(g1, velocity_scale=0.8)
    q, t, _ = jump_path(g1, lim)
    traj = sample([time_segment(q, t, lim)], lim, 250.0)
    assert traj.rate == 250.0 and np.allclose(np.diff(traj.times), 1 / 250)
    assert_inside(traj, lim)


def test_deterministic(g1, limits):
    q, t = smooth_walk(g1, limits, T=4.0, seed=9)
    a = sample([time_segment(q, t, limits)], limits, 100.0)
    b = sample([time_segment(q.copy(), t.copy(), limits)], limits, 100.0)
    for x, y in ((a.q, b.q), (a.qd, b.qd), (a.qdd, b.qdd), (a.times, b.times)):
        assert x.tobytes() == y.tobytes()


def test_key_frames(g1, limits):
    t = np.array([0.0, 1.0, 2.0, 3.5])
    q = np.tile(g1.standing_q, (4, 1))
    j = limits.index("right_shoulder_pitch_joint")
    q[:, j] = [0.0, -1.2, -0.4, 0.0]
    seg = time_segment(q, t, limits, label="keys")
    assert seg.info["grid_points"] > 4 * 10
    assert_inside(sample([seg], limits, 100.0), limits)


def test_key_path_touching_a_limit_stays_inside(g1, limits):
    """Key frames unevenly spaced, one 9 mrad under the elbow's upper limit, then a
    long interval: the spline's sharp turn past the limit falls between the
    points a sampled overshoot check looks at (the "left the position limits"
    error of stochastic key-frame paths). The path must stay inside everywhere."""
    j = limits.index("right_elbow_joint")
    hi = float(limits.q_max[j])
    t = np.array([0.0, 0.3, 0.3333, 0.4, 0.65, 0.6833, 0.85, 1.15])
    q = np.tile(g1.standing_q, (len(t), 1))
    q[:, j] = [0.9, 1.0989, 1.2989, hi - 0.009, 0.6487, 0.6194, 0.3, 0.3]
    # the plain clamped spline goes 0.66 mrad past the limit ...
    from scipy.interpolate import CubicSpline
    dense = np.linspace(0.0, t[-1], 200001)
    assert CubicSpline(t, q[:, j], bc_type="clamped")(dense).max() > hi + 5e-4
    for fastest in (False, True):
        seg = time_segment(q, t, limits, fastest=fastest, label="keys")
        # ... the path does not, anywhere, and still passes through every posture
        path = seg.evaluate.timer.path
        assert path(dense)[:, j].max() <= hi
        assert np.allclose(path(t), q, atol=1e-9)
        assert seg.info["flattened_knots"] > 0
        traj = sample([seg], limits, 100.0)
        assert_inside(traj, limits)


def random_key_frames(g1, limits, n=60, seed=3):
    """Key postures drawn over (and clipped to) the whole range of five joints, at
    uneven intervals (1/30 to 0.3 s): what a stochastic model's key frames look
    like at their worst (many at a limit, so many knots flattened)."""
    rng = np.random.default_rng(seed)
    cols = [limits.index(n) for n in ("left_shoulder_pitch_joint", "left_elbow_joint",
                                      "right_shoulder_roll_joint", "right_elbow_joint", "waist_yaw_joint")]
    t = np.concatenate([[0.0], np.cumsum(rng.choice([1 / 30, 2 / 30, 4 / 30, 0.2, 0.3], n - 1))])
    q = np.tile(g1.standing_q, (n, 1))
    lo, hi = limits.q_min[cols], limits.q_max[cols]
    q[:, cols] = np.clip(lo + (hi - lo) * rng.uniform(-0.1, 1.1, (n, len(cols))), lo, hi)
    q[0] = q[-1] = g1.standing_q
    return q, t


def test_joint_major_states_match_derivatives(g1, limits):
    """The checks evaluate the path joint-major by Horner's rule: the same values as
    ``derivatives`` (power sums), to rounding, flattened knots included."""
    q, t = random_key_frames(g1, limits)
    seg = time_segment(q, t, limits)
    path, cols = seg.evaluate.timer.path, seg.evaluate.timer.cols
    assert seg.info["flattened_knots"] > 0
    s = np.sort(np.random.default_rng(0).uniform(0.0, t[-1], 5000))
    a = path.derivatives(s, (0, 1, 2, 3), cols)
    b = path.states_t(s, cols)
    for k, (x, y) in enumerate(zip(a, b)):
        assert np.allclose(x.T, y, rtol=1e-11, atol=1e-11 * np.abs(x).max()), k
    assert path.states_t(s, cols, position=False)[0] is None


def test_interior_caps_hold_acceleration_between_grid_points(g1, limits):
    """Default mode lowers the first caps where the acceleration inside a grid
    interval goes over the limit (the passes hold it at the grid points only):
    on key frames that turn sharply the first profile's samples go 2x over
    without, within a few percent with; the timed motion is inside either way."""
    from mscript.timing.parameterize import (ACCELERATION_SHARE, END_REFINEMENT, MAX_GRID_STEP, VELOCITY_SHARE,
                                             _grid, _Path, smoothing_window)
    from mscript.timing.pathtime import PathTimer

    q, t = random_key_frames(g1, limits)
    s = t - t[0]
    path = _Path(s, q, limits)
    grid = _grid(s, MAX_GRID_STEP, END_REFINEMENT)
    cols = np.flatnonzero(np.ptp(q, axis=0) > 0)
    worst = {}
    for interior in (False, True):
        timer = PathTimer(path, grid, limits.v_max, limits.a_max, limits.j_max, v_share=VELOCITY_SHARE,
                          a_share=ACCELERATION_SHARE, sd_cap=1.0, window=smoothing_window(limits), cols=cols,
                          interior=interior)
        r, _ = timer.ratios_at(0.01, np.arange(timer.n_samples(0.01) + 1))
        worst[interior] = float(r[1].max())
    assert worst[False] > 1.5
    assert worst[True] < 1.05
    seg = time_segment(q, t, limits)
    assert_inside(sample([seg], limits, 100.0), limits)


def test_incremental_solve_is_exact(g1, limits):
    """After lowering bounds locally, the profile solved again over the stretch
    the change reaches is the full solve's, to the bit."""
    from mscript.timing.pathtime import reachability

    q, t, _ = jump_path(g1, limits)
    seg = time_segment(q, t, limits, fastest=True)
    timer = seg.evaluate.timer.copy()
    dt = 0.01
    idx = np.arange(timer.n_samples(dt) + 1)
    for scale in (0.9, 0.97):  # pretend samples fail: a few windows here and there
        r, _ = timer.ratios_at(dt, idx)
        fake = np.zeros_like(r)
        fake[2, ::37] = 1.0 / scale
        assert timer.lower(idx * dt, fake, 2 * dt)
        timer.solve()
        cache = {k: v for k, v in timer._cache.items() if k != "X"}
        full = reachability(timer.grid, timer.d1, timer.d2, timer.v_lim, timer.a_lim, timer.sd_cap,
                            timer.u_cap, cache)
        assert full.tobytes() == timer.x.tobytes()
    # the segment's own timer is untouched by its copy
    assert seg.evaluate.timer.x.tobytes() != timer.x.tobytes()


def test_still_joints_left_out_and_other_rates(g1, limits):
    q, t, j = jump_path(g1, limits)  # only the left elbow moves
    seg = time_segment(q, t, limits)
    assert seg.evaluate.timer.cols.tolist() == [j]
    for rate in (100.0, 50.0, 250.0):  # 100 Hz reuses time_segment's check
        traj = sample([seg], limits, rate)
        assert_inside(traj, limits)
        others = np.delete(np.arange(limits.n_joints), j)
        assert np.array_equal(traj.q[:, others], np.tile(q[0, others], (traj.n_samples, 1)))
        assert not traj.qd[:, others].any() and not traj.qdd[:, others].any()
    assert sample([seg], limits, 100.0).meta["timing"]["segments"][0]["rate_rounds"] == 0


def test_refined_grid(g1, limits):
    from mscript.timing.parameterize import _Path, _grid
    from mscript.timing.pathtime import refine_grid

    q, t, j = jump_path(g1, limits)
    path = _Path(t - t[0], q, limits)
    grid = _grid(t - t[0], 0.04, 10)
    fine = refine_grid(path, grid, np.array([j]), limits.v_max[[j]], limits.a_max[[j]], 100.0)
    assert np.all(np.isin(grid, fine)) and np.all(np.diff(fine) > 0)
    assert len(grid) < len(fine) <= 8 * len(grid)
    # split where the jump turns, not on the slow stretches
    added = np.setdiff1d(fine, grid)
    assert np.all((added > 1.6) & (added < 2.5))


@pytest.mark.parametrize("case", ["nan", "outside", "zero_length", "one", "shape", "decreasing"])
def test_failures_are_errors(g1, limits, case):
    q, t = smooth_walk(g1, limits, T=2.0, seed=1)
    if case == "nan":
        q[5, 3] = np.nan
    elif case == "outside":
        q[10, limits.index("left_elbow_joint")] = 3.0
    elif case == "zero_length":
        t = np.zeros_like(t)
    elif case == "one":
        q, t = q[:1], t[:1]
    elif case == "shape":
        q = q[:, :10]
    elif case == "decreasing":
        t = t[::-1].copy()
    with pytest.raises(MscriptError) as info:
        time_segment(q, t, limits, label="bad", span=SPAN)
    assert info.value.span == SPAN
    if case == "outside":
        assert "left_elbow_joint" in info.value.message


def test_transition_and_sample_errors(g1, limits):
    with pytest.raises(MscriptError):
        transition(g1.standing_q, np.full(limits.n_joints, np.nan), limits, span=SPAN)
    far = g1.standing_q.copy()
    far[limits.index("waist_roll_joint")] = 2.0
    with pytest.raises(MscriptError):
        transition(g1.standing_q, far, limits, span=SPAN)
    with pytest.raises(MscriptError):
        sample([], limits)
    q, t = smooth_walk(g1, limits, T=2.0, seed=1)
    a = time_segment(q, t, limits)
    b = time_segment(q + 0.01, t, limits)
    with pytest.raises(MscriptError):
        sample([a, b], limits)
    with pytest.raises(MscriptError):
        sample([a], limits, rate=0)
