"""docs/tutorial.md: every file it writes and every command it runs, in order,
in a fresh folder, with the exit status (and, where shown, the output) it says."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from conftest import REPO

DOC = (REPO / "docs" / "tutorial.md").read_text(encoding="utf-8")
STEP = re.compile(r"<!-- (file: (?P<file>\S+)|run(: exits (?P<rc>\d+))?) -->\n```(?:sh|motion)\n(?P<body>.*?)```", re.S)


def steps():
    for m in STEP.finditer(DOC):
        yield m.group("file"), int(m.group("rc") or 0), m.group("body")


def test_the_tutorial_has_steps() -> None:
    kinds = [f is None for f, _, _ in steps()]
    assert kinds.count(True) >= 6 and kinds.count(False) >= 3


def test_every_command_of_the_tutorial(tmp_path: Path) -> None:
    env = dict(os.environ)
    env.pop("MSCRIPT_PATH", None)
    exe = [sys.executable, "-m", "mscript"]
    for file, rc, body in steps():
        if file:
            (tmp_path / file).write_text(body, encoding="utf-8")
            continue
        lines = body.splitlines()
        i = 0
        while i < len(lines):
            line = lines[i]
            assert line.startswith("$ "), line
            cmd = shlex.split(line[2:])
            expected = []
            i += 1
            while i < len(lines) and not lines[i].startswith("$ "):
                expected.append(lines[i])
                i += 1
            assert cmd[0] == "mscript"
            r = subprocess.run(exe + cmd[1:], cwd=tmp_path, capture_output=True, text=True,
                               timeout=600, env=env)
            assert r.returncode == rc, f"{line}\n{r.stdout}\n{r.stderr}"
            if expected:
                shown = (r.stdout + r.stderr).strip().splitlines()
                assert shown == expected, f"{line}: output differs\n" + "\n".join(shown)
    for out in ("hello.csv", "hello.html", "welcome.json", "welcome.html", "welcome_talos.csv"):
        assert (tmp_path / out).stat().st_size > 0, out
