"""Xsens MVNX and position-CSV readers, and MVNX vs the vendor's BVH export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mscript.demos import read_demo
from mscript.demos.bvh import read_bvh
from mscript.demos.mvnx import read_mvnx
from mscript.demos.types import JOINTS
from mscript.errors import DemoError

DEMOS = Path(__file__).resolve().parents[1].parent / "shared" / "demos"
MVNX = DEMOS / "xsens-blender-mvnx-io" / "test_mocap.mvnx"
XBVH = DEMOS / "xsens-blender-mvnx-io" / "test_mocap.bvh"
EMOKINE = DEMOS / "emokine-csv" / "positionExample.csv"


def test_samples_are_present():
    for p in (MVNX, XBVH, EMOKINE):
        assert p.is_file(), f"missing real demo sample {p}"


def _plausible(d):
    assert np.isfinite(d.positions).all()
    for s in "lr":
        upper = np.linalg.norm(d.joint(f"{s}_elbow") - d.joint(f"{s}_shoulder"), axis=1)
        fore = np.linalg.norm(d.joint(f"{s}_wrist") - d.joint(f"{s}_elbow"), axis=1)
        assert 0.2 < upper.mean() < 0.45 and 0.15 < fore.mean() < 0.40
    assert (d.joint("head")[:, 2] > d.joint("pelvis")[:, 2] + 0.3).all()  # Z up


def test_mvnx_loads():
    d = read_mvnx(MVNX)
    assert d.n_frames == 112 and d.meta["calibration_frames"] == 3
    assert d.frame_rate == pytest.approx(60.0)
    np.testing.assert_allclose(d.times, np.arange(112) / 60.0)
    assert d.orientations.shape == (112, len(JOINTS), 3, 3)
    _plausible(d)
    hand = np.linalg.norm(d.joint("l_hand") - d.joint("l_wrist"), axis=1)
    np.testing.assert_allclose(hand, 0.163753, atol=1e-5)  # pLeftTopOfHand
    # the segment origin chain is consistent with the segment orientations
    fore = d.orientations[:, JOINTS.index("l_elbow")]
    np.testing.assert_allclose(d.joint("l_elbow") + fore @ [0.00009, 0.217663, 0], d.joint("l_wrist"), atol=5e-4)


def test_mvnx_agrees_with_the_vendor_bvh_export():
    """Same take, two files.  The BVH's frame 0 is a T-pose reference frame the
    exporter puts in place of the first motion frame; frames 1..111 are the
    MVNX normal frames 1..111, in the same world frame (our Y-up -> Z-up turn
    of the BVH lands exactly on MVNX's axes) and the same joints (segment
    origins = BVH joints).  Measured: spine 0.0 mm, arm joints 1.5 mm mean,
    1.9 mm max (the BVH's rounded Euler angles); orientations 0.0 deg median.
    Tolerance: 5 mm (1 % of the 0.48 m arm, the quantity normalization divides
    by) and 1 degree."""
    m, b = read_mvnx(MVNX), read_bvh(XBVH)
    assert m.n_frames == b.n_frames == 112
    err = np.linalg.norm(m.positions[1:] - b.positions[1:], axis=2)
    assert err.max() < 0.005, err.max(axis=0)
    arm = np.linalg.norm(m.joint("l_elbow") - m.joint("l_shoulder"), axis=1).mean() + \
        np.linalg.norm(m.joint("l_wrist") - m.joint("l_elbow"), axis=1).mean()
    assert err.max() / arm < 0.01
    rel = np.einsum("nkji,nkjl->nkil", m.orientations[1:], b.orientations[1:])
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)))
    assert angle.max() < 1.0
    # frame 0 differs: a T-pose in the BVH, the real first frame in MVNX
    assert np.linalg.norm(m.positions[0] - b.positions[0], axis=1).max() > 0.3


def test_position_csv_loads():
    d = read_demo(EMOKINE)
    assert d.n_frames == 1661 and d.orientations is None and d.skeleton == "xsens"
    assert d.frame_rate == pytest.approx(240, rel=0.01)
    _plausible(d)
    np.testing.assert_array_equal(d.joint("l_hand"), d.joint("l_wrist"))
    first = EMOKINE.read_text().splitlines()[1].split(",")
    np.testing.assert_allclose(d.joint("pelvis")[0], [float(v) for v in first[2:5]])


def _bad(tmp_path, name: str, data: str | bytes) -> DemoError:
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    with pytest.raises(DemoError) as info:
        read_demo(p)
    assert str(p) in info.value.render()
    return info.value


@pytest.fixture(scope="module")
def mvnx_text() -> str:
    return MVNX.read_text()


def test_mvnx_errors(tmp_path, mvnx_text):
    e = _bad(tmp_path, "t.mvnx", mvnx_text[: len(mvnx_text) // 2])
    assert "well-formed" in e.message and e.span.line > 600
    lines = mvnx_text.splitlines()
    k = next(n for n, l in enumerate(lines) if 'type="normal"' in l) + 3  # its <position> line (1-based)
    bad = lines[k - 1].replace("<position>", "<position>1 2 3 ", 1)
    e = _bad(tmp_path, "c.mvnx", "\n".join(lines[: k - 1] + [bad] + lines[k:]))
    assert "<position> holds 72 numbers, expected 69" in e.message and e.span.line == k
    bad = lines[k - 1].replace("<position>-0.000000", "<position>NaN", 1)
    e = _bad(tmp_path, "n.mvnx", "\n".join(lines[: k - 1] + [bad] + lines[k:]))
    assert "non-finite" in e.message and e.span.line == k
    e = _bad(tmp_path, "s.mvnx", mvnx_text.replace('label="LeftForeArm"', 'label="LeftLowerArm"'))
    assert "LeftForeArm" in e.message and "LeftLowerArm" in e.hint
    e = _bad(tmp_path, "f.mvnx", mvnx_text.replace('type="normal"', 'type="tpose"'))
    assert "no motion frames" in e.message
    e = _bad(tmp_path, "x.mvnx", "<mvnx></mvn>")
    assert e.span.line == 1


def test_position_csv_errors(tmp_path):
    text = EMOKINE.read_text()
    lines = text.splitlines()
    e = _bad(tmp_path, "t.csv", "\n".join(lines[:5]) + "\n" + lines[5][:40])
    assert "truncated" in e.message and e.span.line == 6
    cells = lines[3].split(",")
    cells[7] = "abc"
    e = _bad(tmp_path, "c.csv", "\n".join(lines[:3] + [",".join(cells)] + lines[4:10]))
    assert "'abc'" in e.message and "L5_z" in e.message and e.span.line == 4
    assert e.span.column == len(",".join(cells[:7])) + 2
    e = _bad(tmp_path, "m.csv", "\n".join(l.replace("Head_x", "Skull_x") for l in lines[:10]))
    assert "Head_x" in e.message
    e = _bad(tmp_path, "h.csv", lines[0] + "\n")
    assert "no data rows" in e.message
    e = _bad(tmp_path, "u.csv", "a,b,c\n1,2,3\n")
    assert "neither" in e.message
