"""BVH (Biovision Hierarchy) reader: a clip in, a canonical :class:`Demo` out.

What it accepts (every quirk of the clips in ``shared/demos`` and more):

* any channel order, 0-6 channels on any joint; several joints on one line
  (CMU 3dsMax files write ``JOINT LeftElbow OFFSET ... CHANNELS ...`` on one
  line); CRLF, CR and mixed line endings; tabs; ``Frame Time: .0083``.
* **position channels replace the offset**: a joint with ``Xposition`` etc.
  uses those values as its local translation instead of its OFFSET (Bandai's
  ``Hips`` carries absolute world positions that way; its other joints repeat
  their offsets there, which this rule also handles).  A joint with only some
  position channels replaces only those components.
* a ``Frames:`` count that disagrees with the data rows: the rows win and a
  warning is recorded in ``Demo.meta["warnings"]`` (and ``warnings.warn``).
* any unit: metres per file unit are inferred from the skeleton's size
  (:func:`mscript.demos.skeleton.infer_scale`) unless a mapping file gives it.
* Y-up files (the BVH convention) are turned into the Demo's Z-up frame by
  the rotation ``(x, y, z) -> (z, x, y)``: a character that faces +Z with its
  left on +X (Bandai, our bundled demos) faces **+X with its left on +Y**
  (REP 103: x forward, y left, z up).  A mapping file may declare
  ``[axes] up = "z"`` for Z-up exports (then the axes are kept).

Forward kinematics is vectorized over frames: per joint, one ``(n, 3, 3)``
rotation stack is built from its channels, then composed down the tree (a
Python loop over joints, never over frames).  BVH rotation channels are
intrinsic in the order listed: ``Zrotation Xrotation Yrotation`` means
``R = Rz @ Rx @ Ry``; a joint's world frame is ``W = W_parent @ R`` and its
world position ``p = p_parent + W_parent @ t`` where ``t`` is its translation.
"""

from __future__ import annotations

import re
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from mscript.errors import DemoError, Diagnostic, Span

from ._source import SourceText, read_text, span_at, span_of_line
from .skeleton import JointTree, MapFile, find_map_file, infer_scale, map_joints, read_map_file
from .types import JOINTS, Demo

__all__ = ["read_bvh", "BvhClip", "parse_bvh", "forward_kinematics", "Y_UP_TO_Z_UP"]

#: ``p_zup = Y_UP_TO_Z_UP @ p_yup``: (x, y, z) -> (z, x, y).  A proper rotation.
Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

_CHANNELS = {f"{a}{k}": (a.lower(), k) for a in "XYZ" for k in ("position", "rotation")}
_CHANNELS_UPPER = {k.upper(): k for k in _CHANNELS}
_KNOWN_SKELETONS = (
    ("bandai", ("UpperArm_L", "LowerArm_L", "Hand_L")),
    ("cmu-3dsmax", ("LeftCollar", "LeftElbow", "lhand")),
    ("xsens", ("LeftCollar", "LeftElbow", "Chest4")),
    ("cmu", ("LeftArm", "LeftForeArm", "Spine1")),
)


@dataclass(frozen=True, eq=False)
class BvhClip:
    """A parsed BVH file, before mapping (file units, file axes).

    Attributes:
        file: path.
        tree: the skeleton; joints and end sites in file order.
        offsets: ``(n_nodes, 3)`` OFFSET of each node, file units.
        channels: per node, the tuple of channel names (end sites: empty).
        channel_start: per node, the column of its first channel in ``motion``.
        motion: ``(n_frames, n_channels)`` the MOTION rows as given
            (degrees, file units).
        frame_time: seconds per frame.
        frames_declared: the ``Frames:`` count in the header.
        motion_line: the 1-based line of the first data row.
        warnings: diagnostics about recoverable problems.
    """

    file: str
    tree: JointTree
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: tuple[int, ...]
    motion: np.ndarray
    frame_time: float
    frames_declared: int
    motion_line: int
    warnings: tuple[Diagnostic, ...] = ()


class _Tokens:
    """Whitespace-separated tokens of the HIERARCHY part, with positions."""

    def __init__(self, src: SourceText, end_line: int):
        self.src = src
        self.toks: list[tuple[str, int, int]] = []
        for n in range(min(end_line, len(src.lines))):
            for m in re.finditer(r"\S+", src.lines[n]):
                self.toks.append((m.group(0), n + 1, m.start() + 1))
        self.i = 0

    def peek(self) -> tuple[str, int, int] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def next(self, expected: str) -> tuple[str, int, int]:
        if self.i >= len(self.toks):
            line = len(self.src.lines)
            raise DemoError(f"BVH hierarchy ends early: expected {expected}, found the end of the file"
                            " (the file may be truncated)",
                            span_at(self.src, line + 1 if line else 1, 1),
                            "a BVH file is HIERARCHY, ROOT <name> { OFFSET x y z CHANNELS n ... }, MOTION, "
                            "Frames: n, Frame Time: dt, then one row per frame")
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def error(self, tok: tuple[str, int, int], message: str, hint: str | None = None) -> DemoError:
        return DemoError(message, span_at(self.src, tok[1], tok[2], len(tok[0])), hint)

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            v = float(tok[0])
        except ValueError:
            raise self.error(tok, f"expected {what} (a number), found '{tok[0]}'") from None
        if not np.isfinite(v):
            raise self.error(tok, f"expected {what} (a finite number), found '{tok[0]}'")
        return v


def _parse_hierarchy(src: SourceText):
    motion_line = None
    for n, text in enumerate(src.lines):
        s = text.strip()
        if s.upper().startswith("MOTION"):
            motion_line = n + 1
            break
    toks = _Tokens(src, motion_line - 1 if motion_line else len(src.lines))
    first = toks.next("HIERARCHY")
    if first[0].upper() != "HIERARCHY":
        raise toks.error(first, f"expected HIERARCHY at the start of a BVH file, found '{first[0][:40]}'",
                         "is this a BVH file? Its first word must be HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float] | None] = []
    channels: list[tuple[str, ...]] = []
    is_end: list[bool] = []
    lines: list[int] = []
    stack: list[int] = []
    while True:
        tok = toks.peek()
        if tok is None:
            break
        toks.i += 1
        word = tok[0].upper()
        if word in ("ROOT", "JOINT"):
            if word == "ROOT" and stack:
                raise toks.error(tok, f"ROOT inside joint '{names[stack[-1]]}': a '}}' is missing before it")
            if word == "JOINT" and not stack:
                raise toks.error(tok, "JOINT outside any ROOT: expected ROOT <name> or MOTION",
                                 "a '}' may be one too many above this line")
            if stack and is_end[stack[-1]]:
                raise toks.error(tok, "a JOINT inside an End Site: the End Site's '}' is missing")
            name_tok = toks.next(f"a name after {tok[0]}")
            if name_tok[0] in ("{", "}") or name_tok[0].upper() in ("OFFSET", "CHANNELS"):
                raise toks.error(name_tok, f"expected a joint name after {tok[0]}, found '{name_tok[0]}'")
            name = name_tok[0]
            if name in names:
                raise toks.error(name_tok, f"joint '{name}' is declared twice",
                                 "joint names must be unique")
            brace = toks.next("'{'")
            if brace[0] != "{":
                raise toks.error(brace, f"expected '{{' after {tok[0]} {name}, found '{brace[0]}'")
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append(())
            is_end.append(False)
            lines.append(tok[1])
            stack.append(len(names) - 1)
        elif word == "END":
            if not stack or is_end[stack[-1]]:
                raise toks.error(tok, "End Site outside a joint")
            site = toks.peek()
            if site is not None and site[0].upper() == "SITE":
                toks.i += 1
            brace = toks.next("'{'")
            if brace[0] != "{":
                raise toks.error(brace, f"expected '{{' after End Site, found '{brace[0]}'")
            parent = stack[-1]
            base = f"{names[parent]}/end"
            name = base if base not in names else f"{base}{sum(n.startswith(base) for n in names) + 1}"
            names.append(name)
            parents.append(parent)
            offsets.append(None)
            channels.append(())
            is_end.append(True)
            lines.append(tok[1])
            stack.append(len(names) - 1)
        elif word == "OFFSET":
            if not stack:
                raise toks.error(tok, "OFFSET outside a joint")
            offsets[stack[-1]] = [toks.number(f"the {a} of OFFSET") for a in "xyz"]
        elif word == "CHANNELS":
            if not stack:
                raise toks.error(tok, "CHANNELS outside a joint")
            if is_end[stack[-1]]:
                raise toks.error(tok, "an End Site cannot have CHANNELS")
            count_tok = toks.next("the channel count")
            try:
                count = int(count_tok[0])
            except ValueError:
                raise toks.error(count_tok, f"expected the channel count (an integer 0-6), found '{count_tok[0]}'") from None
            if not 0 <= count <= 6:
                raise toks.error(count_tok, f"a joint has 0 to 6 channels, found {count}")
            chans = []
            for k in range(count):
                ch = toks.next(f"channel {k + 1} of {count}")
                canon = _CHANNELS_UPPER.get(ch[0].upper())
                if canon is None:
                    raise toks.error(ch, f"CHANNELS {count} declares {count} channels but found '{ch[0]}' "
                                         f"as channel {k + 1}",
                                     "channel names are Xposition Yposition Zposition Xrotation Yrotation Zrotation")
                if canon in chans:
                    raise toks.error(ch, f"channel {canon} appears twice for joint '{names[stack[-1]]}'")
                chans.append(canon)
            channels[stack[-1]] = tuple(chans)
        elif word == "}":
            if not stack:
                raise toks.error(tok, "a '}' with no joint open")
            j = stack.pop()
            if offsets[j] is None:
                raise DemoError(f"joint '{names[j]}' has no OFFSET", span_at(src, lines[j], 1),
                                "every joint and End Site needs OFFSET x y z")
        elif word == "{":
            raise toks.error(tok, "a '{' without ROOT, JOINT or End Site before it")
        else:
            raise toks.error(tok, f"expected OFFSET, CHANNELS, JOINT, End Site or '}}', found '{tok[0][:40]}'")
    if stack:
        j = stack[0] if len(stack) == 1 else stack[-1]
        where = motion_line or len(src.lines) + 1
        raise DemoError(f"joint '{names[j]}' (line {lines[j]}) is never closed: a '}}' is missing before "
                        + ("MOTION" if motion_line else "the end of the file"),
                        span_at(src, where, 1), "count the braces of the HIERARCHY")
    if not names:
        raise DemoError("the BVH hierarchy has no ROOT joint", span_at(src, first[1], first[2], len(first[0])))
    if motion_line is None:
        raise DemoError("the BVH file has no MOTION section (the file may be truncated)",
                        span_at(src, len(src.lines) + 1, 1), "after the HIERARCHY comes MOTION, Frames: n, Frame Time: dt")
    return names, parents, np.array(offsets, dtype=float), channels, is_end, lines, motion_line


_FRAMES_RE = re.compile(r"^\s*Frames\s*:?\s*(\S*)\s*$", re.IGNORECASE)
_FTIME_RE = re.compile(r"^\s*Frame\s*Time\s*:?\s*(\S*)\s*$", re.IGNORECASE)


def _header_value(src: SourceText, line: int, regex: re.Pattern, what: str, example: str) -> str:
    if line > len(src.lines):
        raise DemoError(f"the BVH MOTION section ends early: expected '{example}' (the file may be truncated)",
                        span_at(src, line, 1))
    m = regex.match(src.lines[line - 1])
    if not m or not m.group(1):
        raise DemoError(f"expected '{example}' in the MOTION header", span_of_line(src, line),
                        f"the line after {'MOTION' if what == 'frames' else 'Frames'} must give {what}")
    return m.group(1)


def _locate_bad_number(src: SourceText, rows: list[int], counts: np.ndarray, flat_index: int) -> tuple[int, int, str]:
    cum = np.cumsum(counts)
    r = int(np.searchsorted(cum, flat_index, side="right"))
    k = flat_index - (int(cum[r - 1]) if r else 0)
    line = rows[r]
    m = list(re.finditer(r"\S+", src.lines[line - 1]))[k]
    return line, m.start() + 1, m.group(0)


def parse_bvh(path: str | Path) -> BvhClip:
    """Parse a BVH file without interpreting it (file units and axes).

    Raises:
        DemoError: any syntax problem, with the line and column.
    """
    src = read_text(path, what="BVH file")
    names, parents, offsets, channels, is_end, lines, motion_line = _parse_hierarchy(src)
    after = src.lines[motion_line - 1].strip()[len("MOTION"):].strip()
    if after:
        raise DemoError(f"unexpected '{after[:40]}' after MOTION", span_of_line(src, motion_line),
                        "MOTION stands alone on its line")
    n = motion_line + 1
    while n <= len(src.lines) and not src.lines[n - 1].strip():
        n += 1
    frames_text = _header_value(src, n, _FRAMES_RE, "frames", "Frames: <count>")
    try:
        declared = int(frames_text)
    except ValueError:
        raise DemoError(f"expected the frame count after 'Frames:', found '{frames_text[:40]}'",
                        span_of_line(src, n)) from None
    ft_line = n + 1
    ft_text = _header_value(src, ft_line, _FTIME_RE, "the frame time", "Frame Time: <seconds>")
    try:
        frame_time = float(ft_text)
    except ValueError:
        frame_time = float("nan")
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise DemoError(f"expected a positive frame time in seconds after 'Frame Time:', found '{ft_text[:40]}'",
                        span_of_line(src, ft_line), "30 fps is 'Frame Time: 0.0333333'")
    starts, total = [], 0
    for ch in channels:
        starts.append(total)
        total += len(ch)
    if total == 0:
        raise DemoError("the BVH hierarchy declares no CHANNELS, so there is no motion to read",
                        span_at(src, lines[0], 1))
    row_lines: list[int] = []
    tokens: list[list[str]] = []
    for k in range(ft_line, len(src.lines)):
        parts = src.lines[k].split()
        if parts:
            row_lines.append(k + 1)
            tokens.append(parts)
    if not tokens:
        raise DemoError("the BVH file has no frames: no data rows after 'Frame Time:'"
                        + (" (the file may be truncated)" if declared else ""),
                        span_at(src, ft_line + 1, 1),
                        f"expected {declared or 'one or more'} rows of {total} numbers")
    counts = np.fromiter((len(t) for t in tokens), dtype=np.int64, count=len(tokens))
    bad = np.flatnonzero(counts != total)
    if bad.size:
        r = int(bad[0])
        last = r == len(tokens) - 1
        raise DemoError(
            f"frame {r + 1} has {counts[r]} values, expected {total} (one per channel declared in the HIERARCHY)"
            + (" — the file may be truncated" if last and counts[r] < total else ""),
            span_of_line(src, row_lines[r]),
            "every data row holds one number per channel, in the order the channels are declared",
        )
    flat = [t for row in tokens for t in row]
    try:
        motion = np.array(flat, dtype=np.float64)
    except ValueError:
        motion = None
        for idx, t in enumerate(flat):
            try:
                float(t)
            except ValueError:
                line, col, text = _locate_bad_number(src, row_lines, counts, idx)
                raise DemoError(f"expected a number in frame {row_lines.index(line) + 1}, found '{text[:40]}'",
                                span_at(src, line, col, len(text))) from None
    finite = np.isfinite(motion)
    if not finite.all():
        idx = int(np.flatnonzero(~finite)[0])
        line, col, text = _locate_bad_number(src, row_lines, counts, idx)
        raise DemoError(f"frame {row_lines.index(line) + 1} holds a non-finite value '{text[:40]}'",
                        span_at(src, line, col, len(text)), "expected finite numbers (no NaN or inf)")
    motion = motion.reshape(len(tokens), total)
    warns: list[Diagnostic] = []
    if declared != len(tokens):
        warns.append(Diagnostic(
            f"'Frames: {declared}' but the file has {len(tokens)} data rows; using the {len(tokens)} rows",
            span_of_line(src, n), None, "warning"))
    tree_rest = offsets.copy()
    for j, ch in enumerate(channels):
        for c, name in enumerate(ch):
            axis, kind = _CHANNELS[name]
            if kind == "position":
                tree_rest[j, "xyz".index(axis)] = motion[0, starts[j] + c]
    tree = JointTree(tuple(names), tuple(parents), tree_rest, tuple(is_end), tuple(lines))
    return BvhClip(src.file, tree, offsets, tuple(channels), tuple(starts), motion, frame_time,
                   declared, row_lines[0], tuple(warns))


def _axis_rotations(axis: str, degrees: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` rotations about one axis, angles in degrees."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[:, i, i] = 1.0
    out[:, j, j] = c
    out[:, k, k] = c
    out[:, j, k] = -s
    out[:, k, j] = s
    return out


def forward_kinematics(clip: BvhClip) -> tuple[np.ndarray, np.ndarray]:
    """World positions and frames of every node, all frames at once.

    Returns:
        positions ``(n_frames, n_nodes, 3)`` in file units and file axes, and
        rotations ``(n_frames, n_nodes, 3, 3)`` (node frame to world; an end
        site has its parent's frame).
    """
    n = clip.motion.shape[0]
    tree = clip.tree
    m = len(tree.names)
    pos = np.zeros((n, m, 3))
    rot = np.zeros((n, m, 3, 3))
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    for j in range(m):
        chans = clip.channels[j]
        trans = np.broadcast_to(clip.offsets[j], (n, 3)).copy()
        local = None
        for c, name in enumerate(chans):
            axis, kind = _CHANNELS[name]
            col = clip.motion[:, clip.channel_start[j] + c]
            if kind == "position":
                trans[:, "xyz".index(axis)] = col
            else:
                r = _axis_rotations(axis, col)
                local = r if local is None else local @ r
        if local is None:
            local = eye
        p = tree.parents[j]
        if p < 0:
            pos[:, j] = trans
            rot[:, j] = local
        else:
            pos[:, j] = pos[:, p] + np.einsum("nij,nj->ni", rot[:, p], trans)
            rot[:, j] = rot[:, p] @ local
    return pos, rot


def _skeleton_label(names: tuple[str, ...]) -> str:
    have = set(names)
    for label, needed in _KNOWN_SKELETONS:
        if all(k in have for k in needed):
            return label
    return "bvh"


def read_bvh(path: str | Path, *, mapping: Mapping[str, str] | None = None,
             map_file: str | Path | None = None) -> Demo:
    """Read a BVH clip as a canonical :class:`Demo` (metres, Z up).

    Args:
        path: the ``.bvh`` file.
        mapping: canonical joint -> BVH joint name, overriding the automatic
            mapping (and the mapping file) for the joints it names.
        map_file: a mapping file to use; by default ``<clip>.map.toml``,
            ``<stem>.map.toml`` or ``skeleton.map.toml`` beside the clip.

    Returns:
        A Demo whose ``positions`` are the FK world positions of the mapped
        joints (``(n_frames, 12, 3)``, metres) and ``orientations`` their
        world frames (``(n_frames, 12, 3, 3)``, ``C @ W @ C.T`` with ``C`` =
        :data:`Y_UP_TO_Z_UP`: the joint's local axes are relabelled the same
        way as the world's, so a joint at zero rotation has the identity
        frame; the rest pose is the file's, so these are comparable between
        files only when their rest poses agree, e.g. MVNX and Xsens BVH).  ``meta`` holds ``frame_time``,
        ``unit``, ``scale`` (metres per file unit), ``size`` (the skeleton size
        used to infer it), ``joint_map`` (canonical -> BVH name),
        ``map_file``, ``warnings`` (Diagnostics) and ``read_seconds``.

    Raises:
        DemoError: malformed file, or a skeleton that cannot be mapped.
    """
    t0 = time.perf_counter()
    file = str(path)
    clip = parse_bvh(path)
    mf_path = Path(map_file) if map_file is not None else find_map_file(path)
    mf: MapFile | None = read_map_file(mf_path) if mf_path is not None else None
    joints = map_joints(clip.tree, file, mf, mapping)
    if mf is not None and mf.scale is not None:
        scale, unit, size = mf.scale, "given", float("nan")
    else:
        scale, unit, size = infer_scale(clip.tree, joints)
    pos, rot = forward_kinematics(clip)
    idx = [joints[k] for k in JOINTS]
    up = (mf.up if mf is not None and mf.up else "y")
    axes = Y_UP_TO_Z_UP if up == "y" else np.eye(3)
    positions = np.einsum("ij,nkj->nki", axes, pos[:, idx]) * scale
    orientations = np.einsum("ij,nkjl,ml->nkim", axes, rot[:, idx], axes)
    if not np.isfinite(positions).all():
        raise DemoError(f"forward kinematics of '{file}' gives non-finite positions (offsets or angles out of range)",
                        Span.point(file, clip.motion_line, 1))
    n = clip.motion.shape[0]
    times = np.arange(n) * clip.frame_time
    for w in clip.warnings:
        warnings.warn(w.render(), stacklevel=2)
    meta = {
        "format": "bvh",
        "frame_time": clip.frame_time,
        "frames_declared": clip.frames_declared,
        "unit": unit,
        "scale": scale,
        "size": size,
        "up": up,
        "joint_map": {k: clip.tree.names[joints[k]] for k in JOINTS},
        "map_file": str(mf_path) if mf_path is not None else None,
        "warnings": clip.warnings,
        "read_seconds": time.perf_counter() - t0,
    }
    label = "mapped" if (mf is not None or mapping) else _skeleton_label(clip.tree.names)
    for a in (times, positions, orientations):
        a.setflags(write=False)
    return Demo(source=file, times=times, positions=positions, orientations=orientations,
                skeleton=label, meta=meta)
