"""Retargeting on real robot models and the real clips in ../shared/demos."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mscript.demos import SUPPORTED_EXTENSIONS, read_demo
from mscript.demos.types import JOINT_INDEX, JOINTS, Demo
from mscript.errors import MscriptError
from mscript.retarget import Cache, RetargetOptions, limbs_for, normalize, retarget, solve
from mscript.retarget import command
from mscript.retarget.cache import cache_key
from mscript.retarget.ik import BOUND_VELOCITY, arm_problem
from mscript.robots import LIMBS, load_robot

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos"
ROBOTS = ("g1", "talos", "romeo", "icub")


def _clips() -> list[Path]:
    return sorted(p for p in DEMOS.rglob("*") if p.suffix.lower() in SUPPORTED_EXTENSIONS)


def test_demos_are_present():
    clips = _clips()
    assert DEMOS.is_dir(), f"missing {DEMOS}"
    assert len([c for c in clips if c.suffix == ".bvh"]) >= 21


@pytest.fixture(scope="module")
def demos() -> dict[Path, Demo]:
    return {clip: read_demo(clip) for clip in _clips()}


def _check_path(path, robot, limbs):
    q = path.q
    assert q.shape == (path.n_frames, robot.n_joints)
    assert np.all(np.isfinite(q))
    # zero position-limit violations, ever
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    # the per-frame step never exceeds velocity limit x frame time
    if path.n_frames > 1:
        allowed = np.outer(np.diff(path.times), robot.velocity)
        assert np.all(np.abs(np.diff(q, axis=0)) <= allowed + 1e-9)
    driven = sorted(i for l in limbs for i in robot.limbs[l])
    undriven = [i for i in range(robot.n_joints) if i not in driven]
    assert np.array_equal(q[:, undriven], np.tile(robot.standing_q[undriven], (path.n_frames, 1)))


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_every_clip_retargets_onto_every_robot(robot_name, demos, tmp_path):
    robot = load_robot(robot_name)
    cache = Cache(tmp_path)
    for clip, demo in demos.items():
        path = retarget(demo, robot, cache=cache if demo.n_frames > 900 else None)
        assert path.n_frames == demo.n_frames, clip
        _check_path(path, robot, LIMBS)
        for side in ("left", "right"):
            assert np.all(np.isfinite(path.wrist_error[side]))


def test_gentle_clips_are_tracked_closely(demos):
    """On slow gestures g1 tracks the wrist to a few % of its arm length."""
    g1 = load_robot("g1")
    for stem in ("dataset-1_guide_normal_001", "dataset-2_raise-up-right-hand_normal_001",
                 "dataset-2_wave-both-hands_normal_001"):
        demo = next(d for c, d in demos.items() if c.stem == stem)
        path = retarget(demo, g1)
        for side in ("left", "right"):
            assert path.wrist_error[side].mean() < 0.03, (stem, side)
            assert path.elbow_error[side].mean() < 10.0, (stem, side)


def _robot_demo(robot, q_arms: np.ndarray, times: np.ndarray) -> Demo:
    """A Demo whose skeleton *is* the robot: FK points of a known joint trajectory."""
    model = robot.model
    data = model.createData()
    n = len(times)
    pos = np.zeros((n, len(JOINTS), 3))
    for t in range(n):
        q = np.array(robot.standing_q)
        q[list(robot.limbs["left_arm"]) + list(robot.limbs["right_arm"])] = q_arms[t]
        pin.framesForwardKinematics(model, data, q)
        for side, p in (("left", "l"), ("right", "r")):
            for role in ("shoulder", "elbow", "wrist"):
                pos[t, JOINT_INDEX[f"{p}_{role}"]] = data.oMf[robot.frame_ids[f"{side}_{role}"]].translation
            pos[t, JOINT_INDEX[f"{p}_hand"]] = pos[t, JOINT_INDEX[f"{p}_wrist"]]
    mid = 0.5 * (robot.shoulders["left"] + robot.shoulders["right"])
    for name, dz in (("pelvis", -0.3), ("chest", -0.1), ("neck", 0.05), ("head", 0.15)):
        pos[:, JOINT_INDEX[name]] = mid + np.array([0.0, 0.0, dz])
    return Demo(source="synthetic", times=times, positions=pos, skeleton="robot")


@pytest.mark.parametrize("robot_name, tol", [("romeo", 0.005), ("icub", 0.005), ("g1", 0.03)])
def test_fk_of_output_matches_targets_on_a_reachable_motion(robot_name, tol):
    """Synthesize targets from FK of a known smooth joint trajectory, retarget, compare.

    Romeo's and iCub's shoulder axes meet in one point, so the targets are
    exactly reachable; G1's shoulder frame moves ~4 mm with shoulder pitch,
    which shifts the demo's shoulder (and body frame) by ~1% of the arm.
    """
    import dataclasses
    # an IK accuracy test: the made-up joint trajectory may bring a hand near the hips,
    # which the keep-out would (rightly) refuse to follow
    robot = dataclasses.replace(load_robot(robot_name), keepout=None)
    arms = list(robot.limbs["left_arm"]) + list(robot.limbs["right_arm"])
    lo, hi = robot.lower[arms], robot.upper[arms]
    times = np.arange(150) / 30.0
    # a smooth, slow trajectory well inside the limits
    phase = np.linspace(0, 2 * np.pi, len(times))[:, None]
    amp = 0.2 * np.minimum(hi - lo, 3.0) * np.array([0.5, 0.3, 0.4, 0.3] * 2)   # (g1's 5.2 rad yaw range: 3)
    centre = np.clip(robot.standing_q[arms], lo + amp + 0.1, hi - amp - 0.1)
    q_true = centre + amp * np.sin(phase + np.arange(len(arms)))
    assert np.all(np.abs(np.diff(q_true, axis=0)) < np.outer(np.diff(times), robot.velocity[arms]))
    demo = _robot_demo(robot, q_true, times)
    targets = normalize(demo)
    path = solve(targets, robot, limbs=("left_arm", "right_arm"))
    _check_path(path, robot, ("left_arm", "right_arm"))
    for side in ("left", "right"):
        assert path.wrist_error[side].max() < tol, side
        assert path.elbow_error[side].mean() < (1.0 if tol < 0.01 else 5.0), side
        # and the reported error is what FK of the output says
        problem = arm_problem(robot, side)
        wrist, _ = problem.targets(targets)
        for t in (0, 75, 149):
            _, _, w = problem.points(path.q[t, list(problem.joints)])
            assert np.isclose(np.linalg.norm(w - wrist[t]) / problem.length, path.wrist_error[side][t], atol=1e-9)


def test_normalization_ignores_heading_and_position(demos):
    demo = next(d for c, d in demos.items() if "wave-right" in c.stem)
    a = 1.1
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = Demo(source="moved", times=demo.times, positions=demo.positions @ R.T + np.array([3.0, -2.0, 0.1]))
    t1, t2 = normalize(Demo(source="x", times=demo.times, positions=demo.positions)), normalize(moved)
    for side in ("left", "right"):
        assert np.allclose(t1.arms[side].wrist, t2.arms[side].wrist, atol=1e-9)
        assert np.allclose(t1.arms[side].elbow, t2.arms[side].elbow, atol=1e-9)
    assert np.allclose(t1.torso, t2.torso, atol=1e-9)
    for side in ("left", "right"):
        assert np.allclose(np.linalg.norm(t1.arms[side].elbow_direction, axis=1), 1.0)


def test_velocity_bound_holds_on_a_fast_clip(demos):
    """The dance is faster than talos can go: the bound holds, and is reported."""
    demo = next(d for c, d in demos.items() if "punch" in c.stem)
    talos = load_robot("talos")
    path = retarget(demo, talos)
    _check_path(path, talos, LIMBS)
    assert np.any(path.bound == BOUND_VELOCITY)
    assert path.bound_frames


def test_cache_returns_identical_arrays_and_recovers_from_corruption(demos, tmp_path):
    demo = next(d for c, d in demos.items() if c.stem == "dataset-1_bye_normal_001")
    robot = load_robot("romeo")
    cache = Cache(tmp_path)
    first = retarget(demo, robot, cache=cache)
    key = cache_key(demo, robot, LIMBS, RetargetOptions())
    file = cache.file(key)
    assert file.is_file()
    second = retarget(demo, robot, cache=cache)
    assert np.array_equal(first.q, second.q) and np.array_equal(first.times, second.times)
    assert np.array_equal(first.bound, second.bound)
    assert first.joint_names == second.joint_names and first.limbs == second.limbs
    for side in ("left", "right"):
        assert np.array_equal(first.wrist_error[side], second.wrist_error[side])
    # different options, different key
    assert cache_key(demo, robot, LIMBS, RetargetOptions(elbow_weight=0.5)) != key
    # corrupt the file: it is ignored, recomputed and rewritten
    file.write_bytes(b"not an npz")
    third = retarget(demo, robot, cache=cache)
    assert np.array_equal(first.q, third.q)
    assert cache.get(key) is not None
    file.write_bytes(file.read_bytes()[:200])          # truncated
    assert np.array_equal(retarget(demo, robot, cache=cache).q, first.q)


def test_using_phrases():
    assert limbs_for("left arm") == ("left_arm",)
    assert limbs_for("Both  Arms") == ("left_arm", "right_arm")
    assert limbs_for("upper body") == LIMBS
    with pytest.raises(MscriptError) as exc:
        limbs_for("left amr")
    assert exc.value.hint == "did you mean 'left arm'?"


def _args(parser_args):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(parser_args)


def test_command_writes_csv(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MSCRIPT_CACHE", str(tmp_path / "cache"))
    clip = DEMOS / "bandai1" / "dataset-1_guide_normal_001.bvh"
    out = tmp_path / "out" / "guide.csv"
    assert command.run(_args([str(clip), "--robot", "g1", "--using", "left arm", "-o", str(out)])) == 0
    printed = capsys.readouterr().out
    assert "86 frames" in printed and "left wrist error" in printed
    rows = list(csv.reader(out.open()))
    g1 = load_robot("g1")
    assert rows[0] == ["time", *g1.joint_names]
    table = np.array(rows[1:], dtype=float)
    assert table.shape == (86, 1 + g1.n_joints)
    assert table[0, 0] == 0.0 and np.isclose(table[-1, 0], 85 / 30, atol=1e-4)
    right = [1 + i for i in g1.limbs["right_arm"]]
    assert np.allclose(table[:, right], g1.standing_q[list(g1.limbs["right_arm"])])
    assert list(tmp_path.joinpath("cache").rglob("*.npz"))       # cached
    assert not list(out.parent.glob("*.tmp"))                     # atomic write left nothing behind


def test_command_errors_are_mscript_errors(tmp_path):
    clip = DEMOS / "bandai1" / "dataset-1_guide_normal_001.bvh"
    with pytest.raises(MscriptError):
        command.run(_args([str(clip), "--robot", "g2", "-o", str(tmp_path / "x.csv"), "--no-cache"]))
    with pytest.raises(MscriptError):
        command.run(_args([str(clip), "--robot", "g1", "--using", "legs", "-o", str(tmp_path / "x.csv")]))


def test_bounded_path_beats_the_causal_clamp_on_a_fast_clip(demos):
    """The best step-bounded path is at least as close to the ideal path as a causal rate
    limiter (which lags), per joint, and is exactly feasible; same for the IK output."""
    from mscript.retarget.bounded import best_bounded_path, clamp_forward, clamp_zero_phase
    from mscript.retarget.ik import RetargetOptions, _ideal_arm

    demo = next(d for c, d in demos.items() if "wave-left" in c.stem)
    talos = load_robot("talos")                 # arm limits 2.7-4.6 rad/s: slower than the wave
    targets = normalize(demo)
    problem = arm_problem(talos, "left")
    wrist, elbow = problem.targets(targets)
    ideal, _, _ = _ideal_arm(problem, wrist, elbow, targets.times, RetargetOptions())
    step = np.outer(np.diff(targets.times), problem.velocity)
    assert np.any(np.abs(np.diff(ideal, axis=0)) > step)         # the clip is too fast for talos
    lo, hi = problem.lower, problem.upper
    causal = clamp_forward(ideal, lo, hi, step)
    zero_phase = clamp_zero_phase(ideal, lo, hi, step)
    best = best_bounded_path(ideal, lo, hi, step)
    for x in (causal, zero_phase, best):
        assert np.all(x >= lo) and np.all(x <= hi)
        assert np.all(np.abs(np.diff(x, axis=0)) <= step)
    err = lambda x: np.sum((x - ideal) ** 2, axis=0)  # noqa: E731
    assert np.all(err(best) <= err(causal) + 1e-12) and np.all(err(best) <= err(zero_phase) + 1e-12)
    assert err(best).sum() < 0.8 * err(causal).sum()
    # and the retargeted wrist is closer than with the causal clamp of the same ideal path
    path = solve(targets, talos, limbs=("left_arm",))
    _check_path(path, talos, ("left_arm",))
    from mscript.retarget.ik import _arm_errors
    causal_err, _ = _arm_errors(problem, causal, wrist, elbow)
    assert path.wrist_error["left"].mean() < 0.8 * causal_err.mean()


def test_bounded_qp_matches_a_generic_solver_and_is_exactly_feasible():
    from scipy.optimize import minimize
    from mscript.retarget.bounded import best_bounded_path

    rng = np.random.default_rng(3)
    n, k = 30, 2
    y = np.clip(np.cumsum(rng.normal(size=(n, k)) * 0.3, axis=0), -1.0, 1.5)
    step = np.full((n - 1, k), 0.12)
    lo, hi = np.array([-1.0, -0.8]), np.array([1.5, 1.5])
    x = best_bounded_path(y, lo, hi, step)
    assert np.all(np.abs(np.diff(x, axis=0)) <= step) and np.all(x >= lo) and np.all(x <= hi)
    cons = [{"type": "ineq", "fun": lambda v, s=s: s * np.diff(v.reshape(n, k), axis=0).ravel() + step.ravel()}
            for s in (1.0, -1.0)]
    ref = minimize(lambda v: 0.5 * np.sum((v - y.ravel()) ** 2), np.clip(y, lo, hi).ravel() * 0,
                   jac=lambda v: v - y.ravel(), constraints=cons, bounds=list(zip(np.tile(lo, n), np.tile(hi, n))),
                   method="SLSQP", options={"maxiter": 500, "ftol": 1e-12})
    assert 0.5 * np.sum((x - y) ** 2) <= ref.fun + 1e-7
    # deterministic
    assert np.array_equal(x, best_bounded_path(y, lo, hi, step))


def _through_the_torso(robot):
    """The heart's targets with the left wrist target swept from the side, through the
    chest, to the far side and back: a motion that would put the hand in the torso."""
    import dataclasses
    from mscript.retarget.normalize import ArmTargets
    targets = normalize(read_demo(Path(__file__).resolve().parents[1] / "library" / "demos" / "heart.bvh"))
    n = targets.n_frames
    s = 0.5 - 0.5 * np.cos(np.linspace(0, 2 * np.pi, n))[:, None]      # 0 -> 1 -> 0
    side = np.array([0.05, 0.25, -0.85])                                  # hanging, a little out
    across = np.array([0.05, -1.1, -0.45])                                # wrist across the body
    wrist = side + s * (across - side)
    elbow = wrist * 0.5 + np.array([0.0, 0.05, -0.1]) * (1 - s)
    arms = dict(targets.arms)
    arms["left"] = ArmTargets(wrist=wrist, elbow=elbow)
    return dataclasses.replace(targets, arms=arms)


def test_keepout_keeps_control_points_outside_on_a_motion_through_the_torso():
    import dataclasses
    import warnings
    from mscript.retarget.ik import KeepoutWarning, keepout_clearance

    g1 = load_robot("g1")
    targets = _through_the_torso(g1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeepoutWarning)
        path = solve(targets, g1, limbs=("left_arm",))
    _check_path(path, g1, ("left_arm",))
    clear = keepout_clearance(path, g1)["left"]
    # The target sits deep in the chest and the step bound holds the arm back: the
    # bounded path leaves a point at most ~5 mm into a volume (which is padded by 5 mm
    # over the mesh's hull), on a few frames; most frames keep the margin.
    assert clear.min() > -0.008
    assert np.mean(clear > 0.0) > 0.6 and np.mean(clear > g1.keepout.margin - 0.003) > 0.6
    # without the keep-out the same targets drive the hand into the body
    bare = solve(targets, dataclasses.replace(g1, keepout=None), limbs=("left_arm",))
    assert keepout_clearance(bare, g1)["left"].min() < -0.01
    # deterministic
    assert np.array_equal(solve(targets, g1, limbs=("left_arm",)).q, path.q)


def test_heart_is_tracked_better_than_with_the_narrowed_limits():
    """The keep-out replaced g1's old content limits (roll >= 0.2, yaw >= -0.3), which
    pinned the shoulder roll on most of the heart and flattened it."""
    import dataclasses
    g1 = load_robot("g1")
    targets = normalize(read_demo(Path(__file__).resolve().parents[1] / "library" / "demos" / "heart.bvh"))
    lower = np.array(g1.lower)
    upper = np.array(g1.upper)
    lower[g1.joint_index("left_shoulder_roll_joint")] = 0.2
    lower[g1.joint_index("left_shoulder_yaw_joint")] = -0.3
    old = dataclasses.replace(g1, lower=lower, upper=upper, keepout=None)
    before = solve(targets, old, limbs=("left_arm",))
    after = solve(targets, g1, limbs=("left_arm",))
    _check_path(after, g1, ("left_arm",))
    wb, wa = before.wrist_error["left"], after.wrist_error["left"]
    assert wa.mean() < 0.7 * wb.mean() and wa.max() < 0.8 * wb.max()
    arm = list(g1.limbs["left_arm"])
    assert (after.bound[:, arm] == 1).any(axis=1).sum() < 0.5 * (before.bound[:, arm] == 1).any(axis=1).sum()


def test_smoothed_bounded_qp_with_rows_matches_a_generic_solver():
    """The banded QP with the second-difference term (bandwidth 2k) and per-frame linear
    constraints (the keep-out's) is the true optimum."""
    from scipy.optimize import minimize
    from mscript.retarget.bounded import bounded_qp

    rng = np.random.default_rng(5)
    n, k = 25, 2
    y = np.cumsum(rng.normal(size=(n, k)) * 0.2, axis=0)
    A = rng.normal(size=(n, k, k))
    H = np.einsum("tij,tkj->tik", A, A) + 0.1 * np.eye(k)
    g = rng.normal(size=(n, k)) * 0.1
    step = np.full((n - 1, k), 0.15)
    lo, hi = y.min(axis=0) + 0.1, y.max(axis=0) - 0.1
    y = np.clip(y, lo, hi)                              # so that the smallest steps are feasible
    w = np.full((n - 2, k), 0.7)
    w[7] = 0.0                                          # a triple that is not three consecutive frames
    A = rng.normal(size=(n, 1, k))
    b = np.abs(rng.normal(size=(n, 1))) * 0.05 + 0.05
    d = bounded_qp(H, g, y, lo, hi, step, smooth=w, rows=(A, b), tol=1e-10)

    def f(v):
        dd = v.reshape(n, k)
        x = y + dd
        e = x[:-2] - 2 * x[1:-1] + x[2:]
        return 0.5 * np.einsum("ti,tij,tj->", dd, H, dd) - np.sum(g * dd) + 0.5 * np.sum(w * e * e)

    cons = [{"type": "ineq", "fun": lambda v, s=s: step.ravel() - s * np.diff(y + v.reshape(n, k), axis=0).ravel()}
            for s in (1.0, -1.0)]
    cons.append({"type": "ineq", "fun": lambda v: (b - np.einsum("tmk,tk->tm", A, v.reshape(n, k))).ravel()})
    bounds = list(zip((lo - y).ravel(), (hi - y).ravel()))
    ref = minimize(f, np.zeros(n * k), constraints=cons, bounds=bounds, method="SLSQP",
                   options={"maxiter": 1000, "ftol": 1e-14})
    x = y + d
    assert np.all(np.abs(np.diff(x, axis=0)) <= step + 1e-7) and np.all(x >= lo - 1e-7) and np.all(x <= hi + 1e-7)
    assert np.all(np.einsum("tmk,tk->tm", A, d) <= b + 1e-7)
    assert ref.success and f(d.ravel()) <= ref.fun + 1e-7


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_vectorized_arm_kinematics_match_pinocchio(robot_name):
    """The arm chain as arrays (forward kinematics and point Jacobians for many frames at
    once, numpy; forward kinematics compiled, :func:`_fk_points`) gives Pinocchio's numbers
    on every robot's reduced arm model."""
    from mscript.retarget.ik import _fk_points

    robot = load_robot(robot_name)
    for side in ("left", "right"):
        problem = arm_problem(robot, side)
        rng = np.random.default_rng(2)
        q = problem.lower + (problem.upper - problem.lower) * rng.random((20, len(problem.joints)))
        pos, jac = problem.chain.kinematics(q)
        assert np.allclose(_fk_points(problem, q), pos, atol=1e-12)
        m, d = problem.model, problem.data
        for t in range(len(q)):
            pin.computeJointJacobians(m, d, q[t])
            pin.updateFramePlacements(m, d)
            for c, f in enumerate((*problem.frames, *problem.cp_frames)):
                assert np.allclose(pos[t, c], d.oMf[f].translation, atol=1e-12)
                assert np.allclose(jac[t, c], pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:3], atol=1e-12)


def test_a_slow_bow_gives_a_smooth_arm_path(demos):
    """The old bow on G1: the hands hang in front of the thighs, which the bending torso
    brings into them. The left arm used to swing between branches at the step bound
    (shoulder yaw -50 .. -150 deg, mean |second difference| 3 deg/frame^2) and end 14 cm
    inside a volume; now it slides along the surface."""
    import warnings
    from mscript.retarget.ik import KeepoutWarning, keepout_clearance

    g1 = load_robot("g1")
    demo = next(d for c, d in demos.items() if c.name == "dataset-1_bow_old_001.bvh")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeepoutWarning)
        path = solve(normalize(demo), g1)
    _check_path(path, g1, LIMBS)
    clear = keepout_clearance(path, g1)
    for side in ("left", "right"):
        q = path.q[:, sorted(g1.limbs[f"{side}_arm"])]
        d2 = np.degrees(np.abs(np.diff(q, 2, axis=0)))
        assert d2.mean() < 0.6 and d2.max() < 15.0, side
        assert clear[side].min() > -0.03, side
        assert path.wrist_error[side].mean() < 0.25, side


def test_bounded_qp_with_inert_rows_on_some_frames_matches_a_generic_solver():
    """Frames whose constraint rows are all zero (``b > 0``: inert) are skipped by the rows'
    products; the answer is still the true optimum of the constrained QP."""
    from scipy.optimize import minimize
    from mscript.retarget.bounded import bounded_qp

    rng = np.random.default_rng(11)
    n, k, m = 24, 3, 2
    y = np.cumsum(rng.normal(size=(n, k)) * 0.2, axis=0)
    B = rng.normal(size=(n, k, k))
    H = np.einsum("tij,tkj->tik", B, B) + 0.1 * np.eye(k)
    g = rng.normal(size=(n, k)) * 0.1
    step = np.full((n - 1, k), 0.15)
    lo, hi = y.min(axis=0) + 0.1, y.max(axis=0) - 0.1
    y = np.clip(y, lo, hi)
    w = np.full((n - 2, k), 0.5)
    A = rng.normal(size=(n, m, k))
    A[::3] = 0.0                                        # inert frames
    A[1, 1] = 0.0                                       # and one inert row in an active frame
    b = np.abs(rng.normal(size=(n, m))) * 0.05 + 0.02
    d = bounded_qp(H, g, y, lo, hi, step, smooth=w, rows=(A, b), tol=1e-10)

    def f(v):
        dd = v.reshape(n, k)
        e = (y + dd)[:-2] - 2 * (y + dd)[1:-1] + (y + dd)[2:]
        return 0.5 * np.einsum("ti,tij,tj->", dd, H, dd) - np.sum(g * dd) + 0.5 * np.sum(w * e * e)

    cons = [{"type": "ineq", "fun": lambda v, s=s: step.ravel() - s * np.diff(y + v.reshape(n, k), axis=0).ravel()}
            for s in (1.0, -1.0)]
    cons.append({"type": "ineq", "fun": lambda v: (b - np.einsum("tmk,tk->tm", A, v.reshape(n, k))).ravel()})
    ref = minimize(f, np.zeros(n * k), constraints=cons, bounds=list(zip((lo - y).ravel(), (hi - y).ravel())),
                   method="SLSQP", options={"maxiter": 1000, "ftol": 1e-14})
    assert np.all(np.einsum("tmk,tk->tm", A, d) <= b + 1e-7)
    assert ref.success and f(d.ravel()) <= ref.fun + 1e-7
    assert np.abs(d - ref.x.reshape(n, k)).max() < 1e-4


def test_batched_polish_matches_the_per_frame_polish():
    """The keep-out re-solve and the first frame's multi-start search polish many postures
    at once (:func:`_polish_batch`, compiled); each row is the per-posture Levenberg-Marquardt
    of :func:`_polish` (Pinocchio), to round-off, keep-out rows included."""
    from mscript.retarget.ik import _polish, _polish_batch, _starts

    g1 = load_robot("g1")
    options = RetargetOptions()
    problem = arm_problem(g1, "left")
    wrist, elbow = problem.targets(_through_the_torso(g1))          # the hand swept through the torso
    m = 12
    frames = np.linspace(0, len(wrist) - 1, m).astype(int)
    q0 = _starts(problem, m, 4)
    q0[0] = problem.standing
    elbow_pts = problem.elbow_points(elbow[frames])
    q, cost = _polish_batch(problem, q0, wrist[frames], elbow_pts, options, 12)
    inside = 0
    for i in range(m):
        qi, ci = _polish(problem, q0[i].copy(), wrist[frames[i]], elbow_pts[i], options, 12)
        assert np.allclose(q[i], qi, atol=1e-8) and abs(cost[i] - ci) < 1e-10
        r, _ = problem.augmented(qi, wrist[frames[i]], elbow_pts[i], options.elbow_weight)
        inside += bool(np.any(r[6:] != 0.0))
    assert inside >= 2                                  # the keep-out rows took part
    assert np.all(q >= problem.lower) and np.all(q <= problem.upper)


def test_frames_the_velocity_bound_leaves_free_reach_their_own_optimum(demos):
    """Talos on a slow gesture the velocity bound hardly touches (guide proud): the output
    follows the wrist as closely as a per-frame bounded least-squares solve of the same
    residual (scipy, tight tolerances, warm-started from our own frames); before the
    vectorized refine the ideal path stopped ~0.01 rad short of it (damped toward standing,
    clipped steps stuck at the narrowed lift/twist limits). And the refine alone: every
    refined frame is a bound-constrained stationary point."""
    from scipy.optimize import least_squares
    from mscript.retarget.ik import _arm_errors, _fk_points, _ideal_arm, _refine

    talos = load_robot("talos")
    demo = next(d for c, d in demos.items() if c.stem == "dataset-1_guide_proud_001")
    targets = normalize(demo)
    options = RetargetOptions()
    path = solve(targets, talos, limbs=("left_arm", "right_arm"))
    _check_path(path, talos, ("left_arm", "right_arm"))
    for side in ("left", "right"):
        problem = arm_problem(talos, side)
        wrist, elbow = problem.targets(targets)
        e_pts = problem.elbow_points(elbow)
        q = np.asarray(path.q)[:, list(problem.joints)]
        lo, hi = problem.lower, problem.upper
        best = np.empty_like(q)
        for t in range(len(q)):
            res = least_squares(lambda x: problem.residual(x, wrist[t], e_pts[t], options.elbow_weight),
                                np.clip(q[t], lo, hi), bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
            best[t] = res.x
        ours, _ = _arm_errors(problem, q, wrist, elbow)
        ref, _ = _arm_errors(problem, best, wrist, elbow)
        assert ours.mean() <= 1.1 * ref.mean() + 1e-4, side
        # the refine on the unrefined ideal path: projected gradient ~0 where it converged
        ideal, J, r = _ideal_arm(problem, wrist, elbow, targets.times, options)

        def projected_gradient(x):
            rr = np.array([problem.residual(x[t], wrist[t], e_pts[t], options.elbow_weight) for t in range(len(x))])
            jj = np.array([problem.residual_and_jacobian(x[t], wrist[t], e_pts[t], options.elbow_weight)[1]
                           for t in range(len(x))])
            g = np.einsum("tri,tr->ti", jj, rr)       # descent direction per joint
            g = np.where((x <= lo + 1e-9) & (g < 0) | (x >= hi - 1e-9) & (g > 0), 0.0, g)
            return np.abs(g).max(axis=1)

        def cost(x):
            return np.array([np.sum(problem.residual(x[t], wrist[t], e_pts[t], options.elbow_weight) ** 2)
                             for t in range(len(x))])

        g_before, c_before = projected_gradient(ideal), cost(ideal)
        pts = _fk_points(problem, ideal)
        _refine(problem, ideal, np.arange(len(ideal)), wrist, e_pts, options, None, r, J, pts)
        assert np.all(ideal >= lo) and np.all(ideal <= hi)
        c_after = cost(ideal)
        assert np.all(c_after <= c_before) and c_after.sum() < c_before.sum(), side
        assert np.median(projected_gradient(ideal)) < 0.05 * np.median(g_before), side
        assert np.allclose(pts, _fk_points(problem, ideal))
