"""The paper's wearable interface (section 2) as a CSV file.

The prototype has four magnetic sensors (position + orientation, one on each
shoulder and each wrist), a 3-axis gyroscope on the back of the neck and two
flex sensors on the hands.  The demonstrator's arm lengths are given by hand.
A recording is a CSV file::

    # mscript wearable v1
    # units = m              lengths: m | cm | mm (positions and the lengths below)
    # angle_units = deg      neck angles: deg | rad
    # time_units = s         s | ms
    # l_upper_arm = 0.30     required: shoulder to elbow, per side
    # l_forearm = 0.26       required: elbow to wrist, per side
    # r_upper_arm = 0.30
    # r_forearm = 0.26
    # torso = 0.50           optional: neck base to pelvis (default 0.50 m)
    # neck_length = 0.10     optional: neck base to head (default 0.10 m)
    # flex_max = 1.0         optional: the flex reading of a closed hand (default 1)
    time,l_shoulder_x,l_shoulder_y,l_shoulder_z,l_wrist_x,l_wrist_y,l_wrist_z,l_wrist_R00,...,l_wrist_R22,r_...,neck_roll,neck_pitch,neck_yaw,l_flex,r_flex
    0.000,0.02,0.18,1.40,...

* Header lines are ``# key = value`` (anything after the value, separated by
  whitespace, is a comment); other ``#`` lines are comments.  The first line
  that is not a comment is the column header; columns may come in any order.
* Positions are in the **transmitter frame**, which must be X forward (the
  demonstrator's facing in the initial posture), Y left, Z up.
* Each wrist's orientation is either nine columns ``<s>_wrist_R00 .. R22``
  (row-major, sensor frame to transmitter frame) or four columns
  ``<s>_wrist_qw, qx, qy, qz``.  In the initial posture, standing to attention
  with the arms hanging, the wrist sensor's frame is the transmitter's (R = I).
* ``neck_roll, neck_pitch, neck_yaw`` (optional): the gyroscope's angles about
  X, Y, Z; the neck frame is ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
* ``l_flex, r_flex`` (optional): hand closure, divided by ``flex_max`` and
  clipped to [0, 1] into ``Demo.hand_flex``.

The **elbow** comes from the paper's equations (1) and (2):
``P_elbow^wrist = [0, 0, -forearm]`` and
``P_elbow = P_wrist - R_wrist @ P_elbow^wrist`` (at attention the elbow is
straight above the wrist).  The rest of the canonical skeleton is derived:

* ``neck``: midway between the two shoulders;
* ``pelvis``: ``torso`` straight below the neck (world -Z);
* ``chest``: a third of the way from the neck to the pelvis;
* ``head``: ``neck + R_neck @ [0, 0, neck_length]`` (straight up without the
  gyroscope columns);
* ``l_hand``: the wrist (the paper models the wrist as the arm's end point).

``Demo.orientations`` holds ``R_wrist`` for the wrist, hand and elbow rows
(the model has no wrist joint, so the forearm turns with the wrist sensor),
``R_neck`` for the neck and head rows, NaN elsewhere.  ``arm_lengths`` holds
the declared lengths in metres.  A warning is recorded when the measured
shoulder-to-elbow distance disagrees with the declared upper arm by more than
20 %.
"""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path
from typing import Mapping

import numpy as np

from mscript.errors import DemoError, Diagnostic

from ._source import SourceText, read_text, span_at, span_of_line
from ._table import parse_table
from .types import JOINT_INDEX, JOINTS, Demo

__all__ = ["read_wearable", "write_wearable_csv", "elbow_from_wrist", "neck_rotation", "looks_like_wearable_csv"]

_LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_ANGLE_UNITS = {"deg": np.pi / 180.0, "rad": 1.0}
_TIME_UNITS = {"s": 1.0, "ms": 0.001}
_REQUIRED_KEYS = ("l_upper_arm", "l_forearm", "r_upper_arm", "r_forearm")
_KEYS = _REQUIRED_KEYS + ("units", "angle_units", "time_units", "torso", "neck_length", "flex_max")
_HEADER_RE = re.compile(r"^\s*#\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(\S+)")


def elbow_from_wrist(wrist: np.ndarray, wrist_rotation: np.ndarray, forearm: float) -> np.ndarray:
    """Paper eq. (1)-(2): ``P_elbow = P_wrist - R_wrist @ [0, 0, -forearm]``.

    Args:
        wrist: ``(n, 3)`` wrist positions, metres.
        wrist_rotation: ``(n, 3, 3)`` wrist sensor frame to world.
        forearm: elbow-to-wrist length, metres.

    Returns:
        ``(n, 3)`` elbow positions, metres.

    >>> elbow_from_wrist(np.zeros((1, 3)), np.eye(3)[None], 0.25).tolist()
    [[0.0, 0.0, 0.25]]
    """
    p_elbow_in_wrist = np.array([0.0, 0.0, -forearm])  # eq. (1)
    return wrist - wrist_rotation @ p_elbow_in_wrist  # eq. (2)


def neck_rotation(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` = ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, angles in radians."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    from .mvnx import quaternions_to_matrices
    return quaternions_to_matrices(q)


def looks_like_wearable_csv(src: SourceText) -> bool:
    for t in src.lines:
        s = t.strip()
        if s and not s.startswith("#"):
            cols = [c.strip() for c in s.split(",")]
            return "time" in cols and "l_wrist_x" in cols
    return False


def _header(src: SourceText) -> tuple[dict[str, tuple[str, int]], int]:
    values: dict[str, tuple[str, int]] = {}
    for n, text in enumerate(src.lines):
        s = text.strip()
        if not s:
            continue
        if not s.startswith("#"):
            return values, n + 1
        m = _HEADER_RE.match(text)
        if m:
            key = m.group(1)
            if key not in _KEYS:
                from mscript.errors import did_you_mean
                raise DemoError(f"unknown header key '{key}' in the wearable CSV",
                                span_at(src, n + 1, m.start(1) + 1, len(key)),
                                did_you_mean(key, _KEYS) or f"expected one of: {', '.join(_KEYS)}")
            values[key] = (m.group(2), n + 1)
    raise DemoError("the wearable CSV has no column header", span_at(src, len(src.lines) + 1, 1),
                    "after the '# key = value' lines comes a line of column names: time,l_shoulder_x,...")


def read_wearable(path: str | Path, src: SourceText | None = None) -> Demo:
    """Read a wearable-interface CSV (module docstring) as a :class:`Demo`.

    Returns:
        Demo with ``positions`` ``(n, 12, 3)`` metres, Z up,
        ``orientations`` ``(n, 12, 3, 3)`` (NaN where not measured),
        ``arm_lengths`` ``{"l": (upper, fore), "r": (upper, fore)}`` metres and
        ``hand_flex`` ``(n, 2)`` or None.

    Raises:
        DemoError: missing header keys or columns, bad units, malformed rows,
            rotation columns that are not rotations, times that do not increase.
    """
    t0 = time.perf_counter()
    src = src or read_text(path, what="wearable CSV")
    head, header_line = _header(src)

    def unit(key: str, table: Mapping[str, float], default: str) -> float:
        text, line = head.get(key, (default, 0))
        if text not in table:
            raise DemoError(f"unknown {key} '{text}'", span_of_line(src, line), f"expected one of: {', '.join(table)}")
        return table[text]

    def number(key: str, default: float | None) -> float:
        if key not in head:
            if default is None:
                raise DemoError(f"the wearable CSV does not give '{key}'", span_at(src, 1, 1),
                                f"add a header line '# {key} = <length>' (the paper's arm lengths are given by hand)")
            return default
        text, line = head[key]
        try:
            v = float(text)
        except ValueError:
            v = float("nan")
        if not np.isfinite(v) or v <= 0:
            raise DemoError(f"'{key}' must be a positive number, found '{text[:40]}'", span_of_line(src, line))
        return v

    scale = unit("units", _LENGTH_UNITS, "m")
    angle = unit("angle_units", _ANGLE_UNITS, "deg")
    tscale = unit("time_units", _TIME_UNITS, "s")
    lengths = {k: number(k, None) * scale for k in _REQUIRED_KEYS}
    torso = number("torso", 0.50 / scale) * scale
    neck_len = number("neck_length", 0.10 / scale) * scale
    flex_max = number("flex_max", 1.0)
    table = parse_table(src, header_line, "wearable CSV")
    cols = {c: i for i, c in enumerate(table.columns)}
    hdr_span = span_of_line(src, header_line)

    def need(names: list[str]) -> np.ndarray:
        missing = [c for c in names if c not in cols]
        if missing:
            raise DemoError(f"the wearable CSV has no column(s) {', '.join(missing)}", hdr_span,
                            "see docs/demos.md for the columns of the wearable format")
        return table.values[:, [cols[c] for c in names]]

    n = table.values.shape[0]
    times = need(["time"])[:, 0] * tscale
    if n > 1 and not (np.diff(times) > 0).all():
        r = int(np.flatnonzero(~(np.diff(times) > 0))[0]) + 1
        raise DemoError(f"the time column does not increase at row {r + 1}", span_of_line(src, table.row_lines[r]))
    times = times - times[0]
    positions = np.full((n, len(JOINTS), 3), np.nan)
    orientations = np.full((n, len(JOINTS), 3, 3), np.nan)
    warns: list[Diagnostic] = []
    for s in ("l", "r"):
        shoulder = need([f"{s}_shoulder_{a}" for a in "xyz"]) * scale
        wrist = need([f"{s}_wrist_{a}" for a in "xyz"]) * scale
        mat_cols = [f"{s}_wrist_R{i}{j}" for i in range(3) for j in range(3)]
        quat_cols = [f"{s}_wrist_q{c}" for c in "wxyz"]
        if all(c in cols for c in mat_cols):
            rot = need(mat_cols).reshape(n, 3, 3)
            err = np.abs(rot @ np.swapaxes(rot, 1, 2) - np.eye(3)).max(axis=(1, 2))
            det = np.linalg.det(rot)
            bad = (err > 0.05) | (det < 0)
            if bad.any():
                r = int(np.flatnonzero(bad)[0])
                raise DemoError(f"{s}_wrist_R00..R22 in row {r + 1} is not a rotation matrix "
                                f"(|R Rᵀ - I| = {err[r]:.3f}, det = {det[r]:.3f})",
                                span_of_line(src, table.row_lines[r]), "expected an orthonormal matrix, row-major")
            u, _, vt = np.linalg.svd(rot)
            rot = u @ vt  # nearest rotation: sensor noise only
        elif all(c in cols for c in quat_cols):
            q = need(quat_cols)
            norms = np.linalg.norm(q, axis=1)
            if (norms < 0.5).any() or (norms > 1.5).any():
                r = int(np.flatnonzero((norms < 0.5) | (norms > 1.5))[0])
                raise DemoError(f"{s}_wrist_qw..qz in row {r + 1} is not a unit quaternion (norm {norms[r]:.3f})",
                                span_of_line(src, table.row_lines[r]))
            rot = _quat_matrices(q)
        else:
            raise DemoError(f"the wearable CSV gives no orientation for the {s} wrist", hdr_span,
                            f"expected columns {mat_cols[0]}..{mat_cols[-1]} or {', '.join(quat_cols)}")
        upper, fore = lengths[f"{s}_upper_arm"], lengths[f"{s}_forearm"]
        elbow = elbow_from_wrist(wrist, rot, fore)
        measured = float(np.median(np.linalg.norm(elbow - shoulder, axis=1)))
        if abs(measured - upper) > 0.2 * upper:
            warns.append(Diagnostic(
                f"the {s} shoulder-to-elbow distance is {measured:.3f} m but {s}_upper_arm declares {upper:.3f} m",
                span_of_line(src, head[f"{s}_upper_arm"][1]), "check the arm lengths or the shoulder sensor", "warning"))
        for name, value in (("shoulder", shoulder), ("elbow", elbow), ("wrist", wrist), ("hand", wrist)):
            positions[:, JOINT_INDEX[f"{s}_{name}"]] = value
        for name in ("elbow", "wrist", "hand"):
            orientations[:, JOINT_INDEX[f"{s}_{name}"]] = rot
    neck = 0.5 * (positions[:, JOINT_INDEX["l_shoulder"]] + positions[:, JOINT_INDEX["r_shoulder"]])
    down = np.array([0.0, 0.0, -1.0])
    positions[:, JOINT_INDEX["neck"]] = neck
    positions[:, JOINT_INDEX["pelvis"]] = neck + torso * down
    positions[:, JOINT_INDEX["chest"]] = neck + (torso / 3.0) * down
    neck_cols = ["neck_roll", "neck_pitch", "neck_yaw"]
    if any(c in cols for c in neck_cols):
        ang = need(neck_cols) * angle
        r_neck = neck_rotation(ang[:, 0], ang[:, 1], ang[:, 2])
        orientations[:, JOINT_INDEX["neck"]] = r_neck
        orientations[:, JOINT_INDEX["head"]] = r_neck
        positions[:, JOINT_INDEX["head"]] = neck + r_neck[:, :, 2] * neck_len
    else:
        positions[:, JOINT_INDEX["head"]] = neck - neck_len * down
    flex = None
    if "l_flex" in cols or "r_flex" in cols:
        flex = np.clip(need(["l_flex", "r_flex"]) / flex_max, 0.0, 1.0)
        flex.setflags(write=False)
    for w in warns:
        warnings.warn(w.render(), stacklevel=2)
    for a in (times, positions, orientations):
        a.setflags(write=False)
    meta = {"format": "wearable-csv", "torso": torso, "neck_length": neck_len, "warnings": tuple(warns),
            "read_seconds": time.perf_counter() - t0}
    arm_lengths = {s: (lengths[f"{s}_upper_arm"], lengths[f"{s}_forearm"]) for s in ("l", "r")}
    return Demo(source=src.file, times=times, positions=positions, orientations=orientations,
                arm_lengths=arm_lengths, hand_flex=flex, skeleton="wearable", meta=meta)


def write_wearable_csv(path: str | Path, times: np.ndarray, shoulders: Mapping[str, np.ndarray],
                       wrists: Mapping[str, np.ndarray], wrist_rotations: Mapping[str, np.ndarray],
                       arm_lengths: Mapping[str, tuple[float, float]], *,
                       neck_angles: np.ndarray | None = None, flex: np.ndarray | None = None,
                       torso: float | None = None, neck_length: float | None = None) -> Path:
    """Write a wearable CSV (metres, seconds, degrees, rotation matrices).

    Args:
        times: ``(n,)`` seconds.
        shoulders, wrists: ``{"l": (n, 3), "r": (n, 3)}`` metres, transmitter frame.
        wrist_rotations: ``{"l": (n, 3, 3), "r": (n, 3, 3)}``.
        arm_lengths: ``{"l": (upper, fore), "r": (upper, fore)}`` metres.
        neck_angles: ``(n, 3)`` roll, pitch, yaw in degrees, or None.
        flex: ``(n, 2)`` left/right closure in [0, 1], or None.

    Returns:
        the path written.
    """
    path = Path(path)
    lines = ["# mscript wearable v1", "# units = m", "# angle_units = deg", "# time_units = s"]
    for s in ("l", "r"):
        lines.append(f"# {s}_upper_arm = {arm_lengths[s][0]:.6f}")
        lines.append(f"# {s}_forearm = {arm_lengths[s][1]:.6f}")
    if torso is not None:
        lines.append(f"# torso = {torso:.6f}")
    if neck_length is not None:
        lines.append(f"# neck_length = {neck_length:.6f}")
    cols = ["time"]
    blocks = [np.asarray(times, float)[:, None]]
    for s in ("l", "r"):
        cols += [f"{s}_shoulder_{a}" for a in "xyz"] + [f"{s}_wrist_{a}" for a in "xyz"]
        cols += [f"{s}_wrist_R{i}{j}" for i in range(3) for j in range(3)]
        blocks += [np.asarray(shoulders[s], float), np.asarray(wrists[s], float),
                   np.asarray(wrist_rotations[s], float).reshape(-1, 9)]
    if neck_angles is not None:
        cols += ["neck_roll", "neck_pitch", "neck_yaw"]
        blocks.append(np.asarray(neck_angles, float))
    if flex is not None:
        cols += ["l_flex", "r_flex"]
        blocks.append(np.asarray(flex, float))
    data = np.hstack(blocks)
    lines.append(",".join(cols))
    lines += [",".join(f"{v:.9g}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
