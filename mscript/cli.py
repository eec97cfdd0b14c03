"""The ``mscript`` command line.

Exit status: 0 when clean, 1 for errors in scripts or demos, 2 for wrong
usage of the command, 3 for an internal error (a bug: one line, with the
version). Each sub-command imports what it needs when it runs, so that
``mscript check`` stays light (no numpy, no Pinocchio, no toppra).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable, Sequence

from mscript import __version__
from mscript.errors import MscriptError

EXIT_OK, EXIT_ERRORS, EXIT_USAGE, EXIT_BUG = 0, 1, 2, 3


def _eprint(text: str) -> None:
    print(text, file=sys.stderr)


# -- check --------------------------------------------------------------------

def _cmd_check(args: argparse.Namespace) -> int:
    from mscript.semantics.check import CheckContext, check_file

    ctx = CheckContext.from_env()
    status = EXIT_OK
    for name in args.files:
        if not Path(name).is_file():
            _eprint(f"{name}: error: no such file")
            status = EXIT_ERRORS
            continue
        try:
            checked = check_file(name, ctx)
        except MscriptError as exc:
            _eprint(exc.render())
            n = len(exc.errors)
            _eprint(f"{name}: {n} error{'s' if n != 1 else ''}")
            status = EXIT_ERRORS
            continue
        for w in checked.warnings:
            _eprint(w.render())
        print(f"{name}: ok")
    return status


# -- fmt ----------------------------------------------------------------------

def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.mscript-tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _cmd_fmt(args: argparse.Namespace) -> int:
    from mscript.syntax.parser import parse
    from mscript.syntax.printer import format_script

    status = EXIT_OK
    for name in args.files:
        if name == "-":
            text = sys.stdin.read()
            try:
                out = format_script(parse(text, "<stdin>"))
            except MscriptError as exc:
                _eprint(exc.render())
                status = EXIT_ERRORS
                continue
            if args.check:
                if out != text:
                    _eprint("<stdin>: not formatted")
                    status = max(status, EXIT_ERRORS)
            else:
                sys.stdout.write(out)
            continue
        path = Path(name)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            _eprint(f"{name}: error: cannot read: {getattr(exc, 'strerror', None) or exc}")
            status = EXIT_ERRORS
            continue
        try:
            out = format_script(parse(text, name))
        except MscriptError as exc:
            _eprint(exc.render())
            status = EXIT_ERRORS
            continue
        if out == text:
            continue
        if args.check:
            print(f"{name}: would reformat")
            status = max(status, EXIT_ERRORS)
        else:
            _write_atomic(path, out)
            print(f"{name}: reformatted")
    return status


# -- the parser ---------------------------------------------------------------

def _external(module: str) -> tuple[Callable, Callable]:
    """A sub-command that lives in a stage's own ``command`` module."""

    def add(p: argparse.ArgumentParser) -> None:
        __import__(module, fromlist=["add_arguments"]).add_arguments(p)

    def run(args: argparse.Namespace) -> int:
        return __import__(module, fromlist=["run"]).run(args)

    return add, run


def _subcommands() -> dict[str, tuple[str, Callable, Callable]]:
    def add_check(p):
        p.add_argument("files", nargs="+", metavar="FILE", help=".motion scripts to check")

    def add_fmt(p):
        p.add_argument("files", nargs="+", metavar="FILE",
                       help=".motion scripts to format in place ('-' for standard input)")
        p.add_argument("--check", action="store_true",
                       help="change nothing; exit 1 when a file is not formatted")

    cmds: dict[str, tuple[str, Callable, Callable]] = {
        "check": ("check scripts and report every error", add_check, _cmd_check),
        "fmt": ("format scripts into canonical form", add_fmt, _cmd_fmt),
    }
    here = Path(__file__).resolve().parent
    if (here / "retarget" / "command.py").is_file():
        add, run = _external("mscript.retarget.command")
        cmds["retarget"] = ("retarget a demonstration onto a robot (dense joint angles)", add, run)
    return cmds


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. Only the ``selected`` sub-command's arguments
    are added (its module imported), so that ``mscript check`` never loads
    the heavy stages; with ``selected=None`` every command is complete."""
    parser = argparse.ArgumentParser(
        prog="mscript",
        description="Turn human demonstrations into safe motions for humanoid robots.",
    )
    parser.add_argument("--version", action="version", version=f"mscript {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, add, run) in _subcommands().items():
        p = sub.add_parser(name, help=help_text, description=help_text[0].upper() + help_text[1:] + ".")
        if selected is None or selected == name:
            add(p)
        p.set_defaults(_run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        selected = next((a for a in argv if not a.startswith("-")), "")
        parser = build_parser(selected)
        args = parser.parse_args(argv)
        if not getattr(args, "_run", None):
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        return int(args._run(args) or 0)
    except SystemExit as exc:  # argparse: --help, --version, usage errors
        code = exc.code
        return code if isinstance(code, int) else (EXIT_OK if code is None else EXIT_USAGE)
    except MscriptError as exc:
        _eprint(exc.render())
        return EXIT_ERRORS
    except KeyboardInterrupt:
        _eprint("interrupted")
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except BaseException as exc:  # noqa: BLE001 - the last line of defence
        _eprint(f"internal error: {type(exc).__name__}: {exc} -- this is a bug in mscript "
                f"{__version__}; please report it with the command you ran")
        if os.environ.get("MSCRIPT_DEBUG"):
            import traceback

            traceback.print_exc()
        return EXIT_BUG
