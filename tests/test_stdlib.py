"""Every script in stdlib_motions/ checks cleanly (later issues also run them)."""

from __future__ import annotations

import pytest

from conftest import REPO
from mscript import check_file

SCRIPTS = sorted((REPO / "stdlib_motions").glob("*.motion"))


def test_stdlib_has_the_standard_scripts() -> None:
    names = {p.stem for p in SCRIPTS}
    assert {"greeting", "handshake", "introduce", "welcome", "heart", "infinity", "boxing", "dance"} <= names


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.stem)
def test_stdlib_script_checks(path) -> None:
    checked = check_file(path)
    assert checked.plays, "a standard script plays something"
    assert not checked.warnings, [w.render() for w in checked.warnings]
    for (_, name), demo in checked.demo_files.items():
        assert demo.is_file() and demo.stat().st_size > 0, name
