"""``mscript repl [--robot NAME] [FILE]``: compose motions live."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", nargs="?", help="a .motion script whose definitions start the session")
    p.add_argument("--robot", metavar="NAME", help="perform on this robot (default: FILE's, else g1)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from mscript.repl.app import run_plain, run_repl
    from mscript.repl.session import Session

    if args.file and not Path(args.file).is_file():
        print(f"{args.file}: error: no such file", file=sys.stderr)
        return 1
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        session = Session(robot=args.robot, file=args.file)
        if args.file:
            out = session.load(args.file)
            print(out.text, file=sys.stderr if out.error else sys.stdout)
        return run_plain(session)
    return run_repl(robot=args.robot, file=args.file)
