"""The paper's wearable interface (section 2): CSV format and eq. (1)-(2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mscript.demos import read_demo, write_wearable_csv
from mscript.demos.wearable import elbow_from_wrist, neck_rotation, read_wearable
from mscript.errors import DemoError

UPPER, FORE = 0.30, 0.26


def test_equations_1_and_2_by_hand():
    wrist = np.array([[0.1, 0.2, 0.9], [0.1, 0.2, 0.9], [0.0, 0.0, 0.0]])
    rot = np.stack([np.eye(3),
                    Rotation.from_euler("y", 90, degrees=True).as_matrix(),   # z -> x
                    Rotation.from_euler("x", 90, degrees=True).as_matrix()])  # z -> -y
    elbow = elbow_from_wrist(wrist, rot, FORE)
    np.testing.assert_allclose(elbow[0], [0.1, 0.2, 0.9 + FORE])  # at attention the elbow is straight above
    np.testing.assert_allclose(elbow[1], [0.1 + FORE, 0.2, 0.9], atol=1e-15)
    np.testing.assert_allclose(elbow[2], [0.0, -FORE, 0.0], atol=1e-15)


def _simulate(n: int = 90, seed: int = 3):
    """A 4-DOF arm per side (3-DOF shoulder, 1-DOF elbow, the paper's model).

    At attention both bones hang straight down (-Z) and every frame is the
    identity.  Returns the CSV inputs and the true elbows."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    out = {"shoulders": {}, "wrists": {}, "rots": {}, "elbows": {}}
    for s, y in (("l", 0.18), ("r", -0.18)):
        shoulder = np.column_stack([0.02 * np.sin(t), np.full(n, y), 1.40 + 0.01 * np.cos(2 * t)])
        phase = rng.uniform(0, np.pi)
        euler = np.column_stack([0.8 * np.sin(t + phase), -1.2 * (1 - np.cos(t)), 0.5 * np.sin(2 * t)])
        r_shoulder = Rotation.from_euler("xyz", euler).as_matrix()
        r_elbow = Rotation.from_euler("y", (-1.5 * (0.5 - 0.5 * np.cos(1.3 * t)))[:, None]).as_matrix()
        elbow = shoulder + r_shoulder @ np.array([0, 0, -UPPER])
        r_wrist = r_shoulder @ r_elbow
        wrist = elbow + r_wrist @ np.array([0, 0, -FORE])
        out["shoulders"][s], out["wrists"][s], out["rots"][s], out["elbows"][s] = shoulder, wrist, r_wrist, elbow
    neck = np.column_stack([10 * np.sin(t), 20 * np.sin(0.5 * t), 45 * np.sin(0.3 * t)])
    flex = np.column_stack([0.5 + 0.5 * np.sin(t), np.linspace(0, 1, n)])
    return t, out, neck, flex


@pytest.fixture()
def sample(tmp_path) -> tuple[Path, dict, np.ndarray, np.ndarray, np.ndarray]:
    t, sim, neck, flex = _simulate()
    p = write_wearable_csv(tmp_path / "demo.csv", t, sim["shoulders"], sim["wrists"], sim["rots"],
                           {"l": (UPPER, FORE), "r": (UPPER, FORE)}, neck_angles=neck, flex=flex,
                           torso=0.55, neck_length=0.12)
    return p, sim, t, neck, flex


def test_generated_sample_reads_back(sample):
    p, sim, t, neck, flex = sample
    text = p.read_text()
    assert text.startswith("# mscript wearable v1\n# units = m") and "\ntime,l_shoulder_x," in text
    d = read_demo(p)
    assert d.skeleton == "wearable" and d.n_frames == len(t)
    np.testing.assert_allclose(d.times, t, atol=1e-9)
    assert d.arm_lengths == {"l": (UPPER, FORE), "r": (UPPER, FORE)}
    for s in "lr":
        # eq. (1)-(2) recovers the true elbow from the wrist sensor alone
        np.testing.assert_allclose(d.joint(f"{s}_elbow"), sim["elbows"][s], atol=1e-7)
        np.testing.assert_allclose(np.linalg.norm(d.joint(f"{s}_elbow") - d.joint(f"{s}_shoulder"), axis=1),
                                   UPPER, atol=1e-7)
        np.testing.assert_allclose(d.joint(f"{s}_hand"), d.joint(f"{s}_wrist"))
    assert d.meta["warnings"] == ()
    neck_pos = 0.5 * (d.joint("l_shoulder") + d.joint("r_shoulder"))
    np.testing.assert_allclose(d.joint("neck"), neck_pos)
    np.testing.assert_allclose(d.joint("pelvis"), neck_pos - [0, 0, 0.55])
    head = d.joint("head") - neck_pos
    np.testing.assert_allclose(np.linalg.norm(head, axis=1), 0.12, atol=1e-9)
    assert (head[:, 2] > 0.08).all()
    r = Rotation.from_euler("ZYX", neck[:, ::-1], degrees=True).as_matrix()  # yaw, pitch, roll
    np.testing.assert_allclose(d.orientations[:, 3], r, atol=1e-7)
    np.testing.assert_allclose(d.hand_flex, flex, atol=1e-8)
    assert np.isnan(d.orientations[:, 0]).all()  # pelvis not measured


def test_neck_rotation_convention():
    r = neck_rotation(np.array([0.0]), np.array([0.0]), np.array([np.pi / 2]))
    np.testing.assert_allclose(r[0] @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # yaw turns forward to the left


def test_quaternion_columns_and_units(sample, tmp_path):
    p, sim, t, _, _ = sample
    ref = read_wearable(p)
    lines = p.read_text().splitlines()
    header = lines[lines.index(next(l for l in lines if l.startswith("time,")))]
    cols = header.split(",")
    rows = np.array([[float(v) for v in l.split(",")] for l in lines[len(lines) - len(t):]])
    new_cols, blocks = [], []
    i = 0
    while i < len(cols):
        c = cols[i]
        if c.endswith("_R00"):
            s = c[0]
            q = Rotation.from_matrix(rows[:, i:i + 9].reshape(-1, 3, 3)).as_quat()  # x y z w
            blocks.append(q[:, [3, 0, 1, 2]])
            new_cols += [f"{s}_wrist_q{a}" for a in "wxyz"]
            i += 9
        else:
            val = rows[:, i:i + 1]
            if c.split("_")[-1] in "xyz" and c != "time":
                val = val * 100.0  # to centimetres
            if c == "time":
                val = val * 1000.0  # to milliseconds
            if c.startswith("neck_"):
                val = np.radians(val)
            blocks.append(val)
            new_cols.append(c)
            i += 1
    data = np.hstack(blocks)
    head = ["# units = cm", "# angle_units = rad", "# time_units = ms", "# torso = 55", "# neck_length = 12"]
    head += [f"# {s}_{k} = {v * 100}" for s in "lr" for k, v in (("upper_arm", UPPER), ("forearm", FORE))]
    q = tmp_path / "quat.csv"
    q.write_text("\n".join(head + [",".join(new_cols)] + [",".join(f"{v:.10g}" for v in r) for r in data]) + "\n")
    d = read_demo(q)
    np.testing.assert_allclose(d.positions, ref.positions, atol=1e-7)
    np.testing.assert_allclose(d.times, ref.times, atol=1e-9)
    assert d.arm_lengths["l"] == pytest.approx((UPPER, FORE))


def test_upper_arm_mismatch_warns(sample, tmp_path):
    p, *_ = sample
    bad = tmp_path / "mismatch.csv"
    bad.write_text(p.read_text().replace(f"# l_upper_arm = {UPPER:.6f}", "# l_upper_arm = 0.500000"))
    with pytest.warns(UserWarning, match="l_upper_arm declares 0.500"):
        d = read_wearable(bad)
    assert len(d.meta["warnings"]) == 1


def _err(tmp_path, text: str) -> DemoError:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DemoError) as info:
        read_demo(p)
    assert str(p) in info.value.render()
    return info.value


def test_wearable_errors(sample, tmp_path):
    p, *_ = sample
    text = p.read_text()
    lines = text.splitlines()
    e = _err(tmp_path, text.replace(f"# r_forearm = {FORE:.6f}\n", ""))
    assert "r_forearm" in e.message and "by hand" in e.hint
    e = _err(tmp_path, text.replace("# angle_units = deg", "# angle_unit = deg"))
    assert "unknown header key 'angle_unit'" in e.message and "angle_units" in e.hint and e.span.line == 3
    e = _err(tmp_path, text.replace("# units = m", "# units = furlong"))
    assert "furlong" in e.message and e.span.line == 2
    k = next(n for n, l in enumerate(lines) if l.startswith("time,")) + 3
    cells = lines[k - 1].split(",")
    cells[7] = str(float(cells[7]) + 0.5)  # l_wrist_R00 off: not a rotation
    e = _err(tmp_path, "\n".join(lines[: k - 1] + [",".join(cells)] + lines[k:]))
    assert "not a rotation matrix" in e.message and e.span.line == k
    cells[7] = "inf"
    e = _err(tmp_path, "\n".join(lines[: k - 1] + [",".join(cells)] + lines[k:]))
    assert "non-finite" in e.message and "l_wrist_R00" in e.message
    e = _err(tmp_path, text.replace("l_wrist_R22,", "l_wrist_Q22,"))
    assert "no orientation for the l wrist" in e.message
    e = _err(tmp_path, "\n".join(lines[: k + 2]) + "\n" + lines[k + 2][:30] + "\n")
    assert "truncated" in e.message
    e = _err(tmp_path, "\n".join(lines[:k - 1] + [lines[k]] + [lines[k - 1]] + lines[k + 1:]))
    assert "does not increase" in e.message


def test_the_example_in_the_docs_reads(tmp_path):
    doc = (Path(__file__).resolve().parents[1] / "docs" / "demos.md").read_text()
    start = doc.index("# mscript wearable v1")
    example = doc[start:doc.index("```", start)]
    p = tmp_path / "doc_example.csv"
    p.write_text(example)
    d = read_demo(p)
    assert d.n_frames == 2 and d.arm_lengths == {"l": (0.30, 0.26), "r": (0.30, 0.26)}
    np.testing.assert_allclose(d.joint("l_elbow")[0], [0, 0.18, 0.84 + 0.26])  # R = I: straight above
    np.testing.assert_allclose(d.hand_flex[1], [0.1, 0.0])
