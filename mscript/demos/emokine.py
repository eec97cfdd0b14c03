"""Position-only Xsens CSV (the EmokineDataset layout).

Header ``frame_idx, ms, <Segment>_x, <Segment>_y, <Segment>_z, ...`` with the
23 Xsens segment names (``Pelvis, L5, ..., T8, Neck, Head, RightShoulder,
RightUpperArm, RightForeArm, RightHand, ...``); one row per frame; segment
origin positions in metres, Z up; ``ms`` a millisecond timestamp (240 Hz in
the sample).  There are no orientations, so ``Demo.orientations`` is None,
and no hand tip, so ``l_hand`` is the wrist.  The joints are those of
:data:`mscript.demos.mvnx.MVNX_SEGMENTS`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mscript.errors import DemoError

from ._source import SourceText, read_text, span_of_line
from ._table import parse_table
from .mvnx import MVNX_SEGMENTS
from .types import JOINTS, Demo

__all__ = ["read_position_csv", "looks_like_position_csv"]


def looks_like_position_csv(header: str) -> bool:
    """Whether a CSV header line is the Emokine/Xsens position layout."""
    cols = [c.strip() for c in header.split(",")]
    return len(cols) >= 3 and cols[0] == "frame_idx" and any(c.endswith("_x") for c in cols)


def read_position_csv(path: str | Path, src: SourceText | None = None) -> Demo:
    """Read an Xsens segment-position CSV as a :class:`Demo`.

    Returns:
        Demo with ``positions`` ``(n, 12, 3)`` metres, Z up; ``times`` from
        the ``ms`` column (seconds, from 0).

    Raises:
        DemoError: malformed rows, missing segment columns, times that do not
            increase.
    """
    t0 = time.perf_counter()
    src = src or read_text(path, what="position CSV")
    header_line = next((n + 1 for n, t in enumerate(src.lines) if t.strip() and not t.lstrip().startswith("#")), 1)
    table = parse_table(src, header_line, "position CSV")
    cols = {c: i for i, c in enumerate(table.columns)}
    need = ["ms"] + [f"{MVNX_SEGMENTS[k]}_{a}" for k in JOINTS for a in "xyz"]
    missing = sorted({c for c in need if c not in cols})
    if missing:
        raise DemoError(f"the position CSV has no column(s) {', '.join(missing[:6])}"
                        + (" ..." if len(missing) > 6 else ""), span_of_line(src, header_line),
                        "expected frame_idx, ms and <Segment>_x/_y/_z for the Xsens segments "
                        + ", ".join(sorted(set(MVNX_SEGMENTS.values()))))
    ms = table.values[:, cols["ms"]]
    times = (ms - ms[0]) / 1000.0
    if times.size > 1 and not (np.diff(times) > 0).all():
        r = int(np.flatnonzero(~(np.diff(times) > 0))[0]) + 1
        raise DemoError(f"the 'ms' times do not increase at row {r + 1}", span_of_line(src, table.row_lines[r]))
    positions = np.stack([
        table.values[:, [cols[f"{MVNX_SEGMENTS[k]}_{a}"] for a in "xyz"]] for k in JOINTS], axis=1)
    for a in (times, positions):
        a.setflags(write=False)
    meta = {"format": "position-csv", "joint_map": dict(MVNX_SEGMENTS, l_hand="LeftHand", r_hand="RightHand"),
            "warnings": (), "read_seconds": time.perf_counter() - t0}
    return Demo(source=src.file, times=times, positions=positions, skeleton="xsens", meta=meta)
