"""``mscript plot``: joint angles with key frames, wrist paths with edited variants (issue 5, item 6)."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from mscript.errors import MscriptError

ROOT = Path(__file__).resolve().parents[1]
HEART = ROOT / "library" / "demos" / "heart.bvh"
WAVE = ROOT / "library" / "demos" / "wave.bvh"
HEART_SCRIPT = ROOT / "stdlib_motions" / "heart.motion"

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(*argv: str) -> int:
    from mscript.plot import command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return command.run(parser.parse_args([str(a) for a in argv]))


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# -- data (no matplotlib) ------------------------------------------------------------

def test_parse_variant_uses_the_script_words():
    from mscript.plot import parse_variant

    (r,) = parse_variant("rotate 30deg")
    assert (r.kind, r.axis) == ("rotate", "z") and r.value == pytest.approx(np.radians(30))
    (s,) = parse_variant("scale 70%")
    assert (s.kind, s.value) == ("scale", pytest.approx(0.7))
    assert parse_variant("scale 1.5")[0].value == pytest.approx(1.5)
    m, r2 = parse_variant("mirror  rotate 0.1rad about x")
    assert m.kind == "mirror" and (r2.kind, r2.axis, r2.value) == ("rotate", "x", pytest.approx(0.1))
    for bad in ("rotate 30", "speed 2", "bogus", "", "scale -1", "rotate 5deg about w"):
        with pytest.raises(MscriptError):
            parse_variant(bad)


@pytest.fixture(scope="module")
def heart_paths():
    from mscript.plot import wrist_paths

    return wrist_paths(HEART, "g1", using="left arm", variants=["rotate 30deg", "scale 0.7", "mirror"])


def test_rotate_variant_turns_the_wrist_path_about_the_shoulder(heart_paths):
    from mscript.edit import rotation_matrix

    original, rotated = heart_paths[0], heart_paths[1]
    assert [p.label for p in heart_paths] == ["original", "rotate 30deg", "scale 0.7", "mirror"]
    o, r = original.positions["left"], rotated.positions["left"]
    assert o.shape == r.shape == (len(original.times), 3)
    sh = original.shoulders["left"]
    R = rotation_matrix(np.radians(30), "z")
    # the targets are turned exactly; the robot's wrist wherever it reaches both
    np.testing.assert_allclose(sh + (original.targets["left"] - sh) @ R.T, rotated.targets["left"], atol=1e-9)
    reach = (original.wrist_error["left"] < 0.02) & (rotated.wrist_error["left"] < 0.02)
    assert reach.sum() > len(reach) // 2
    miss = np.linalg.norm(sh + (o - sh) @ R.T - r, axis=1)[reach]
    assert miss.max() < 0.015 and np.median(miss) < 0.003          # metres
    az = lambda p: np.arctan2(p[:, 1] - sh[1], p[:, 0] - sh[0])     # noqa: E731
    turn = np.degrees(np.mean(np.unwrap(az(r[reach]) - az(o[reach]))))
    assert turn == pytest.approx(30, abs=3)
    assert not np.allclose(o, r, atol=0.02)


def test_scale_variant_shrinks_the_path_about_its_centroid(heart_paths):
    from mscript.edit import fit_plane, shape_centroid

    original, scaled = heart_paths[0], heart_paths[2]
    t0, t1 = original.targets["left"], scaled.targets["left"]
    sh = original.shoulders["left"]
    plane = fit_plane(t0 - sh)
    p0, p1 = plane.project(t0 - sh), plane.project(t1 - sh)
    c = shape_centroid(p0)
    ratio = np.linalg.norm(p1 - c, axis=1) / np.maximum(np.linalg.norm(p0 - c, axis=1), 1e-9)
    assert np.median(ratio) == pytest.approx(0.7, abs=0.02)
    o, s = original.positions["left"], scaled.positions["left"]
    assert np.ptp(s, axis=0).max() < np.ptp(o, axis=0).max()
    assert not np.allclose(o, s, atol=0.01)


def test_mirror_variant_moves_to_the_other_arm(heart_paths):
    original, mirrored = heart_paths[0], heart_paths[3]
    assert list(original.positions) == ["left"] and list(mirrored.positions) == ["right"]
    # G1 is left-right symmetric (to 0.01 mm): the mirrored target is the sagittal reflection
    flip = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(original.targets["left"] * flip, mirrored.targets["right"], atol=1e-4)


def test_key_frames_index_the_path(heart_paths):
    for p in heart_paths:
        k = np.asarray(p.key_index)
        assert k[0] == 0 and k[-1] == len(p.times) - 1 and np.all(np.diff(k) > 0)
        assert 3 <= len(k) < len(p.times) // 3


def test_demo_motion_has_key_frames_and_playback():
    from mscript.plot import demo_motion

    m = demo_motion(WAVE, "g1", "both arms")
    assert m.limbs == ("left_arm", "right_arm")
    assert set(m.limb_joints()) == {"left_arm", "right_arm"}
    assert m.q.shape == m.reconstruction.shape == (m.n_frames, len(m.joint_names))
    assert m.worst_rms_deg <= 3.0 + 1e-9 and m.worst_max_deg <= 8.0 + 1e-9      # the key-frame bounds
    # the key postures are the demonstrated ones (the key frames carry their tangents), and the playback
    # passes through them
    k = m.key_index
    np.testing.assert_allclose(m.reconstruction[k], m.q[k], atol=1e-9)
    assert 0 < len(k) <= m.n_frames / 8
    assert len(m.segments) == 1 and m.segments[0].end == m.n_frames


def test_script_motion_is_the_interpreters_pieces():
    from mscript.plot import script_motion

    m = script_motion(HEART_SCRIPT, "hearts")
    labels = [s.label for s in m.segments]
    assert len(labels) == 5 and [s.hold for s in m.segments] == [False, True, False, True, False]
    assert "rotate 30deg" in labels[2] and "scale 70%" in labels[4]
    assert np.all(np.diff(m.times) >= 0)
    assert m.segments[-1].end == m.n_frames and m.segments[1].t0 == pytest.approx(m.segments[0].t1)
    assert m.limbs == ("left_arm",)


def test_variant_retargeting_is_cached(tmp_path):
    from mscript.plot import wrist_paths
    from mscript.retarget import Cache

    cache = Cache(tmp_path)
    a = wrist_paths(HEART, "g1", using="left arm", variants=["rotate 20deg"], cache=cache)
    stored = sorted((tmp_path / "retarget").glob("*.npz"))
    assert len(stored) == 2
    b = wrist_paths(HEART, "g1", using="left arm", variants=["rotate 20deg"], cache=cache)
    assert sorted((tmp_path / "retarget").glob("*.npz")) == stored
    np.testing.assert_allclose(a[1].positions["left"], b[1].positions["left"])


# -- pictures --------------------------------------------------------------------------

needs_matplotlib = pytest.mark.skipif(importlib.util.find_spec("matplotlib") is None,
                                      reason="matplotlib (mscript[plot]) is not installed")


@needs_matplotlib
def test_joint_plot_of_a_demo_is_a_png(tmp_path):
    out = tmp_path / "wave.png"
    assert _run(WAVE, "--robot", "g1", "--using", "left arm", "-o", out, "--no-cache") == 0
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 20_000
    assert _files(tmp_path) == ["wave.png"]                     # no temporary file left


@needs_matplotlib
def test_wrist_plot_with_variants_is_an_svg(tmp_path):
    out = tmp_path / "heart.svg"
    assert _run(HEART, "--robot", "g1", "--wrist", "--variants", "rotate 30deg", "scale 0.7",
                "-o", out, "--no-cache") == 0
    text = out.read_text()
    assert text.lstrip().startswith(("<?xml", "<svg")) and "</svg>" in text and len(text) > 50_000
    assert "rotate 30deg" in text and "scale 0.7" in text      # the legend names each variant


@needs_matplotlib
def test_script_plots(tmp_path):
    joints, wrist = tmp_path / "hearts.png", tmp_path / "hearts_wrist.png"
    assert _run(HEART_SCRIPT, "hearts", "-o", joints, "--no-cache") == 0
    assert _run(HEART_SCRIPT, "hearts", "--wrist", "--variants", "mirror", "-o", wrist, "--no-cache") == 0
    for f in (joints, wrist):
        data = f.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 20_000


@needs_matplotlib
@pytest.mark.parametrize("argv, words", [
    ((HEART, "--wrist"), "--robot"),                                           # a demo needs a robot
    ((HEART_SCRIPT, "no_such_motion", "--wrist"), "not defined"),
    ((HEART_SCRIPT, "heartz"), "did you mean 'heart"),
    ((HEART, "heart", "--robot", "g1"), "demo file"),
    ((HEART, "--robot", "g1", "--variants", "rotate 30deg"), "--wrist"),
    ((HEART, "--robot", "g1", "--wrist", "--variants", "spin 30deg"), "variant"),
    ((HEART, "--robot", "no_such_robot"), "no_such_robot"),
    ((ROOT / "library" / "demos" / "missing.bvh", "--robot", "g1"), "missing.bvh"),
    ((HEART, "--robot", "g1", "--using", "left leg"), "left leg"),
])
def test_errors_write_nothing(tmp_path, argv, words):
    out = tmp_path / "out.png"
    with pytest.raises(MscriptError) as exc:
        _run(*argv, "-o", out, "--no-cache")
    assert words in exc.value.render()
    assert _files(tmp_path) == []


@needs_matplotlib
def test_bad_output_names_write_nothing(tmp_path):
    with pytest.raises(MscriptError, match="image format"):
        _run(HEART, "--robot", "g1", "-o", tmp_path / "out.txt")
    with pytest.raises(MscriptError, match="does not exist"):
        _run(HEART, "--robot", "g1", "-o", tmp_path / "no" / "out.png", "--no-cache")
    assert _files(tmp_path) == []


def test_missing_matplotlib_is_a_clear_error(tmp_path, monkeypatch):
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)          # import matplotlib -> ImportError
    with pytest.raises(MscriptError) as exc:
        _run(HEART, "--robot", "g1", "-o", tmp_path / "out.png", "--no-cache")
    assert "matplotlib" in exc.value.render() and "mscript[plot]" in exc.value.render()
    assert _files(tmp_path) == []


@needs_matplotlib
def test_cli_registration(tmp_path):
    from mscript import cli

    if "plot" not in cli._subcommands():
        pytest.skip("'plot' is not registered in mscript/cli.py yet")
    out = tmp_path / "wave.png"
    assert cli.main(["plot", str(WAVE), "--robot", "g1", "--using", "left arm", "-o", str(out), "--no-cache"]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC


def test_key_tangent_strokes_follow_the_playback_within_each_piece():
    from mscript.plot.data import Segment
    from mscript.plot.draw import _handles, _key_slopes

    # two pieces back to back (the boundary time occurs twice), slopes 2 and -1 deg/s, and a 1-frame piece
    t = np.r_[np.linspace(0, 1, 11), np.linspace(1, 3, 11), [3.0]]
    rec = np.r_[2 * np.linspace(0, 1, 11), 2 - (np.linspace(1, 3, 11) - 1), [0.0]][:, None]
    segs = (Segment("a", 0, 11, 0.0, 1.0, False), Segment("b", 11, 22, 1.0, 3.0, False),
            Segment("c", 22, 23, 3.0, 3.0, True))
    keys = np.array([0, 5, 10, 11, 16, 21, 22])
    s = _key_slopes(t, rec, keys, segs)[:, 0]
    np.testing.assert_allclose(s, [2, 2, 2, -1, -1, -1, 0], atol=1e-12)
    x, y = _handles(t[keys], rec[keys, 0], s, np.full(len(keys), 0.1))
    assert len(x) == 3 * len(keys) and np.isnan(x[2::3]).all()
    np.testing.assert_allclose((y[1::3] - y[0::3]) / (x[1::3] - x[0::3]), s, atol=1e-12)
