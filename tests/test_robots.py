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
