"""Every standard script performs safely on every built-in robot (issue 4):
checked, retargeted, timed and validated, with every limit held on every
sample (finite differences of what would be written)."""

from __future__ import annotations

import pytest

import mscript
from conftest import REPO
from mscript.timing import Limits, check_limits

SCRIPTS = ["greeting", "handshake", "introduce", "welcome", "heart", "infinity", "mirror_wave"]
ROBOTS = ["g1", "talos", "romeo", "icub"]

#: Known failures, kept visible: strict, so a fix turns them into errors to remove.
KNOWN: dict[tuple[str, str], str] = {}


@pytest.fixture(scope="module")
def interpreters():
    return {r: mscript.Interpreter(robot=r) for r in ROBOTS}


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("script", SCRIPTS)
def test_stdlib_script_runs_safely(script: str, robot: str, interpreters, request) -> None:
    if (script, robot) in KNOWN:
        request.applymarker(pytest.mark.xfail(reason=KNOWN[(script, robot)], strict=True,
                                              raises=mscript.MscriptError))
    interp = interpreters[robot]
    traj = interp.run_file(REPO / "stdlib_motions" / f"{script}.motion")
    assert interp.last_report.ok
    rob = interp.robot(robot)
    assert traj.robot == robot and traj.duration > 2.0
    assert check_limits(traj, Limits.from_robot(rob)) == []
