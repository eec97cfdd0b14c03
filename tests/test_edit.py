"""Motion editing (paper 4.2-4.3): algebraic laws on real clips, and IK on the real G1 model."""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mscript.demos import read_demo
from mscript.edit import (MIRROR_S, Edited, fit_plane, limit_warnings, mirror, mirror_limbs, rotate,
                          rotation_matrix, scale)
from mscript.errors import MscriptError, Span
from mscript.retarget import normalize, solve
from mscript.retarget.ik import arm_problem
from mscript.robots import load_robot

REPO = Path(__file__).resolve().parents[1]
DEMOS = REPO.parent / "shared" / "demos"
BUNDLED = ("wave", "raise_left", "heart", "infinity", "handshake", "boxing", "dance_a", "introduce")
REAL = (
    "bandai1/dataset-1_bye_normal_001.bvh",
    "bandai1/dataset-1_guide_normal_001.bvh",
    "bandai1/dataset-1_punch_normal_001.bvh",
    "bandai1/dataset-1_respond_normal_001.bvh",
    "bandai2/dataset-2_wave-left-hand_normal_001.bvh",
    "bandai2/dataset-2_raise-up-both-hands_normal_001.bvh",
    "deepmotionediting-xia/depressed_18_000.bvh",
    "xsens-blender-mvnx-io/test_mocap.bvh",
)
CLIPS = tuple(f"bundled:{n}" for n in BUNDLED) + REAL
SIDES = ("left", "right")
SPAN = Span.point("edit.motion", 3, 10, 6)
ARMS = ("left_arm", "right_arm")


@lru_cache(maxsize=None)
def targets_of(clip: str):
    if clip.startswith("bundled:"):
        path = REPO / "library" / "demos" / f"{clip.split(':', 1)[1]}.bvh"
    else:
        path = DEMOS / clip
    assert path.is_file(), f"missing demo {path}"
    return normalize(read_demo(path))


def window(t, start: float, end: float):
    """The frames of targets ``t`` between ``start`` and ``end`` seconds."""
    import dataclasses
    from types import MappingProxyType

    from mscript.retarget.normalize import ArmTargets

    sel = (t.times >= start) & (t.times <= end)
    arms = {k: ArmTargets(v.wrist[sel], v.elbow[sel]) for k, v in t.arms.items()}
    return dataclasses.replace(t, times=t.times[sel] - t.times[sel][0], arms=MappingProxyType(arms),
                               torso=t.torso[sel], head=t.head[sel], body=t.body[sel])


@lru_cache(maxsize=None)
def small_targets_of(clip: str):
    """The clip at half size: a real motion that can be scaled up again without leaving reach."""
    return scale(targets_of(clip), 0.5, quiet_below=0.0).targets


def g1():
    return load_robot("g1")


def assert_targets_close(a, b, tol):
    for side in SIDES:
        np.testing.assert_allclose(a.arms[side].wrist, b.arms[side].wrist, rtol=0, atol=tol)
        np.testing.assert_allclose(a.arms[side].elbow, b.arms[side].elbow, rtol=0, atol=tol)
    np.testing.assert_allclose(a.head, b.head, rtol=0, atol=tol)
    np.testing.assert_allclose(a.torso, b.torso, rtol=0, atol=tol)


def assert_targets_equal(a, b):
    """Bit for bit, every field."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "arms":
            assert set(x) == set(y)
            for side in x:
                assert np.array_equal(x[side].wrist, y[side].wrist)
                assert np.array_equal(x[side].elbow, y[side].elbow)
        elif isinstance(x, np.ndarray):
            assert np.array_equal(x, y), f.name
        elif f.name == "arm_lengths":
            assert dict(x) == dict(y)
        else:
            assert x == y, f.name


clips = st.sampled_from(CLIPS)
angles = st.floats(-np.pi, np.pi, allow_nan=False)
axes = st.one_of(st.sampled_from(["x", "y", "z"]),
                 st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1))
limb_sets = st.sampled_from([ARMS, ("left_arm",), ("right_arm",), ("left_arm", "right_arm", "head", "torso")])
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------- rotate


@SETTINGS
@given(clips, angles, axes, limb_sets, st.booleans())
def test_rotate_then_back_is_identity(clip, a, axis, limbs, symmetric):
    t = targets_of(clip)
    there, w1 = rotate(t, a, axis, limbs, symmetric=symmetric)
    back, w2 = rotate(there, -a, axis, limbs, symmetric=symmetric)
    assert w1 == () and w2 == ()
    assert_targets_close(back, t, 1e-12)


@SETTINGS
@given(clips, axes)
def test_rotate_zero_is_identity(clip, axis):
    t = targets_of(clip)
    r, _ = rotate(t, 0.0, axis, ("left_arm", "right_arm", "head", "torso"))
    assert_targets_equal(r, t)


@SETTINGS
@given(clips, angles, angles, axes, st.booleans())
def test_rotate_composes(clip, a, b, axis, symmetric):
    t = targets_of(clip)
    twice = rotate(rotate(t, a, axis, symmetric=symmetric).targets, b, axis, symmetric=symmetric).targets
    once = rotate(t, a + b, axis, symmetric=symmetric).targets
    assert_targets_close(twice, once, 1e-12)


@SETTINGS
@given(clips, angles, axes)
def test_rotate_preserves_distances_from_the_shoulder(clip, a, axis):
    t = targets_of(clip)
    r, _ = rotate(t, a, axis)
    for side in SIDES:
        old, new = t.arms[side], r.arms[side]
        for f in (lambda arm: arm.wrist, lambda arm: arm.elbow, lambda arm: arm.wrist - arm.elbow):
            np.testing.assert_allclose(np.linalg.norm(f(new), axis=1), np.linalg.norm(f(old), axis=1),
                                       rtol=0, atol=1e-12)


@SETTINGS
@given(clips, angles)
def test_rotate_about_z_turns_the_azimuth_and_keeps_height(clip, a):
    t = targets_of(clip)
    r, _ = rotate(t, a, "z")
    for side in SIDES:
        w, w2 = t.arms[side].wrist, r.arms[side].wrist
        np.testing.assert_allclose(w2[:, 2], w[:, 2], atol=1e-12)
        moving = np.hypot(w[:, 0], w[:, 1]) > 0.05
        turn = np.arctan2(w2[:, 1], w2[:, 0]) - np.arctan2(w[:, 1], w[:, 0])
        # compare on the unit circle: +pi and -pi are the same turn
        assert np.abs(np.exp(1j * turn[moving]) - np.exp(1j * a)).max() < 1e-9


@SETTINGS
@given(clips, angles)
def test_rotate_and_mirror_commute_with_opposite_angles(clip, a):
    t = targets_of(clip)
    lhs = mirror(rotate(t, a, "z").targets).targets
    rhs = rotate(mirror(t).targets, -a, "z").targets
    assert_targets_close(lhs, rhs, 1e-12)
    # symmetric: the right arm gets the mirror image of the left arm's turn
    s, _ = rotate(t, a, "z", symmetric=True)
    np.testing.assert_allclose(s.arms["left"].wrist, rotate(t, a, "z").targets.arms["left"].wrist, atol=0)
    np.testing.assert_allclose(s.arms["right"].wrist, rotate(t, -a, "z").targets.arms["right"].wrist, atol=1e-12)


def test_rotate_sign_convention():
    R = rotation_matrix(np.pi / 2, "z")
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)   # forward -> left, seen from above CCW
    np.testing.assert_allclose(rotation_matrix(np.pi / 2, "y") @ [1, 0, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(np.pi / 2, "x") @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(MIRROR_S @ rotation_matrix(0.3, "z") @ MIRROR_S, rotation_matrix(-0.3, "z"),
                               atol=1e-15)


def test_rotate_leaves_other_limbs_and_input_alone():
    t = targets_of("bundled:wave")
    before = {s: t.arms[s].wrist.copy() for s in SIDES}
    r, _ = rotate(t, 0.5, "z", ("left_arm",))
    assert r.arms["right"] is t.arms["right"]
    assert r.head is t.head and r.torso is t.torso
    for s in SIDES:
        assert np.array_equal(t.arms[s].wrist, before[s])
    assert not r.arms["left"].wrist.flags.writeable
    h, _ = rotate(t, 0.5, "z", ("head",))
    np.testing.assert_allclose(h.head, rotation_matrix(0.5, "z") @ t.head, atol=1e-15)
    np.testing.assert_allclose(h.head_in_torso[:, :, 2], (t.torso.transpose(0, 2, 1) @ rotation_matrix(0.5)
                                                          @ t.head)[:, :, 2], atol=1e-12)


def test_bad_arguments_are_errors_with_hints():
    t = targets_of("bundled:wave")
    with pytest.raises(MscriptError) as e:
        rotate(t, 0.1, limbs=("left_amr",), span=SPAN)
    assert e.value.hint == "did you mean 'left_arm'?" and e.value.span == SPAN
    with pytest.raises(MscriptError):
        rotate(t, 0.1, "w")
    with pytest.raises(MscriptError):
        rotate(t, float("nan"))
    with pytest.raises(MscriptError) as e:
        scale(t, -1.0, span=SPAN)
    assert e.value.span == SPAN
    with pytest.raises(MscriptError):
        scale(t, 1.0, elbow="wrong")


# ------------------------------------------------------------------------ scale


def _arm_warned(warnings, side):
    return any(f"the {side} wrist" in d.message for d in warnings)


@SETTINGS
@given(clips, limb_sets)
def test_scale_one_is_identity(clip, limbs):
    t = targets_of(clip)
    s, warnings = scale(t, 1.0, limbs, quiet_below=0.0)
    assert warnings == ()
    assert_targets_close(s, t, 1e-12)


@SETTINGS
@given(clips, st.floats(1.0, 1.8))
def test_scale_preserves_the_plane_normal(clip, k):
    t = small_targets_of(clip)
    s, warnings = scale(t, k, quiet_below=0.0)
    for side in SIDES:
        if _arm_warned(warnings, side):
            continue
        plane = fit_plane(t.arms[side].wrist)
        # every point keeps its offset from the plane ...
        np.testing.assert_allclose(plane.distances(s.arms[side].wrist), plane.distances(t.arms[side].wrist),
                                   atol=1e-12)
        # ... and refitting the scaled motion finds the same plane
        refit = fit_plane(s.arms[side].wrist)
        assert np.abs(refit.normal - plane.normal).max() < 1e-7, (side, refit.normal, plane.normal)


@SETTINGS
@given(clips, st.floats(1.0, 1.8))
def test_scale_then_inverse_returns_the_original(clip, k):
    t = small_targets_of(clip)
    s, w1 = scale(t, k, quiet_below=0.0)
    back, w2 = scale(s, 1.0 / k, quiet_below=0.0)
    for side in SIDES:
        if _arm_warned(w1 + w2, side):
            continue
        np.testing.assert_allclose(back.arms[side].wrist, t.arms[side].wrist, atol=1e-8)
        np.testing.assert_allclose(back.arms[side].elbow, t.arms[side].elbow, atol=1e-8)


def test_scale_round_trip_happens_unclamped_somewhere():
    """The round-trip property above must not pass vacuously."""
    unclamped = sum(not _arm_warned(scale(small_targets_of(c), 1.5, quiet_below=0.0).warnings, s)
                    for c in CLIPS for s in SIDES)
    assert unclamped >= len(CLIPS)


@SETTINGS
@given(clips, st.floats(0.3, 2.5))
def test_scale_keeps_segment_lengths_and_reach(clip, k):
    t = targets_of(clip)
    s, _ = scale(t, k)
    for side in SIDES:
        old, new = t.arms[side], s.arms[side]
        np.testing.assert_allclose(np.linalg.norm(new.elbow, axis=1), np.linalg.norm(old.elbow, axis=1), atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(new.wrist - new.elbow, axis=1),
                                   np.linalg.norm(old.wrist - old.elbow, axis=1), atol=1e-9)
        limit = np.maximum(np.linalg.norm(old.wrist, axis=1), 0.98)
        assert np.all(np.linalg.norm(new.wrist, axis=1) <= limit + 1e-9)


def test_scale_grows_the_shape_about_its_centroid():
    t = small_targets_of("bundled:heart")
    s, warnings = scale(t, 1.6, ("left_arm",), quiet_below=0.0)
    assert not _arm_warned(warnings, "left")
    plane = fit_plane(t.arms["left"].wrist)
    p0, p1 = plane.project(t.arms["left"].wrist), plane.project(s.arms["left"].wrist)
    # in-plane extent grows by the factor in every direction
    np.testing.assert_allclose(np.ptp(p1, axis=0), 1.6 * np.ptp(p0, axis=0), rtol=1e-9)
    assert s.arms["right"] is t.arms["right"]


def test_scale_out_of_reach_is_clamped_and_reported():
    t = targets_of("bundled:wave")
    s, warnings = scale(t, 1.5, span=SPAN)
    assert warnings and all(d.severity == "warning" and d.span == SPAN for d in warnings)
    msg = warnings[0].message
    assert "scale 1.5" in msg and "left wrist" in msg and "out of reach" in msg and " s" in msg and "%" in msg
    assert np.linalg.norm(s.arms["left"].wrist, axis=1).max() <= 0.98 + 1e-9
    assert "edit.motion:3:10: warning:" in warnings[0].render()


def test_fit_plane_is_l1_not_least_squares():
    rng = np.random.default_rng(1)
    p = np.c_[rng.uniform(-1, 1, (300, 2)), rng.normal(0, 1e-3, 300)]
    p[:30, 2] += 3.0                                  # 10 % of the frames far off the plane
    plane = fit_plane(p)
    assert abs(plane.normal[2]) > 0.9999 and abs(plane.offset) < 0.01
    # least squares is pulled towards the outliers
    X = p - p.mean(axis=0)
    ls = np.linalg.eigh(X.T @ X)[1][:, 0]
    assert plane.cost <= np.abs((p - p.mean(axis=0)) @ ls).sum()


# ----------------------------------------------------------------------- mirror


@settings(max_examples=len(CLIPS), deadline=None)
@given(clips)
def test_mirror_twice_is_identity(clip):
    t = targets_of(clip)
    assert_targets_equal(mirror(mirror(t).targets).targets, t)


@settings(max_examples=len(CLIPS), deadline=None)
@given(clips)
def test_mirror_reflects_and_swaps(clip):
    t = targets_of(clip)
    m, warnings = mirror(t)
    assert warnings == ()
    S = MIRROR_S
    np.testing.assert_array_equal(m.arms["left"].wrist, t.arms["right"].wrist @ S)
    np.testing.assert_array_equal(m.arms["right"].elbow, t.arms["left"].elbow @ S)
    np.testing.assert_allclose(m.head, S @ t.head @ S, atol=0)
    np.testing.assert_allclose(np.linalg.det(m.torso), 1.0, atol=1e-9)
    assert m.arm_lengths["left"] == t.arm_lengths["right"]
    assert mirror_limbs(("left_arm", "torso")) == ("right_arm", "torso")


# ------------------------------------------------------------------ IK (real G1)


def _fk_wrists(robot, path, side):
    """``(n, 3)`` wrist minus shoulder by FK of the path, in the robot's body frame at standing, metres."""
    problem = arm_problem(robot, side)
    q = path.q[:, list(problem.joints)]
    pts = np.array([problem.points(qi)[2] for qi in q])
    return (pts - problem.shoulder) @ problem.axes


def test_mirror_of_a_left_wave_drives_the_right_arm():
    robot = g1()
    t = targets_of("bundled:wave")
    left, right = list(robot.limbs["left_arm"]), list(robot.limbs["right_arm"])
    original = solve(t, robot, ("left_arm",))
    assert np.ptp(original.q[:, left], axis=0).max() > 0.5
    m, _ = mirror(t)
    # performed by the mirrored limbs: the right arm moves, the left stays exactly at standing
    path = solve(m, robot, mirror_limbs(("left_arm",)))
    assert np.ptp(path.q[:, right], axis=0).max() > 0.5
    assert np.array_equal(path.q[:, left], np.tile(robot.standing_q[left], (path.n_frames, 1)))
    # both arms driven: the left arm now follows the (mirrored) hanging arm: it moves far
    # less than the waving one (a hanging arm's upper-arm twist is nearly free, and the
    # keep-out steers the hand off the hip, so it is not still)
    both = solve(m, robot, ARMS)
    assert np.ptp(both.q[:, right], axis=0).max() > 0.5
    assert np.ptp(both.q[:, left], axis=0).max() < 0.5 * np.ptp(both.q[:, right], axis=0).max()
    # the robot's right wrist draws the mirror image of what its left wrist drew
    fk_l, fk_r = _fk_wrists(robot, original, "left"), _fk_wrists(robot, path, "right")
    err = np.linalg.norm(fk_r - fk_l @ MIRROR_S, axis=1) / robot.arm_length("left")
    bound = path.wrist_error["right"] + original.wrist_error["left"]
    assert np.all(err <= bound + 1e-9)
    assert np.median(err) < 0.05


@pytest.mark.parametrize("degrees", [20.0, 35.0])
def test_rotated_motion_turns_the_robot_wrist_path(degrees):
    """FK of IK(rotate(t, a)) equals R(a) FK(IK(t)), within both IK tracking errors.

    Tolerance: rotation keeps distances, so with ``e`` the reported wrist
    errors (FK vs target) the triangle inequality gives, per frame,
    ``|FK_rot - R FK| <= e_rot + e_orig`` exactly. On a reachable motion the
    errors are small (median < 3 % of the arm length), so the best-fit turn
    of the whole path about the vertical is the requested angle to within
    1.5 deg (a 3 % error at ~0.5 arm lengths from the axis is ~3 deg per
    frame, and it averages down over the path).
    """
    robot = g1()
    # the waving itself (1-3.5 s): the hand is up, clear of the body, so the
    # turned motion stays inside the content limits that keep a low arm
    # clear of the hips (library/robots/g1.toml)
    t = window(targets_of("bundled:wave"), 1.0, 3.5)
    a = np.radians(degrees)
    before = solve(t, robot, ("left_arm",))
    r, _ = rotate(t, a, "z")
    after = solve(r, robot, ("left_arm",))
    assert np.median(before.wrist_error["left"]) < 0.03 and np.median(after.wrist_error["left"]) < 0.03
    p0, p1 = _fk_wrists(robot, before, "left"), _fk_wrists(robot, after, "left")
    R = rotation_matrix(a, "z")
    err = np.linalg.norm(p1 - p0 @ R.T, axis=1) / robot.arm_length("left")
    assert np.all(err <= before.wrist_error["left"] + after.wrist_error["left"] + 1e-9)
    # best-fit rotation about z of the horizontal components (2-D Procrustes, weighted by radius)
    z0, z1 = p0[:, 0] + 1j * p0[:, 1], p1[:, 0] + 1j * p1[:, 1]
    turn = np.angle(np.sum(z1 * np.conj(z0)))
    assert abs(np.degrees(turn) - degrees) < 1.5
    np.testing.assert_allclose(p1[:, 2], p0[:, 2], atol=0.05 * robot.arm_length("left"))
    assert limit_warnings(before, after, SPAN, robot=robot, kinds=("position",)) == []


def test_limit_warnings_name_joints_times_and_span():
    robot = g1()
    t = targets_of("bundled:wave")
    before = solve(t, robot, ARMS)
    assert limit_warnings(before, before, SPAN) == []
    after = solve(rotate(t, np.radians(90), "z").targets, robot, ARMS)
    warnings = limit_warnings(before, after, SPAN, what="rotate 90deg", robot=robot)
    assert warnings
    joints = {n for n in robot.joint_names if any(n in d.message for d in warnings)}
    # both arms turn (rotate acts on both by default); the waving left arm is held
    arm_joints = {robot.joint_names[i] for limb in ARMS for i in robot.limbs[limb]}
    assert joints and joints <= arm_joints and any(n.startswith("left_") for n in joints)
    for d in warnings:
        assert d.severity == "warning" and d.span == SPAN and d.message.startswith("rotate 90deg: ")
        side = "left" if "left_" in d.message.split(":", 1)[1].split()[0] else "right"
        assert " s" in d.message and f"{side} wrist misses its target" in d.message
    pos = [d for d in warnings if "limit," in d.message]
    assert pos and "deg" in pos[0].message
    # the robot-free form still names the joint and the angle
    assert len(limit_warnings(before, after, SPAN)) == len(warnings)


def test_edited_is_a_named_pair():
    t = targets_of("bundled:wave")
    e = mirror(t)
    assert isinstance(e, Edited) and isinstance(e, tuple) and e.targets is e[0] and e.warnings == e[1]


# ------------------------------------------------------------------ body clearance


def _edit(kind, value, line):
    from mscript.semantics.lower import Edit

    return Edit(kind, value, "z", Span.point("infinity.motion", line, 14, 6))


@lru_cache(maxsize=None)
def _infinity_runs():
    """IK of infinity as written and turned by -30 and +30 deg, plain and kept clear (real G1)."""
    from mscript.edit import apply_edits
    from mscript.retarget.ik import keepout_clearance

    robot = g1()
    t = targets_of("bundled:infinity")
    out = {"plain": solve(t, robot, ("left_arm",))}
    for deg, line in ((-30, 9), (30, 10)):
        edits = (_edit("rotate", np.radians(deg), line),)
        kept, warns = apply_edits(t, edits, robot, ("left_arm",))
        out[deg] = (rotate(t, np.radians(deg)).targets, kept, warns, solve(kept, robot, ("left_arm",)))
    out["clearance"] = {k: keepout_clearance(v if k == "plain" else v[3], robot)["left"]
                        for k, v in out.items()}
    return out


def test_turned_infinity_is_held_back_where_the_hand_would_enter_the_body():
    """rotate -30deg turns the left-hand infinity into the body: IK alone pushes its control points
    through the keep-out margin while missing the wrist target by over half the arm length; kept
    clear, the arm keeps the margin and follows its targets about as well as the unedited motion."""
    robot = g1()
    runs = _infinity_runs()
    margin = robot.keepout.margin
    _, kept, warns, path = runs[-30]
    assert runs["clearance"][-30].min() >= margin - 0.001
    extra = path.wrist_error["left"] - runs["plain"].wrist_error["left"]
    assert extra.max() < 0.15
    assert len(warns) == 1
    w = warns[0]
    assert w.severity == "warning" and w.span.line == 9
    assert w.message.startswith("rotate -30deg: the left arm would reach into the body at ")
    assert "held back" in w.message and " s" in w.message
    # most of the turn is kept: the held-back share is local, not the whole motion
    plain_r, *_ = runs[-30]
    moved = np.linalg.norm(kept.arms["left"].wrist - plain_r.arms["left"].wrist, axis=1)
    assert np.mean(moved < 1e-9) > 0.2


def test_turning_away_from_the_body_is_left_exactly_as_rotate_makes_it():
    runs = _infinity_runs()
    plain_r, kept, warns, _ = runs[30]
    assert warns == ()
    assert_targets_equal(kept, plain_r)


def test_kept_clear_infinity_plays_clear_of_the_torso():
    """End to end on the real G1 meshes: the key-frame spline the timing stage plays through the
    turned motion came within 0.5 mm of the torso (--fastest: a collision); kept clear, every
    arm link stays > 3 mm from the body (the upper arm of the unedited motion comes within 6-9 mm)."""
    from mscript.compose import Piece
    from mscript.compose.timed import time_pieces
    from mscript.validate import check_collisions, collision_model

    robot = g1()
    path = _infinity_runs()[-30][3]
    driven = np.zeros(robot.n_joints, bool)
    driven[list(robot.limbs["left_arm"])] = True
    piece = Piece(np.asarray(path.times, float), np.asarray(path.q, float), driven, "infinity", None)
    traj, _ = time_pieces([piece], robot)
    check = check_collisions(collision_model(robot), robot.model, np.asarray(traj.q, float), traj.rate)
    assert not check.hits
    assert check.min_distance > 0.003, (check.min_distance, check.min_bodies)


def test_no_edits_and_robots_without_keepout_change_nothing():
    from mscript.edit import apply_edits, keep_clear

    t = targets_of("bundled:infinity")
    assert apply_edits(t, (), g1(), ("left_arm",)).targets is t
    r = rotate(t, np.radians(-30)).targets
    talos = load_robot("talos")
    assert talos.keepout is None
    assert keep_clear(t, r, talos, ("left_arm",)) == (r, ())


def test_turns_that_cancel_are_the_clip_as_it_was_even_where_one_is_held_back():
    """rotate -30deg alone is held back on g1 infinity (it would take the hand into the body); with
    rotate 30deg after it the clip is exactly as it was (the run is checked as its net turn), and
    rotate -20deg then rotate -10deg is rotate -30deg, held back the same way."""
    from mscript.edit import apply_edits

    robot, t = g1(), targets_of("bundled:infinity")
    one = apply_edits(t, (_edit("rotate", np.radians(-30), 9),), robot, ("left_arm",))
    assert one.warnings and one.targets is not rotate(t, np.radians(-30)).targets
    back = apply_edits(t, (_edit("rotate", np.radians(-30), 9), _edit("rotate", np.radians(30), 10)), robot,
                       ("left_arm",))
    assert back.targets is t and back.warnings == ()
    two = apply_edits(t, (_edit("rotate", np.radians(-20), 9), _edit("rotate", np.radians(-10), 10)), robot,
                      ("left_arm",))
    np.testing.assert_allclose(two.targets.arms["left"].wrist, one.targets.arms["left"].wrist, atol=1e-12)
    assert [w.span.line for w in two.warnings] == [9] * len(two.warnings) and len(two.warnings) == len(one.warnings)
    # a mirror between them, or another axis, keeps them apart
    from mscript.edit.clearance import _merge_rotations

    apart = (_edit("rotate", 0.1, 1), _edit("mirror", None, 2), _edit("rotate", -0.1, 3))
    assert len(_merge_rotations(apart)) == 3
    from mscript.semantics.lower import Edit

    assert len(_merge_rotations((Edit("rotate", 0.1, "x"), Edit("rotate", -0.1, "z")))) == 2
    assert _merge_rotations((Edit("rotate", 0.1, "x"), Edit("rotate", -0.1, "x"))) == ()


def test_blend_goes_from_the_reference_to_the_edit():
    from mscript.edit.clearance import blend

    t = targets_of("bundled:infinity")
    r = rotate(t, np.radians(40)).targets
    n = len(t.times)
    assert_targets_equal(blend(t, r, {"left": np.ones(n)}), r)
    zero = blend(t, r, {"left": np.zeros(n)})
    np.testing.assert_allclose(zero.arms["left"].wrist, t.arms["left"].wrist, atol=1e-15)
    assert zero.arms["right"] is r.arms["right"]
    half = blend(t, r, {"left": np.full(n, 0.5)}).arms["left"].wrist
    # a half share of a rotation about z: halfway in azimuth, the distance from the shoulder kept
    w = t.arms["left"].wrist
    np.testing.assert_allclose(np.linalg.norm(half, axis=1), np.linalg.norm(w, axis=1))
    turn = np.angle((half[:, 0] + 1j * half[:, 1]) * np.conj(w[:, 0] + 1j * w[:, 1]))
    np.testing.assert_allclose(np.degrees(turn), 20.0, atol=1e-9)


def test_held_back_share_stays_under_its_cap_and_ramps():
    from mscript.edit.clearance import _ramped

    times = np.arange(300) / 30.0
    cap = np.ones(300)
    cap[100:110] = 0.2
    cap[200] = 0.5
    lam = _ramped(cap, times, 0.5)
    assert np.all(lam <= cap + 1e-12) and np.all(lam >= 0)
    assert np.max(np.abs(np.diff(lam)) / np.diff(times)) <= 2.0 / 0.5 + 1e-9
    assert lam[0] == 1.0 and lam[-1] == 1.0 and lam[150] == 1.0
