"""Key frames that carry their tangents (``mscript.keyframes.tangent``, the default playback): the
derivative filter, the batched interval errors against their plain definition, the quintic playback
against the timing stage's path, and the extraction on real clips retargeted to G1 with its limits
(the figures of issue 5: 8x where the posture-only spline cannot reach it)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mscript.demos import read_demo
from mscript.errors import MscriptError
from mscript.keyframes import KeyframeMotion, KeyframeOptions, extract_keyframes
from mscript.keyframes import tangent
from mscript.retarget import Cache, retarget
from mscript.timing.pathtime import QuinticPath

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos"
#: Clips on which postures alone cannot reach 8x (docs/keyframes.md, "Feasibility"), and two more.
CLIPS = ("bandai2/dataset-2_raise-up-both-hands_normal_001.bvh",
         "bandai2/dataset-2_raise-up-right-hand_normal_001.bvh",
         "bandai2/dataset-2_wave-both-hands_normal_001.bvh",
         "bandai1/dataset-1_punch_normal_001.bvh",
         "bandai1/dataset-1_byebye_normal_001.bvh")


@pytest.fixture(scope="module")
def paths(g1, tmp_path_factory):
    cache = Cache(tmp_path_factory.mktemp("retarget"))
    return {c: retarget(read_demo(DEMOS / c), g1, cache=cache) for c in CLIPS}


# ------------------------------------------------------------------ derivatives


def test_frame_derivatives_are_exact_on_cubics_and_savitzky_golay():
    from scipy.signal import savgol_filter

    t = np.arange(40) / 30.0
    q = np.c_[2 - t + 3 * t ** 2 - 4 * t ** 3, 0 * t + 0.5]
    v, a = tangent.frame_derivatives(t, q)
    np.testing.assert_allclose(v[:, 0], -1 + 6 * t - 12 * t ** 2, atol=1e-9)
    np.testing.assert_allclose(a[:, 0], 6 - 24 * t, atol=1e-7)
    assert not v[:, 1].any() and not a[:, 1].any()               # a joint that does not move: exact zeros
    rng = np.random.default_rng(3)
    noisy = rng.standard_normal((50, 3)).cumsum(axis=0)
    t = np.arange(50) / 30.0
    v, a = tangent.frame_derivatives(t, noisy)
    np.testing.assert_allclose(v, savgol_filter(noisy, 5, 3, deriv=1, delta=1 / 30, axis=0, mode="interp"),
                               rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(a, savgol_filter(noisy, 5, 3, deriv=2, delta=1 / 30, axis=0, mode="interp"),
                               rtol=1e-10, atol=1e-7)
    # times that are not uniform: finite differences (exact on quadratics)
    t = np.sort(rng.uniform(0, 2, 30))
    v, a = tangent.frame_derivatives(t, (t ** 2)[:, None])
    np.testing.assert_allclose(v[:, 0], 2 * t, atol=1e-9)
    # two frames, one frame
    v, a = tangent.frame_derivatives(np.array([0.0, 0.5]), np.array([[0.0], [1.0]]))
    np.testing.assert_allclose(v, 2.0) and np.testing.assert_allclose(a, 0.0)
    assert tangent.frame_derivatives(np.zeros(1), np.ones((1, 2)))[0].shape == (1, 2)


# ------------------------------------------------------------------ kernels


def test_batched_interval_errors_are_their_plain_definition():
    """The tabulated look-ahead and the flat interval errors against the quintic evaluated one interval
    at a time by the timing stage's QuinticPath, limit checks included."""
    rng = np.random.default_rng(7)
    n, j = 90, 4
    t = np.arange(n) / 30.0
    Y = np.degrees(np.cumsum(rng.normal(0, 0.02, (n, j)), axis=0))
    V, A = (np.degrees(x) for x in tangent.frame_derivatives(t, np.radians(Y)))
    lo, hi = Y.min(axis=0) + 0.5, Y.max(axis=0) + 0.2
    cols = np.arange(j)

    def plain(i, c, limits):
        seg = QuinticPath(t[[i, c]] - t[i], Y[[i, c]], v=V[[i, c]], a=A[[i, c]])
        P = seg(t[i + 1:c] - t[i])
        if len(P) == 0:
            return 0.0
        if limits and tangent._leaves(P, lo, hi, Y[i], Y[c]).any():
            return np.inf
        return float(np.abs(P - Y[i + 1:c]).max())

    ahead = tangent._Ahead(t, Y, V, A, (lo, hi, cols, False))
    for i in (0, 17, 40):
        got = ahead.worst(i, 1, 30)
        want = [plain(i, i + L, True) for L in range(1, 31)]
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        got = tangent._Ahead(t, Y, V, A, None).worst(i, 5, 12)
        np.testing.assert_allclose(got, [plain(i, i + L, False) for L in range(5, 13)], rtol=1e-9, atol=1e-9)
    a = np.array([0, 3, 10, 50])
    c = np.array([1, 9, 31, 89])
    worst, sse = tangent._edge_errors(t, Y, V, A, a, c, (lo, hi, cols, False))
    np.testing.assert_allclose(worst, [plain(x, y, True) for x, y in zip(a, c)], rtol=1e-9, atol=1e-9)
    worst, sse = tangent._edge_errors(t, Y, V, A, a, c)
    for k, (x, y) in enumerate(zip(a, c)):
        P = QuinticPath(t[[x, y]] - t[x], Y[[x, y]], v=V[[x, y]], a=A[[x, y]])(t[x + 1:y] - t[x])
        np.testing.assert_allclose(sse[k], ((P - Y[x + 1:y]) ** 2).sum(axis=0), rtol=1e-9, atol=1e-9)


def test_exact_flattening_check_is_the_timing_stages_rule():
    """``_flattened`` against QuinticPath's own flattening, interval by interval, on random intervals
    near a limit (knots off the limits, so only an interval's overshoot can flatten it)."""
    rng = np.random.default_rng(11)
    m = 400
    t = np.arange(2 * m) / 30.0
    lo, hi = np.array([-10.0]), np.array([10.0])
    Y = rng.uniform(5.0, 9.99, (2 * m, 1)) * rng.choice([-1.0, 1.0], (2 * m, 1))
    V = rng.normal(0, 60, (2 * m, 1))
    A = rng.normal(0, 2000, (2 * m, 1))
    a = np.arange(0, 2 * m - 4, 4)
    c = a + rng.integers(1, 4, len(a))
    got = tangent._flattened(t, Y, V, A, a, c, (lo, hi, np.array([0]), True))
    want = np.array([QuinticPath(np.array([0.0, t[y] - t[x]]), Y[[x, y]], lo, hi, v=V[[x, y]],
                                 a=A[[x, y]]).flattened.any() for x, y in zip(a, c)])
    assert want.any() and not want.all()
    np.testing.assert_array_equal(got, want)
    # with the exact check a longer interval that the frames alone would keep is refused
    worst_frames, _ = tangent._edge_errors(t, Y, V, A, a, c, (lo, hi, np.array([0]), False), 1e9)
    worst_exact, _ = tangent._edge_errors(t, Y, V, A, a, c, (lo, hi, np.array([0]), True), 1e9)
    assert np.all(worst_exact >= worst_frames)
    assert np.any(np.isinf(worst_exact) & np.isfinite(worst_frames))


def test_quintic_path_matches_the_key_data_at_the_knots():
    rng = np.random.default_rng(1)
    s = np.cumsum(rng.uniform(0.1, 0.5, 6)) - 0.1
    q, v, a = (rng.normal(size=(6, 3)) for _ in range(3))
    path = QuinticPath(s - s[0], q, v=v, a=a)
    x = s - s[0]
    np.testing.assert_allclose(path(x), q, atol=1e-9)
    d0, d1, d2 = path.derivatives(x, (0, 1, 2))
    np.testing.assert_allclose(d1, v, atol=1e-8)
    np.testing.assert_allclose(d2, a, atol=1e-6)
    # the flat playback of the key-frame search is the same curve
    t = np.linspace(x[0], x[-1], 200)
    frames = np.searchsorted(t, x)
    t[frames] = x
    Y = np.zeros((200, 3))
    V = np.zeros((200, 3))
    A = np.zeros((200, 3))
    Y[frames], V[frames], A[frames] = q, v, a
    np.testing.assert_allclose(tangent.quintic_playback(t, Y, V, A, frames), path(t), atol=1e-9)


# ------------------------------------------------------------------ real clips


@pytest.mark.parametrize("clip", CLIPS)
def test_quintic_keys_reach_8x_within_both_bounds_on_the_played_path(clip, paths, g1):
    path = paths[clip]
    limits = (g1.lower, g1.upper)
    m = extract_keyframes(path, source=clip, position_limits=limits)
    assert m.interpolation == "quintic"
    assert m.compression >= 8.0, (clip, m.n_keyframes, path.n_frames)
    err = m.error(path)
    assert err.worst_rms_deg <= 3.0 + 1e-9 and err.worst_max_deg <= 8.0 + 1e-9
    # the postures are the demonstrated ones; the tangents the dense motion's; at rest at both ends
    q = np.asarray(path.q)
    np.testing.assert_array_equal(m.q, q[m.indices])
    v, a = tangent.frame_derivatives(np.asarray(path.times, float), q)
    assert not m.velocities[[0, -1]].any()
    inner = m.indices[1:-1]
    at = (q[inner] > g1.upper - 1e-5) | (q[inner] < g1.lower + 1e-5)
    np.testing.assert_allclose(m.velocities[1:-1][~at], v[inner][~at], atol=1e-12)
    assert not m.velocities[1:-1][at].any()
    np.testing.assert_allclose(m.reconstruct(m.times), m.q, atol=1e-12)
    # the same every time
    again = extract_keyframes(path, source=clip, position_limits=limits)
    np.testing.assert_array_equal(again.indices, m.indices)
    assert again.velocities.tobytes() == m.velocities.tobytes()
    # postures alone need more keys on these clips
    spline = extract_keyframes(path, KeyframeOptions(interpolation="spline"), position_limits=limits)
    assert spline.n_keyframes > m.n_keyframes


def test_no_single_key_can_be_removed(paths):
    """The merge is exact over subsets of its keys: without limits, no key of the result can go."""
    path = paths["bandai2/dataset-2_wave-both-hands_normal_001.bvh"]
    m = extract_keyframes(path)
    t = np.asarray(path.times, float)
    moving = np.ptp(path.q, axis=0) > 0
    Y = np.degrees(np.asarray(path.q)[:, moving])
    V, A = (np.degrees(x) for x in tangent.frame_derivatives(t, np.asarray(path.q)[:, moving]))
    V[[0, -1]] = 0.0
    share = max(tangent.TIGHTEN)
    for r in range(1, m.n_keyframes - 1):
        e = tangent.quintic_playback(t, Y, V, A, np.delete(m.indices, r)) - Y
        assert np.abs(e).max() > share * 8.0 or np.sqrt((e ** 2).mean(axis=0)).max() > 3.0, r


def test_hand_made_curve_and_short_paths():
    t = np.linspace(0, 2, 61)
    q = np.c_[np.sin(np.pi * t) * 1.2, 0.3 * np.cos(3 * t), 0 * t]
    path = SimpleNamespace(times=t, q=q, joint_names=("a", "b", "c"), limbs=(), robot="r", n_frames=61,
                           duration=2.0)
    m = extract_keyframes(path)
    err = m.error(path)
    assert m.n_keyframes <= 8 and err.worst_max_deg <= 8.0 and err.worst_rms_deg <= 3.0
    for n in (1, 2, 3):
        short = SimpleNamespace(times=t[:n], q=q[:n], joint_names=("a", "b", "c"), limbs=(), robot="r",
                                n_frames=n, duration=float(t[n - 1]))
        k = extract_keyframes(short)
        assert k.n_keyframes == min(n, 2 if n > 1 else 1)
        np.testing.assert_allclose(k.reconstruct(t[:n]), q[:n], atol=1e-12 if n < 3 else 0.2)


def test_quintic_motions_validate_their_tangents():
    base = dict(times=np.array([0.0, 1.0]), q=np.zeros((2, 2)), joint_names=("a", "b"), limbs=(),
                source="", robot="r", indices=np.array([0, 1]), frames=2)
    with pytest.raises(MscriptError, match="velocities"):
        KeyframeMotion(**base, interpolation="quintic")
    with pytest.raises(MscriptError, match="velocities"):
        KeyframeMotion(**base, interpolation="quintic", velocities=np.zeros((3, 2)), accelerations=np.zeros((2, 2)))
    with pytest.raises(MscriptError, match="only quintic"):
        KeyframeMotion(**base, velocities=np.zeros((2, 2)))
    with pytest.raises(MscriptError, match="interpolation"):
        KeyframeMotion(**base, interpolation="linear")
    m = KeyframeMotion(**base, interpolation="quintic", velocities=np.ones((2, 2)), accelerations=np.zeros((2, 2)))
    assert m.reconstruct(np.array([0.5])).shape == (1, 2)


# ------------------------------------------------------------------ timing


def test_time_segment_plays_the_key_tangents(paths, g1):
    from mscript.timing import Limits, check_limits, sample, time_segment

    path = paths["bandai2/dataset-2_raise-up-both-hands_normal_001.bvh"]
    m = extract_keyframes(path, position_limits=(g1.lower, g1.upper))
    limits = Limits.from_robot(g1)
    seg = time_segment(m.q, m.times, limits, label="raise", dq=m.velocities, ddq=m.accelerations)
    traj = sample([seg], limits, rate=100.0, robot_name=g1.name)
    assert check_limits(traj, limits) == []
    # the timed motion goes through every key posture, in order, and ends at rest on the last
    np.testing.assert_allclose(np.asarray(traj.q)[-1], m.q[-1], atol=1e-9)
    fine = np.asarray(seg.evaluate(np.linspace(0.0, seg.duration, int(seg.duration * 5000)))[0])
    for k in m.q:
        assert np.abs(fine - k).max(axis=1).min() < 1e-3
    # the same postures through the spline are another path
    other = time_segment(m.q, m.times, limits, label="raise")
    assert abs(other.duration - seg.duration) > 1e-6
    with pytest.raises(MscriptError, match="velocities"):
        time_segment(m.q, m.times, limits, dq=m.velocities[:-1])
    with pytest.raises(MscriptError, match="velocities"):
        time_segment(m.q, m.times, limits, ddq=m.accelerations)


# ------------------------------------------------------------------ properties

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(3, 240), joints=st.integers(1, 5),
       clip=st.booleans(), rms=st.sampled_from([3.0, 1.0, 0.3]), mx=st.sampled_from([8.0, 4.0, 2.0]))
def test_any_path_gets_keys_within_both_bounds(seed, n, joints, clip, rms, mx):
    """Random walks, some pressed against tight limits, any tolerances: both bounds hold on the played
    path, the ends are keys, and the motion is at rest at both ends."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    q = np.cumsum(rng.normal(0, 0.05, (n, joints)), axis=0)
    lo, hi = q.min(axis=0) - 0.1, q.max(axis=0) + 0.1
    if clip:                                      # the path held at its limits for stretches
        lo, hi = np.quantile(q, 0.2, axis=0), np.quantile(q, 0.8, axis=0)
        q = np.clip(q, lo, hi)
    path = SimpleNamespace(times=t, q=q, joint_names=tuple(f"j{i}" for i in range(joints)), limbs=(),
                           robot="r", n_frames=n, duration=float(t[-1]))
    m = extract_keyframes(path, KeyframeOptions(rms_tolerance=rms, max_tolerance=mx), position_limits=(lo, hi))
    err = m.error(path)
    assert err.worst_max_deg <= mx + 1e-9 and err.worst_rms_deg <= rms + 1e-9
    assert m.indices[0] == 0 and m.indices[-1] == n - 1
    assert not m.velocities[[0, -1]].any()
    played = m.reconstruct(t - t[0])
    assert np.all(played >= lo - 1e-9) and np.all(played <= hi + 1e-9)
