"""Fuzzing the front end: whatever the text, only MscriptError comes out.

Random text, and random deletions, insertions and swaps of tokens in valid
scripts, go through parse, format and the full checker. Each input must
finish well within a second (hypothesis' deadline).
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import REPO, language_md_scripts
from mscript import MscriptError, check_text, format_script, parse

SEEDS = [t for _, t in language_md_scripts()] + [
    p.read_text(encoding="utf-8") for p in sorted((REPO / "stdlib_motions").glob("*.motion"))
] + [(REPO / "tests" / "golden" / "fmt" / "messy.motion").read_text(encoding="utf-8")]

_TOKEN = re.compile(r'"[^"\n]*"|#[^\n]*|\n[ \t]*|[A-Za-z_][A-Za-z0-9_]*|[+-]?\d+(?:\.\d+)?[A-Za-z%]*|\.\.|\S')
VOCAB = sorted({t for s in SEEDS for t in _TOKEN.findall(s)}) + [
    "\t", "\n\t", "\n        ", ":", "=", ",", "..", '"', "#", "\\\n", "-", "1e9", "9" * 400,
    "0", "0s", "-1deg", "nan", "inf", "é", "\x00", "\r\n", "behaviour", "together", "  ",
]

WORKDIR = Path(tempfile.mkdtemp(prefix="mscript-fuzz-"))
FUZZ = settings(max_examples=150, deadline=1000, suppress_health_check=[HealthCheck.too_slow])


def exercise(text: str) -> None:
    try:
        ast = parse(text, "fuzz.motion")
    except MscriptError as exc:
        assert exc.render()
        return
    out = format_script(ast)
    again = parse(out, "fuzz.motion")
    assert again == ast  # parse(print(ast)) == ast
    assert format_script(again) == out  # formatting is idempotent
    try:
        check_text(text, str(WORKDIR / "fuzz.motion"))
    except MscriptError as exc:
        assert exc.render()


@FUZZ
@given(st.text(max_size=300))
def test_random_text(text: str) -> None:
    exercise(text)


def join(pieces: list[str]) -> str:
    """Tokens back to text: one space between tokens, none after a newline."""
    out: list[str] = []
    for piece in pieces:
        if out and not out[-1].startswith("\n") and not piece.startswith("\n"):
            out.append(" ")
        out.append(piece)
    return "".join(out)


@FUZZ
@given(st.lists(st.sampled_from(VOCAB), max_size=60).map(join))
def test_random_token_soup(text: str) -> None:
    exercise(text)


@st.composite
def mutated(draw) -> str:
    tokens = _TOKEN.findall(draw(st.sampled_from(SEEDS)))
    # keep the whitespace between tokens: rebuild from a list of pieces
    pieces = list(tokens)
    for _ in range(draw(st.integers(1, 4))):
        if not pieces:
            break
        op = draw(st.sampled_from(["delete", "insert", "swap", "duplicate"]))
        i = draw(st.integers(0, len(pieces) - 1))
        if op == "delete":
            del pieces[i]
        elif op == "insert":
            pieces.insert(i, draw(st.sampled_from(VOCAB)))
        elif op == "swap":
            j = draw(st.integers(0, len(pieces) - 1))
            pieces[i], pieces[j] = pieces[j], pieces[i]
        else:
            pieces.insert(i, pieces[i])
    return join(pieces)


@FUZZ
@given(mutated())
def test_token_mutations_of_valid_scripts(text: str) -> None:
    exercise(text)


def test_the_seeds_themselves_are_valid() -> None:
    for s in SEEDS:
        parse(s, "seed.motion")
    # the token join used above keeps a valid script valid
    for s in SEEDS:
        joined = join(_TOKEN.findall(s))
        assert parse(joined, "x") == parse(s, "y")
