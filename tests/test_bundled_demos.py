"""The demonstrations bundled in library/demos/ (authored by tools/author_demos.py).

The files are parsed here with a minimal parser of their own and posed with an
independent forward kinematics (scipy's intrinsic "ZXY" Euler convention, i.e. the
BVH channel order ``Zrotation Xrotation Yrotation``), then checked against what the
generator meant to do and against what each demo is named after.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
DEMO_DIR = ROOT / "library" / "demos"
REQUIRED = ("raise_left", "wave", "handshake", "introduce", "boxing", "dance_a", "dance_b",
            "heart", "infinity")
#: expected duration range (seconds) of each demo
DURATIONS = {"raise_left": (1.5, 2.8), "wave": (4.0, 5.0), "handshake": (2.5, 3.5),
             "introduce": (2.5, 3.5), "boxing": (15.0, 20.0), "dance_a": (8.0, 12.0),
             "dance_b": (8.0, 12.0), "heart": (3.5, 5.0), "infinity": (3.5, 5.0)}


def _load_generator():
    spec = importlib.util.spec_from_file_location("author_demos", ROOT / "tools" / "author_demos.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["author_demos"] = mod
    spec.loader.exec_module(mod)
    return mod


gen = _load_generator()


# ----------------------------------------------------------------------------- parser

class Bvh:
    def __init__(self, names, parents, offsets, channels, end_sites, frames, frame_time, data):
        self.names, self.parents, self.offsets = names, parents, np.array(offsets)
        self.channels, self.end_sites = channels, end_sites
        self.frames, self.frame_time, self.data = frames, frame_time, data

    def index(self, name):
        return self.names.index(name)


def parse_bvh(text: str) -> Bvh:
    lines = text.split("\n")
    assert lines[0].strip() == "HIERARCHY"
    names, parents, offsets, channels, end_sites = [], [], [], [], {}
    stack, i, in_end = [], 1, False
    while lines[i].strip() != "MOTION":
        tok = lines[i].split()
        if tok[0] in ("ROOT", "JOINT"):
            names.append(tok[1])
            parents.append(stack[-1] if stack else -1)
        elif tok[0] == "End":
            in_end = True
        elif tok[0] == "{":
            if not in_end:
                stack.append(len(names) - 1)
        elif tok[0] == "}":
            if in_end:
                in_end = False
            else:
                stack.pop()
        elif tok[0] == "OFFSET":
            v = [float(x) for x in tok[1:4]]
            if in_end:
                end_sites[stack[-1]] = np.array(v)
            else:
                offsets.append(v)
        elif tok[0] == "CHANNELS":
            assert int(tok[1]) == len(tok) - 2
            channels.append(tok[2:])
        i += 1
    assert not stack
    frames = int(lines[i + 1].split(":")[1])
    frame_time = float(lines[i + 2].split(":")[1])
    rows = [ln for ln in lines[i + 3:] if ln.strip()]
    data = np.array([[float(x) for x in r.split()] for r in rows])
    return Bvh(names, parents, offsets, channels, end_sites, frames, frame_time, data)


def fk(b: Bvh):
    """World positions (n, J, 3), rotations (n, J, 3, 3) and end sites, cm, BVH frame."""
    n, J = len(b.data), len(b.names)
    pos = np.zeros((n, J, 3))
    rot = np.zeros((n, J, 3, 3))
    col = 0
    for j in range(J):
        ch = b.channels[j]
        vals = b.data[:, col:col + len(ch)]
        col += len(ch)
        rot_names = [c for c in ch if c.endswith("rotation")]
        order = "".join(c[0] for c in rot_names)                    # "ZXY": intrinsic
        angles = vals[:, [ch.index(c) for c in rot_names]]
        local = Rotation.from_euler(order.upper(), angles, degrees=True).as_matrix()
        if b.parents[j] < 0:
            p = vals[:, [ch.index(c) for c in ("Xposition", "Yposition", "Zposition")]]
            pos[:, j] = p + b.offsets[j]
            rot[:, j] = local
        else:
            pj = b.parents[j]
            pos[:, j] = pos[:, pj] + np.einsum("nij,j->ni", rot[:, pj], b.offsets[j])
            rot[:, j] = rot[:, pj] @ local
    ends = {j: pos[:, j] + np.einsum("nij,j->ni", rot[:, j], e) for j, e in b.end_sites.items()}
    return pos, rot, ends


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    clips = gen.write_all(out)
    return out, clips


@pytest.fixture(scope="module")
def posed():
    """name -> (parsed BVH, positions, rotations, end sites) of the bundled files."""
    out = {}
    for name in REQUIRED:
        b = parse_bvh((DEMO_DIR / f"{name}.bvh").read_text())
        out[name] = (b,) + fk(b)
    return out


def joint(posed, name, j):
    b, pos, _, _ = posed[name]
    return pos[:, b.index(j)]


def times(posed, name):
    b = posed[name][0]
    return np.arange(b.frames) * b.frame_time


# ----------------------------------------------------------------------------- files

@pytest.mark.parametrize("name", REQUIRED)
def test_demo_exists_parses_and_is_small(name, posed):
    path = DEMO_DIR / f"{name}.bvh"
    assert path.stat().st_size < 500_000
    b = posed[name][0]
    assert b.names[0] == "Hips"
    assert b.channels[0] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
    assert all(c == ["Zrotation", "Xrotation", "Yrotation"] for c in b.channels[1:])
    for j in ("Spine", "Spine1", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
              "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand",
              "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightToeBase"):
        assert j in b.names
    assert {b.names[j] for j in b.end_sites} == {"Head", "LeftHand", "RightHand", "LeftToeBase", "RightToeBase"}
    assert b.frames == len(b.data) and b.data.shape[1] == sum(len(c) for c in b.channels)
    assert b.frame_time == pytest.approx(1 / 30, rel=1e-5)
    lo, hi = DURATIONS[name]
    assert lo <= (b.frames - 1) * b.frame_time <= hi


def test_rest_pose_is_an_adult_t_pose(posed):
    b = posed["wave"][0]
    zero = Bvh(b.names, b.parents, b.offsets, b.channels, b.end_sites, 1, b.frame_time,
               np.zeros((1, b.data.shape[1])))
    pos, _, ends = fk(zero)
    head_top = ends[b.index("Head")][0]
    toe = ends[b.index("LeftToeBase")][0]
    assert 160 < head_top[1] - toe[1] < 180                           # cm, Y up
    for side, sx in (("Left", 1), ("Right", -1)):
        s, e, w = (pos[0, b.index(side + k)] for k in ("Arm", "ForeArm", "Hand"))
        assert sx * (e[0] - s[0]) == pytest.approx(28.0) and sx * (w[0] - e[0]) == pytest.approx(25.0)
        assert np.allclose([e[1], w[1]], s[1]) and sx * s[0] > 15      # arms along +-X
    assert (toe[2] - pos[0, b.index("LeftFoot")][2]) > 10               # feet point +Z


def test_regeneration_is_byte_identical(regenerated):
    out, _ = regenerated
    for name in REQUIRED:
        assert (out / f"{name}.bvh").read_bytes() == (DEMO_DIR / f"{name}.bvh").read_bytes(), name


# ----------------------------------------------------------------------------- kinematics

@pytest.mark.parametrize("name", REQUIRED)
def test_fk_reproduces_the_intended_wrist_targets(name, posed, regenerated):
    clip = regenerated[1][name]
    for side, key in (("Left", "L"), ("Right", "R")):
        got = joint(posed, name, side + "Hand")
        err = np.linalg.norm(got - clip.targets[key], axis=1).max()
        assert err < 1.0, f"{name} {side} wrist off its target by {err:.2f} cm"


def test_fk_check_is_sensitive_to_the_euler_convention(posed, regenerated):
    # the same angles read as extrinsic x-y-z (a common mistake) miss the targets badly
    b = posed["heart"][0]
    wrong = Bvh(b.names, b.parents, b.offsets, [["Xrotation", "Yrotation", "Zrotation"]
                                                 if c[0] != "Xposition" else c for c in b.channels],
                b.end_sites, b.frames, b.frame_time, b.data)
    pos, _, _ = fk(wrong)
    err = np.linalg.norm(pos[:, b.index("LeftHand")] - regenerated[1]["heart"].targets["L"], axis=1)
    assert err.max() > 5.0


@pytest.mark.parametrize("name", REQUIRED)
def test_motion_is_smooth_and_feet_stay_planted(name, posed):
    b, pos, rot, _ = posed[name]
    for j in ("LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand", "Spine1"):
        r = rot[:, b.index(j)]
        rel = np.einsum("nji,njk->nik", r[:-1], r[1:])
        ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        assert ang.max() < 40.0, f"{name} {j} turns {ang.max():.0f} deg in one frame"
    for foot in ("LeftFoot", "RightFoot"):
        assert np.ptp(pos[:, b.index(foot)], axis=0).max() < 0.5


def test_read_demo_agrees(regenerated):
    demos = pytest.importorskip("mscript.demos")
    if not hasattr(demos, "read_demo"):
        pytest.skip("mscript.demos.read_demo not available")
    for name in ("wave", "handshake", "heart"):
        d = demos.read_demo(DEMO_DIR / f"{name}.bvh")
        assert d.n_frames == len(regenerated[1][name].channels)
        assert d.duration == pytest.approx(regenerated[1][name].plan.times[-1], abs=1e-3)
        for side, key in (("l", "L"), ("r", "R")):
            tgt = regenerated[1][name].targets[key]
            expected = tgt[:, [2, 0, 1]] / 100.0   # BVH (x left, y up, z fwd) cm -> (fwd, left, up) m
            assert np.abs(d.joint(f"{side}_wrist") - expected).max() < 0.01, (name, side)


# ----------------------------------------------------------------------------- what the demos show

def test_raise_left_raises_the_left_arm_only(posed):
    lw, rw = joint(posed, "raise_left", "LeftHand"), joint(posed, "raise_left", "RightHand")
    ls, rs = joint(posed, "raise_left", "LeftArm"), joint(posed, "raise_left", "RightArm")
    head = joint(posed, "raise_left", "Head")
    assert lw[0, 1] < ls[0, 1] - 40                       # starts at rest
    assert lw[-1, 1] > ls[-1, 1] + 12                     # ends raised above the shoulder,
    assert abs(lw[-1, 1] - head[-1, 1]) < 15              # at about head height,
    assert lw[-1, 0] > ls[-1, 0] and lw[-1, 2] > ls[-1, 2] + 5   # to the left side, in front
    assert (rw[:, 1] < rs[:, 1] - 40).all()               # right arm stays down
    t = times(posed, "raise_left")
    held = t > t[-1] - 0.5
    assert np.ptp(lw[held], axis=0).max() < 2.0           # and is held
    mid = np.argmin(np.abs(lw[:, 1] - ls[:, 1]))          # passing shoulder height: out at the side
    assert lw[mid, 0] - ls[mid, 0] > 30


def test_wave_raises_the_left_hand_and_waves_in_the_trim_window(posed):
    t = times(posed, "wave")
    lw, rw = joint(posed, "wave", "LeftHand"), joint(posed, "wave", "RightHand")
    ls, rs = joint(posed, "wave", "LeftArm"), joint(posed, "wave", "RightArm")
    le = joint(posed, "wave", "LeftForeArm")
    win = (t >= 1.0) & (t <= 3.5)
    assert (lw[win, 1] > ls[win, 1] + 10).all()           # left hand up at head height
    assert (rw[:, 1] < rs[:, 1] - 40).all()               # right arm at rest
    # the forearm swings side to side about a still elbow: >= 3 cycles in 1 s..3.5 s
    x = lw[win, 0] - le[win, 0]
    crossings = np.count_nonzero(np.diff(np.sign(x - x.mean())))
    assert crossings >= 6
    assert np.ptp(x) > 12
    assert np.ptp(le[win], axis=0).max() < 4.0


def test_handshake_extends_the_right_hand_forward(posed):
    t = times(posed, "handshake")
    rw, lw = joint(posed, "handshake", "RightHand"), joint(posed, "handshake", "LeftHand")
    rs, ls = joint(posed, "handshake", "RightArm"), joint(posed, "handshake", "LeftArm")
    hold = (t > 1.2) & (t < 2.8)
    assert (rw[hold, 2] - rs[hold, 2] > 30).all()
    assert (rw[hold, 1] > 95).all() and (rw[hold, 1] < 125).all()   # waist-chest height
    assert (lw[:, 1] < ls[:, 1] - 40).all()
    shake = rw[(t > 1.4) & (t < 2.6), 1]
    assert 4 < np.ptp(shake) < 12
    assert np.count_nonzero(np.diff(np.sign(np.diff(shake)))) >= 5   # up-down several times


def test_introduce_opens_both_arms_with_palms_up(posed):
    b, pos, rot, _ = posed["introduce"]
    t = times(posed, "introduce")
    hold = (t > 1.2) & (t < 2.2)
    for side, sx in (("Left", 1), ("Right", -1)):
        w, s = pos[:, b.index(side + "Hand")], pos[:, b.index(side + "Arm")]
        assert (sx * (w[hold, 0] - s[hold, 0]) > 15).all()          # out to the side
        assert (w[hold, 2] - s[hold, 2] > 15).all()                 # and forward
        palm = -rot[:, b.index(side + "Hand"), :, 1]                # palm normal: hand -Y
        assert (palm[hold, 1] > 0.5).all()                          # open palm turned up
        assert np.linalg.norm(w[-1] - w[0]) < 3.0                   # back to rest


def _extension_events(fwd, threshold=40.0):
    above = fwd > threshold
    starts = np.nonzero(above[1:] & ~above[:-1])[0] + 1
    return list(starts)


def test_boxing_has_left_jabs_right_straights_guard_and_drops(posed):
    t = times(posed, "boxing")
    lw, rw = joint(posed, "boxing", "LeftHand"), joint(posed, "boxing", "RightHand")
    spine = joint(posed, "boxing", "Spine1")
    head = joint(posed, "boxing", "Head")
    lf, rf = lw[:, 2] - spine[:, 2], rw[:, 2] - spine[:, 2]       # forward (+Z) of the chest
    left, right = _extension_events(lf), _extension_events(rf)
    assert len(left) >= 3 and len(right) >= 3
    for f in left:      # a jab extends the left hand forward at head height; right in guard
        g = f + int(np.argmax(lf[f:f + 10]))
        assert lf[g] > 45 and rf[g] < 35 and abs(lw[g, 1] - head[g, 1]) < 20
    for f in right:
        g = f + int(np.argmax(rf[f:f + 10]))
        assert rf[g] > 45 and lf[g] < 35
    # guard: both wrists near the chin, in front of the face, for a good part of the clip
    guard = (np.abs(lw[:, 1] - head[:, 1]) < 15) & (np.abs(rw[:, 1] - head[:, 1]) < 15) \
        & (lf < 35) & (rf < 35)
    assert guard.mean() > 0.3
    # dropped guard: both hands down at times, after the start as well
    down = (lw[:, 1] < 100) & (rw[:, 1] < 100)
    assert down[(t > 3) & (t < t[-1] - 1)].any()
    # not a fixed cycle: both "same hand twice" and "alternating" occur
    seq = "".join(s for _, s in sorted([(f, "L") for f in left] + [(f, "R") for f in right]))
    assert ("LL" in seq or "RR" in seq) and ("LR" in seq or "RL" in seq)


def test_boxing_sequence_has_at_least_eight_actions():
    assert len(gen.BOX_SEQUENCE) >= 8
    assert {"guard", "jab", "straight", "drop"} <= set(gen.BOX_SEQUENCE)


def test_dances_are_rhythmic_and_different(posed):
    for name in ("dance_a", "dance_b"):
        lw, rw = joint(posed, name, "LeftHand"), joint(posed, name, "RightHand")
        ls = joint(posed, name, "LeftArm")
        assert (lw[:, 1] > ls[:, 1] + 30).any() and (rw[:, 1] > ls[:, 1] + 30).any()   # arms up
        assert np.ptp(lw[:, 0]) > 40 and np.ptp(rw[:, 0]) > 40                          # swings
        hips = joint(posed, name, "Hips")
        assert np.ptp(hips[:, 1]) > 2.0                                                  # bounce
    a, b = joint(posed, "dance_a", "LeftHand"), joint(posed, "dance_b", "LeftHand")
    n = min(len(a), len(b))
    assert np.abs(a[:n] - b[:n]).mean() > 10


def _draw_trace(posed, name, regenerated):
    t0, t1 = regenerated[1][name].plan.windows["draw"]
    t = times(posed, name)
    w = joint(posed, name, "LeftHand")[(t >= t0) & (t <= t1)]
    return w


def test_heart_looks_like_a_heart_from_the_front(posed, regenerated):
    w = _draw_trace(posed, "heart", regenerated)
    s = joint(posed, "heart", "LeftArm")[0]
    assert np.ptp(w[:, 2]) < 3.0 and 28 < np.mean(w[:, 2] - s[2]) < 45   # a plane in front
    xy = w[:, :2]
    assert 30 < np.ptp(xy[:, 0]) < 40 and 25 < np.ptp(xy[:, 1]) < 40
    cx = 0.5 * (xy[:, 0].min() + xy[:, 0].max())
    mirrored = xy * [-1, 1] + [2 * cx, 0]
    d = np.linalg.norm(xy[:, None] - mirrored[None], axis=2).min(axis=1)
    assert d.max() < 1.5                                   # symmetric about a vertical axis
    bottom = xy[np.argmin(xy[:, 1])]
    assert abs(bottom[0] - cx) < 1.5                       # the point is at the bottom, centred
    near_axis = np.abs(xy[:, 0] - cx) < 1.0
    notch = xy[near_axis, 1].max()
    assert xy[:, 1].max() - notch > 4                      # two lobes with a notch between
    tops = xy[xy[:, 1] > notch + 2]
    assert (tops[:, 0] < cx).any() and (tops[:, 0] > cx).any()
    assert np.linalg.norm(w[0] - w[-1]) < 1.0              # a closed curve


def _self_intersections(xy):
    pts = []
    a, b = xy[:-1], xy[1:]
    for i in range(len(a)):
        for j in range(i + 2, len(a)):
            p, r, q, s = a[i], b[i] - a[i], a[j], b[j] - a[j]
            den = r[0] * s[1] - r[1] * s[0]
            if abs(den) < 1e-12:
                continue
            u = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / den
            v = ((q - p)[0] * r[1] - (q - p)[1] * r[0]) / den
            if 0 <= u <= 1 and 0 <= v <= 1:
                pts.append(p + u * r)
    return np.array(pts)


def test_infinity_crosses_itself_in_the_centre_and_has_two_lobes(posed, regenerated):
    w = _draw_trace(posed, "infinity", regenerated)
    assert np.ptp(w[:, 2]) < 3.0
    xy = w[::2, :2]
    cx = 0.5 * (xy[:, 0].min() + xy[:, 0].max())
    cy = 0.5 * (xy[:, 1].min() + xy[:, 1].max())
    assert 30 < np.ptp(xy[:, 0]) < 42 and np.ptp(xy[:, 1]) < 0.7 * np.ptp(xy[:, 0])   # lying on its side
    left, right = xy[:, 0] < cx - 6, xy[:, 0] > cx + 6
    assert 0.2 < left.mean() < 0.5 and 0.2 < right.mean() < 0.5                       # two lobes
    assert abs(left.mean() - right.mean()) < 0.1
    for lobe in (left, right):                     # each lobe has an upper and a lower arc
        assert (xy[lobe, 1] > cy + 4).any() and (xy[lobe, 1] < cy - 4).any()
    cross = _self_intersections(xy)
    assert len(cross) and np.linalg.norm(cross - [cx, cy], axis=1).min() < 2.0
    # drawn twice: the hand passes the centre at least 4 times
    near = np.linalg.norm(xy - [cx, cy], axis=1) < 2.5
    assert np.count_nonzero(near[1:] & ~near[:-1]) + near[0] >= 4
