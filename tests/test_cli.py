"""The command line: exit codes, output, fmt, and no tracebacks ever."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO
from mscript import cli


def run(*args: str, cwd: Path | None = None, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mscript", *args], cwd=cwd or REPO, input=stdin,
                          capture_output=True, text=True, timeout=60)


def test_check_ok_on_bundled_script() -> None:
    r = run("check", "stdlib_motions/welcome.motion")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "stdlib_motions/welcome.motion: ok"


def test_check_errors_exit_1_with_caret(tmp_path: Path) -> None:
    p = tmp_path / "bad.motion"
    p.write_text("robot g1\nplay wave_lef\n")
    r = run("check", str(p))
    assert r.returncode == 1
    assert f"{p}:2:6: error: unknown motion 'wave_lef'" in r.stderr
    assert "    play wave_lef\n         ^~~~~~~~" in r.stderr
    assert "Traceback" not in r.stderr


def test_usage_errors_exit_2() -> None:
    assert run().returncode == 2
    assert run("frobnicate").returncode == 2
    assert run("check").returncode == 2


def test_version_and_help() -> None:
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip().startswith("mscript 0.")
    r = run("--help")
    assert r.returncode == 0 and "check" in r.stdout and "fmt" in r.stdout


def test_missing_file_is_an_error_not_a_traceback(tmp_path: Path) -> None:
    r = run("check", str(tmp_path / "none.motion"))
    assert r.returncode == 1 and "no such file" in r.stderr


def test_binary_file_is_an_error(tmp_path: Path) -> None:
    p = tmp_path / "bin.motion"
    p.write_bytes(b"\xff\xfe\x00robot")
    r = run("check", str(p))
    assert r.returncode == 1 and "not UTF-8" in r.stderr


def test_fmt_check_and_rewrite(tmp_path: Path) -> None:
    p = tmp_path / "m.motion"
    p.write_text("robot   g1\nbehaviour b:\n  x\n")
    r = run("fmt", "--check", str(p))
    assert r.returncode == 1 and "would reformat" in r.stdout
    assert p.read_text() == "robot   g1\nbehaviour b:\n  x\n"
    r = run("fmt", str(p))
    assert r.returncode == 0
    assert p.read_text() == "robot g1\n\nbehaviour b:\n    x\n"
    assert run("fmt", "--check", str(p)).returncode == 0
    r = run("fmt", "-", stdin="play   x\n")
    assert r.stdout == "play x\n"


def test_fmt_leaves_a_broken_file_untouched(tmp_path: Path) -> None:
    p = tmp_path / "m.motion"
    p.write_text("behaviour b\n  x\n")
    r = run("fmt", str(p))
    assert r.returncode == 1 and "expected" in r.stderr
    assert p.read_text() == "behaviour b\n  x\n"


def test_stdlib_scripts_are_formatted() -> None:
    files = sorted(str(p) for p in (REPO / "stdlib_motions").glob("*.motion"))
    r = run("fmt", "--check", *files)
    assert r.returncode == 0, r.stdout


def test_internal_error_is_one_line_and_exit_3(monkeypatch, capsys) -> None:
    def boom(args):
        raise RuntimeError("kaboom")

    real = cli._subcommands

    def patched():
        cmds = real()
        h, add, _ = cmds["check"]
        cmds["check"] = (h, add, boom)
        return cmds

    monkeypatch.setattr(cli, "_subcommands", patched)
    assert cli.main(["check", "x.motion"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "this is a bug in mscript" in err[0] and "kaboom" in err[0]


def test_check_imports_nothing_heavy(tmp_path: Path) -> None:
    code = ("import sys\nfrom mscript.cli import main\n"
            "rc = main(['check', 'stdlib_motions/welcome.motion'])\n"
            "heavy = [m for m in ('numpy', 'pinocchio', 'toppra', 'ruckig', 'scipy', 'matplotlib') if m in sys.modules]\n"
            "print(rc, heavy)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip().endswith("0 []"), r.stdout + r.stderr


def test_the_command_line_runs_blas_on_one_thread_unless_told_otherwise() -> None:
    """``mscript`` sets the BLAS thread counts to 1 before numpy loads (extra threads only spin on the
    pipeline's small matrices), and leaves a count the user set alone."""
    code = ("import os, sys; import mscript.cli as c; c.main(['--version']); "
            "import numpy; print(','.join(os.environ[v] for v in c.BLAS_THREAD_VARIABLES))")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "1,1,1"
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "1,2,1"
