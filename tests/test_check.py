"""The checker: resolution, search order, and what each check catches."""

from __future__ import annotations

from pathlib import Path

import pytest

from mscript import CheckContext, MscriptError, ScriptError, check_file, check_text, parse
from mscript.resources import library_dir, stdlib_dir
from mscript.syntax import ast as A


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def errors_of(path: Path, ctx: CheckContext | None = None) -> list[str]:
    with pytest.raises(ScriptError) as info:
        check_file(path, ctx)
    return [d.message for d in info.value.errors]


@pytest.fixture
def demo_dir(tmp_path: Path) -> Path:
    (tmp_path / "demos").mkdir()
    for n in ("wave", "raise"):
        (tmp_path / "demos" / f"{n}.bvh").write_text("")
    return tmp_path


def test_clean_script_checks(demo_dir: Path) -> None:
    p = write(demo_dir, "a.motion", 'robot g1\naction wave from "demos/wave.bvh" using left arm\nplay wave mirror\n')
    checked = check_file(p)
    assert checked.robot.name == "g1"
    d = checked.definitions["wave"]
    assert d.kind == "action" and d.limbs == {"left_arm"}
    assert d.demo == demo_dir / "demos" / "wave.bvh"
    assert [pl.motion.name.name for pl in checked.plays] == ["wave"]


def test_errors_are_all_reported_in_source_order(demo_dir: Path) -> None:
    p = write(demo_dir, "a.motion", "robot g1\nplay b\nplay a\nplay c speed 0\n")
    with pytest.raises(ScriptError) as info:
        check_file(p)
    lines = [d.span.line for d in info.value.errors]
    assert lines == sorted(lines) and len(lines) == 4


def test_use_search_order_script_folder_first(tmp_path: Path, monkeypatch) -> None:
    lib = tmp_path / "lib"
    write(lib, "gest.motion", 'action from_lib from "x.bvh"\n')
    (lib / "x.bvh").write_text("")
    main = tmp_path / "proj"
    write(main, "gest.motion", 'action local_one from "x.bvh"\n')
    (main / "x.bvh").write_text("")
    p = write(main, "m.motion", 'use "gest.motion"\nplay local_one\n')
    ctx = CheckContext(mscript_path=str(lib))
    assert "local_one" in check_file(p, ctx).definitions
    # only in MSCRIPT_PATH: found there
    (main / "gest.motion").unlink()
    p = write(main, "m.motion", 'use "gest.motion"\nplay from_lib\n')
    checked = check_file(p, ctx)
    assert checked.definitions["from_lib"].demo == lib / "x.bvh"
    # and through the environment variable
    monkeypatch.setenv("MSCRIPT_PATH", str(lib))
    assert "from_lib" in check_file(p).definitions


def test_use_finds_the_bundled_stdlib(tmp_path: Path) -> None:
    assert (stdlib_dir() / "welcome.motion").is_file()
    p = write(tmp_path, "m.motion", 'robot g1\nuse "stdlib/welcome.motion"\nplay welcome\n')
    checked = check_file(p)
    assert checked.definitions["wave_left"].demo == library_dir() / "demos" / "wave.bvh"


def test_import_not_found_lists_tried_paths(tmp_path: Path) -> None:
    p = write(tmp_path, "m.motion", 'use "nothere.motion"\n')
    (msg,) = errors_of(p)
    assert str(tmp_path / "nothere.motion") in msg and str(stdlib_dir()) in msg


def test_import_cycle_is_named(tmp_path: Path) -> None:
    write(tmp_path, "a.motion", 'use "b.motion"\n')
    write(tmp_path, "b.motion", 'use "c.motion"\n')
    write(tmp_path, "c.motion", 'use "a.motion"\n')
    msgs = errors_of(tmp_path / "a.motion")
    assert any("a.motion -> b.motion -> c.motion -> a.motion" in m for m in msgs), msgs


def test_diamond_import_is_not_a_duplicate(demo_dir: Path) -> None:
    write(demo_dir, "base.motion", 'action wave from "demos/wave.bvh"\n')
    write(demo_dir, "l.motion", 'use "base.motion"\n')
    write(demo_dir, "r.motion", 'use "base.motion"\n')
    p = write(demo_dir, "m.motion", 'use "l.motion"\nuse "r.motion"\nplay wave\n')
    assert "wave" in check_file(p).definitions


def test_duplicate_points_at_both(demo_dir: Path) -> None:
    p = write(demo_dir, "m.motion", 'action wave from "demos/wave.bvh"\naction wave from "demos/raise.bvh"\n')
    with pytest.raises(ScriptError) as info:
        check_file(p)
    (d,) = info.value.errors
    assert d.span.line == 2 and d.notes[0][1].line == 1


@pytest.mark.parametrize("typo,expect", [("wav", "wave"), ("raize", "raise"), ("Wave", None)])
def test_did_you_mean(demo_dir: Path, typo: str, expect: str | None) -> None:
    text = f'action wave from "demos/wave.bvh"\naction raise from "demos/raise.bvh"\nplay {typo.lower()}\n'
    p = write(demo_dir, "m.motion", text)
    if typo != typo.lower():
        return
    with pytest.raises(ScriptError) as info:
        check_file(p)
    assert info.value.errors[0].hint == f"did you mean '{expect}'?"


def test_self_containment_direct_and_indirect(demo_dir: Path) -> None:
    p = write(demo_dir, "m.motion", "behaviour a:\n    a\nbehaviour b:\n    c\nscenario c:\n    b\naction d = d mirror\n")
    msgs = errors_of(p)
    assert any("'a' contains itself: a -> a" in m for m in msgs)
    assert any("b -> c -> b" in m for m in msgs)
    assert any("'d' contains itself" in m for m in msgs)


@pytest.mark.parametrize("step,needle", [
    ("wave rotate 30", "needs a unit: an angle"),
    ("wave rotate 30s", "wrong unit: expected an angle"),
    ("hold 2", "needs a unit: a time"),
    ("wave lasting 3deg", "wrong unit: expected a time"),
    ("wave speed 2s", "expected a speed factor in a plain number or a percentage"),
    ("wave scale 0", "scale factor must be more than zero"),
    ("wave scale -1", "scale factor must be more than zero"),
    ("wave speed 0%", "speed factor must be more than zero"),
    ("wave repeat 0", "repeat needs 1 or more"),
    ("wave repeat 2.5", "whole number"),
    ("hold 0ms", "a hold must be more than zero"),
    ("wave lasting 0s", "a duration must be more than zero"),
    ("wave rotate 10deg about q", "unknown axis 'q'"),
    ("hold 3sec", "unknown unit 'sec'"),
])
def test_units_and_ranges(demo_dir: Path, step: str, needle: str) -> None:
    p = write(demo_dir, "m.motion", f'action wave from "demos/wave.bvh"\nbehaviour b:\n    {step}\n')
    msgs = errors_of(p)
    assert any(needle in m for m in msgs), msgs


@pytest.mark.parametrize("item,needle", [
    ("vigilance 0", "vigilance must be in (0, 1]"),
    ("vigilance 1.01", "vigilance must be in (0, 1]"),
    ("vigilance 75%", None),
    ("vigilance 1", None),
    ("seed 1.5", "whole number"),
    ("seed 3", None),
])
def test_stochastic_values(demo_dir: Path, item: str, needle: str | None) -> None:
    p = write(demo_dir, "m.motion", f'stochastic s for 20s:\n    learn from "demos/wave.bvh"\n    {item}\n')
    if needle is None:
        check_file(p)
    else:
        assert any(needle in m for m in errors_of(p))


def test_trim_end_after_start(demo_dir: Path) -> None:
    p = write(demo_dir, "m.motion", 'action w from "demos/wave.bvh" trim 2s..2000ms\n')
    assert any("not after its start" in m for m in errors_of(p))
    p = write(demo_dir, "m.motion", 'action w from "demos/wave.bvh" trim 500ms..2s\n')
    check_file(p)


def test_together_limbs(demo_dir: Path) -> None:
    base = ('action wl from "demos/wave.bvh" using left arm\n'
            'action both from "demos/raise.bvh" using both arms\n'
            'behaviour twin = \n')
    ok = write(demo_dir, "ok.motion", base.replace("behaviour twin = \n", "behaviour b:\n    together:\n        wl\n        wl mirror\n"))
    assert check_file(ok).definitions["b"].limbs == {"left_arm", "right_arm"}
    bad = write(demo_dir, "bad.motion", base.replace("behaviour twin = \n", "behaviour b:\n    together:\n        wl\n        both\n"))
    (msg,) = errors_of(bad)
    assert msg == "'wl' and 'both' both drive the left arm"
    # limbs flow through aliases and behaviours, and mirror swaps them
    via = write(demo_dir, "via.motion", base.replace("behaviour twin = \n",
                "action wr = wl mirror\nbehaviour g:\n    wr\nbehaviour b:\n    together:\n        g\n        wl mirror\n"))
    (msg,) = errors_of(via)
    assert "both drive the right arm" in msg


def test_unknown_robot_lists_known(tmp_path: Path) -> None:
    p = write(tmp_path, "m.motion", "robot g2\n")
    with pytest.raises(ScriptError) as info:
        check_file(p)
    d = info.value.errors[0]
    for name in ("g1", "talos", "romeo", "icub"):
        assert name in d.message
    assert d.hint == "did you mean 'g1'?"


def test_urdf_robot_files_must_exist(tmp_path: Path) -> None:
    p = write(tmp_path, "m.motion", 'robot "arm.urdf" profile "arm.toml"\n')
    msgs = errors_of(p)
    assert any("URDF file 'arm.urdf' not found" in m for m in msgs)
    assert any("robot profile 'arm.toml' not found" in m for m in msgs)
    (tmp_path / "arm.urdf").write_text("<robot/>")
    (tmp_path / "arm.toml").write_text("")
    assert check_file(p).robot.urdf == tmp_path / "arm.urdf"


def test_demo_not_found_lists_paths_and_suggests(demo_dir: Path) -> None:
    p = write(demo_dir, "m.motion", 'action w from "demos/wav.bvh"\n')
    with pytest.raises(ScriptError) as info:
        check_file(p)
    d = info.value.errors[0]
    assert str(demo_dir / "demos" / "wav.bvh") in d.message
    assert str(library_dir() / "demos" / "wav.bvh") in d.message
    assert d.hint == "did you mean 'demos/wave.bvh'?"


def test_keywords_are_reserved() -> None:
    for kw in ("mirror", "robot", "play"):
        with pytest.raises(ScriptError, match="is a keyword"):
            parse(f'action {kw} from "x.bvh"\n')


def test_both_spellings_of_behaviour() -> None:
    a = parse("behaviour b:\n    x\n")
    b = parse("behavior b:\n    x\n")
    assert a == b and isinstance(a.statements[0], A.Behaviour)


def test_spans_point_at_the_node() -> None:
    s = parse('robot g1\naction w from "d.bvh" using left arm rotate 30deg\n', "f.motion")
    act = s.statements[1]
    assert (act.name.span.line, act.name.span.column, act.name.span.end_column) == (2, 8, 9)
    rot = act.transforms[0]
    assert (rot.span.column, rot.angle.span.column, rot.angle.span.end_column) == (38, 45, 50)
    assert act.span.end_line == 2


def test_check_text_without_a_file(tmp_path: Path) -> None:
    with pytest.raises(MscriptError) as info:
        check_text("play nothing\n", str(tmp_path / "x.motion"))
    assert "unknown motion 'nothing'" in info.value.render()
