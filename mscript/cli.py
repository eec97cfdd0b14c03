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


# -- run ----------------------------------------------------------------------

def _percent(text: str) -> float:
    t = text.strip()
    try:
        v = float(t[:-1]) / 100.0 if t.endswith("%") else float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction like 80% or 0.8, not '{text}'") from None
    if not (0 < v <= 1):
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 100%], not '{text}'")
    return v


def _hertz(text: str) -> float:
    t = text.strip()
    t = t[:-2] if t.lower().endswith("hz") else t
    try:
        v = float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate like 100 or 100Hz, not '{text}'") from None
    if not (0 < v <= 10000):
        raise argparse.ArgumentTypeError(f"expected a rate in (0, 10000] Hz, not '{text}'")
    return v


def _add_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="the .motion script to perform")
    p.add_argument("-o", "--output", metavar="OUT",
                   help="where to write the trajectory: .csv, .json, .npz or .yaml (ROS 2 "
                        "JointTrajectory); default: FILE's name with .csv, in the current folder")
    p.add_argument("--robot", metavar="NAME", help="perform on this robot instead of the script's")
    p.add_argument("--rate", metavar="HZ", type=_hertz, default=100.0,
                   help="output samples per second (default 100)")
    p.add_argument("--velocity-scale", metavar="FRACTION", type=_percent, default=1.0,
                   help="use this fraction of every joint's velocity limit, e.g. 80%% (default 100%%)")
    p.add_argument("--fastest", action="store_true",
                   help="as fast as the limits allow, instead of the demonstrated tempo")
    p.add_argument("--allow-unsafe", action="store_true",
                   help="write the trajectory even if validation fails (the violations go into its metadata)")
    p.add_argument("--no-collision", action="store_true", help="skip the self-collision check")
    p.add_argument("--no-cache", action="store_true", help="do not use the cache of retargeted clips")


def _cmd_run(args: argparse.Namespace) -> int:
    from mscript.interpreter import Interpreter, RunOptions

    script = Path(args.file)
    if not script.is_file():
        _eprint(f"{args.file}: error: no such file")
        return EXIT_ERRORS
    out = Path(args.output) if args.output else Path(script.stem + ".csv")
    from mscript.export import FORMATS, write_trajectory

    if out.suffix.lower() not in FORMATS:
        _eprint(f"error: cannot write '{out}': unknown format; use one of {', '.join(sorted(FORMATS))}")
        return EXIT_USAGE
    interp = Interpreter(RunOptions(robot=args.robot, rate=args.rate, velocity_scale=args.velocity_scale,
                                    fastest=args.fastest, allow_unsafe=args.allow_unsafe,
                                    collision=not args.no_collision, cache=not args.no_cache))
    if sys.stderr.isatty():
        def status(label: str) -> None:
            sys.stderr.write(f"\r\x1b[Kretargeting {label} ...")
            sys.stderr.flush()

        interp.progress = status
    try:
        traj = interp.run_file(script)
    except MscriptError as exc:
        if interp.progress is not None:
            sys.stderr.write("\r\x1b[K")
        for w in interp.warnings:
            _eprint(w.render())
        _eprint(exc.render())
        return EXIT_ERRORS
    finally:
        if interp.progress is not None:
            sys.stderr.write("\r\x1b[K")
    for w in interp.warnings:
        _eprint(w.render())
    write_trajectory(traj, out)
    report = interp.last_report
    print(f"{script}: {traj.duration:.2f} s on {traj.robot}, {traj.n_samples} samples at {traj.rate:g} Hz "
          f"-> {out}")
    if report is not None and hasattr(report, "summary"):
        print(report.summary())
    if interp.warnings:
        print(f"{len(interp.warnings)} warning{'s' if len(interp.warnings) != 1 else ''}")
    return EXIT_OK


# -- library and show ---------------------------------------------------------

def _add_library(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", nargs="?",
                   help="a .motion script (default: every script on the search path)")
    p.add_argument("--robot", metavar="NAME",
                   help="give each motion's duration on this robot (retargets, cached)")


def _library_scripts() -> list[Path]:
    from mscript.resources import library_roots

    seen, out = set(), []
    for root in library_roots(os.environ.get("MSCRIPT_PATH")):
        if Path(root).is_dir():
            for p in sorted(Path(root).rglob("*.motion")):
                if p.resolve() not in seen:
                    seen.add(p.resolve())
                    out.append(p)
    return out


def _cmd_library(args: argparse.Namespace) -> int:
    from mscript.models.hierarchy import entries
    from mscript.semantics.check import CheckContext, check_file

    files = [Path(args.file)] if args.file else _library_scripts()
    if args.file and not files[0].is_file():
        _eprint(f"{args.file}: error: no such file")
        return EXIT_ERRORS
    ctx = CheckContext.from_env()
    rows, seen, status = [], set(), EXIT_OK
    for f in files:
        try:
            checked = check_file(f, ctx)
        except MscriptError as exc:
            _eprint(exc.render())
            status = EXIT_ERRORS
            continue
        for e in entries(checked):
            key = (e.name, e.where)
            if key not in seen:
                seen.add(key)
                rows.append((e, checked))
    durations: dict = {}
    if args.robot and rows:
        durations = _durations(rows, args.robot)
    table = [("NAME", "LEVEL", "LIMBS", "DURATION", "DEMO", "DEFINED AT")]
    cwd = Path.cwd()

    def rel(where: str) -> str:
        file, _, line = where.rpartition(":")
        try:
            return f"{Path(file).resolve().relative_to(cwd)}:{line}"
        except ValueError:
            return where

    for e, _ in rows:
        d = durations.get((e.name, e.where))
        table.append((e.name, e.level, ", ".join(e.limbs).replace("_", " ") or "-",
                      f"{d:.2f} s" if isinstance(d, float) else (d or "-"),
                      Path(e.demo).name if e.demo else "-", rel(e.where)))
    widths = [max(len(r[i]) for r in table) for i in range(len(table[0]))]
    for r in table:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return status


def _durations(rows, robot_name: str) -> dict:
    """Demonstrated duration of each motion on the robot (seconds), from
    the cached retargeted clips; stochastic models give their length."""
    from mscript.compose import BuildContext, demonstrated_duration, flatten
    from mscript.interpreter import Interpreter, RunOptions
    from mscript.semantics import lower as L

    interp = Interpreter(RunOptions(robot=robot_name))
    robot = interp.robot(robot_name)
    ctx = BuildContext(robot=robot, cache=interp.cache())
    out = {}
    for e, checked in rows:
        try:
            ir = L.lower_name(checked, e.name)
            if isinstance(ir, L.Stochastic):
                out[(e.name, e.where)] = float(ir.seconds)
            else:
                out[(e.name, e.where)] = demonstrated_duration(flatten(ir, ctx))
        except MscriptError as exc:
            out[(e.name, e.where)] = f"error: {exc.message}"
    return out


def _add_show(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="a .motion script")
    p.add_argument("name", metavar="NAME", help="the motion to show")
    p.add_argument("--png", metavar="OUT", help="also draw the tree to this image (.png or .svg)")


def _cmd_show(args: argparse.Namespace) -> int:
    from mscript.errors import did_you_mean
    from mscript.models.hierarchy import draw_tree, render_tree, tree
    from mscript.semantics.check import check_file

    if not Path(args.file).is_file():
        _eprint(f"{args.file}: error: no such file")
        return EXIT_ERRORS
    checked = check_file(args.file)
    if args.name not in checked.definitions:
        raise MscriptError(f"'{args.name}' is not defined in {args.file}",
                           hint=did_you_mean(args.name, checked.definitions)
                           or "defined: " + ", ".join(sorted(checked.definitions)))
    node = tree(checked, args.name)
    print(render_tree(node))
    if args.png:
        print(f"wrote {draw_tree(node, args.png)}")
    return EXIT_OK


# -- the parser ---------------------------------------------------------------

def _external(module: str) -> tuple[Callable, Callable]:
    """A sub-command that lives in a stage's own ``command`` module."""

    def add(p: argparse.ArgumentParser) -> None:
        __import__(module, fromlist=["add_arguments"]).add_arguments(p)

    def run(args: argparse.Namespace) -> int:
        if module == "mscript.models.command" and str(args.file).endswith(".motion"):
            return _graph_of_script(args)
        return __import__(module, fromlist=["run"]).run(args)

    return add, run


def _graph_of_script(args: argparse.Namespace) -> int:
    """``mscript graph FILE.motion NAME -o graph.png``: the model of one
    stochastic definition, on the script's robot (or --robot)."""
    from mscript.compose import BuildContext, learn_stochastic
    from mscript.errors import did_you_mean
    from mscript.interpreter import Interpreter, RunOptions
    from mscript.models.command import graph_figure
    from mscript.semantics import lower as L

    interp = Interpreter(RunOptions(robot=args.robot, cache=not args.no_cache))
    checked = interp.check(args.file)
    stochastic = sorted(n for n, d in checked.definitions.items() if d.kind == "stochastic")
    if not args.name or args.name not in stochastic:
        what = f"'{args.name}' is not a stochastic definition of {args.file}" if args.name else \
            f"name the stochastic definition of {args.file} to draw"
        raise MscriptError(what, hint=(did_you_mean(args.name, stochastic) if args.name else None)
                           or ("its stochastic definitions: " + (", ".join(stochastic) or "none")))
    ir = L.lower_name(checked, args.name)
    robot = interp.robot(None, checked.robot)
    model, _ = learn_stochastic(ir, BuildContext(robot=robot, cache=interp.cache()))
    out = graph_figure(model, args.output, title=f"{args.name} on {robot.name}: {model.k} clusters")
    print(f"{args.name}: {model.k} clusters, {int(model.counts.sum())} transitions -> {out}")
    return EXIT_OK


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
    cmds["run"] = ("perform a script: a validated, time-parameterized joint trajectory", _add_run, _cmd_run)
    cmds["library"] = ("list the actions, behaviours and scenarios a script defines or imports",
                       _add_library, _cmd_library)
    cmds["show"] = ("print a motion's tree down to its atomic actions", _add_show, _cmd_show)
    here = Path(__file__).resolve().parent
    for name, module, help_text in (
        ("retarget", "mscript.retarget.command", "retarget a demonstration onto a robot (dense joint angles)"),
        ("keyframes", "mscript.keyframes.command", "extract the key frames of a demonstration (paper 4.1)"),
        ("graph", "mscript.models.command", "draw the transition graph of a stochastic model (paper figure 11)"),
        ("plot", "mscript.plot.command",
         "draw joint angles with key frames, or wrist paths with edited variants (paper figures 5-7, 14, 16-18)"),
        ("view", "mscript.view.command", "play a motion on the robot's 3-D model in a browser (self-contained HTML)"),
        ("repl", "mscript.repl.command", "compose motions live: check, play and view as you type"),
    ):
        if (here / Path(*module.split(".")[1:])).with_suffix(".py").is_file():
            add, run = _external(module)
            cmds[name] = (help_text, add, run)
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


#: Thread-count variables of the BLAS libraries numpy and scipy may load.
BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _single_threaded_blas() -> None:
    """Run BLAS on one thread unless the user chose otherwise (before numpy is loaded, when it can still
    take effect). The pipeline's linear algebra is small matrices and long dot products, where extra
    BLAS threads only spin: ``mscript run stdlib_motions/welcome.motion`` cost 1.1-1.2 s of CPU for
    ~1.0 s of wall time with them, 0.8 s without, and retargeting the 63 s dance onto g1 2.2 s of CPU
    for 1.2 s of wall time (3.7-4.5 s on a loaded machine) before its dot products left BLAS."""
    if "numpy" not in sys.modules:
        for name in BLAS_THREAD_VARIABLES:
            os.environ.setdefault(name, "1")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    _single_threaded_blas()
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
