"""Reading a demo file's text and pointing at places in it.

Every reader starts here: :func:`read_text` turns a path into text and its
lines, or a :class:`~mscript.errors.DemoError` that names the file and the
place (empty file, binary garbage, bytes that are not UTF-8).  Line numbers
are those of ``str.splitlines()`` — the same split that
:func:`mscript.errors.register_source` uses to quote a line under an error —
so CRLF, CR and mixed line endings all count as one line break.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mscript.errors import DemoError, Span, register_source

__all__ = ["SourceText", "read_text", "span_at", "span_of_line", "offset_to_line_col"]


@dataclass(frozen=True, eq=False)
class SourceText:
    """The text of one demo file.

    Attributes:
        file: the path as given (used in every span).
        text: the decoded text.
        lines: ``text.splitlines()``; ``lines[i]`` is line ``i + 1``.
    """

    file: str
    text: str
    lines: list[str]


def offset_to_line_col(data: bytes, offset: int) -> tuple[int, int]:
    """1-based (line, column) of byte ``offset`` in ``data`` (columns in bytes)."""
    head = data[:offset]
    # Count line breaks the way splitlines does for the common ones.
    normalized = head.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    line = normalized.count(b"\n") + 1
    last = max(head.rfind(b"\n"), head.rfind(b"\r"))
    return line, offset - last


def read_text(path: str | Path, *, what: str = "demo file") -> SourceText:
    """Read ``path`` as UTF-8 text.

    Raises:
        DemoError: the file cannot be read, is empty, holds NUL bytes
            (binary data), or is not valid UTF-8; the span points at the
            first offending byte.
    """
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except IsADirectoryError:
        raise DemoError(f"cannot read {what} '{file}': it is a directory") from None
    except OSError as exc:
        raise DemoError(f"cannot read {what} '{file}': {exc.strerror or exc}") from None
    if not data.strip():
        raise DemoError(f"{what} '{file}' is empty", Span.point(file, 1, 1),
                        "expected the file's header on the first line")
    nul = data.find(b"\x00")
    if nul >= 0:
        register_source(file, data.decode("utf-8", errors="replace").replace("\x00", " "))
        line, col = offset_to_line_col(data, nul)
        raise DemoError(f"{what} '{file}' holds binary data (a NUL byte at byte offset {nul})",
                        Span.point(file, line, col), "expected a text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        register_source(file, data.decode("utf-8", errors="replace"))
        line, col = offset_to_line_col(data, exc.start)
        raise DemoError(
            f"{what} '{file}' is not UTF-8 text: byte 0x{data[exc.start]:02x} at byte offset "
            f"{exc.start} ({exc.reason})",
            Span.point(file, line, col),
            "expected plain ASCII/UTF-8 text; re-export the file or convert its encoding",
        ) from None
    if text.startswith("\ufeff"):
        text = text[1:]
    register_source(file, text)
    return SourceText(file, text, text.splitlines())


def span_at(src: SourceText | str, line: int, column: int = 1, length: int = 1) -> Span:
    """A span of ``length`` characters at 1-based ``line``/``column``."""
    file = src.file if isinstance(src, SourceText) else src
    return Span.point(file, line, column, length)


def span_of_line(src: SourceText, line: int) -> Span:
    """A span covering the non-blank part of 1-based ``line`` (or its start)."""
    if 1 <= line <= len(src.lines):
        text = src.lines[line - 1]
        stripped = text.lstrip()
        col = len(text) - len(stripped) + 1
        return Span.point(src.file, line, col, max(len(stripped.rstrip()), 1))
    return Span.point(src.file, max(line, 1), 1)
