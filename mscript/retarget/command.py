"""``mscript retarget DEMO --robot NAME [--using "left arm"] -o OUT.csv [--no-cache]``.

Writes the dense retargeted motion at the demo's frame rate as CSV: header
``time,<URDF joint name>,...`` (every actuated joint; undriven joints at the
standing posture), radians, seconds from 0. Prints a summary.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from mscript.progress import ProgressBar

__all__ = ["add_arguments", "run", "write_csv", "summary"]

#: Clips longer than this (seconds) show a progress bar (on a terminal).
PROGRESS_AFTER_S = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``retarget`` command's arguments to ``parser``."""
    parser.add_argument("demo", metavar="DEMO", help="demonstration file (.bvh, .mvnx, .csv)")
    parser.add_argument("--robot", required=True, metavar="NAME",
                        help="bundled robot name (g1, talos, romeo, icub) or a profile .toml path")
    parser.add_argument("--urdf", default=None, metavar="URDF", help="use this URDF instead of the profile's")
    parser.add_argument("--using", default="upper body", metavar="LIMBS",
                        help="'left arm', 'right arm', 'both arms' or 'upper body' (default)")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="where to write the joint CSV")
    parser.add_argument("--no-cache", action="store_true", help="recompute even when a cached result exists")


def _ranges(frames) -> str:
    frames = list(frames)
    if not frames:
        return "none"
    parts, start, prev = [], frames[0], frames[0]
    for f in frames[1:] + [None]:
        if f is not None and f == prev + 1:
            prev = f
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if f is not None:
            start = prev = f
    if len(parts) > 8:
        return ", ".join(parts[:8]) + f", ... ({len(parts) - 8} more spans)"
    return ", ".join(parts)


def summary(path, robot) -> str:
    """Human-readable summary of a :class:`~mscript.retarget.ik.JointPath`."""
    from mscript.retarget.ik import BOUND_POSITION, BOUND_VELOCITY

    lines = [f"{path.n_frames} frames, {path.duration:.2f} s at {path.frame_rate:.1f} Hz onto {path.robot} "
             f"({', '.join(path.limbs)})"]
    for side in sorted(path.wrist_error):
        w, e = path.wrist_error[side], path.elbow_error[side]
        lines.append(f"  {side} wrist error: mean {w.mean():.3f}, worst {w.max():.3f} (fraction of arm length, "
                     f"worst at frame {int(w.argmax())}); elbow direction: mean {e.mean():.1f} deg, worst {e.max():.1f} deg")
    frames = path.bound_frames
    if frames:
        pos = np.where(np.any(path.bound == BOUND_POSITION, axis=1))[0]
        vel = np.where(np.any(path.bound == BOUND_VELOCITY, axis=1))[0]
        if len(pos):
            joints = sorted({path.joint_names[j] for j in np.where(np.any(path.bound == BOUND_POSITION, axis=0))[0]})
            lines.append(f"  at a position limit in {len(pos)} frames ({_ranges(pos)}): {', '.join(joints)}")
        if len(vel):
            joints = sorted({path.joint_names[j] for j in np.where(np.any(path.bound == BOUND_VELOCITY, axis=0))[0]})
            lines.append(f"  held back by the velocity limit in {len(vel)} frames ({_ranges(vel)}): {', '.join(joints)}")
    else:
        lines.append("  no limit bound the solution")
    return "\n".join(lines)


def write_csv(path, out: Path) -> None:
    """Write ``time,<joints>`` rows whole or not at all (:mod:`mscript.fileio`)."""
    import io

    from mscript.fileio import write_output

    buf = io.StringIO()
    buf.write(",".join(("time",) + tuple(path.joint_names)) + "\n")
    table = np.column_stack([path.times - path.times[0], path.q]) if path.n_frames else np.zeros((0, 1))
    np.savetxt(buf, table, delimiter=",", fmt="%.9g")
    write_output(out, buf.getvalue().encode("utf-8"))


def run(args: argparse.Namespace, stdout: TextIO | None = None) -> int:
    """Run the command; raises :class:`MscriptError` on user errors, returns 0 on success."""
    from mscript.demos import read_demo
    from mscript.retarget import Cache, limbs_for, retarget
    from mscript.robots import load_robot

    stdout = stdout or sys.stdout
    limbs = limbs_for(args.using)
    robot = load_robot(args.robot, urdf=getattr(args, "urdf", None))
    demo = read_demo(args.demo)
    cache = None if getattr(args, "no_cache", False) else Cache.default()
    bar = ProgressBar(f"retargeting onto {robot.name}") if demo.duration > PROGRESS_AFTER_S else None
    try:
        path = retarget(demo, robot, limbs, cache=cache, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    write_csv(path, Path(args.output))
    print(summary(path, robot), file=stdout)
    print(f"wrote {args.output}", file=stdout)
    return 0
