"""The fitted stage's exact search (``refine._exact_prune``: removals and merges tried with every key value
refitted on the whole clip, and ``refine._slide``: keys moved to repair a near miss), on real clips
retargeted to G1 with its limits: both bounds always kept on the played path, deterministic, and the
dense-posture preset untouched by it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mscript.demos import read_demo
from mscript.keyframes import extract_keyframes
from mscript.keyframes import refine
from mscript.keyframes.fit import fit_key_values
from mscript.keyframes.motion import DEMONSTRATED_POSTURES, FIT_MARGIN, KeyframeOptions, fit_bounds

#: The fitted-posture spline extraction that the exact search belongs to (the default plays quintic keys).
SPLINE = KeyframeOptions(interpolation="spline")
from mscript.retarget import Cache, retarget

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos"
PUNCH = "bandai1/dataset-1_punch_normal_001.bvh"
BYEBYE = "bandai1/dataset-1_byebye_normal_001.bvh"


@pytest.fixture(scope="module")
def robot(g1):
    return g1


@pytest.fixture(scope="module")
def paths(robot, tmp_path_factory):
    cache = Cache(tmp_path_factory.mktemp("retarget"))
    return {c: retarget(read_demo(DEMOS / c), robot, cache=cache) for c in (PUNCH, BYEBYE)}


def _played_errors(motion, path):
    err = motion.error(path)
    return err.worst_rms_deg, err.worst_max_deg


@pytest.mark.parametrize("clip", (PUNCH, BYEBYE))
def test_exact_search_removes_keys_keeps_the_bounds_and_is_deterministic(clip, paths, robot, monkeypatch):
    path = paths[clip]
    limits = (robot.lower, robot.upper)
    a = extract_keyframes(path, SPLINE, position_limits=limits)
    b = extract_keyframes(path, SPLINE, position_limits=limits)
    np.testing.assert_array_equal(a.indices, b.indices)
    assert a.q.tobytes() == b.q.tobytes()
    rms, mx = _played_errors(a, path)
    assert rms <= 3.0 + 1e-9 and mx <= 8.0 + 1e-9
    # without the exact search (no budget): more keys, and the dense-posture preset is the same either way
    dense = extract_keyframes(path, DEMONSTRATED_POSTURES, position_limits=limits)
    monkeypatch.setattr(refine, "EXACT_BUDGET", 0)
    without = extract_keyframes(path, SPLINE, position_limits=limits)
    dense0 = extract_keyframes(path, DEMONSTRATED_POSTURES, position_limits=limits)
    assert a.n_keyframes < without.n_keyframes
    np.testing.assert_array_equal(dense.indices, dense0.indices)
    assert dense.q.tobytes() == dense0.q.tobytes()
    # the pinned ends: the motion still starts and ends at the demonstrated postures
    np.testing.assert_array_equal(a.q[[0, -1]], np.asarray(path.q)[[0, -1]])


def _peak(amplitude: float, keys) -> tuple:
    """A 61-frame single-joint clip (30 fps) rising linearly to ``amplitude`` degrees at frame 30 and back
    by frame 45, and the state of the key frames ``keys`` with fitted values (plain spline)."""
    n = 61
    t = np.arange(n) / 30.0
    Y = (amplitude * np.maximum(0.0, 1.0 - np.abs(np.arange(n) - 30) / 15.0))[:, None]
    fb = fit_bounds(Y, 8.0 - FIT_MARGIN, None)
    keys = np.asarray(keys)
    return t, Y, fb, refine._FState(t, Y, keys, fit_key_values(t, keys, fb)[0])


def test_slide_moves_a_misplaced_key_until_the_bounds_hold():
    # keys 0, 15, 22, 45, 60 on a 40-degree peak at frame 30: 1.12x the bounds; with the key at 24, within
    t, Y, fb, st = _peak(40.0, [0, 15, 22, 45, 60])
    ratio = refine._ratio(st.err, st.sse, len(t), 3.0, 8.0)
    assert 1.0 < ratio <= refine.SLIDE_SCREEN + 0.05
    out, left = refine._slide(t, Y, st, ratio, fb, 3.0, 8.0, 40)
    assert out is not None and 0 <= left < 40
    assert len(out.keys) == 5 and out.keys[0] == 0 and out.keys[-1] == 60 and np.all(np.diff(out.keys) > 0)
    assert refine._ok(out, len(t), 3.0, 8.0)
    e = refine.spline_values(t[out.keys], out.values, refine.spline_slopes(t[out.keys], out.values), t) - Y
    assert np.abs(e).max() <= 8.0 + 1e-9 and np.sqrt((e ** 2).mean()) <= 3.0 + 1e-9
    again, left2 = refine._slide(t, Y, st, ratio, fb, 3.0, 8.0, 40)
    np.testing.assert_array_equal(out.keys, again.keys)
    assert out.values.tobytes() == again.values.tobytes() and left == left2


def test_slide_gives_up_when_no_move_is_enough():
    # a 200-degree peak cannot be followed within 8 degrees by three keys wherever the middle one is
    t, Y, fb, st = _peak(200.0, [0, 26, 60])
    ratio = refine._ratio(st.err, st.sse, len(t), 3.0, 8.0)
    assert ratio > 2.0
    out, left = refine._slide(t, Y, st, ratio, fb, 3.0, 8.0, 40)
    assert out is None and 0 <= left < 40
    out, left = refine._slide(t, Y, st, ratio, fb, 3.0, 8.0, 0)         # no tries: nothing done
    assert out is None and left == 0


def test_exact_search_is_off_on_long_clips_and_without_budget():
    """A clip longer than EXACT_FRAMES gets no tries: the state comes back as it went in."""
    n = refine.EXACT_FRAMES + 1
    t = np.arange(n) / 30.0
    Y = 20.0 * np.sin(2 * np.pi * 0.3 * t)[:, None]
    fb = fit_bounds(Y, 8.0 - FIT_MARGIN, None)
    keys = np.unique(np.linspace(0, n - 1, 60).astype(int))
    st = refine._FState(t, Y, keys, fit_key_values(t, keys, fb)[0])
    assert refine._ok(st, n, 3.0, 8.0)
    out = refine._exact_prune(t, Y, st, fb, 3.0, 8.0)
    assert out is st
    # a shorter clip of the same motion: the search removes keys and keeps the bounds
    m = 400
    st2 = refine._FState(t[:m], Y[:m], np.unique(np.linspace(0, m - 1, 40).astype(int)),
                         fit_key_values(t[:m], np.unique(np.linspace(0, m - 1, 40).astype(int)),
                                        fit_bounds(Y[:m], 8.0 - FIT_MARGIN, None))[0])
    out2 = refine._exact_prune(t[:m], Y[:m], st2, fit_bounds(Y[:m], 8.0 - FIT_MARGIN, None), 3.0, 8.0)
    assert len(out2.keys) < len(st2.keys)
    assert refine._ok(out2, m, 3.0, 8.0)
    np.testing.assert_allclose(out2.values[[0, -1]], Y[[0, m - 1]])
