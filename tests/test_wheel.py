"""The wheel carries grammar, library and stdlib: an installed mscript works
from any folder, in a fresh virtual environment."""

from __future__ import annotations

import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from conftest import REPO


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                        "-w", str(out), str(REPO)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = out.glob("mscript-*.whl")
    return whl


def test_wheel_contains_the_data(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    assert "mscript/_data/grammar/motion.lark" in names
    assert "mscript/_data/stdlib_motions/welcome.motion" in names
    assert any(n.startswith("mscript/_data/library/robots/") and n.endswith(".toml") for n in names)
    assert any(n.startswith("mscript/_data/library/demos/") and n.endswith(".bvh") for n in names)


def test_installed_mscript_checks_from_another_folder(wheel: Path, tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    # checking needs lark alone; the heavy dependencies come from pip's cache
    # when the network is slow, so install the wheel's own requirements too
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheel)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    (work / "hello.motion").write_text(
        'robot g1\nuse "welcome.motion"\naction mine = wave_left mirror\nplay mine\n')
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MSCRIPT_PATH")}
    exe = env_dir / "bin" / "mscript"
    r = subprocess.run([str(exe), "check", "hello.motion"], cwd=work, capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == "hello.motion: ok"
    # and the data came from the installed package, not from the checkout
    r = subprocess.run([str(py), "-c", "import mscript.resources as r; print(r.grammar_path())"],
                       cwd=work, capture_output=True, text=True, timeout=60, env=env)
    assert "site-packages" in r.stdout and str(REPO) not in r.stdout
