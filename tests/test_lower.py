"""Lowering to MotionIR: edits pushed down to clips, limbs swapped by mirror."""

from __future__ import annotations

import math
from pathlib import Path

from mscript import check_text
from mscript.semantics import lower as L

SCRIPT = """robot g1
action wl from "demos/wave.bvh" using left arm trim 1s..3.5s
action up from "demos/raise_left.bvh" using left arm
behaviour greet:
    up
    wl repeat 2
    hold 1s
    up reversed
scenario s:
    greet rotate 20deg mirror
    greet speed 50% lasting 4s
play s
"""


def clips(ir) -> list[L.Clip]:
    if isinstance(ir, L.Clip):
        return [ir]
    if isinstance(ir, (L.Sequence, L.Together)):
        return [c for i in ir.items for c in clips(i)]
    if isinstance(ir, (L.Retime, L.Repeat)):
        return clips(ir.child)
    return []


def test_edits_reach_every_clip_and_mirror_swaps_limbs(tmp_path: Path) -> None:
    checked = check_text(SCRIPT, str(tmp_path / "x.motion"))
    ir = L.lower_script(checked)
    (play,) = ir.items
    scenario = play.items[0]
    first, second = scenario.items
    edited = clips(first)
    assert len(edited) == 3
    for c in edited:
        assert [e.kind for e in c.edits] == ["rotate", "mirror"]
        assert math.isclose(c.edits[0].value, math.radians(20))
        assert c.limbs == {"right_arm"}
    for c in clips(second):
        assert c.edits == () and c.limbs == {"left_arm"}
    assert clips(first)[1].trim == (1.0, 3.5)


def test_time_edits_stay_as_nodes(tmp_path: Path) -> None:
    checked = check_text(SCRIPT, str(tmp_path / "x.motion"))
    second = L.lower_script(checked).items[0].items[0].items[1]
    assert isinstance(second, L.Sequence) and second.label == "greet speed 50% lasting 4s"
    lasting = second.items[0]
    assert isinstance(lasting, L.Retime) and lasting.kind == "lasting" and lasting.value == 4.0
    speed = lasting.child
    assert speed.kind == "speed" and speed.value == 0.5


def test_references_carry_their_use_site(tmp_path: Path) -> None:
    checked = check_text(SCRIPT, str(tmp_path / "x.motion"))
    greet = L.lower_name(checked, "greet")
    wave_ref = greet.items[1]
    assert wave_ref.label == "wl repeat 2" and wave_ref.span.line == 6
    assert isinstance(wave_ref.items[0], L.Repeat) and wave_ref.items[0].count == 2
    hold = greet.items[2]
    assert isinstance(hold, L.Hold) and hold.seconds == 1.0
