"""A comma-separated table of numbers with a named header, with positions.

Shared by the CSV readers.  Rows are parsed all at once (numpy), and only
when something is wrong is the offending cell located for the error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mscript.errors import DemoError

from ._source import SourceText, span_at, span_of_line

__all__ = ["Table", "parse_table"]


@dataclass(frozen=True, eq=False)
class Table:
    """Attributes:
        columns: header names, stripped.
        values: ``(n_rows, n_columns)`` float64, all finite.
        header_line: 1-based line of the header.
        row_lines: 1-based line of each row.
    """

    columns: tuple[str, ...]
    values: np.ndarray
    header_line: int
    row_lines: tuple[int, ...]

    def col(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]


def _cell_span(src: SourceText, line: int, k: int):
    text = src.lines[line - 1]
    start = 0
    for _ in range(k):
        start = text.index(",", start) + 1
    end = text.find(",", start)
    end = len(text) if end < 0 else end
    cell = text[start:end]
    lead = len(cell) - len(cell.lstrip())
    return span_at(src, line, start + lead + 1, max(len(cell.strip()), 1)), cell.strip()


def parse_table(src: SourceText, header_line: int, what: str) -> Table:
    """Parse the header at ``header_line`` (1-based) and every later non-blank,
    non-``#`` line as a row of numbers.

    Raises:
        DemoError: duplicate or empty column names, rows with the wrong number
            of cells, cells that are not finite numbers, no rows at all.
    """
    header = [c.strip() for c in src.lines[header_line - 1].split(",")]
    for k, name in enumerate(header):
        if not name:
            raise DemoError(f"column {k + 1} of the {what} header has no name", _cell_span(src, header_line, k)[0])
        if header.index(name) != k:
            raise DemoError(f"column '{name}' appears twice in the {what} header", _cell_span(src, header_line, k)[0])
    rows: list[list[str]] = []
    lines: list[int] = []
    for n in range(header_line, len(src.lines)):
        text = src.lines[n]
        s = text.strip()
        if not s or s.startswith("#"):
            continue
        cells = s.split(",")
        if cells[-1] == "" and len(cells) == len(header) + 1:
            cells = cells[:-1]  # a trailing comma
        if len(cells) != len(header):
            raise DemoError(
                f"row {len(rows) + 1} has {len(cells)} values, expected {len(header)} (one per header column)"
                + (" — the file may be truncated" if n == len(src.lines) - 1 and len(cells) < len(header) else ""),
                span_of_line(src, n + 1))
        rows.append(cells)
        lines.append(n + 1)
    if not rows:
        raise DemoError(f"the {what} has a header but no data rows", span_at(src, header_line + 1, 1),
                        "expected one row of numbers per frame after the header")
    flat = [c for r in rows for c in r]
    try:
        values = np.array(flat, dtype=np.float64).reshape(len(rows), len(header))
    except ValueError:
        for i, cell in enumerate(flat):
            try:
                float(cell)
            except ValueError:
                r, k = divmod(i, len(header))
                span, text = _cell_span(src, lines[r], k)
                raise DemoError(f"expected a number in column '{header[k]}' of row {r + 1}, found '{text[:40]}'",
                                span) from None
        raise  # pragma: no cover
    bad = ~np.isfinite(values)
    if bad.any():
        r, k = map(int, np.argwhere(bad)[0])
        span, text = _cell_span(src, lines[r], k)
        raise DemoError(f"column '{header[k]}' of row {r + 1} holds a non-finite value '{text[:40]}'", span,
                        "expected finite numbers (no NaN or inf)")
    return Table(tuple(header), values, header_line, tuple(lines))
