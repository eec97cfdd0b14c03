"""Validation on the real robot models: limits, self-collision, balance, spans."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from mscript.errors import Span
from mscript.robots import load_robot
from mscript.timing.trajectory import SourceInterval, Trajectory
from mscript.validate import (
    ValidationError,
    check_collisions,
    collision_model,
    find_srdf,
    full_configurations,
    sinusoid_trajectory,
    standing_trajectory,
    validate,
)

ROBOTS = ("g1", "talos", "romeo", "icub")
SPAN = Span("x.motion", 3, 5, 3, 14)


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ROBOTS}


def _with_map(tr: Trajectory, source_map) -> Trajectory:
    return dataclasses.replace(tr, source_map=tuple(source_map))


@pytest.mark.parametrize("name", ROBOTS)
def test_standing_is_clean(robots, name):
    robot = robots[name]
    report = validate(standing_trajectory(robot, 2.0), robot)
    assert report.ok, [d.render() for d in report.diagnostics()]
    assert report.diagnostics() == ()
    assert report.min_distance > 0
    assert report.balance_margin > 0
    assert len(report.margins) == robot.n_joints
    assert all(m.clearance >= 0 for m in report.margins)


def test_pairs_per_robot(robots):
    counts = {}
    for name in ROBOTS:
        cm = collision_model(robots[name])
        counts[name] = (cm.n_all_pairs, cm.n_pairs)
        # No candidate pair touches at standing, by construction.
        assert cm.n_pairs == len(cm.mesh.collisionPairs) == len(cm.hull.collisionPairs)
        assert cm.pair_joints.shape == (cm.n_pairs, robots[name].n_joints)
        assert np.all(cm.lever >= 0)
    assert counts["g1"][0] == 615
    assert counts["talos"][0] == 1235
    assert find_srdf(robots["talos"]).name == "talos.srdf"
    assert find_srdf(robots["romeo"]).name == "romeo.srdf"
    assert find_srdf(robots["g1"]) is None
    assert find_srdf(robots["icub"]) is None  # its SRDF names a quadruped's links
    assert collision_model(robots["g1"]).standing_contacts == ()
    assert collision_model(robots["talos"]).standing_contacts == ()


def test_arm_through_torso_is_reported(robots):
    g1 = robots["g1"]
    # Left shoulder roll from 0.15 (standing) to -0.8 rad: the upper arm swings into the torso.
    tr = sinusoid_trajectory(g1, {"left_shoulder_roll_joint": -0.95}, period=4.0, duration=4.0,
                             label="handshake rotate 20deg", span=SPAN)
    report = validate(tr, g1, balance=False)
    assert not report.ok
    hits = report.of_kind("collision")
    torso = [v for v in hits if "torso_link" in v.bodies]
    assert torso, [v.message() for v in hits]
    v = next(v for v in torso if "left_elbow_link" in v.bodies)
    assert 0.5 < v.start < v.time < v.end < 3.5
    assert v.source.span == SPAN
    msg = v.message()
    assert "left_elbow_link and torso_link collide at t = " in msg
    assert "(inside 'handshake rotate 20deg')" in msg
    assert report.min_distance <= 0
    d = next(d for d in report.diagnostics() if "left_elbow_link and torso_link" in d.message)
    assert d.span == SPAN and d.severity == "error"
    assert "x.motion:3:5: error:" in d.render()
    with pytest.raises(ValidationError):
        report.raise_if_failed()


def _brute_force(robot, q, margin=0.0):
    """Every candidate pair on the meshes at every sample: {(bodies, sample)}."""
    cm = collision_model(robot)
    gd = pin.GeometryData(cm.mesh)
    for req in gd.collisionRequests:
        req.security_margin = margin
    data = robot.model.createData()
    out = set()
    for s, qs in enumerate(q):
        pin.computeCollisions(robot.model, data, cm.mesh, gd, qs, False)
        for k in range(cm.n_pairs):
            if gd.collisionResults[k].isCollision():
                out.add((tuple(sorted(cm.pair_names(k))), s))
    return out


@pytest.mark.parametrize("name, motion, period, check_rate, margin", [
    ("g1", {"left_shoulder_roll_joint": -0.95, "left_elbow_joint": -0.6}, 2.0, 20.0, 0.0),
    ("g1", {"right_shoulder_roll_joint": 0.9, "right_shoulder_pitch_joint": -0.8, "waist_yaw_joint": 0.4},
     1.0, 10.0, 0.0),
    ("g1", {"left_shoulder_roll_joint": -0.3}, 2.0, 25.0, 0.01),
    ("talos", {"arm_left_2_joint": -0.6, "arm_left_4_joint": -1.6, "arm_left_1_joint": -0.6}, 2.0, 20.0, 0.0),
])
def test_coarse_check_matches_brute_force(robots, name, motion, period, check_rate, margin):
    robot = robots[name]
    tr = sinusoid_trajectory(robot, motion, period=period, duration=2.0, rate=100.0)
    q, _ = full_configurations(tr, robot)
    cm = collision_model(robot)
    res = check_collisions(cm, robot.model, q, tr.rate, check_rate=check_rate, margin=margin)
    found = {(h.bodies, s) for h in res.hits for s in range(h.first, h.last + 1)}
    truth = _brute_force(robot, q, margin)
    assert found == truth
    assert truth, "the motion should collide somewhere"
    assert res.n_checks < len(q)


def test_clean_motion_is_clean_and_cheap(robots):
    g1 = robots["g1"]
    tr = sinusoid_trajectory(g1, {"left_shoulder_pitch_joint": -1.2, "left_elbow_joint": -0.8,
                                  "right_shoulder_roll_joint": -0.4}, period=3.0, duration=6.0)
    report = validate(tr, g1)
    assert report.ok, [d.render() for d in report.diagnostics()]
    c = report.collision
    assert c.n_moving < c.n_candidates          # pairs that do not move are not checked along the motion
    assert c.n_hull_queries < c.n_moving * c.n_checks  # spheres settle most pairs
    assert 0 < report.min_distance < 0.05


def test_velocity_spike_is_reported(robots):
    g1 = robots["g1"]
    tr = standing_trajectory(g1, 3.0)
    j = g1.joint_index("left_elbow_joint")
    qd = np.array(tr.qd)
    qd[120, j] = 6.0 * 1.12
    tr = _with_map(dataclasses.replace(tr, qd=qd), [
        SourceInterval(0.0, 1.0, "stand"),
        SourceInterval(1.0, 3.01, "wave", SPAN),
    ])
    report = validate(tr, g1, collision=False, balance=False)
    vel = report.of_kind("velocity")
    assert len(vel) == 1
    v = vel[0]
    assert v.joint == "left_elbow_joint" and v.time == pytest.approx(1.2)
    assert v.value == pytest.approx(6.72) and v.limit == pytest.approx(6.0)
    assert v.message() == "left_elbow_joint exceeds its velocity limit 6 rad/s by 12% at t = 1.20 s (inside 'wave')"
    assert v.diagnostic().span == SPAN
    # The finite differences of qd also give an acceleration spike and a jerk spike at the same place.
    assert {x.kind for x in report.violations} >= {"velocity", "acceleration"}
    assert all(x.joint == "left_elbow_joint" for x in report.violations)
    assert report.margin("left_elbow_joint").velocity == pytest.approx(1.12)


def test_position_jump_is_caught_by_finite_differences(robots):
    g1 = robots["g1"]
    tr = standing_trajectory(g1, 2.0)
    j = g1.joint_index("left_shoulder_pitch_joint")
    q = np.array(tr.q)
    q[100:, j] += 0.2          # a 0.2 rad step in one sample: 20 rad/s, while qd says 0
    report = validate(dataclasses.replace(tr, q=q), g1, collision=False, balance=False)
    v = report.of_kind("velocity")[0]
    assert v.joint == "left_shoulder_pitch_joint" and v.value == pytest.approx(20.0)


def test_limit_tolerance(robots):
    g1 = robots["g1"]
    tr = standing_trajectory(g1, 1.0)
    j = g1.joint_index("left_elbow_joint")
    qd = np.array(tr.qd)
    qd[50, j] = 6.0 * (1 + 1e-7)      # inside the 1e-6 relative tolerance
    rep = validate(dataclasses.replace(tr, qd=qd), g1, collision=False, balance=False)
    assert not rep.of_kind("velocity")
    qd = np.array(qd)
    qd[50, j] = 6.0 * (1 + 1e-5)      # outside it
    rep = validate(dataclasses.replace(tr, qd=qd), g1, collision=False, balance=False)
    assert len(rep.of_kind("velocity")) == 1
    q = np.array(tr.q)
    q[:, j] = g1.upper[j] + 1e-3
    rep = validate(dataclasses.replace(tr, q=q), g1, collision=False, balance=False)
    pos = rep.of_kind("position")
    assert len(pos) == 1 and pos[0].limit == pytest.approx(g1.upper[j])
    assert "goes past its upper position limit" in pos[0].message()
    assert rep.margin("left_elbow_joint").clearance == pytest.approx(-1e-3)


def test_balance_margin_violation_talos(robots):
    talos = robots["talos"]
    # Lean the torso 45 degrees forward with both arms forward: the centre of
    # mass stays over the feet, but within 3 cm of the toes.
    motion = {"torso_2_joint": 0.77, "arm_left_1_joint": -1.5, "arm_right_1_joint": 1.5}
    tr = sinusoid_trajectory(talos, motion, period=6.0, duration=6.0, label="bow", span=SPAN)
    report = validate(tr, talos, collision=False, support_margin=0.03)
    bal = report.of_kind("balance")
    assert len(bal) == 1
    assert 0 < bal[0].value < 0.03 and bal[0].time == pytest.approx(3.0, abs=0.05)
    assert "comes within" in bal[0].message() and bal[0].source.span == SPAN
    assert report.balance_margin == pytest.approx(bal[0].value)
    assert report.balance_time == pytest.approx(3.0, abs=0.05)
    assert validate(tr, talos, collision=False).ok


def test_centre_of_mass_too_close_to_the_edge_icub(robots):
    # With level soles (the profile's standing ankle pitch), leaning iCub's
    # torso back as far as it goes keeps its centre of mass a few mm inside
    # the feet: it is reported when a support margin of 2 cm is asked for,
    # and not without one.
    icub = robots["icub"]
    tr = sinusoid_trajectory(icub, {"torso_pitch": -0.35}, period=4.0, duration=4.0, label="lean back", span=SPAN)
    report = validate(tr, icub, collision=False)
    assert not report.of_kind("balance") and 0 < report.balance_margin < 0.02
    strict = validate(tr, icub, collision=False, support_margin=0.02)
    bal = strict.of_kind("balance")
    assert bal and bal[0].value < 0.02
    assert bal[0].span == SPAN


def test_transition_without_span(robots):
    g1 = robots["g1"]
    tr = standing_trajectory(g1, 2.0)
    qd = np.array(tr.qd)
    qd[150, g1.joint_index("waist_yaw_joint")] = 3.0
    tr = _with_map(dataclasses.replace(tr, qd=qd), [
        SourceInterval(0.0, 1.0, "wave", SPAN),
        SourceInterval(1.0, 2.01, "transition from 'wave' to 'bow'"),
    ])
    v = validate(tr, g1, collision=False, balance=False).of_kind("velocity")[0]
    assert v.diagnostic().span is None
    assert "(in transition from 'wave' to 'bow')" in v.message()


def test_unknown_joint_is_an_error(robots):
    g1 = robots["g1"]
    tr = standing_trajectory(g1, 0.1)
    tr = dataclasses.replace(tr, joint_names=("left_elbow_jiont",) + tr.joint_names[1:])
    from mscript.errors import RobotError
    with pytest.raises(RobotError, match="did you mean|left_elbow_jiont"):
        validate(tr, g1)


def test_deterministic(robots):
    g1 = robots["g1"]
    tr = sinusoid_trajectory(g1, {"left_shoulder_roll_joint": -0.95}, period=2.0, duration=2.0, span=SPAN)
    a, b = validate(tr, g1), validate(tr, g1)
    assert a.violations == b.violations
    assert [d.render() for d in a.diagnostics()] == [d.render() for d in b.diagnostics()]
    assert a.min_distance == b.min_distance and a.balance_margin == b.balance_margin
    assert a.margins == b.margins
