"""Writing trajectories: CSV, JSON, NPZ and ROS 2 JointTrajectory YAML.

The format comes from the file's extension. Every file is written whole or
not at all: to a temporary file in the same folder, then renamed over the
target (``os.replace``), so an interrupted or failed run never leaves a
partial output.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from mscript.errors import MscriptError
from mscript.timing.trajectory import Trajectory

__all__ = ["FORMATS", "write_trajectory", "write_atomic", "trajectory_metadata"]

FORMATS = {".csv": "CSV", ".json": "JSON", ".npz": "NumPy NPZ", ".yaml": "ROS 2 YAML", ".yml": "ROS 2 YAML"}


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all (see :mod:`mscript.fileio`)."""
    from mscript.fileio import write_atomic as _write

    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise MscriptError(f"cannot write '{path}': the folder '{folder}' does not exist")
    _write(path, data)


def trajectory_metadata(traj: Trajectory) -> dict:
    """Everything but the samples, as JSON-ready values."""
    meta = {
        "robot": traj.robot,
        "joint_names": list(traj.joint_names),
        "rate_hz": traj.rate,
        "duration_s": traj.duration,
        "samples": traj.n_samples,
        "source_map": [
            {"start": iv.start, "end": iv.end, "label": iv.label,
             "file": iv.span.file if iv.span else None,
             "line": iv.span.line if iv.span else None,
             "column": iv.span.column if iv.span else None}
            for iv in traj.source_map
        ],
    }
    meta.update(_jsonable(traj.meta))
    return meta


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


def _csv(traj: Trajectory) -> bytes:
    buf = io.StringIO()
    buf.write("time," + ",".join(traj.joint_names) + "\n")
    data = np.column_stack([traj.times, traj.q])
    np.savetxt(buf, data, delimiter=",", fmt="%.9g")
    return buf.getvalue().encode()


def _json(traj: Trajectory) -> bytes:
    doc = trajectory_metadata(traj)
    doc["time"] = np.round(traj.times, 9).tolist()
    doc["q"] = np.round(traj.q, 9).tolist()
    doc["qd"] = np.round(traj.qd, 9).tolist()
    doc["qdd"] = np.round(traj.qdd, 9).tolist()
    return (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode()


def _npz(traj: Trajectory) -> bytes:
    buf = io.BytesIO()
    meta = json.dumps(trajectory_metadata(traj), sort_keys=True)
    np.savez_compressed(buf, time=traj.times, q=traj.q, qd=traj.qd, qdd=traj.qdd,
                        joint_names=np.array(traj.joint_names), meta=np.array(meta))
    return buf.getvalue()


def _ros2_yaml(traj: Trajectory) -> bytes:
    """A ``trajectory_msgs/msg/JointTrajectory`` as YAML (``ros2 topic pub`` form)."""
    lines = ["# trajectory_msgs/msg/JointTrajectory written by mscript",
             "header:", "  stamp: {sec: 0, nanosec: 0}", "  frame_id: ''", "joint_names:"]
    lines += [f"- {n}" for n in traj.joint_names]
    lines.append("points:")
    fmt = lambda row: "[" + ", ".join(f"{v:.9g}" for v in row) + "]"  # noqa: E731
    for t, q, qd, qdd in zip(traj.times, traj.q, traj.qd, traj.qdd):
        sec = int(np.floor(t))
        nsec = int(round((t - sec) * 1e9))
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        lines.append(f"- positions: {fmt(q)}")
        lines.append(f"  velocities: {fmt(qd)}")
        lines.append(f"  accelerations: {fmt(qdd)}")
        lines.append("  effort: []")
        lines.append(f"  time_from_start: {{sec: {sec}, nanosec: {nsec}}}")
    return ("\n".join(lines) + "\n").encode()


_WRITERS = {".csv": _csv, ".json": _json, ".npz": _npz, ".yaml": _ros2_yaml, ".yml": _ros2_yaml}


def write_trajectory(traj: Trajectory, path: str | os.PathLike) -> Path:
    """Write ``traj`` to ``path``; the format comes from the extension."""
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise MscriptError(f"cannot write '{path}': unknown format '{path.suffix or '(none)'}'",
                           hint="use one of " + ", ".join(sorted(_WRITERS)))
    write_atomic(path, writer(traj))
    return path
