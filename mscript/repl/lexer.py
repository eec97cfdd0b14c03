"""Syntax highlighting and completion for the REPL (prompt_toolkit).

:func:`tokens` splits a line into ``(kind, text)`` by the token shapes of
the language (keywords from :data:`mscript.syntax.ast.KEYWORDS`, names,
numbers with their units, strings, comments, ``:commands``); the
prompt_toolkit :class:`MotionLexer` and :class:`MotionCompleter` sit on it.
"""

from __future__ import annotations

import re
from typing import Callable, Iterable

from mscript.syntax.ast import KEYWORDS

__all__ = ["tokens", "MotionLexer", "MotionCompleter", "STYLE"]

_TOKEN = re.compile(r"""
    (?P<comment>\#.*)
  | (?P<string>"[^"\n]*"?)
  | (?P<number>[-+]?\d+(?:\.\d+)?(?:ms|s|deg|rad|Hz|%)?)
  | (?P<command>(?<![\w:]):[a-z]+)
  | (?P<word>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<space>\s+)
  | (?P<other>\.\.|.)
""", re.X)

#: prompt_toolkit styles of the token kinds.
STYLE = {
    "keyword": "bold #005fd7",
    "name": "#000000",
    "known": "#008700",
    "number": "#af5f00",
    "string": "#af0087",
    "comment": "italic #808080",
    "command": "bold #5f00af",
    "error": "#d70000",
    "info": "#5f5f5f",
}


def tokens(line: str, known: Iterable[str] = ()) -> list[tuple[str, str]]:
    """``(kind, text)`` pieces of ``line``; kinds: keyword, known (a defined
    name), name, number, string, comment, command, space, other."""
    known = set(known)
    out = []
    for m in _TOKEN.finditer(line):
        kind = m.lastgroup
        text = m.group()
        if kind == "word":
            kind = "keyword" if text in KEYWORDS else ("known" if text in known else "name")
        out.append((kind, text))
    return out


try:
    from prompt_toolkit.completion import Completer, Completion, PathCompleter
    from prompt_toolkit.document import Document
    from prompt_toolkit.lexers import Lexer
except ImportError:  # pragma: no cover - prompt_toolkit is a dependency
    Lexer = Completer = object  # type: ignore[misc,assignment]


class MotionLexer(Lexer):  # type: ignore[misc]
    """Highlights ``.motion`` input; ``known()`` gives the defined names."""

    def __init__(self, known: Callable[[], Iterable[str]] = tuple) -> None:
        self.known = known

    def lex_document(self, document):
        lines = document.lines
        known = set(self.known())

        def line(i: int):
            return [(f"class:{k}" if k not in ("space", "other") else "", t)
                    for k, t in tokens(lines[i], known)]

        return line


class MotionCompleter(Completer):  # type: ignore[misc]
    """Completes keywords, defined names, commands, robots and file paths."""

    def __init__(self, names: Callable[[], Iterable[str]], commands: Iterable[str],
                 robots: Callable[[], Iterable[str]] = tuple) -> None:
        self.names = names
        self.commands = list(commands)
        self.robots = robots
        self._paths = PathCompleter(expanduser=True)

    def get_completions(self, document, complete_event):
        before = document.text_before_cursor
        line = before.split("\n")[-1]
        stripped = line.lstrip()
        if stripped.startswith(":"):
            parts = stripped.split()
            if len(parts) <= 1 and not stripped.endswith(" "):
                for c in self.commands:
                    if c.startswith(stripped):
                        yield Completion(c, -len(stripped))
                return
            cmd = parts[0]
            if cmd == ":robot":
                word = "" if stripped.endswith(" ") else parts[-1]
                for r in self.robots():
                    if r.startswith(word):
                        yield Completion(r, -len(word))
                return
            if cmd in (":save", ":load") or (cmd == ":export" and len(parts) + stripped.endswith(" ") > 2):
                word = "" if stripped.endswith(" ") else parts[-1]
                yield from self._paths.get_completions(Document(word, len(word)), complete_event)
                return
            if cmd in (":show", ":export"):
                word = "" if stripped.endswith(" ") else parts[-1]
                for n in sorted(self.names()):
                    if n.startswith(word):
                        yield Completion(n, -len(word))
            return
        if line.count('"') % 2 == 1:  # inside a file name
            word = line[line.rfind('"') + 1:]
            yield from self._paths.get_completions(Document(word, len(word)), complete_event)
            return
        m = re.search(r"[A-Za-z_][A-Za-z0-9_]*$", line)
        word = m.group() if m else ""
        if not word and not complete_event.completion_requested:
            return
        seen = set()
        for cand in sorted(self.names()) + sorted(KEYWORDS):
            if cand.startswith(word) and cand != word and cand not in seen:
                seen.add(cand)
                yield Completion(cand, -len(word),
                                 display_meta="keyword" if cand in KEYWORDS else "motion")
