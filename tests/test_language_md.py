"""Every example script of LANGUAGE.md parses, round-trips and checks."""

from __future__ import annotations

import pytest

from conftest import language_md_scripts
from mscript import MscriptError, check_text, format_script, parse

SCRIPTS = language_md_scripts()


def test_found_the_examples() -> None:
    names = [n for n, _ in SCRIPTS]
    assert {"welcome.motion", "boxing.motion", "mirror_wave.motion", "dance.motion"} <= set(names)


@pytest.mark.parametrize("name,text", SCRIPTS, ids=[n for n, _ in SCRIPTS])
def test_parses_and_round_trips(name: str, text: str) -> None:
    ast = parse(text, name)
    assert ast.statements
    out = format_script(ast)
    assert parse(out, name) == ast
    assert format_script(parse(out, name)) == out


@pytest.mark.parametrize("name,text", SCRIPTS, ids=[n for n, _ in SCRIPTS])
def test_checks(name: str, text: str, tmp_path) -> None:
    # placed in an empty folder: imports and demos come from the bundled
    # stdlib_motions/ and library/demos/
    checked = check_text(text, str(tmp_path / name))
    assert checked.plays
    assert checked.robot is not None
