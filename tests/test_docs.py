"""Every example in docs/language.md parses; the docs mention every keyword."""

from __future__ import annotations

import re

from conftest import REPO
from mscript import parse
from mscript.syntax.ast import KEYWORDS

DOC = (REPO / "docs" / "language.md").read_text(encoding="utf-8")
EXAMPLES = re.findall(r"```motion\n(.*?)```", DOC, re.S)


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 10


def test_every_example_parses() -> None:
    for i, text in enumerate(EXAMPLES):
        parse(text, f"docs/language.md example {i + 1}")


def test_every_keyword_is_documented() -> None:
    for kw in KEYWORDS:
        assert re.search(rf"\b{kw}\b", DOC), kw


def test_every_keyword_is_used_in_an_example() -> None:
    used = set(re.findall(r"[a-z_]+", "\n".join(EXAMPLES)))
    assert KEYWORDS <= used, sorted(KEYWORDS - used)
