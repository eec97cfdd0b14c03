"""Golden files: the formatter's canonical output and every error message.

Set MSCRIPT_UPDATE_GOLDEN=1 to rewrite the expected files after a deliberate
change, then review the diff.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from conftest import GOLDEN, REPO
from mscript import MscriptError, check_file, format_script, parse

UPDATE = os.environ.get("MSCRIPT_UPDATE_GOLDEN") == "1"

FMT_CASES = sorted((GOLDEN / "fmt").glob("*.motion"))
ERROR_CASES = sorted(p for p in (GOLDEN / "errors").glob("*.motion") if not p.stem.endswith("_b"))


def _compare(actual: str, expected_path: Path) -> None:
    if UPDATE:
        expected_path.write_text(actual, encoding="utf-8")
    assert expected_path.is_file(), f"no golden file {expected_path}; run with MSCRIPT_UPDATE_GOLDEN=1"
    assert actual == expected_path.read_text(encoding="utf-8")


@pytest.mark.parametrize("case", FMT_CASES, ids=lambda p: p.stem)
def test_formatter_golden(case: Path) -> None:
    out = format_script(parse(case.read_text(encoding="utf-8"), case.name))
    _compare(out, case.with_suffix(".fmt"))
    # idempotent, and the AST survives the round trip
    assert format_script(parse(out, case.name)) == out
    assert parse(out, "x") == parse(case.read_text(encoding="utf-8"), "y")


def test_canonical_file_is_unchanged() -> None:
    case = GOLDEN / "fmt" / "canonical.motion"
    text = case.read_text(encoding="utf-8")
    assert format_script(parse(text, case.name)) == text


def _render_check(case: Path, monkeypatch) -> str:
    monkeypatch.chdir(case.parent)
    monkeypatch.delenv("MSCRIPT_PATH", raising=False)
    try:
        checked = check_file(case.name)
    except MscriptError as exc:
        text = exc.render()
    else:
        text = "\n".join(w.render() for w in checked.warnings) + "\nok"
    return text.replace(str(REPO), "<mscript>") + "\n"


@pytest.mark.parametrize("case", ERROR_CASES, ids=lambda p: p.stem)
def test_error_golden(case: Path, monkeypatch) -> None:
    _compare(_render_check(case, monkeypatch), case.with_suffix(".err"))


def test_every_error_case_reports_an_error_or_warning(monkeypatch) -> None:
    for case in ERROR_CASES:
        text = _render_check(case, monkeypatch)
        assert ": error: " in text or ": warning: " in text, case.name
