"""The hierarchical motion database: mscript library and mscript show."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from conftest import REPO
from mscript import check_file
from mscript.models.hierarchy import entries, render_tree, tree

INTRODUCE = REPO / "stdlib_motions" / "introduce.motion"


def test_introduce_has_seven_actions_and_four_behaviours() -> None:
    # paper 7.4, figure 19
    checked = check_file(INTRODUCE)
    levels = [e.level for e in entries(checked)]
    assert levels.count("atomic action") == 7
    assert levels.count("basic behaviour") == 4
    assert levels.count("task scenario") == 1
    by_name = {e.name: e for e in entries(checked)}
    assert by_name["raise_right"].limbs == ("right_arm",)
    assert Path(by_name["lower_right"].demo).name == "raise_left.bvh"


def test_tree_goes_down_to_atomic_actions() -> None:
    checked = check_file(INTRODUCE)
    text = render_tree(tree(checked, "introduce"))
    lines = text.splitlines()
    assert lines[0] == "introduce  (task scenario)"
    assert sum("(basic behaviour)" in l for l in lines) == 4
    assert "│   ├── raise_left  [raise_left.bvh, left arm]  (atomic action)" in lines
    assert any("hold 800ms" in l for l in lines)


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mscript", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def test_library_command_lists_levels_and_durations() -> None:
    r = run("library", "stdlib_motions/welcome.motion", "--robot", "g1")
    assert r.returncode == 0, r.stderr
    rows = {l.split()[0]: l for l in r.stdout.splitlines()[1:]}
    assert {"raise_left", "wave_left", "greeting", "handshake", "welcome"} <= set(rows)
    assert "atomic action" in rows["wave_left"] and "2.47 s" in rows["wave_left"]
    assert "wave.bvh" in rows["wave_left"] and "welcome.motion:5" in rows["wave_left"]
    assert "task scenario" in rows["welcome"]


def test_library_without_a_file_lists_the_search_path() -> None:
    r = run("library")
    assert r.returncode == 0, r.stderr
    assert "boxing" in r.stdout and "point_the_way" in r.stdout


def test_show_command_text_and_png(tmp_path: Path) -> None:
    r = run("show", "stdlib_motions/welcome.motion", "welcome", "--png", str(tmp_path / "t.png"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("welcome  (task scenario)")
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    r = run("show", "stdlib_motions/welcome.motion", "welcom")
    assert r.returncode == 1 and "did you mean 'welcome'?" in r.stderr
