"""The 3-D viewer (``mscript view``): the page draws the robot, moves it, and
loads nothing from the network.

The page is opened in headless Chromium (Debian's ``chromium`` package; CI
installs it). Chromium missing is a failure, not a skip.

Screenshots are compared with screenshots of the same page, so the
thresholds do not depend on colours or the exact renderer: WebGL runs on
SwiftShader (a CPU rasterizer, deterministic), so two shots of the same
scene differ in no pixel, and the robot changes a large share of the frame.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mscript.errors import MscriptError, Span

REPO = Path(__file__).resolve().parents[1]
INSTALL = "install it with: apt-get update && apt-get install -y chromium"

#: A pixel "differs" when one of its channels changes by more than this
#: (of 255): far above SwiftShader's zero noise, below any real edge.
PIXEL_DELTA = 24
#: Share of the centre region the robot must cover over the empty scene
#: (measured: g1 covers 11.7% of it at 800x600; the same shot taken twice
#: differs in 0 pixels).
DRAWN_FRACTION = 0.05
#: Share of the centre region that must change between the two times
#: (measured: 3.5% for the raised left arm).
MOVED_FRACTION = 0.004


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail(f"headless Chromium is needed to test the viewer and is not installed; {INSTALL}")


def _browser(args: list[str], timeout: float = 45.0) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="mscript-chromium-") as profile:
        cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-extensions", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
               "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--window-size=800,600",
               "--virtual-time-budget=6000", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _screenshot(page: Path, fragment: str, out: Path) -> np.ndarray:
    from PIL import Image

    res = _browser([f"--screenshot={out}", f"{page.as_uri()}#{fragment}"])
    assert out.is_file(), f"chromium wrote no screenshot (exit {res.returncode}): {res.stderr[-2000:]}"
    return np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)


def _centre(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    return img[int(0.1 * h):int(0.9 * h), int(0.25 * w):int(0.75 * w)]


def _differing(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a - b).max(axis=2) > PIXEL_DELTA))


@pytest.fixture(scope="module")
def robot():
    from mscript.robots import load_robot

    return load_robot("g1")


@pytest.fixture(scope="module")
def page(robot, tmp_path_factory) -> Path:
    """A 4 s g1 trajectory that raises the left arm, from a two-line script."""
    from mscript.timing.trajectory import SourceInterval, Trajectory
    from mscript.view import render_html

    folder = tmp_path_factory.mktemp("view")
    script = folder / "demo.motion"
    script.write_text("robot g1\n\naction lift from \"demos/raise_left.bvh\" using left arm\n", encoding="utf-8")
    rate = 50.0
    times = np.arange(0, 4.0 + 1e-9, 1 / rate)
    q = np.tile(np.asarray(robot.standing_q, dtype=float), (len(times), 1))
    j = robot.joint_index("left_shoulder_roll_joint")
    k = robot.joint_index("left_shoulder_pitch_joint")
    s = np.clip(times / 3.0, 0, 1)
    ramp = 3 * s**2 - 2 * s**3
    q[:, j] = np.clip(robot.standing_q[j] + 1.4 * ramp, robot.lower[j], robot.upper[j])
    q[:, k] = np.clip(robot.standing_q[k] - 1.2 * ramp, robot.lower[k], robot.upper[k])
    qd = np.gradient(q, times, axis=0)
    span = Span(str(script), 3, 1, 3, 7)
    traj = Trajectory(robot="g1", joint_names=robot.joint_names, times=times, q=q, qd=qd,
                      qdd=np.gradient(qd, times, axis=0), rate=rate,
                      source_map=(SourceInterval(0.0, 0.2, "the move from the standing posture to lift"),
                                  SourceInterval(0.2, 4.0, "lift", span)))
    out = folder / "view.html"
    out.write_text(render_html(traj, robot, title="demo.motion on g1"), encoding="utf-8")
    return out


def test_the_page_loads_nothing_from_outside(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    # No element or style pulls anything in by URL ...
    assert not re.search(r"""(?:\bsrc|\bhref|\baction|\bposter)\s*=\s*["']?\s*(?:https?:)?//""", text, re.I)
    assert not re.search(r"""url\(\s*["']?\s*(?:https?:)?//|@import""", text, re.I)
    assert not re.search(r"<(?:script|link|iframe|img)\b[^>]*\b(?:src|href)\s*=", text, re.I)
    # ... the page forbids every load (the browser enforces it) ...
    assert "Content-Security-Policy" in text and "default-src 'none'" in text
    # ... and, opened in Chromium, it requested nothing and was refused nothing.
    res = _browser(["--dump-dom", f"{page.as_uri()}#t=1.5&audit"])
    m = re.search(r'<pre id="ms-audit"[^>]*>(.*?)</pre>', res.stdout, re.S)
    assert m, f"the page did not start (exit {res.returncode}): {res.stderr[-2000:]}"
    audit = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert audit["resources"] == [], audit
    assert audit["violations"] == [], audit
    assert audit["webgl"] is True
    assert abs(audit["time"] - 1.5) < 1e-6
    assert audit["line"] == "demo.motion:3"  # the overlay shows the script line at that time


def test_the_robot_is_drawn_and_moves(page: Path, tmp_path: Path) -> None:
    empty = _centre(_screenshot(page, "t=0&empty&noui", tmp_path / "empty.png"))
    start = _centre(_screenshot(page, "t=0.1&noui", tmp_path / "start.png"))
    raised = _centre(_screenshot(page, "t=3.5&noui", tmp_path / "raised.png"))
    drawn = _differing(start, empty)
    assert drawn > DRAWN_FRACTION, f"the robot covers only {drawn:.1%} of the centre of the view"
    moved = _differing(start, raised)
    assert moved > MOVED_FRACTION, f"only {moved:.2%} of the view changed between 0.1 s and 3.5 s"
    # The change is the robot's, not the background's: the raised pose still draws a robot.
    assert _differing(raised, empty) > DRAWN_FRACTION


def test_view_command_writes_a_page_for_a_demonstration(tmp_path: Path) -> None:
    from mscript.view import command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    out = tmp_path / "wave.html"
    args = parser.parse_args([str(REPO / "library" / "demos" / "wave.bvh"), "--robot", "g1", "--skeleton",
                              "-o", str(out), "--no-cache"])
    assert command.run(args) == 0
    text = out.read_text(encoding="utf-8")
    assert "<title>wave.bvh retargeted onto g1</title>" in text and '"skeleton":true' in text
    assert not list(tmp_path.glob(".wave.html.*"))  # written atomically, no temporary left
    with pytest.raises(MscriptError, match="say which robot"):
        command.run(parser.parse_args([str(REPO / "library" / "demos" / "wave.bvh")]))


def test_without_meshcat_the_error_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    from mscript.view.scene import import_meshcat

    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(MscriptError) as err:
        import_meshcat()
    assert "pip install 'mscript[view]'" in err.value.render()
