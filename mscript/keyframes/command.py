"""``mscript keyframes DEMO --robot NAME [--using LIMBS] -o OUT.json [--no-cache] [--postures-only]``.

Retargets the demo (cached), extracts key frames and writes JSON::

    {"robot": "g1", "source": "...", "joint_names": [...], "limbs": [...],
     "interpolation": "quintic",
     "keyframes": [{"index": 0, "time": 0.0, "q": [...], "dq": [...], "ddq": [...]}, ...],
     "frames": 187, "rms_error_deg": 1.2, "max_error_deg": 6.5}

``index`` is the frame in the dense retargeted motion, ``time`` seconds
from 0, ``q`` radians in ``joint_names`` order, ``dq`` and ``ddq`` the
velocity (rad/s) and acceleration (rad/s^2) the key carries: each interval
is played as the quintic curve that matches both keys' ``q``, ``dq`` and
``ddq`` (:mod:`mscript.keyframes.tangent`). ``--postures-only`` writes
postures alone (``"interpolation": "spline"``, no ``dq``/``ddq``), played as
a C2 cubic spline through them; that needs more keys. The errors are the worst
joint's RMS and the largest error of any joint, degrees, of playback from
the key frames (the timing stage's path through them, inside the robot's
position limits) against the dense motion. The file is written atomically.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TextIO


__all__ = ["add_arguments", "run", "to_json", "write_json"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``keyframes`` command's arguments to ``parser``."""
    parser.add_argument("demo", metavar="DEMO", help="demonstration file (.bvh, .mvnx, .csv)")
    parser.add_argument("--robot", required=True, metavar="NAME",
                        help="bundled robot name (g1, talos, romeo, icub) or a profile .toml path")
    parser.add_argument("--urdf", default=None, metavar="URDF", help="use this URDF instead of the profile's")
    parser.add_argument("--using", default="upper body", metavar="LIMBS",
                        help="'left arm', 'right arm', 'both arms' or 'upper body' (default)")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.json", help="where to write the key frames")
    parser.add_argument("--no-cache", action="store_true", help="recompute the retargeting even when cached")
    parser.add_argument("--paper", action="store_true",
                        help="Lowe + Fuzzy ART only, without the error-bounded refinement")
    parser.add_argument("--postures-only", action="store_true",
                        help="key frames without velocities and accelerations, played as a cubic spline "
                             "through the postures (more keys)")


def to_json(motion, error) -> dict:
    """The JSON document for a :class:`~mscript.keyframes.KeyframeMotion` and its error."""
    return {
        "robot": motion.robot,
        "source": motion.source,
        "joint_names": list(motion.joint_names),
        "limbs": list(motion.limbs),
        "interpolation": motion.interpolation,
        "keyframes": [_key(motion, k) for k in range(motion.n_keyframes)],
        "frames": int(motion.frames),
        "rms_error_deg": round(error.worst_rms_deg, 6),
        "max_error_deg": round(error.worst_max_deg, 6),
    }


def _key(motion, k: int) -> dict:
    key = {"index": int(motion.indices[k]), "time": float(motion.times[k]), "q": [float(v) for v in motion.q[k]]}
    if motion.velocities is not None:
        key["dq"] = [float(v) for v in motion.velocities[k]]
        key["ddq"] = [float(v) for v in motion.accelerations[k]]
    return key


def write_json(doc: dict, out: Path) -> None:
    """Write ``doc`` whole or not at all (:mod:`mscript.fileio`)."""
    from mscript.fileio import write_output

    write_output(out, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))


def run(args: argparse.Namespace, stdout: TextIO | None = None) -> int:
    """Run the command; raises :class:`MscriptError` on user errors, returns 0 on success."""
    from mscript.demos import read_demo
    from mscript.keyframes.motion import KeyframeOptions, extract_keyframes
    from mscript.retarget import Cache, limbs_for, retarget
    from mscript.robots import load_robot

    stdout = stdout or sys.stdout
    limbs = limbs_for(args.using)
    robot = load_robot(args.robot, urdf=getattr(args, "urdf", None))
    demo = read_demo(args.demo)
    cache = None if getattr(args, "no_cache", False) else Cache.default()
    path = retarget(demo, robot, limbs, cache=cache)
    options = KeyframeOptions(refine=not getattr(args, "paper", False),
                              interpolation="spline" if getattr(args, "postures_only", False) else "quintic")
    motion = extract_keyframes(path, options, source=str(args.demo),
                               position_limits=(robot.lower, robot.upper))
    error = motion.error(path)
    write_json(to_json(motion, error), Path(args.output))
    print(f"{motion.n_keyframes} key frames from {motion.frames} frames ({motion.compression:.1f}x) onto "
          f"{robot.name}; playback error: worst joint RMS {error.worst_rms_deg:.2f} deg, "
          f"worst {error.worst_max_deg:.2f} deg", file=stdout)
    print(f"wrote {args.output}", file=stdout)
    return 0
