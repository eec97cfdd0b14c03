"""The complete example of docs/embedding.md runs (with a small cycle count)."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "embedding.md"


def test_embedding_example_runs(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    assert len(blocks) == 1, "docs/embedding.md has one complete example"
    code, n = re.subn(r"^MAX_CYCLES = \d+", "MAX_CYCLES = 300", blocks[0], flags=re.M)
    assert n == 1
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__main__"}
    exec(compile(code, str(DOC), "exec"), namespace)
    out = capsys.readouterr().out
    assert "defined: ['greet', 'up']" in out
    assert "300 cycles streamed; done: True" in out
    player = namespace["player"]
    assert player.phase == "hold"
    # it went to the standing posture, retargeted mid-motion
    assert abs(namespace["q"][-1] - namespace["standing"]).max() < 1e-9
    speed = abs(namespace["v"]) / player.limits.v_max
    assert speed.max() <= 1 + 1e-6
