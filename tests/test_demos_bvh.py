"""BVH reader: every real clip in shared/demos, FK, mapping, units, errors."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mscript.demos import read_demo
from mscript.demos.bvh import Y_UP_TO_Z_UP, forward_kinematics, parse_bvh, read_bvh
from mscript.demos.skeleton import side_of
from mscript.demos.types import JOINTS
from mscript.errors import DemoError

DEMOS = Path(__file__).resolve().parents[1].parent / "shared" / "demos"

BANDAI = [
    "bandai1/dataset-1_bow_normal_001.bvh", "bandai1/dataset-1_bow_old_001.bvh",
    "bandai1/dataset-1_bye_normal_001.bvh", "bandai1/dataset-1_byebye_normal_001.bvh",
    "bandai1/dataset-1_guide_normal_001.bvh", "bandai1/dataset-1_guide_proud_001.bvh",
    "bandai1/dataset-1_respond_normal_001.bvh", "bandai1/dataset-1_call_normal_001.bvh",
    "bandai1/dataset-1_punch_normal_001.bvh", "bandai1/dataset-1_kick_normal_001.bvh",
    "bandai1/dataset-1_dance-short_normal_001.bvh", "bandai1/dataset-1_walk_normal_001.bvh",
    "bandai2/dataset-2_wave-right-hand_normal_001.bvh", "bandai2/dataset-2_wave-left-hand_normal_001.bvh",
    "bandai2/dataset-2_wave-both-hands_normal_001.bvh", "bandai2/dataset-2_raise-up-right-hand_normal_001.bvh",
    "bandai2/dataset-2_raise-up-both-hands_normal_001.bvh",
]
OTHERS = [
    "deepmotionediting-xia/depressed_18_000.bvh", "deepmotionediting-xia/neutral_01_000.bvh",
    "cmu-bvh11/131_01.bvh", "xsens-blender-mvnx-io/test_mocap.bvh",
]
ALL = BANDAI + OTHERS
# (frames, frame time, skeleton label, unit) from MANIFEST.md
EXPECTED = {
    "bandai1/dataset-1_walk_normal_001.bvh": (195, 0.0333333, "bandai", "cm"),
    "bandai1/dataset-1_dance-short_normal_001.bvh": (1901, 0.0333333, "bandai", "cm"),
    "deepmotionediting-xia/depressed_18_000.bvh": (105, 0.008333, "cmu", "cmu"),
    "deepmotionediting-xia/neutral_01_000.bvh": (327, 0.008333, "cmu", "cmu"),
    "cmu-bvh11/131_01.bvh": (994, 0.0083333, "cmu-3dsmax", "cmu"),
    "xsens-blender-mvnx-io/test_mocap.bvh": (112, 0.016667, "xsens", "cm"),
}
# canonical shoulder / elbow / wrist per skeleton: "Shoulder" resolved by structure
EXPECTED_ARM = {
    "bandai": ("UpperArm_L", "LowerArm_L", "Hand_L", "Shoulder_R"),
    "cmu": ("LeftArm", "LeftForeArm", "LeftHand", "RightShoulder"),
    "cmu-3dsmax": ("LeftShoulder", "LeftElbow", "LeftWrist", "RightCollar"),
    "xsens": ("LeftShoulder", "LeftElbow", "LeftWrist", "RightCollar"),
}

_cache: dict[str, object] = {}


def load(rel: str):
    if rel not in _cache:
        _cache[rel] = read_bvh(DEMOS / rel)
    return _cache[rel]


def test_shared_demos_are_present():
    assert DEMOS.is_dir(), f"the real demo clips are missing: {DEMOS}"
    found = sorted(str(p.relative_to(DEMOS)) for p in DEMOS.rglob("*.bvh"))
    assert found == sorted(ALL)


@pytest.mark.parametrize("rel", ALL)
def test_clip_loads_with_plausible_body(rel):
    d = load(rel)
    n = d.n_frames
    assert d.positions.shape == (n, len(JOINTS), 3) and d.orientations.shape == (n, len(JOINTS), 3, 3)
    assert np.isfinite(d.positions).all() and n > 50
    assert d.times[0] == 0 and (np.diff(d.times) > 0).all()
    rot = d.orientations
    assert np.allclose(rot @ np.swapaxes(rot, -1, -2), np.eye(3), atol=1e-9)
    for s in "lr":
        upper = np.linalg.norm(d.joint(f"{s}_elbow") - d.joint(f"{s}_shoulder"), axis=1)
        fore = np.linalg.norm(d.joint(f"{s}_wrist") - d.joint(f"{s}_elbow"), axis=1)
        assert 0.2 < upper.mean() < 0.45, (s, upper.mean())
        assert 0.15 < fore.mean() < 0.40, (s, fore.mean())
        assert np.ptp(upper) < 0.01 and np.ptp(fore) < 0.01  # rigid bones
        hand = np.linalg.norm(d.joint(f"{s}_hand") - d.joint(f"{s}_wrist"), axis=1)
        assert hand.max() < 0.25
    # Z up: the head is above the pelvis, the neck above the chest
    assert (d.joint("head")[:, 2] > d.joint("pelvis")[:, 2] + 0.2).mean() > 0.95
    assert (d.joint("neck")[:, 2] > d.joint("chest")[:, 2]).mean() > 0.95
    # shoulders are about shoulder-width apart, neck between them
    width = np.linalg.norm(d.joint("l_shoulder") - d.joint("r_shoulder"), axis=1)
    assert 0.15 < np.median(width) < 0.5


@pytest.mark.parametrize("rel", ALL)
def test_left_is_left(rel):
    """The left shoulder is on the left of the way the toes point.

    The toes are found by name in the BVH tree, independently of the canonical
    mapping, so a left/right swap anywhere (names, axes) makes this fail."""
    d = load(rel)
    clip = parse_bvh(DEMOS / rel)
    pos, _ = forward_kinematics(clip)
    pos = pos @ Y_UP_TO_Z_UP.T
    toes = [i for i, n in enumerate(clip.tree.names) if "toe" in n.lower() and not clip.tree.is_end[i]]
    assert len(toes) == 2
    foot = np.mean([pos[:, i] - pos[:, clip.tree.parents[i]] for i in toes], axis=0)[:, :2]
    left = (d.joint("l_shoulder") - d.joint("r_shoulder"))[:, :2]
    forward = np.stack([left[:, 1], -left[:, 0]], axis=1)  # left x up
    cos = (foot * forward).sum(1) / np.linalg.norm(foot, axis=1) / np.linalg.norm(forward, axis=1)
    assert np.median(cos) > 0.5
    assert all(side_of(clip.tree.names[i]) in "lr" for i in toes)


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_header_units_and_skeleton(rel):
    frames, dt, label, unit = EXPECTED[rel]
    d = load(rel)
    assert d.n_frames == frames
    assert d.frame_rate == pytest.approx(1 / dt, rel=1e-6)
    assert d.skeleton == label and d.meta["unit"] == unit
    shoulder, elbow, wrist, r_clavicle_not_shoulder = EXPECTED_ARM[label]
    jm = d.meta["joint_map"]
    assert (jm["l_shoulder"], jm["l_elbow"], jm["l_wrist"]) == (shoulder, elbow, wrist)
    assert jm["r_shoulder"] != r_clavicle_not_shoulder


def test_bandai_faces_plus_x_and_walks_forward():
    d = load("bandai1/dataset-1_walk_normal_001.bvh")
    left = d.joint("l_shoulder") - d.joint("r_shoulder")
    facing = np.cross(left, [0.0, 0.0, 1.0])
    facing = facing.mean(0) / np.linalg.norm(facing.mean(0))
    assert facing[0] > 0.95  # BVH +Z forward -> Demo +X
    move = d.joint("pelvis")[-1] - d.joint("pelvis")[0]
    assert 6.0 < np.linalg.norm(move[:2]) < 10.0  # "~8 m forward"
    assert move[:2] @ facing[:2] > 0.95 * np.linalg.norm(move[:2])
    assert 0.8 < d.joint("pelvis")[:, 2].mean() < 1.05  # hips ~94 cm
    assert 1.3 < d.joint("head")[:, 2].mean() < 1.6


@pytest.mark.parametrize("rel, raised", [
    ("bandai2/dataset-2_wave-left-hand_normal_001.bvh", "l"),
    ("bandai2/dataset-2_wave-right-hand_normal_001.bvh", "r"),
    ("bandai1/dataset-1_respond_normal_001.bvh", "l"),
])
def test_one_hand_waves_raise_the_right_side(rel, raised):
    d = load(rel)
    other = "r" if raised == "l" else "l"
    head = d.joint("head")[:, 2]
    assert (d.joint(f"{raised}_wrist")[:, 2] > head).mean() > 0.5
    assert (d.joint(f"{other}_wrist")[:, 2] > head).mean() < 0.02
    assert (d.joint(f"{other}_wrist")[:, 2] < d.joint("chest")[:, 2]).mean() > 0.9


def test_xsens_bvh_frame0_is_a_tpose():
    d = load("xsens-blender-mvnx-io/test_mocap.bvh")
    for s in "lr":
        arm = d.joint(f"{s}_hand")[0] - d.joint(f"{s}_shoulder")[0]
        assert abs(arm[2]) < 0.03 and abs(arm[1]) > 0.55  # horizontal, sideways


def test_dance_reads_fast():
    path = DEMOS / "bandai1/dataset-1_dance-short_normal_001.bvh"
    best = min(_timed(read_bvh, path) for _ in range(3))
    assert best < 0.5, best


def _timed(f, *a):
    t = time.perf_counter()
    f(*a)
    return time.perf_counter() - t


# ---- FK against an independent rotation library, on a synthetic skeleton ----

def _mb_skeleton_bvh(rows: list[list[float]], hips_channels="Xposition Yposition Zposition Zrotation Xrotation Yrotation",
                     arm_channels="Zrotation Xrotation Yrotation") -> str:
    """A CMU-MotionBuilder-named skeleton in cm, T-pose rest, Y up, facing +Z
    (what library/demos will hold)."""
    def joint(name, off, kids="", ch=arm_channels, end=None):
        body = f"JOINT {name}\n{{\nOFFSET {off}\nCHANNELS 3 {ch}\n{kids}"
        if end:
            body += f"End Site\n{{\nOFFSET {end}\n}}\n"
        return body + "}\n"
    arm = lambda s, x: joint(f"{s}Shoulder", f"{5 * x} 10 0", joint(f"{s}Arm", f"{10 * x} 0 0", joint(
        f"{s}ForeArm", f"{28 * x} 0 0", joint(f"{s}Hand", f"{25 * x} 0 0", end=f"{10 * x} 0 0"))))
    spine = joint("Spine", "0 10 0", joint("Spine1", "0 10 0", joint("Neck", "0 15 0", joint(
        "Head", "0 10 0", end="0 15 0")) + arm("Left", 1) + arm("Right", -1)))
    legs = "".join(joint(f"{s}UpLeg", f"{10 * x} -5 0", joint(f"{s}Leg", "0 -45 0", joint(
        f"{s}Foot", "0 -45 0", joint(f"{s}ToeBase", "0 -5 12", end="0 0 5")))) for s, x in (("Left", 1), ("Right", -1)))
    text = f"HIERARCHY\nROOT Hips\n{{\nOFFSET 0 0 0\nCHANNELS 6 {hips_channels}\n{spine}{legs}}}\n"
    text += f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.04\n"
    return text + "".join(" ".join(f"{v:g}" for v in r) + "\n" for r in rows)


def _n_channels(text: str) -> int:
    return sum(int(line.split()[1]) for line in text.splitlines() if line.strip().startswith("CHANNELS"))


def test_fk_on_a_known_tpose_skeleton(tmp_path):
    probe = _mb_skeleton_bvh([[0.0]])
    nch = _n_channels(probe)
    names = [l.split()[1] for l in probe.splitlines() if l.split()[:1] in (["ROOT"], ["JOINT"])]
    col = {}
    k = 6
    for name in names[1:]:
        col[name] = k
        k += 3
    rest = [0.0] * nch
    rest[1] = 100.0  # hips 1 m up
    up = list(rest)
    up[col["LeftArm"]] = 90.0  # Zrotation of the left upper arm: +X -> +Y, arm points up
    turned = list(rest)
    turned[4], turned[5] = 0.0, 90.0  # Hips Yrotation 90 (channel order Z X Y)
    p = tmp_path / "mb.bvh"
    p.write_text(_mb_skeleton_bvh([rest, up, turned]))
    d = read_bvh(p)
    assert d.skeleton == "cmu" and d.meta["unit"] == "cm"
    assert d.meta["joint_map"]["l_shoulder"] == "LeftArm" and d.meta["joint_map"]["l_hand"] == "LeftHand/end"
    j = {k: d.positions[0, i] for i, k in enumerate(JOINTS)}
    # rest: facing +X, left +Y, up +Z; metres
    np.testing.assert_allclose(j["pelvis"], [0, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(j["chest"], [0, 0, 1.2], atol=1e-12)
    np.testing.assert_allclose(j["neck"], [0, 0, 1.35], atol=1e-12)
    np.testing.assert_allclose(j["head"], [0, 0, 1.45], atol=1e-12)
    np.testing.assert_allclose(j["l_shoulder"], [0, 0.15, 1.3], atol=1e-12)
    np.testing.assert_allclose(j["l_elbow"], [0, 0.43, 1.3], atol=1e-12)
    np.testing.assert_allclose(j["l_wrist"], [0, 0.68, 1.3], atol=1e-12)
    np.testing.assert_allclose(j["l_hand"], [0, 0.78, 1.3], atol=1e-12)
    np.testing.assert_allclose(j["r_wrist"], [0, -0.68, 1.3], atol=1e-12)
    # frame 1: left arm straight up
    np.testing.assert_allclose(d.joint("l_wrist")[1], [0, 0.15, 1.3 + 0.53], atol=1e-12)
    np.testing.assert_allclose(d.joint("r_wrist")[1], j["r_wrist"], atol=1e-12)
    # frame 2: turned 90 deg left about up: facing +Y, left -X
    np.testing.assert_allclose(d.joint("l_wrist")[2], [-0.68, 0, 1.3], atol=1e-12)
    np.testing.assert_allclose(d.orientations[0], np.broadcast_to(np.eye(3), (12, 3, 3)), atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YXZ", "ZYX", "YZX", "XZY"])
def test_fk_rotation_order_matches_scipy(tmp_path, order):
    rng = np.random.default_rng(len(order) + ord(order[0]))
    ch = " ".join(f"{a}rotation" for a in order)
    probe = _mb_skeleton_bvh([[0.0]], hips_channels="Xposition Yposition Zposition " + ch, arm_channels=ch)
    nch = _n_channels(probe)
    rows = rng.uniform(-170, 170, size=(4, nch))
    rows[:, :3] = rng.uniform(-50, 50, size=(4, 3))
    p = tmp_path / "r.bvh"
    p.write_text(_mb_skeleton_bvh(rows.tolist(), hips_channels="Xposition Yposition Zposition " + ch, arm_channels=ch))
    clip = parse_bvh(p)
    pos, rot = forward_kinematics(clip)
    # root: intrinsic rotations in the listed order
    angles = np.array([[float(f"{v:g}") for v in r[3:6]] for r in rows])
    expected = Rotation.from_euler(order.upper(), angles, degrees=True).as_matrix()
    np.testing.assert_allclose(rot[:, 0], expected, atol=1e-9)
    # a child: world = parent world @ local; position = parent + parent world @ offset
    i = clip.tree.names.index("Spine")
    local = Rotation.from_euler(order.upper(), [[float(f"{v:g}") for v in r[6:9]] for r in rows], degrees=True)
    np.testing.assert_allclose(rot[:, i], expected @ local.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(pos[:, i], pos[:, 0] + expected @ np.array([0, 10, 0.0]), atol=1e-9)


def test_position_channels_replace_the_offset(tmp_path):
    text = ("HIERARCHY\nROOT A\n{\nOFFSET 0 500 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
            "JOINT B\n{\nOFFSET 0 99 0\nCHANNELS 3 Xposition Yposition Zposition\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0.1\n1 2 3 0 0 0 0 7 0\n")
    p = tmp_path / "pos.bvh"
    p.write_text(text)
    pos, _ = forward_kinematics(parse_bvh(p))
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [1, 9, 3], [1, 10, 3]])


def test_bandai_hips_position_is_absolute():
    clip = parse_bvh(DEMOS / "bandai1/dataset-1_walk_normal_001.bvh")
    pos, _ = forward_kinematics(clip)
    hips = clip.tree.names.index("Hips")
    # the Hips OFFSET (0 93.9 -3) is replaced, not added: height stays ~90 cm, not ~184
    assert 85 < pos[:, hips, 1].mean() < 100
    np.testing.assert_allclose(pos[:, hips], clip.motion[:, 6:9])


def test_line_endings_do_not_matter(tmp_path):
    src = (DEMOS / "deepmotionediting-xia/depressed_18_000.bvh").read_bytes()
    ref = read_bvh(DEMOS / "deepmotionediting-xia/depressed_18_000.bvh")
    for name, data in (("crlf", src.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")),
                       ("cr", src.replace(b"\r\n", b"\n").replace(b"\n", b"\r"))):
        p = tmp_path / f"{name}.bvh"
        p.write_bytes(data)
        np.testing.assert_array_equal(read_bvh(p).positions, ref.positions)
    cmu = read_bvh(DEMOS / "cmu-bvh11/131_01.bvh")  # mixed CRLF / LF in the original
    assert cmu.n_frames == 994


def test_frames_count_disagreeing_with_rows_warns_and_uses_rows(tmp_path):
    text = (DEMOS / "bandai2/dataset-2_raise-up-both-hands_normal_001.bvh").read_text()
    p = tmp_path / "wrong_count.bvh"
    p.write_text(text.replace("Frames:\t51", "Frames:\t60"))
    with pytest.warns(UserWarning, match="Frames: 60"):
        d = read_bvh(p)
    assert d.n_frames == 51
    (w,) = d.meta["warnings"]
    assert w.severity == "warning" and w.span.line == text.splitlines().index("Frames:\t51") + 1


# ---- the skeleton mapping and the mapping file ----

def _renamed_bandai(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    src = DEMOS / "bandai2/dataset-2_wave-left-hand_normal_001.bvh"
    text = src.read_text()
    names = [l.split()[1] for l in text.splitlines() if l.split()[:1] in (["ROOT"], ["JOINT"])]
    rename = {n: f"J{k:02d}" for k, n in enumerate(names)}
    out = []
    for line in text.splitlines(keepends=True):
        parts = line.split()
        if parts[:1] in (["ROOT"], ["JOINT"]):
            line = line.replace(parts[1], rename[parts[1]])
        out.append(line)
    p = tmp_path / "mystery.bvh"
    p.write_text("".join(out))
    return p, rename


def test_unmappable_skeleton_lists_joints_then_map_file_works(tmp_path):
    p, rename = _renamed_bandai(tmp_path)
    with pytest.raises(DemoError) as info:
        read_bvh(p)
    err = info.value
    assert "cannot map the skeleton" in err.message and "l_wrist" in err.message
    assert "J00" in err.hint and "J21" in err.hint and "mystery.map.toml" in err.hint
    assert err.span is not None and err.span.file == str(p)
    rendered = err.render()
    assert "skeleton.map.toml" in rendered and "[joints]" in rendered
    canon = {"pelvis": "Hips", "chest": "Chest", "neck": "Neck", "head": "Head",
             "l_shoulder": "UpperArm_L", "l_elbow": "LowerArm_L", "l_wrist": "Hand_L",
             "r_shoulder": "UpperArm_R", "r_elbow": "LowerArm_R", "r_wrist": "Hand_R"}
    lines = ["# joints of mystery.bvh", "[joints]"] + [f'{k} = "{rename[v]}"' for k, v in canon.items()]
    lines += [f'l_hand = "{rename["Hand_L"]}/end"', f'r_hand = "{rename["Hand_R"]}/end"', "[units]", 'unit = "cm"']
    (tmp_path / "mystery.map.toml").write_text("\n".join(lines) + "\n")
    d = read_demo(p)
    ref = read_bvh(DEMOS / "bandai2/dataset-2_wave-left-hand_normal_001.bvh")
    np.testing.assert_allclose(d.positions, ref.positions, atol=1e-12)
    assert d.skeleton == "mapped" and d.meta["map_file"].endswith("mystery.map.toml")


def test_partial_map_file_in_folder_and_its_errors(tmp_path):
    src = DEMOS / "bandai2/dataset-2_wave-left-hand_normal_001.bvh"
    p = tmp_path / "clip.bvh"
    p.write_bytes(src.read_bytes())
    mf = tmp_path / "skeleton.map.toml"
    mf.write_text('[joints]\nl_shoulder = "Shoulder_L"\n')  # the clavicle, on purpose
    d = read_bvh(p)
    assert d.meta["joint_map"]["l_shoulder"] == "Shoulder_L" and d.meta["joint_map"]["l_elbow"] == "LowerArm_L"
    mf.write_text('[joints]\nl_shoulder = "UpperArm_Left"\n')
    with pytest.raises(DemoError, match="no joint 'UpperArm_Left'") as info:
        read_bvh(p)
    assert info.value.hint == "did you mean 'UpperArm_L'?" and info.value.span.line == 2
    mf.write_text('[joints]\nl_sholder = "UpperArm_L"\n')
    with pytest.raises(DemoError, match="unknown canonical joint") as info:
        read_bvh(p)
    assert "l_shoulder" in info.value.hint
    mf.write_text('[joints\nl_shoulder = "UpperArm_L"\n')
    with pytest.raises(DemoError, match="not valid TOML") as info:
        read_bvh(p)
    assert info.value.span.line == 1


@pytest.mark.parametrize("name, side", [
    ("LeftArm", "l"), ("RightForeArm", "r"), ("Hand_L", "l"), ("UpperArm_R", "r"), ("lhand", "l"),
    ("rhand", "r"), ("LThumb", "l"), ("RHipJoint", "r"), ("lShldr", "l"), ("mixamorig:LeftHand", "l"),
    ("L_Wrist", "l"), ("Spine1", None), ("lowerback", None), ("lowerneck", None), ("Hips", None),
    ("joint_Root", None), ("Head", None), ("Chest4", None),
])
def test_side_of(name, side):
    assert side_of(name) == side


# ---- malformed files: the error names the line ----

@pytest.fixture()
def small_clip() -> str:
    return (DEMOS / "bandai2/dataset-2_raise-up-both-hands_normal_001.bvh").read_text()


def _error(tmp_path, text: str | bytes) -> DemoError:
    p = tmp_path / "bad.bvh"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(DemoError) as info:
        read_demo(p)
    rendered = info.value.render()
    assert str(p) in rendered
    return info.value


def _line_of(text: str, needle: str) -> int:
    return next(n for n, l in enumerate(text.splitlines(), 1) if needle in l)


def test_error_nan_and_corrupt_number(tmp_path, small_clip):
    rows = small_clip.splitlines()
    k = _line_of(small_clip, "Frame Time") + 3
    parts = rows[k - 1].split(" ")
    parts[10] = "nan"
    bad = "\n".join(rows[:k - 1] + [" ".join(parts)] + rows[k:]) + "\n"
    e = _error(tmp_path, bad)
    assert "non-finite" in e.message and e.span.line == k
    assert e.span.column == len(" ".join(parts[:10])) + 2
    parts[10] = "0.12.5"
    bad = "\n".join(rows[:k - 1] + [" ".join(parts)] + rows[k:]) + "\n"
    e = _error(tmp_path, bad)
    assert "'0.12.5'" in e.message and e.span.line == k and "^~~~~~" in e.render()


def test_error_truncated(tmp_path, small_clip):
    e = _error(tmp_path, small_clip[: len(small_clip) // 2])
    assert "truncated" in e.message and "expected 132" in e.message
    e = _error(tmp_path, small_clip[:1500])
    assert e.span.line > 1
    e = _error(tmp_path, small_clip[: small_clip.index("MOTION")])
    assert "MOTION" in e.message


def test_error_structure(tmp_path, small_clip):
    e = _error(tmp_path, small_clip.replace("}\n", "", 1))
    assert "never closed" in e.message
    e = _error(tmp_path, small_clip.replace("CHANNELS 6 X", "CHANNELS 5 X", 1))
    assert "found 'Yrotation'" in e.message or "found" in e.message
    e = _error(tmp_path, small_clip.replace("OFFSET 0.0 0.0 0.0", "OFFSET 0.0 zero 0.0", 1))
    assert "expected the y of OFFSET" in e.message and e.span.line == 4
    e = _error(tmp_path, small_clip[: small_clip.index("Frame Time")] + "Frame Time:\t0.0333333\n")
    assert "no frames" in e.message
    e = _error(tmp_path, small_clip.replace("Frame Time:\t0.0333333", "Frame Time:\t0", 1))
    assert "positive frame time" in e.message
    e = _error(tmp_path, "")
    assert "empty" in e.message
    e = _error(tmp_path, b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    assert "binary" in e.message
    e = _error(tmp_path, small_clip[:300].encode() + b"\xe9" + small_clip[300:].encode())
    assert "not UTF-8" in e.message and e.span.line == 13
    e = _error(tmp_path, "hello\n")
    assert "expected HIERARCHY" in e.message


def test_unknown_extension_lists_supported(tmp_path):
    p = tmp_path / "x.c3d"
    p.write_bytes(b"\x00")
    with pytest.raises(DemoError) as info:
        read_demo(p)
    assert all(ext in info.value.hint for ext in (".bvh", ".mvnx", ".csv"))


@pytest.mark.parametrize("rel, expected", [
    ("bandai1/dataset-1_walk_normal_001.bvh",
     ("Hips", "Chest", "Neck", "Head", "UpperArm_L", "LowerArm_L", "Hand_L", "Hand_L/end",
      "UpperArm_R", "LowerArm_R", "Hand_R", "Hand_R/end")),
    ("deepmotionediting-xia/neutral_01_000.bvh",
     ("Hips", "Spine1", "Neck1", "Head", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandIndex1/end",
      "RightArm", "RightForeArm", "RightHand", "RightHandIndex1/end")),
    ("cmu-bvh11/131_01.bvh",
     ("Hips", "Chest2", "Neck", "Head", "LeftShoulder", "LeftElbow", "LeftWrist", "LFingers/end",
      "RightShoulder", "RightElbow", "RightWrist", "RFingers/end")),
    ("xsens-blender-mvnx-io/test_mocap.bvh",
     ("Hips", "Chest4", "Neck", "Head", "LeftShoulder", "LeftElbow", "LeftWrist", "LeftWrist/end",
      "RightShoulder", "RightElbow", "RightWrist", "RightWrist/end")),
])
def test_full_joint_map_per_skeleton(rel, expected):
    """The table in docs/demos.md."""
    assert tuple(load(rel).meta["joint_map"][k] for k in JOINTS) == expected
