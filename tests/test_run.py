"""``mscript run`` and the embedding API end to end, on real robots.

Limits are checked on what is written (finite differences of the output),
failed runs write nothing, the same script gives the same bytes, and an
arm driven into the torso is refused with both body names and the line.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mscript
from conftest import REPO
from mscript.timing import Limits, check_limits

GREETING = REPO / "stdlib_motions" / "greeting.motion"


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mscript", "run", *args], cwd=cwd or REPO,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def greeting_traj():
    interp = mscript.Interpreter(robot="g1")
    return interp.run_file(GREETING), interp


def test_run_file_gives_a_safe_trajectory(greeting_traj) -> None:
    traj, interp = greeting_traj
    robot = interp.robot("g1")
    assert traj.robot == "g1" and traj.joint_names == robot.joint_names
    assert traj.rate == 100.0 and traj.duration > 8.0
    assert np.allclose(np.diff(traj.times), 0.01)
    assert check_limits(traj, Limits.from_robot(robot)) == []
    assert interp.last_report.ok
    # starts at standing, at rest
    assert np.allclose(traj.q[0], robot.standing_q, atol=1e-9)
    assert np.allclose(traj.qd[0], 0) and np.allclose(traj.qd[-1], 0)


def test_source_map_points_at_script_lines(greeting_traj) -> None:
    traj, _ = greeting_traj
    lines = {iv.span.line for iv in traj.source_map if iv.span is not None}
    assert {12, 13} <= lines, lines  # raise_left, wave_left repeat 2
    mid = next(iv for iv in traj.source_map if iv.span is not None and iv.span.line == 13)
    t = 0.5 * (mid.start + mid.end)
    assert traj.source_at(t).span.line == 13
    i = int(np.searchsorted(traj.times, t))
    q, qd, qdd = traj.at_time(float(traj.times[i]))
    assert np.allclose(q, traj.q[i]) and np.allclose(qd, traj.qd[i])
    # between two samples, at_time stays between their postures (up to the curvature)
    qm, _, _ = traj.at_time(float(traj.times[i] + 0.5 / traj.rate))
    lo, hi = np.minimum(traj.q[i], traj.q[i + 1]), np.maximum(traj.q[i], traj.q[i + 1])
    assert np.all(qm >= lo - 1e-3) and np.all(qm <= hi + 1e-3)


def test_cli_writes_every_format_and_the_same_bytes_twice(tmp_path: Path) -> None:
    outs = {ext: tmp_path / f"g{ext}" for ext in (".csv", ".json", ".npz", ".yaml")}
    for ext, out in outs.items():
        r = run_cli(str(GREETING), "-o", str(out), "--no-collision")
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr
    header = outs[".csv"].read_text().splitlines()[0].split(",")
    robot = mscript.Interpreter().robot("g1")
    assert header == ["time", *robot.joint_names]
    data = np.loadtxt(outs[".csv"], delimiter=",", skiprows=1)
    assert data.shape[1] == 1 + robot.n_joints and data[0, 0] == 0.0
    doc = json.loads(outs[".json"].read_text())
    assert doc["robot"] == "g1" and doc["rate_hz"] == 100.0
    assert {"source_map", "report", "limits", "q", "qd", "qdd"} <= set(doc)
    assert len(doc["q"]) == data.shape[0]
    npz = np.load(outs[".npz"])
    assert np.allclose(npz["q"], data[:, 1:], atol=1e-8)
    import yaml

    msg = yaml.safe_load(outs[".yaml"].read_text())
    assert msg["joint_names"] == list(robot.joint_names)
    assert len(msg["points"]) == data.shape[0]
    last = msg["points"][-1]
    t_last = last["time_from_start"]["sec"] + last["time_from_start"]["nanosec"] * 1e-9
    assert abs(t_last - data[-1, 0]) < 1e-6 and len(last["positions"]) == robot.n_joints
    again = tmp_path / "again.csv"
    assert run_cli(str(GREETING), "-o", str(again), "--no-collision").returncode == 0
    assert again.read_bytes() == outs[".csv"].read_bytes()


# Both arms extended and turned 45 degrees towards the midline: the left hand
# is driven into the pelvis and torso (the IK's keep-out volumes are soft:
# they steer the arm away but cannot undo a target inside the body).
COLLIDING = ('robot g1\naction shake from "demos/handshake.bvh" using right arm\n'
             'behaviour cross:\n    together:\n        shake rotate 45deg\n'
             '        shake mirror rotate -45deg\nplay cross\n')


def test_an_arm_through_the_body_is_refused_and_nothing_written(tmp_path: Path) -> None:
    script = tmp_path / "bad.motion"
    script.write_text(COLLIDING)
    out = tmp_path / "out.csv"
    r = run_cli(str(script), "-o", str(out))
    assert r.returncode == 1
    assert not out.exists()
    assert not list(tmp_path.glob(".out.csv*")), "no temporary file is left behind"
    errors = [l for l in r.stderr.splitlines() if ": error: " in l and "collide" in l]
    assert errors, r.stderr
    assert any(l.startswith(f"{script}:4:5:") and " and " in l and "left_wrist" in l for l in errors), errors
    # an existing output is left untouched
    out.write_text("keep me")
    assert run_cli(str(script), "-o", str(out)).returncode == 1
    assert out.read_text() == "keep me"


def test_allow_unsafe_writes_and_records_the_violations(tmp_path: Path) -> None:
    script = tmp_path / "bad.motion"
    script.write_text(COLLIDING)
    out = tmp_path / "out.json"
    r = run_cli(str(script), "-o", str(out), "--allow-unsafe")
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["options"]["allow_unsafe"] is True
    assert "collide" in json.dumps(doc["report"])


def test_velocity_scale_slows_the_motion(greeting_traj) -> None:
    traj, _ = greeting_traj
    slow = mscript.run_file(GREETING, robot="g1", velocity_scale=0.5, collision=False)
    assert slow.duration >= traj.duration
    v = np.abs(slow.qd).max(axis=0)
    robot = mscript.Interpreter().robot("g1")
    assert np.all(v <= 0.5 * robot.velocity * (1 + 1e-6) + 1e-9)


def test_usage_errors(tmp_path: Path) -> None:
    assert run_cli(str(GREETING), "-o", str(tmp_path / "x.txt")).returncode == 2
    assert run_cli(str(GREETING), "--rate", "fast").returncode == 2
    assert run_cli(str(GREETING), "--velocity-scale", "150%").returncode == 2
    r = run_cli(str(tmp_path / "none.motion"))
    assert r.returncode == 1 and "no such file" in r.stderr


ACTIONS = {
    "up": ('"demos/raise_left.bvh"', "left arm"),
    "wave": ('"demos/wave.bvh"', "left arm trim 1s..3.5s"),
    "shake": ('"demos/handshake.bvh"', "right arm"),
    "open": ('"demos/introduce.bvh"', "both arms"),
}
TRANSFORMS = st.sampled_from(["", "reversed", "speed 150%", "speed 70%", "repeat 2", "lasting 2s",
                              "mirror", "rotate 10deg", "rotate -15deg", "scale 0.8"])


@st.composite
def compositions(draw) -> str:
    lines = ["robot g1"]
    for name, (demo, using) in ACTIONS.items():
        lines.append(f"action {name} from {demo} using {using}")
    lines.append("behaviour b:")
    for _ in range(draw(st.integers(1, 3))):
        step = draw(st.sampled_from(sorted(ACTIONS) + ["hold"]))
        if step == "hold":
            lines.append("    hold 300ms")
        else:
            lines.append(f"    {step} {draw(TRANSFORMS)}".rstrip())
    lines.append("play b")
    return "\n".join(lines) + "\n"


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(compositions())
def test_limits_hold_on_random_compositions(text: str) -> None:
    interp = mscript.Interpreter(robot="g1", collision=False, allow_unsafe=True)
    traj = interp.run_text(text, str(REPO / "tests" / "random.motion"))
    robot = interp.robot("g1")
    assert check_limits(traj, Limits.from_robot(robot)) == [], text
    assert np.all(traj.q >= robot.lower - 1e-9) and np.all(traj.q <= robot.upper + 1e-9)


def test_outputs_get_ordinary_permissions(tmp_path: Path) -> None:
    import os
    import stat

    from mscript.fileio import write_atomic

    out = tmp_path / "x.csv"
    write_atomic(out, b"a")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask
    os.chmod(out, 0o640)
    write_atomic(out, b"b")  # replacing keeps the file's mode
    assert stat.S_IMODE(out.stat().st_mode) == 0o640 and out.read_bytes() == b"b"
