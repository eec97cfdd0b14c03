"""``mscript plot FILE-or-DEMO [NAME] [--robot R] [--using LIMBS] [--wrist] [--variants ...] -o OUT``.

* A demo file (``.bvh``, ``.mvnx``, ``.csv``) is retargeted onto ``--robot``
  (cached) and its key frames extracted; a ``.motion`` script's motion
  ``NAME`` (default: what its ``play`` lines perform) is built as the
  interpreter builds it, on the script's robot or ``--robot``.
* Without ``--wrist``: the joint angles of the driven joints (degrees
  against seconds, one panel per limb) with the key frames as triangles and
  the playback from them dashed (paper figures 5-7).
* With ``--wrist``: the robot's wrist path (forward kinematics) in 3-D, from
  the front and from above, key frames as squares, and each ``--variants``
  edit overlaid in its own colour (figures 14, 16-18).

The image (``.png``, ``.svg`` or ``.pdf``) is written atomically, and not at
all when anything fails. matplotlib is an optional extra (``mscript[plot]``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from mscript.errors import MscriptError

__all__ = ["add_arguments", "run", "plot"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``plot`` command's arguments to ``parser``."""
    parser.add_argument("file", metavar="FILE", help="a demo file (.bvh, .mvnx, .csv) or a .motion script")
    parser.add_argument("name", metavar="NAME", nargs="?", default=None,
                        help="the script's motion to draw (default: what its play lines perform)")
    parser.add_argument("--robot", default=None, metavar="NAME",
                        help="robot (g1, talos, romeo, icub or a profile .toml); required for a demo file, "
                             "overrides a script's robot")
    parser.add_argument("--using", default=None, metavar="LIMBS",
                        help="limbs for a demo file: 'left arm', 'right arm', 'both arms' or 'upper body' (default)")
    parser.add_argument("--wrist", action="store_true", help="draw the wrist path instead of the joint angles")
    parser.add_argument("--variants", nargs="+", default=[], metavar="EDIT",
                        help="with --wrist: edited variants to overlay, as in a script: "
                             "\"rotate 30deg\" \"scale 1.5\" \"mirror\" \"rotate 20deg about x\"")
    parser.add_argument("--side", choices=("left", "right", "both"), default=None,
                        help="with --wrist: which wrist (default: the ones that move)")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.png", help="image to write (.png, .svg, .pdf)")
    parser.add_argument("--dpi", type=int, default=110, help="resolution of a .png (default 110)")
    parser.add_argument("--no-cache", action="store_true", help="retarget afresh")


def plot(file, name=None, *, output, robot=None, using=None, wrist=False, variants=(), side=None,
         cache=None, title=None, dpi: int = 110) -> dict:
    """Draw and write the picture; returns a summary (``{"output", "kind", ...}``).

    Everything is computed and rendered before the file is written, so on
    any error no file appears.
    """
    from mscript.plot import data as D
    from mscript.plot import draw

    fmt = draw.check_output(output)
    if not 20 <= int(dpi) <= 600:
        raise MscriptError(f"--dpi must be between 20 and 600, not {dpi}")
    draw.require_matplotlib()
    file = Path(file)
    is_demo = file.suffix.lower() in D.DEMO_EXTENSIONS
    if is_demo:
        if name is not None:
            raise MscriptError(f"'{file}' is a demo file: it has no motions to name ('{name}')",
                               hint=f"mscript plot {file} --robot NAME -o {output}")
        if robot is None:
            raise MscriptError("a demo file needs --robot NAME to be retargeted", hint="e.g. --robot g1")
        if not file.is_file():
            raise MscriptError(f"'{file}': no such file")
    elif using is not None:
        raise MscriptError("--using is for demo files; a script's actions say which limbs they use")
    if variants and not wrist:
        raise MscriptError("--variants draws wrist paths: add --wrist")
    using = using or "upper body"
    if wrist:
        paths = D.wrist_paths(file, robot, name=name, using=using, variants=variants, cache=cache)
        sides = None if side is None else (("left", "right") if side == "both" else (side,))
        if sides is not None:
            missing = [s for s in sides if s not in paths[0].positions]
            if missing:
                raise MscriptError(f"the {missing[0]} arm is not driven by this motion",
                                   hint="driven: " + ", ".join(paths[0].positions))
        what = f"{file.name}" + (f": {name}" if name else "")
        head = title or (f"wrist path of {what} on {paths[0].robot}"
                         + (f", with {', '.join(variants)}" if variants else "")
                         + f" ({len(paths[0].key_index)} key frames)")
        image = draw.wrist_figure(paths, fmt, title=head, sides=sides, dpi=dpi)
        summary = {"kind": "wrist", "paths": paths}
    else:
        motion = (D.demo_motion(file, robot, using, cache=cache) if is_demo
                  else D.script_motion(file, name, robot, cache=cache))
        image = draw.joint_figure(motion, fmt, title=title, dpi=dpi)
        summary = {"kind": "joints", "motion": motion}
    summary["output"] = draw.save(image, output)
    summary["bytes"] = len(image)
    return summary


def run(args: argparse.Namespace, stdout: TextIO | None = None) -> int:
    """Run the command; raises :class:`MscriptError` on user errors, returns 0 on success."""
    from mscript.retarget import Cache

    stdout = stdout or sys.stdout
    cache = None if getattr(args, "no_cache", False) else Cache.default()
    out = plot(args.file, args.name, output=args.output, robot=args.robot, using=args.using, wrist=args.wrist,
               variants=tuple(args.variants or ()), side=getattr(args, "side", None), cache=cache,
               dpi=getattr(args, "dpi", 110))
    if out["kind"] == "joints":
        m = out["motion"]
        print(f"{len(m.key_index)} key frames of {m.n_frames} frames on {m.robot.name}; playback error: "
              f"worst joint RMS {m.worst_rms_deg:.2f} deg, max {m.worst_max_deg:.2f} deg", file=stdout)
    else:
        for p in out["paths"]:
            for w in p.warnings:
                print(f"warning: {p.label}: {w.message}", file=sys.stderr)
        print(f"{len(out['paths'])} wrist path(s): " + ", ".join(p.label for p in out["paths"]), file=stdout)
    print(f"wrote {out['output']}", file=stdout)
    return 0
