"""The REPL: driven through prompt_toolkit's pipe input, and in a pseudo-terminal
(killed mid-session, restarted, restored)."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from mscript.repl import Session, needs_more
from mscript.repl.lexer import MotionCompleter, tokens

REPO = Path(__file__).resolve().parents[1]
UP = 'action up from "demos/raise_left.bvh" using left arm'


@pytest.fixture()
def folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MSCRIPT_STATE", str(tmp_path / "state"))
    return tmp_path


def test_blocks_tokens_and_completion():
    assert needs_more("behaviour g:")
    assert needs_more("behaviour g:\n    up")
    assert not needs_more("behaviour g:\n    up\n    ")
    assert not needs_more(UP) and not needs_more(":list")
    kinds = [k for k, _ in tokens('action up from "demos/x.bvh" trim 1s..2.5s  # hi', known={"up"})
             if k != "space"]
    assert kinds == ["keyword", "known", "keyword", "string", "keyword", "number", "other",
                     "number", "comment"]
    from prompt_toolkit.completion import CompleteEvent
    from prompt_toolkit.document import Document

    comp = MotionCompleter(lambda: ["wave_left", "up"], [":list", ":load"], lambda: ["g1", "talos"])

    def words(text):
        return [c.text for c in comp.get_completions(Document(text), CompleteEvent(completion_requested=True))]

    assert words("play wa") == ["wave_left"]
    assert "behaviour" in words("beh") and "together" in words("    tog")
    assert words(":l") == [":list", ":load"]
    assert words(":robot ta") == ["talos"]


def test_session_without_terminal(folder):
    s = Session(robot="g1", viewer=False, three_d=False)
    s.start_journal()
    try:
        out = s.handle(UP)
        assert out.kind == "ok" and "defined up: atomic action, left arm" in out.text
        bad = s.handle("behaviour g:\n    up\n    wave_lef\n")
        assert bad.error
        assert bad.text.splitlines()[:3] == ["<input>:3:5: error: unknown motion 'wave_lef'",
                                             "        wave_lef", "        ^~~~~~~~"]
        assert "g" not in s.names  # an input that does not check changes nothing
        assert s.handle("behaviour g:\n    up\n    hold 1s\n    up reversed\n").kind == "ok"
        assert "redefined up" in s.handle(UP + " speed 80%").text
        listing = s.handle(":list").text
        assert re.search(r"up\s+atomic action\s+left arm\s+session", listing)
        assert re.search(r"g\s+basic behaviour\s+left arm\s+session", listing)
        assert "hold 1s" in s.handle(":show g").text
        assert s.handle(":show nope").error
        assert "unknown command ':nope'" in s.handle(":nope").text
        assert s.handle(":robot nobot").error
        export = s.handle(":export up up.json")
        assert export.kind == "ok", export.text
        assert json.loads(Path("up.json").read_text())["robot"] == "g1"
        assert s.handle(":save lib.motion").kind == "ok"
        assert s.journal.unsaved() == []  # saved: nothing to restore
    finally:
        s.close()
    fresh = Session(robot="g1", viewer=False, three_d=False)
    assert "loaded lib.motion" in fresh.handle(":load lib.motion").text
    assert {"up", "g"} <= set(fresh.names)
    fresh.close()


def test_repl_through_pipe_input(folder):
    from prompt_toolkit.input import create_pipe_input
    from prompt_toolkit.output import DummyOutput

    from mscript.repl.app import run_repl

    outputs, pages = [], []

    def echo(out):
        outputs.append(out)
        if out.version is not None:  # the page is served at once, on 127.0.0.1 only
            url = session.viewer.url
            assert url.startswith("http://127.0.0.1:")
            version = json.loads(urllib.request.urlopen(url + "version", timeout=5).read())["version"]
            pages.append((version, urllib.request.urlopen(url, timeout=5).read().decode()))

    session = Session(robot="g1", three_d=False)
    with create_pipe_input() as inp:
        inp.send_text(UP + "\r")
        inp.send_text("play up\r")
        inp.send_text("behaviour greet:\r" "up\r" "wave_lef\r" "\r")  # an error: shown with a caret
        inp.send_text("behaviour greet:\r" "up\r" "hold 500ms\r" "up reversed\r" "\r")
        inp.send_text("play greet\r")
        inp.send_text(":save greeting.motion\r")
        inp.send_text(":quit\r")
        assert run_repl(session=session, input=inp, output=DummyOutput(), echo=echo, restore=False) == 0
    texts = [o.text for o in outputs]
    assert any("defined up: atomic action, left arm" in t for t in texts)
    errors = [o.text for o in outputs if o.error]
    assert errors and "error: unknown motion 'wave_lef'" in errors[0]
    assert "        wave_lef\n        ^~~~~~~~" in errors[0]
    assert any("defined greet: basic behaviour" in t for t in texts)
    assert [v for v, _ in pages] == [1, 2]
    assert "play up" in pages[0][1] and "play greet" in pages[1][1] and "<svg" in pages[1][1]
    assert outputs[-1].kind == "quit"
    saved = Path("greeting.motion").read_text()
    assert saved.startswith("robot g1\n") and "behaviour greet:\n    up\n    hold 500ms\n" in saved
    check = subprocess.run([sys.executable, "-m", "mscript", "check", "greeting.motion"],
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr
    assert (folder / "state" / "history").is_file()  # history across sessions


_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Z0-9]|\x1b[=>]|\r")


class _Pty:
    def __init__(self, cwd: Path, env: dict) -> None:
        self.master, slave = pty.openpty()
        self.proc = subprocess.Popen([sys.executable, "-m", "mscript.repl"], stdin=slave, stdout=slave,
                                     stderr=slave, cwd=cwd, env=env, close_fds=True, start_new_session=True)
        os.close(slave)
        self.seen = ""

    def expect(self, pattern: str, timeout: float = 40.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            plain = _ANSI.sub("", self.seen)
            if re.search(pattern, plain):
                return plain
            r, _, _ = select.select([self.master], [], [], 0.2)
            if r:
                try:
                    self.seen += os.read(self.master, 65536).decode("utf-8", "replace")
                except OSError:
                    break
        raise AssertionError(f"did not see {pattern!r}; saw:\n{_ANSI.sub('', self.seen)[-2000:]}")

    def send(self, text: str) -> None:
        os.write(self.master, text.encode())

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        os.close(self.master)


def test_killed_repl_is_restored(folder):
    env = dict(os.environ, MSCRIPT_STATE=str(folder / "state"), PROMPT_TOOLKIT_NO_CPR="1", TERM="xterm",
               MSCRIPT_VIEWER="summary", PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    first = _Pty(folder, env)
    try:
        first.expect("motion>")
        first.send(UP + "\r")
        first.expect("defined up")
        first.send("behaviour greet:\r" "up\r" "up reversed\r" "\r")
        first.expect("defined greet")
        first.proc.send_signal(signal.SIGKILL)  # killed mid-session: nothing saved
        first.proc.wait(timeout=10)
    finally:
        first.close()
    second = _Pty(folder, env)
    try:
        second.expect(r"restore previous session\? \[Y/n\]")
        second.send("\r")
        second.expect("restored 2 definitions: up, greet")
        second.send(":list\r")
        plain = second.expect(r"greet\s+basic behaviour\s+left arm\s+session")
        assert re.search(r"up\s+atomic action\s+left arm\s+session", plain)
        second.send(":quit\r")
        assert second.proc.wait(timeout=20) == 0
    finally:
        second.close()
