"""The Player: streams a trajectory at the control rate, retargetable mid-motion."""

from __future__ import annotations

import numpy as np
import pytest

from mscript.errors import MscriptError
from mscript.player import Player
from mscript.timing import sample, time_segment
from mscript.timing.sample import CHECK_RTOL

RATE = 100.0


def _traj(g1, limits, amplitude=0.6, seconds=2.0, rate=RATE):
    """A real timed trajectory: the left arm raised and lowered, through the timing stage."""
    names = list(limits.joint_names)
    q0 = np.clip(np.asarray(g1.standing_q, dtype=float), limits.q_min, limits.q_max)
    t = np.linspace(0.0, seconds, 41)
    path = np.tile(q0, (len(t), 1))
    s = np.sin(np.pi * t / seconds) ** 2
    for j in (i for i, n in enumerate(names) if n.startswith("left_shoulder") or n.startswith("left_elbow")):
        mid = 0.5 * (limits.q_min[j] + limits.q_max[j])
        path[:, j] = q0[j] + amplitude * s * np.sign(mid - q0[j] or 1.0) * min(
            1.0, 0.8 * (limits.q_max[j] - limits.q_min[j]) / 2 / amplitude)
    path = np.clip(path, limits.q_min, limits.q_max)
    seg = time_segment(path, t, limits, label="raise")
    return sample([seg], limits, rate=rate, robot_name="g1")


@pytest.fixture(scope="module")
def traj(g1, limits):
    return _traj(g1, limits)


def _stream(player, cycles):
    out = [player.state]
    for _ in range(cycles):
        q, qd, qdd = player.step()
        out.append((q.copy(), qd.copy(), qdd.copy()))
    return (np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([o[2] for o in out]))


def _within(q, qd, qdd, limits, dt):
    tol = 1 + 1e-6
    assert np.all(np.abs(qd) <= limits.v_max * tol + 1e-12)
    assert np.all(np.abs(qdd) <= limits.a_max * tol + 1e-12)
    v = np.diff(q, axis=0) / dt
    a = np.diff(qd, axis=0) / dt
    j = np.diff(qdd, axis=0) / dt
    assert np.max(np.abs(v) / limits.v_max) <= tol, "velocity by finite differences"
    assert np.max(np.abs(a) / limits.a_max) <= tol, "acceleration by finite differences"
    assert np.max(np.abs(j) / limits.j_max) <= tol, "jerk by finite differences"
    assert np.all(q >= limits.q_min - 1e-9) and np.all(q <= limits.q_max + 1e-9)


def test_follows_the_trajectory_within_limits(traj, limits):
    player = Player(traj, limits)
    assert player.rate == traj.rate and player.dt == pytest.approx(0.01)
    q, qd, qdd = _stream(player, traj.n_samples + 5)
    m = traj.n_samples
    assert np.max(np.abs(q[:m] - traj.q)) < 1e-12       # follows it: max deviation
    assert np.max(np.abs(qd[:m] - traj.qd)) < 1e-12
    _within(q, qd, qdd, limits, player.dt)
    assert player.done and player.phase == "hold"
    assert np.allclose(q[-1], traj.q[-1]) and not np.any(qd[-1])


def test_limits_from_the_trajectory_metadata_or_robot(traj, limits, g1):
    assert Player(traj, g1).limits.v_max.tolist() == limits.v_max.tolist()
    with pytest.raises(MscriptError, match="carries no limits"):
        Player(traj)  # this one was not made by the interpreter


def test_retarget_to_a_goal_mid_motion_has_no_jump(traj, limits, g1):
    player = Player(traj, limits)
    mid = traj.n_samples // 4
    before = _stream(player, mid)
    assert np.max(np.abs(before[1][-1])) > 0.1, "the arm is moving when it is retargeted"
    goal = np.clip(np.asarray(g1.standing_q, dtype=float), limits.q_min, limits.q_max)
    player.retarget(goal)
    after = _stream(player, 400)
    q = np.concatenate([before[0], after[0][1:]])
    qd = np.concatenate([before[1], after[1][1:]])
    qdd = np.concatenate([before[2], after[2][1:]])
    # position continuous: the first retargeted step moves no more than v_max * dt
    step = np.abs(after[0][1] - before[0][-1])
    assert np.all(step <= limits.v_max * player.dt * (1 + 1e-6))
    _within(q, qd, qdd, limits, player.dt)
    assert player.done
    assert np.max(np.abs(after[0][-1] - goal)) < 1e-9 and np.max(np.abs(after[1][-1])) < 1e-9


def test_retarget_to_a_new_trajectory_and_by_joint_name(traj, limits, g1):
    other = _traj(g1, limits, amplitude=0.3, seconds=1.5)
    player = Player(traj, limits)
    before = _stream(player, 60)
    player.retarget(other)
    after = _stream(player, 600)
    q = np.concatenate([before[0], after[0][1:]])
    qd = np.concatenate([before[1], after[1][1:]])
    qdd = np.concatenate([before[2], after[2][1:]])
    _within(q, qd, qdd, limits, player.dt)
    assert player.done and np.allclose(after[0][-1], other.q[-1])
    # it did follow the new trajectory: its samples appear, in order
    k = int(np.argmin(np.abs(after[0] - other.q[0]).max(axis=1)))
    assert np.max(np.abs(after[0][k:k + other.n_samples] - other.q)) < 1e-12
    name = limits.joint_names[limits.joint_names.index("left_elbow_joint")]
    p2 = Player(traj, limits)
    _stream(p2, 30)
    p2.retarget({name: 0.2})
    _stream(p2, 300)
    assert p2.state[0][limits.index(name)] == pytest.approx(0.2, abs=1e-9)


def test_bad_goals_are_refused(traj, limits):
    player = Player(traj, limits)
    with pytest.raises(MscriptError, match="outside its limits"):
        player.retarget(limits.q_max + 1.0)
    with pytest.raises(MscriptError, match="shape"):
        player.retarget([0.0, 1.0])
    with pytest.raises(MscriptError, match="player runs at 500 Hz") as err:
        Player(traj, limits, rate=500)
    assert "Interpreter(rate=500)" in err.value.render()


def test_deterministic_and_run_callback(traj, limits, g1):
    def go():
        p = Player(traj, limits)
        seen = []

        def cb(t, q, qd, qdd):
            seen.append((t, q.copy()))
            if len(seen) == 80:
                p.retarget(np.clip(g1.standing_q, limits.q_min, limits.q_max))

        n = p.run(cb)
        return n, seen

    n1, s1 = go()
    n2, s2 = go()
    assert n1 == n2 and n1 > 80
    assert all(a[0] == b[0] and np.array_equal(a[1], b[1]) for a, b in zip(s1, s2))
    assert s1[0][0] == pytest.approx(0.01)
    p = Player(traj, limits)
    assert p.run(lambda *a: None, cycles=5) == 5 and p.cycle == 5
    assert p.run(lambda *a: False) == 1
