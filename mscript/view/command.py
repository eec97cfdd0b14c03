"""``mscript view FILE [-o out.html] [--robot NAME] [--skeleton]``.

FILE is a ``.motion`` script (run like ``mscript run``: checked, retargeted,
timed and validated) or a demonstration (``.bvh``, ``.mvnx``, ``.csv``),
which is retargeted onto ``--robot`` and shown as is (not timed, not
validated), with the demonstrator's skeleton if ``--skeleton`` is given.
Writes one self-contained HTML file (default: FILE's name with ``.html``,
in the current folder). Needs ``pip install 'mscript[view]'``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mscript.errors import MscriptError

__all__ = ["add_arguments", "run"]

#: Demonstration extensions ``view`` retargets directly.
DEMO_SUFFIXES = (".bvh", ".mvnx", ".csv")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``view`` command's arguments to ``parser``."""
    parser.add_argument("file", metavar="FILE", help="a .motion script, or a demonstration (.bvh, .mvnx, .csv)")
    parser.add_argument("-o", "--output", metavar="OUT.html",
                        help="where to write the page (default: FILE's name with .html, in the current folder)")
    parser.add_argument("--robot", metavar="NAME",
                        help="show on this robot instead of the script's (needed for a demonstration)")
    parser.add_argument("--skeleton", action="store_true",
                        help="show the demonstrator's skeleton beside the robot (a demonstration, or a "
                             "script whose motions all come from one demonstration)")
    parser.add_argument("--using", default="upper body", metavar="LIMBS",
                        help="for a demonstration: the limbs to retarget (default 'upper body')")
    parser.add_argument("--fps", type=float, default=25.0, metavar="N",
                        help="animation frames per second (default 25)")
    parser.add_argument("--allow-unsafe", action="store_true",
                        help="show a script's motion even if it fails validation (the page says so)")
    parser.add_argument("--no-collision", action="store_true", help="skip the self-collision check")
    parser.add_argument("--no-cache", action="store_true", help="do not use the cache of retargeted clips")


def _script_demo(checked) -> Path | None:
    files = sorted({Path(p) for p in checked.demo_files.values()})
    if len(files) != 1:
        raise MscriptError(
            f"--skeleton needs a script whose motions come from one demonstration; this one uses "
            f"{len(files)}" + (f" ({', '.join(f.name for f in files)})" if files else ""),
            hint="view the demonstration itself: mscript view DEMO.bvh --robot NAME --skeleton")
    return files[0]


def _first_action_start(traj) -> float:
    for iv in traj.source_map:
        if iv.span is not None:
            return float(iv.start)
    return 0.0


def _trim_start(checked, demo_path: Path) -> float:
    for d in checked.definitions.values():
        if d.kind == "action" and d.demo is not None and Path(d.demo) == demo_path:
            trim = getattr(d.node, "trim", None)
            return float(trim.start.seconds()) if trim is not None else 0.0
    return 0.0


def run(args: argparse.Namespace) -> int:
    """Run the command; raises :class:`MscriptError` on user errors, returns 0 on success."""
    from mscript.export import write_atomic
    from mscript.view import render_html
    from mscript.view.scene import import_meshcat

    import_meshcat()  # say what to install before any slow work
    src = Path(args.file)
    if not src.is_file():
        raise MscriptError(f"{args.file}: no such file")
    out = Path(args.output) if args.output else Path(src.stem + ".html")
    if not args.fps > 0:
        raise MscriptError(f"--fps must be more than 0, not {args.fps:g}")
    demo = None
    offset = 0.0
    if src.suffix.lower() in DEMO_SUFFIXES:
        from mscript.demos import read_demo
        from mscript.retarget import Cache, limbs_for, retarget
        from mscript.robots import load_robot
        from mscript.view import trajectory_of_path

        if not args.robot:
            raise MscriptError(f"{src.name} is a demonstration: say which robot to show it on",
                               hint=f"mscript view {args.file} --robot g1")
        robot = load_robot(args.robot)
        demo = read_demo(src)
        path = retarget(demo, robot, limbs_for(args.using), cache=None if args.no_cache else Cache.default())
        traj = trajectory_of_path(path, robot)
        title = f"{src.name} retargeted onto {robot.name}"
        if not args.skeleton:
            demo = None
    else:
        from mscript.interpreter import Interpreter, RunOptions

        interp = Interpreter(RunOptions(robot=args.robot, allow_unsafe=args.allow_unsafe,
                                        collision=not args.no_collision, cache=not args.no_cache))
        try:
            traj = interp.run_file(src)
        finally:
            for w in interp.warnings:
                print(w.render(), file=sys.stderr)
        checked = interp.check(src)
        robot = interp.robot(args.robot, checked.robot)  # the one it ran on (cached)
        title = f"{src.name} on {robot.name}"
        if args.skeleton:
            from mscript.demos import read_demo

            demo_path = _script_demo(checked)
            demo = read_demo(demo_path)
            offset = _first_action_start(traj) - _trim_start(checked, demo_path)
    page = render_html(traj, robot, demo=demo, demo_offset=offset, title=title, fps=args.fps)
    write_atomic(out, page.encode("utf-8"))
    size = os.path.getsize(out)
    print(f"{src}: {traj.duration:.2f} s on {robot.name} -> {out} ({size / 1e6:.1f} MB); "
          f"open it in a browser")
    return 0
