"""Xsens MVNX reader (the XML an Xsens MVN suit writes).

An MVNX file lists its segments (``Pelvis, L5, L3, T12, T8, Neck, Head,
RightShoulder, RightUpperArm, RightForeArm, RightHand, Left..., legs``) and,
per frame, each segment's **origin position** (metres, Z up; the order of
``<segments>``) and **orientation quaternion** ``q0 q1 q2 q3`` = ``w x y z``
(segment frame to world).  Frames of type ``identity``, ``tpose`` and
``tpose-isb`` are calibration poses and are skipped; only ``normal`` frames
are motion.

The segment origin is the proximal joint, so the canonical joints are::

    pelvis     Pelvis origin (pHipOrigin)     l_shoulder  LeftUpperArm origin (jLeftShoulder)
    chest      T8 origin (jT9T8)              l_elbow     LeftForeArm origin (jLeftElbow)
    neck       Neck origin (jT1C7)            l_wrist     LeftHand origin (jLeftWrist)
    head       Head origin (jC1Head)          l_hand      LeftHand's pLeftTopOfHand point

(the same for Right).  ``l_hand`` is the hand segment's ``pLeftTopOfHand``
point (its ``pos_b`` in the segment frame) placed by the hand orientation; if
the file has no such point it is the wrist.  These are the same points as the
vendor's BVH export (``Hips, Chest..Chest4, Neck, Head, LeftShoulder,
LeftElbow, LeftWrist`` and the wrist's End Site).

Times: ``index / frameRate`` of the normal frames (the ``time`` attribute is
rounded to whole milliseconds), starting at 0.

XML is read with the stdlib's expat parser (``xml.parsers.expat``, which
``xml.etree`` is built on) so that every error can name the line.
"""

from __future__ import annotations

import time
from pathlib import Path
from xml.parsers import expat

import numpy as np

from mscript.errors import DemoError, Span

from ._source import SourceText, read_text, span_at, span_of_line
from .types import JOINTS, Demo

__all__ = ["read_mvnx", "MVNX_SEGMENTS", "quaternions_to_matrices"]

#: canonical joint -> MVNX segment whose origin it is.
MVNX_SEGMENTS: dict[str, str] = {
    "pelvis": "Pelvis", "chest": "T8", "neck": "Neck", "head": "Head",
    "l_shoulder": "LeftUpperArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand", "l_hand": "LeftHand",
    "r_shoulder": "RightUpperArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand", "r_hand": "RightHand",
}
_HAND_POINT = {"l_hand": "pLeftTopOfHand", "r_hand": "pRightTopOfHand"}
_CALIBRATION = ("identity", "tpose", "tpose-isb")


def quaternions_to_matrices(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` quaternions ``w x y z`` (normalized here) to ``(..., 3, 3)``."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


class _Collector:
    """Expat callbacks that keep only what the reader needs."""

    def __init__(self, src: SourceText, parser):
        self.src = src
        self.p = parser
        self.frame_rate: float | None = None
        self.segments: list[str] = []
        self.segment_line: dict[str, int] = {}
        self.points: dict[tuple[str, str], tuple[str, int]] = {}
        self.frames: list[dict] = []
        self._segment: str | None = None
        self._point: str | None = None
        self._frame: dict | None = None
        self._text: list[str] | None = None
        self._text_line = 0
        self._depth_frames = False

    def start(self, tag: str, attrs: dict) -> None:
        tag = tag.rsplit("}", 1)[-1].rsplit(" ", 1)[-1]
        line = self.p.CurrentLineNumber
        if tag == "subject" and "frameRate" in attrs:
            try:
                self.frame_rate = float(attrs["frameRate"])
            except ValueError:
                self.frame_rate = float("nan")
            self.frame_rate_line = line
        elif tag == "segment" and self._frame is None and "label" in attrs:
            self._segment = attrs["label"]
            if self._segment not in self.segment_line:
                self.segments.append(self._segment)
                self.segment_line[self._segment] = line
        elif tag == "point" and self._segment is not None:
            self._point = attrs.get("label")
        elif tag == "pos_b" and self._segment is not None and self._point is not None:
            self._text, self._text_line = [], line
        elif tag == "frame":
            self._frame = {"type": attrs.get("type", "normal"), "index": attrs.get("index"),
                           "time": attrs.get("time"), "line": line}
        elif tag in ("orientation", "position") and self._frame is not None:
            self._text, self._text_line = [], line

    def end(self, tag: str) -> None:
        tag = tag.rsplit("}", 1)[-1].rsplit(" ", 1)[-1]
        if tag == "segment" and self._frame is None:
            self._segment = None
        elif tag == "point":
            self._point = None
        elif tag == "pos_b" and self._text is not None and self._segment and self._point:
            self.points[(self._segment, self._point)] = ("".join(self._text), self._text_line)
            self._text = None
        elif tag in ("orientation", "position") and self._frame is not None and self._text is not None:
            self._frame[tag] = ("".join(self._text), self._text_line)
            self._text = None
        elif tag == "frame" and self._frame is not None:
            self.frames.append(self._frame)
            self._frame = None

    def chars(self, data: str) -> None:
        if self._text is not None:
            self._text.append(data)


def _numbers(src: SourceText, text: str, line: int, what: str, expected: int) -> np.ndarray:
    parts = text.split()
    try:
        values = np.array(parts, dtype=np.float64)
    except ValueError:
        bad = next(p for p in parts if not _is_float(p))
        raise DemoError(f"expected numbers in <{what}>, found '{bad[:40]}'", _find(src, line, bad)) from None
    if values.size != expected:
        raise DemoError(f"<{what}> holds {values.size} numbers, expected {expected}"
                        + (" (the file may be truncated)" if values.size < expected else ""),
                        span_of_line(src, line))
    if not np.isfinite(values).all():
        bad = parts[int(np.flatnonzero(~np.isfinite(values))[0])]
        raise DemoError(f"<{what}> holds a non-finite value '{bad[:40]}'", _find(src, line, bad),
                        "expected finite numbers (no NaN or inf)")
    return values


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _find(src: SourceText, line: int, token: str) -> Span:
    for n in range(line, min(line + 3, len(src.lines) + 1)):
        col = src.lines[n - 1].find(token)
        if col >= 0:
            return span_at(src, n, col + 1, len(token))
    return span_of_line(src, line)


def read_mvnx(path: str | Path) -> Demo:
    """Read an Xsens MVNX file as a canonical :class:`Demo`.

    Returns:
        A Demo with ``positions`` ``(n, 12, 3)`` metres, Z up (MVNX's own
        world frame), ``orientations`` ``(n, 12, 3, 3)`` segment frames and
        ``meta`` with ``frame_rate``, ``segments``, ``calibration_frames``
        skipped and ``read_seconds``.

    Raises:
        DemoError: XML errors (line and column), missing segments or frames,
            wrong value counts, non-finite values.
    """
    t0 = time.perf_counter()
    src = read_text(path, what="MVNX file")
    file = src.file
    parser = expat.ParserCreate()
    col = _Collector(src, parser)
    parser.StartElementHandler = col.start
    parser.EndElementHandler = col.end
    parser.CharacterDataHandler = col.chars
    parser.buffer_text = True
    try:
        parser.Parse(src.text, True)
    except expat.ExpatError as exc:
        raise DemoError(f"MVNX file '{file}' is not well-formed XML: {expat.errors.messages.get(exc.code, exc)}"
                        + (" (the file may be truncated)" if exc.code == expat.errors.codes.get(expat.errors.XML_ERROR_NO_ELEMENTS) or exc.lineno >= len(src.lines) else ""),
                        span_at(src, exc.lineno, exc.offset + 1), "expected an <mvnx> XML document") from None
    if not col.segments:
        raise DemoError(f"MVNX file '{file}' lists no <segment>s", span_at(src, 1, 1),
                        "expected <segments><segment label=\"Pelvis\" .../>...</segments> in <subject>")
    missing = sorted({s for s in MVNX_SEGMENTS.values() if s not in col.segment_line})
    if missing:
        raise DemoError(f"MVNX file '{file}' has no segment(s) {', '.join(missing)}",
                        span_at(src, col.segment_line[col.segments[0]], 1),
                        f"segments in the file: {', '.join(col.segments)}")
    normal = [f for f in col.frames if f["type"] not in _CALIBRATION]
    skipped = len(col.frames) - len(normal)
    if not normal:
        where = col.frames[-1]["line"] if col.frames else len(src.lines)
        raise DemoError(f"MVNX file '{file}' has no motion frames (only {skipped} calibration frames)",
                        span_at(src, where, 1), "expected <frame type=\"normal\"> elements inside <frames>")
    nseg = len(col.segments)
    quats = np.empty((len(normal), nseg, 4))
    poss = np.empty((len(normal), nseg, 3))
    for k, fr in enumerate(normal):
        for tag, arr, width in (("orientation", quats, 4), ("position", poss, 3)):
            if tag not in fr:
                raise DemoError(f"frame {k} (index {fr['index']}) has no <{tag}>", span_of_line(src, fr["line"]))
            text, line = fr[tag]
            arr[k] = _numbers(src, text, line, tag, nseg * width).reshape(nseg, width)
    norms = np.linalg.norm(quats, axis=-1)
    if (norms < 0.5).any() or (norms > 1.5).any():
        k = int(np.flatnonzero(((norms < 0.5) | (norms > 1.5)).any(axis=1))[0])
        raise DemoError(f"frame {k} holds an orientation that is not a unit quaternion",
                        span_of_line(src, normal[k]["orientation"][1]), "expected q0 q1 q2 q3 (w x y z) per segment")
    rate = col.frame_rate
    indices = None
    try:
        indices = np.array([int(f["index"]) for f in normal], dtype=float)
    except (TypeError, ValueError):
        indices = None
    if rate is not None and np.isfinite(rate) and rate > 0 and indices is not None:
        times = (indices - indices[0]) / rate
    else:
        try:
            ms = np.array([float(f["time"]) for f in normal])
        except (TypeError, ValueError):
            raise DemoError(f"MVNX file '{file}' gives neither a frameRate nor frame times",
                            span_of_line(src, normal[0]["line"])) from None
        times = (ms - ms[0]) / 1000.0
    if len(times) > 1 and not (np.diff(times) > 0).all() or not np.isfinite(times).all():
        k = int(np.flatnonzero(~(np.diff(times) > 0))[0]) + 1 if len(times) > 1 else 0
        raise DemoError(f"MVNX frame times are not increasing at frame {k}", span_of_line(src, normal[k]["line"]))
    seg = {s: i for i, s in enumerate(col.segments)}
    rots = quaternions_to_matrices(quats)
    idx = [seg[MVNX_SEGMENTS[k]] for k in JOINTS]
    positions = poss[:, idx].copy()
    orientations = rots[:, idx].copy()
    for key, point in _HAND_POINT.items():
        hand = seg[MVNX_SEGMENTS[key]]
        if (MVNX_SEGMENTS[key], point) in col.points:
            text, line = col.points[(MVNX_SEGMENTS[key], point)]
            local = _numbers(src, text, line, "pos_b", 3)
            j = JOINTS.index(key)
            positions[:, j] = poss[:, hand] + rots[:, hand] @ local
    for a in (times, positions, orientations):
        a.setflags(write=False)
    meta = {"format": "mvnx", "frame_rate": rate, "segments": tuple(col.segments),
            "calibration_frames": skipped, "joint_map": dict(MVNX_SEGMENTS), "warnings": (),
            "read_seconds": time.perf_counter() - t0}
    return Demo(source=file, times=times, positions=positions, orientations=orientations,
                skeleton="xsens", meta=meta)
