"""Errors and warnings that a user can cause, and how they are shown.

Every error a user can cause is an :class:`MscriptError` (or a subclass). It
carries a :class:`Span` where one is known, a message that says what was
expected, and an optional hint (``did you mean 'wave_left'?``).  ``render()``
gives the text the command line prints::

    welcome.motion:4:24: error: unknown action 'wave_lef'
        wave_lef repeat 2
        ^~~~~~~~
    hint: did you mean 'wave_left'?
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

__all__ = [
    "Span",
    "Diagnostic",
    "MscriptError",
    "ScriptError",
    "DemoError",
    "RobotError",
    "suggest",
    "did_you_mean",
]


@dataclass(frozen=True, order=True)
class Span:
    """A place in a source file.

    ``line`` and ``column`` are 1-based; ``end_line``/``end_column`` point one
    past the last character (exclusive end), so a one-character span at
    column 5 has ``end_column == 6``.
    """

    file: str
    line: int
    column: int
    end_line: int
    end_column: int

    @classmethod
    def point(cls, file: str, line: int, column: int, length: int = 1) -> "Span":
        return cls(file, line, column, line, column + max(length, 1))

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


_SOURCE_CACHE: dict[str, list[str]] = {}


def register_source(file: str, text: str) -> None:
    """Remember the text of ``file`` so diagnostics can quote it.

    The parser registers every text it reads; a diagnostic for a file that
    was never registered reads it from disk when rendered.
    """
    _SOURCE_CACHE[file] = text.splitlines()


def _source_line(file: str, line: int) -> str | None:
    lines = _SOURCE_CACHE.get(file)
    if lines is None:
        try:
            lines = Path(file).read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return None
        _SOURCE_CACHE[file] = lines
    if 1 <= line <= len(lines):
        return lines[line - 1]
    if line == len(lines) + 1:
        return ""
    return None


@dataclass(frozen=True)
class Diagnostic:
    """One error or warning: where, what, and how to fix it."""

    message: str
    span: Span | None = None
    hint: str | None = None
    severity: str = "error"  # "error" or "warning"
    notes: tuple[tuple[str, Span], ...] = field(default=())

    def render(self) -> str:
        """``path:line:col: error: message``, the line, a caret range, hints."""
        out: list[str] = []
        if self.span is None:
            out.append(f"{self.severity}: {self.message}")
        else:
            out.append(f"{self.span}: {self.severity}: {self.message}")
            out.extend(_quote(self.span))
        for note, span in self.notes:
            out.append(f"{span}: note: {note}")
            out.extend(_quote(span))
        if self.hint:
            out.append(f"hint: {self.hint}")
        return "\n".join(out)


def _quote(span: Span) -> list[str]:
    text = _source_line(span.file, span.line)
    if text is None:
        return []
    text = text.replace("\t", " ")
    start = max(span.column - 1, 0)
    if span.end_line == span.line:
        width = max(span.end_column - span.column, 1)
    else:
        width = max(len(text) - start, 1)
    width = min(width, max(len(text) - start, 1))
    marker = "^" + "~" * (width - 1)
    return ["    " + text, "    " + " " * start + marker]


class MscriptError(Exception):
    """The base of every error a user can cause.

    ``diagnostics`` holds one or more :class:`Diagnostic`, in source order;
    ``span`` is the first one's span.
    """

    def __init__(
        self,
        message: str | None = None,
        span: Span | None = None,
        hint: str | None = None,
        *,
        diagnostics: Sequence[Diagnostic] | None = None,
    ) -> None:
        if diagnostics:
            self.diagnostics = tuple(diagnostics)
        else:
            self.diagnostics = (Diagnostic(message or "error", span, hint),)
        first = self.diagnostics[0]
        self.message = first.message
        self.span = first.span
        self.hint = first.hint
        super().__init__(first.message if len(self.diagnostics) == 1 else
                         f"{first.message} (and {len(self.diagnostics) - 1} more)")

    @property
    def errors(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.severity == "error")

    def render(self) -> str:
        return "\n".join(d.render() for d in self.diagnostics)


class ScriptError(MscriptError):
    """An error in a ``.motion`` script: syntax, names, units, values."""


class DemoError(MscriptError):
    """A demonstration file that cannot be read."""


class RobotError(MscriptError):
    """A robot, profile or URDF that cannot be loaded or does not fit."""


def _distance(a: str, b: str) -> int:
    """Levenshtein distance (small strings only)."""
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1]


def suggest(name: str, candidates: Iterable[str], strict: bool = False) -> str | None:
    """The candidate closest to ``name``, or None when nothing is close.

    Close means an edit distance of at most a third of the name's length
    (at least 1), or (unless ``strict``) difflib's similarity of 0.6 or more.
    """
    cands = sorted(set(candidates))
    if not cands or len(name) > 200:
        return None
    lowered = {c.lower(): c for c in cands}
    if name.lower() in lowered and lowered[name.lower()] != name:
        return lowered[name.lower()]
    scored = sorted((_distance(name.lower(), c.lower()), c) for c in cands if len(c) < 200)
    if scored and scored[0][0] <= max(1, len(name) // 3):
        return scored[0][1]
    if strict:
        return None
    match = difflib.get_close_matches(name, cands, n=1, cutoff=0.6)
    return match[0] if match else None


def did_you_mean(name: str, candidates: Iterable[str]) -> str | None:
    """A ``did you mean 'x'?`` hint, or None."""
    best = suggest(name, candidates)
    return f"did you mean '{best}'?" if best else None
