"""Robot profiles on the real example-robot-data models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mscript.errors import RobotError
from mscript.resources import library_dir
from mscript.robots import LIMBS, known_robots, load_robot, profile_path

ROBOTS = ("g1", "talos", "romeo", "icub")


def test_known_robots_are_the_bundled_profiles():
    assert set(ROBOTS) <= set(known_robots())
    assert (Path(str(library_dir())) / "robots" / "g1.toml").is_file()


@pytest.mark.parametrize("name", ROBOTS)
def test_profile_loads_and_names_only_valid_frames_and_joints(name):
    robot = load_robot(name)
    model = robot.model
    for role, fname in robot.frame_names.items():
        assert model.existFrame(fname), (role, fname)
        assert model.frames[robot.frame_ids[role]].name == fname
    urdf_joints = {model.names[j] for j in range(1, model.njoints)}
    assert set(robot.joint_names) <= urdf_joints
    assert set(robot.limbs) == set(LIMBS)
    for limb in ("left_arm", "right_arm"):
        assert len(robot.limbs[limb]) >= 3
    # standing inside the limits; limits finite and positive where needed
    assert np.all(robot.standing_q >= robot.lower) and np.all(robot.standing_q <= robot.upper)
    driven = [i for l in LIMBS for i in robot.limbs[l]]
    assert np.all(robot.velocity[driven] > 0) and np.all(np.isfinite(robot.velocity[driven]))
    assert np.all(robot.acceleration > 0) and np.all(robot.jerk > 0)
    # content velocity never above the URDF's where the URDF states one
    known = robot.urdf_velocity > 0
    assert np.all(robot.velocity[known] <= robot.urdf_velocity[known])
    # arms of plausible length, left/right symmetric
    up_l, lo_l = robot.arm_lengths["left"]
    up_r, lo_r = robot.arm_lengths["right"]
    assert 0.1 < up_l < 0.5 and 0.1 < lo_l < 0.5
    assert abs(up_l - up_r) < 1e-3 and abs(lo_l - lo_r) < 1e-3
    # body frame: right-handed, the left shoulder is on the left
    B = robot.body_axes
    assert np.allclose(B.T @ B, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(B), 1.0)
    assert (robot.shoulders["left"] - robot.shoulders["right"]) @ B[:, 1] > 0.1


def test_g1_velocity_is_capped_far_below_the_urdf():
    g1 = load_robot("g1")
    arm = list(g1.limbs["left_arm"])
    assert np.all(g1.urdf_velocity[arm] >= 20)
    assert np.all(g1.velocity[arm] <= 10)


def test_model_is_built_once_per_process():
    assert load_robot("talos").model is load_robot("talos").model


def test_unknown_robot_suggests_a_name():
    with pytest.raises(RobotError) as exc:
        load_robot("talso")
    assert "talos" in (exc.value.hint or "")


def _write_profile(tmp_path, old: str, new: str, robot: str = "g1") -> Path:
    text = profile_path(robot).read_text()
    assert old in text
    out = tmp_path / f"bad_{robot}.toml"
    # keep the URDF resolvable from the temp folder: make it absolute
    urdf = load_robot(robot).urdf_path
    text = text.replace(old, new)
    import re
    text = re.sub(r'^urdf = ".*"$', f'urdf = "{urdf.as_posix()}"', text, count=1, flags=re.M)
    out.write_text(text)
    return out


def test_bad_frame_lists_valid_names_and_suggests(tmp_path):
    bad = _write_profile(tmp_path, 'shoulder = "left_shoulder_roll_link"', 'shoulder = "left_shoulder_rol_link"')
    with pytest.raises(RobotError) as exc:
        load_robot(bad)
    err = exc.value
    assert "left_shoulder_rol_link" in err.message
    assert "left_elbow_link" in err.message          # the list of valid frames
    assert err.hint == "did you mean 'left_shoulder_roll_link'?"
    assert "error:" in err.render()


def test_bad_joint_lists_valid_names_and_suggests(tmp_path):
    bad = _write_profile(tmp_path, '"left_elbow_joint"]', '"left_elbo_joint"]')
    with pytest.raises(RobotError) as exc:
        load_robot(bad)
    assert "left_elbo_joint" in exc.value.message and "right_elbow_joint" in exc.value.message
    assert exc.value.hint == "did you mean 'left_elbow_joint'?"


def test_standing_outside_limits_is_an_error(tmp_path):
    bad = _write_profile(tmp_path, "left_elbow_joint = 1.3", "left_elbow_joint = 3.0")
    with pytest.raises(RobotError, match="outside its limits"):
        load_robot(bad)


def test_missing_jerk_table_is_an_error(tmp_path):
    text = profile_path("icub").read_text()
    cut = text[: text.index("[jerk]")]
    bad = _write_profile(tmp_path, "[jerk]", "[jerk]", robot="icub")
    bad.write_text(cut.replace('urdf = "icub_description/robots/icub.urdf"',
                               f'urdf = "{load_robot("icub").urdf_path.as_posix()}"'))
    with pytest.raises(RobotError, match="jerk"):
        load_robot(bad)


def test_custom_urdf_with_profile(tmp_path):
    """``robot "x.urdf" profile "x.toml"``: the URDF argument overrides the profile's."""
    talos = load_robot("talos")
    full = talos.urdf_path.with_name("talos_full_v2.urdf")
    robot = load_robot(profile_path("talos"), urdf=full)
    assert robot.urdf_path == full.resolve()
    assert robot.n_joints > talos.n_joints          # the full model has fingers
    assert abs(robot.arm_length("left") - talos.arm_length("left")) < 1e-6


def test_frames_follow_the_kinematics():
    """Arm lengths are the distances between the profile's frames at standing."""
    robot = load_robot("romeo")
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(robot.standing_q))
    s, e, w = (data.oMf[robot.frame_ids[f"left_{r}"]].translation for r in ("shoulder", "elbow", "wrist"))
    assert np.isclose(np.linalg.norm(e - s), robot.arm_lengths["left"][0])
    assert np.isclose(np.linalg.norm(w - e), robot.arm_lengths["left"][1])


def test_position_table_narrows_the_urdf_limits():
    """[position] ranges are intersected with the URDF's (g1: shoulder roll >= 0,
    elbow <= pi/2); joints without an entry keep the URDF's limits."""
    g1 = load_robot("g1")
    roll = g1.joint_index("left_shoulder_roll_joint")
    assert g1.lower[roll] == pytest.approx(0.0) and g1.upper[roll] == g1.urdf_upper[roll]
    assert g1.urdf_lower[roll] < 0.0
    assert g1.upper[g1.joint_index("right_shoulder_roll_joint")] == pytest.approx(0.0)
    yaw = g1.joint_index("left_shoulder_yaw_joint")            # the keep-out replaced its narrowing
    assert (g1.lower[yaw], g1.upper[yaw]) == (g1.urdf_lower[yaw], g1.urdf_upper[yaw])
    elbow = g1.joint_index("left_elbow_joint")
    assert g1.upper[elbow] == pytest.approx(np.pi / 2, abs=1e-4)
    assert g1.upper[elbow] < g1.urdf_upper[elbow]
    pitch = g1.joint_index("left_shoulder_pitch_joint")
    assert (g1.lower[pitch], g1.upper[pitch]) == (g1.urdf_lower[pitch], g1.urdf_upper[pitch])
    # the model keeps the URDF's limits
    assert g1.model.lowerPositionLimit[roll] == g1.urdf_lower[roll]
    assert np.all(g1.lower >= g1.urdf_lower) and np.all(g1.upper <= g1.urdf_upper)


def test_position_limb_entry_and_joint_override(tmp_path):
    """A limb entry narrows each joint of the limb (intersection); a joint entry beats it."""
    prof = _write_profile(tmp_path, "right_elbow_joint = [-1.0472, 1.5708]\n",
                          "right_arm = [-0.5, 0.5]\nright_elbow_joint = [0.1, 1.4]\n")
    robot = load_robot(prof)
    i = robot.joint_index("right_shoulder_pitch_joint")      # only the limb's entry
    assert (robot.lower[i], robot.upper[i]) == (-0.5, 0.5)
    i = robot.joint_index("right_shoulder_roll_joint")       # its own entry beats the limb's
    assert (robot.lower[i], robot.upper[i]) == (robot.urdf_lower[i], pytest.approx(0.0))
    i = robot.joint_index("right_shoulder_yaw_joint")       # no entry of its own: the limb's
    assert (robot.lower[i], robot.upper[i]) == (-0.5, 0.5)
    i = robot.joint_index("right_elbow_joint")
    assert (robot.lower[i], robot.upper[i]) == (0.1, 1.4)


@pytest.mark.parametrize("entry, match", [
    ("left_wrist_roll_joint = [3.5, 4.0]", r"left_wrist_roll_joint = \[3.5, 4\] does not overlap"),
    ("left_wrist_roll_joint = [0.5, 0.1]", r"left_wrist_roll_joint = \[0.5, 0.1\] is empty"),
    ("left_wrist_rol_joint = [0.0, 0.1]", r"'left_wrist_rol_joint' is neither a joint nor a limb"),
    ("left_wrist_roll_joint = 0.3", r"left_wrist_roll_joint must be \[lower, upper\]"),
])
def test_bad_position_entry_is_an_error(tmp_path, entry, match):
    bad = _write_profile(tmp_path, "[position]\n", f"[position]\n{entry}\n")
    with pytest.raises(RobotError, match=match) as exc:
        load_robot(bad)
    if "rol_joint" in entry:
        assert exc.value.hint == "did you mean 'left_wrist_roll_joint'?"


def test_standing_outside_narrowed_limits_is_an_error(tmp_path):
    bad = _write_profile(tmp_path, "left_shoulder_roll_joint = 0.2\n", "left_shoulder_roll_joint = -0.1\n")
    with pytest.raises(RobotError, match=r"left_shoulder_roll_joint = -0.1 rad is outside its limits.*narrowed"):
        load_robot(bad)


@pytest.mark.parametrize("name, feet", [
    ("g1", ("left_ankle_roll_link", "right_ankle_roll_link")),
    ("talos", ("left_sole_link", "right_sole_link")),
    ("romeo", ("l_sole", "r_sole")),
    ("icub", ("l_sole", "r_sole")),
])
def test_foot_frames_load(name, feet):
    robot = load_robot(name)
    assert (robot.frame_names["left_foot"], robot.frame_names["right_foot"]) == feet
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(robot.standing_q))
    left, right = (data.oMf[robot.frame_ids[f"{s}_foot"]] for s in ("left", "right"))
    # the soles: the lowest frames of the robot, level with each other, left on the left
    assert abs(left.translation[2] - right.translation[2]) < 1e-3
    assert (left.translation - right.translation) @ robot.body_axes[:, 1] > 0.05
    assert left.translation[2] < robot.shoulders["left"][2] - 0.3
    # standing with the soles flat (the balance check takes the root's z as up)
    assert left.rotation[2, 2] > np.cos(0.02) and right.rotation[2, 2] > np.cos(0.02)


def test_bad_foot_frame_is_an_error(tmp_path):
    bad = _write_profile(tmp_path, 'foot = "left_ankle_roll_link"', 'foot = "left_ankle_rol_link"')
    with pytest.raises(RobotError, match="left_foot = 'left_ankle_rol_link'") as exc:
        load_robot(bad)
    assert exc.value.hint == "did you mean 'left_ankle_roll_link'?"


def test_unknown_key_under_a_side_is_an_error(tmp_path):
    bad = _write_profile(tmp_path, 'foot = "left_ankle_roll_link"', 'feet = "left_ankle_roll_link"')
    with pytest.raises(RobotError, match=r"unknown key 'feet' in \[frames.left\]"):
        load_robot(bad)


def test_collision_table_is_checked(tmp_path):
    robot = load_robot("icub")
    assert robot.profile.collision == {"collada_up_axis": "ignore"}
    assert load_robot("g1").profile.collision == {}
    bad = _write_profile(tmp_path, 'collada_up_axis = "ignore"', 'collada_up_axis = "sideways"', robot="icub")
    with pytest.raises(RobotError, match="collada_up_axis must be one of"):
        load_robot(bad)


def test_icub_collision_meshes_follow_the_joints():
    """With collada_up_axis = "ignore", iCub's upper-arm mesh spans shoulder to
    elbow and the forearm elbow to wrist (assimp's Y_UP rotation put them
    horizontal / at the pelvis), and no arm body touches the torso at standing."""
    from mscript.validate.geometry import collision_model, geometry_points
    robot = load_robot("icub")
    cm = collision_model(robot)
    model, data = robot.model, robot.model.createData()
    gd = pin.GeometryData(cm.mesh)
    pin.framesForwardKinematics(model, data, np.asarray(robot.standing_q))
    pin.updateGeometryPlacements(model, data, cm.mesh, gd)
    z = {}
    for i, g in enumerate(cm.mesh.geometryObjects):
        M = gd.oMg[i]
        pts = geometry_points(g.geometry) @ np.asarray(M.rotation).T + np.asarray(M.translation)
        z[cm.body_names[i]] = (pts[:, 2].min(), pts[:, 2].max())
    joint_z = {n: data.oMi[model.getJointId(n)].translation[2] for n in ("l_shoulder_yaw", "l_elbow", "l_wrist_pitch")}
    assert z["l_upper_arm"][1] == pytest.approx(joint_z["l_shoulder_yaw"], abs=0.01)
    assert z["l_upper_arm"][0] == pytest.approx(joint_z["l_elbow"], abs=0.02)
    assert z["l_forearm"][0] == pytest.approx(joint_z["l_wrist_pitch"], abs=0.02)
    touching = {frozenset(p) for p in cm.standing_contacts}
    for arm in ("l_upper_arm", "l_forearm", "l_hand", "r_upper_arm", "r_forearm", "r_hand"):
        for body in ("root_link", "torso_1", "chest", "l_upper_leg", "r_upper_leg"):
            assert frozenset((arm, body)) not in touching


@pytest.mark.parametrize("name", ["g1", "romeo"])
def test_keepout_table_loads(name):
    robot = load_robot(name)
    ko = robot.keepout
    assert ko is not None and 0 <= ko.margin <= 0.05
    assert len(ko.volume_names) >= 6 and ko.volume_a.shape == ko.volume_b.shape == (len(ko.volume_names), 3)
    assert np.all(ko.volume_radius > 0) and np.all(ko.volume_radius < 0.2)
    for side in ("left", "right"):
        assert len(ko.point_names[side]) >= 3
        assert ko.point_at[side].shape == (len(ko.point_names[side]), 3)
        assert np.all(ko.point_radius[side] > 0)
    # at standing every control point clears every volume by the margin (the IK would
    # otherwise push a resting arm out)
    from mscript.robots import clearances
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.standing_q)
    a, b = ko.volumes_world(robot.model, data)
    for side in ("left", "right"):
        c, _ = clearances(ko.points_world(side, robot.model, data), ko.point_radius[side], a, b, ko.volume_radius)
        assert c.min() >= ko.margin - 1e-3, side



@pytest.mark.parametrize("old, new, match", [
    ('link = "torso_link", a = [0.0100', 'link = "torso_lnk", a = [0.0100', "torso_lnk"),
    ('l_knee = { link = "left_knee_link"', 'l_knee = { link = "left_elbow_link"', "which an arm moves"),
    ('hand = { link = "left_elbow_link"', 'hand = { link = "right_elbow_link"', "do not move"),
    ('margin = 0.01', 'margin = -0.01', "margin"),
    ('radius = 0.0876 }', 'radius = 0 }', "radius"),
])
def test_bad_keepout_entry_is_a_robot_error(tmp_path, old, new, match):
    with pytest.raises(RobotError, match=match) as exc:
        load_robot(_write_profile(tmp_path, old, new))
    if "lnk" in new:
        assert exc.value.hint == "did you mean 'torso_link'?"
