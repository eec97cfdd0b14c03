"""The REPL's core: a session you can drive without a terminal.

>>> s = Session(robot="g1", journal=False, viewer=False)            # doctest: +SKIP
>>> print(s.handle('action up from "demos/raise_left.bvh" using left arm').text)  # doctest: +SKIP
defined up: atomic action, left arm
>>> s.handle("play up").kind                                         # doctest: +SKIP
'ok'

Every input is checked at once, together with everything defined before
(the session text: a ``robot`` line, then each accepted definition, in the
order typed), as a script in the session's folder, so ``use`` and demo
paths resolve as they would in a script there. An input that does not
check changes nothing and its errors are shown against the input itself
(``<input>:1:24: error: ...`` with the line and a caret). Typing a
definition again replaces the earlier one.

``play MOTION`` retargets (the retargeted clips are cached on disk), times
and validates the motion and publishes its page to the viewer server.
"""

from __future__ import annotations

import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path

from mscript.errors import Diagnostic, MscriptError, ScriptError, Span, did_you_mean, register_source
from mscript.syntax import ast as A

__all__ = ["Session", "Output", "COMMANDS", "needs_more"]

#: Commands and their one-line help.
COMMANDS = {
    ":help": "this list",
    ":robot": ":robot NAME  perform on another robot (g1, talos, romeo, icub)",
    ":list": "every definition, with its level and limbs",
    ":show": ":show NAME  the tree of a motion down to its atomic actions",
    ":save": ":save [FILE]  everything defined this session, as a formatted .motion script",
    ":load": ":load FILE  take the definitions of a script into the session",
    ":export": ":export NAME FILE  NAME's trajectory to .csv, .json, .npz or .yaml",
    ":quit": "leave (the session stays in the journal until it is saved)",
}

_DEFS = (A.Action, A.Alias, A.Behaviour, A.Scenario, A.Stochastic)


@dataclass
class Output:
    """What one input gave: ``text`` to show and its ``kind``.

    ``kind`` is ``ok``, ``info``, ``error``, ``empty`` or ``quit``.
    ``timings`` holds the seconds of each stage of a ``play``;
    ``version`` the viewer page's version after it.
    """

    text: str = ""
    kind: str = "ok"
    timings: dict = field(default_factory=dict)
    version: int | None = None

    @property
    def error(self) -> bool:
        return self.kind == "error"


def _code_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def needs_more(text: str) -> bool:
    """Whether a multi-line input goes on: its first code line ends with
    ``:`` (a block) and it does not end with a blank line yet."""
    code = _code_lines(text)
    if not code or code[0].lstrip().startswith(":"):
        return False
    first = code[0].split("#", 1)[0].rstrip()
    if not first.endswith(":"):
        return False
    return text.split("\n")[-1].strip() != ""


def _chunks(text: str, sts) -> list[tuple]:
    """Each statement with its source lines (comments before it included)
    and the input line number where they start."""
    lines = text.splitlines()
    out = []
    for i, st in enumerate(sts):
        first = 1 if i == 0 else sts[i - 1].span.end_line + 1
        last = len(lines) if i == len(sts) - 1 else st.span.end_line
        while first < last and not lines[first - 1].strip():
            first += 1
        out.append((st, "\n".join(lines[first - 1:last]).rstrip(), first))
    return out


@dataclass
class _Entry:
    name: str | None  # None: a 'use' line
    text: str


class Session:
    """The REPL's state and commands; see the module documentation.

    Args:
        robot: the robot to perform on (default: FILE's, else ``g1``).
        file: a script whose definitions start the session (``:load``).
        folder: where the session's script lives (relative paths resolve
            from there); default FILE's folder, else the current folder.
        journal: a :class:`~mscript.repl.journal.Journal`, True for the
            default one of ``folder``, or False for none.
        viewer: a :class:`~mscript.repl.server.ViewerServer`, True to start
            one on 127.0.0.1 on the first ``play``, or False for none.
        interpreter: the :class:`~mscript.Interpreter` that builds motions.
        three_d: also publish the 3-D view (in the background) when it is
            installed; see :mod:`mscript.repl.viewer`.
    """

    def __init__(self, robot: str | None = None, file: str | None = None, *, folder=None,
                 journal=True, viewer=True, interpreter=None, three_d: bool = True) -> None:
        import threading

        from mscript.interpreter import Interpreter, RunOptions

        self.folder = Path(folder) if folder else (Path(file).resolve().parent if file else Path.cwd())
        self.filename = str(self.folder / "<repl>.motion")
        self.interp = interpreter or Interpreter(RunOptions())
        self.entries: list[_Entry] = []
        self.robot_stmt = f"robot {robot or 'g1'}"
        self._robot_given = robot is not None
        self.file = file
        self.checked = None
        self.memo = True
        self._memo: dict = {}
        self.last_trajectory = None
        self.last_timings: dict = {}
        self._viewer_opt = viewer
        self.viewer = viewer if viewer not in (True, False, None) else None
        if journal is True:
            from mscript.repl.journal import Journal

            journal = Journal(self.folder)
        self.journal = journal or None
        self._replaying = False
        self.three_d = three_d
        self.background_error: str | None = None
        self._render_lock = threading.Lock()
        self._render_thread = None
        self._render_job = None
        self._saved_since_change = True
        self.checked = self._check(self._compose(self.entries, self.robot_stmt)[0])

    # -- the session text
    def _compose(self, entries, robot_stmt, new: tuple = (), extra: tuple = ()):
        """The session script: ``(text, where)``; ``where`` maps a line number
        of the text to ``(input line)`` for the lines of the new input."""
        lines = [robot_stmt]
        where: dict[int, int] = {}
        for e in entries:
            start = len(lines) + 1
            lines.extend(e.text.splitlines())
            if any(e is n for n, _ in new):
                first = next(off for n, off in new if n is e)
                for i in range(start, len(lines) + 1):
                    where[i] = first + (i - start)
        for text, first in extra:
            start = len(lines) + 1
            lines.extend(text.splitlines())
            for i in range(start, len(lines) + 1):
                where[i] = first + (i - start)
        return "\n".join(lines) + "\n", where

    def _context(self):
        import os

        from mscript.semantics.check import CheckContext

        env = os.environ.get("MSCRIPT_PATH")
        extra = self.interp.options.search_path
        return CheckContext(mscript_path=os.pathsep.join(p for p in (extra, env) if p) or None)

    def _check(self, text: str, where: dict | None = None):
        from mscript.semantics.check import check_text

        try:
            return check_text(text, self.filename, self._context())
        except ScriptError as exc:
            raise ScriptError(diagnostics=[self._remap(d, text, where or {}) for d in exc.diagnostics]) \
                from None

    def _remap_span(self, span: Span | None, where: dict) -> Span | None:
        if span is None or span.file != self.filename:
            return span
        if span.line in where:
            line = where[span.line]
            end = where.get(span.end_line, line + span.end_line - span.line)
            return Span("<input>", line, span.column, end, span.end_column)
        return Span("<session>", span.line, span.column, span.end_line, span.end_column)

    def _remap(self, d: Diagnostic, text: str, where: dict) -> Diagnostic:
        register_source("<session>", text)
        return Diagnostic(d.message, self._remap_span(d.span, where), d.hint, d.severity,
                          tuple((m, self._remap_span(s, where)) for m, s in d.notes))

    @property
    def text(self) -> str:
        """The session script so far (what ``:save`` formats)."""
        return self._compose(self.entries, self.robot_stmt)[0]

    @property
    def names(self) -> list[str]:
        """Every visible definition, imported ones too."""
        return sorted(self.checked.definitions) if self.checked else []

    # -- input
    def handle(self, text: str) -> Output:
        """One complete input: definitions, ``play``, or a ``:command``."""
        try:
            if not _code_lines(text):
                return Output("", "empty")
            stripped = text.strip()
            if stripped.startswith(":"):
                return self._command(stripped)
            return self._statements(text)
        except MscriptError as exc:
            return Output(exc.render(), "error")

    def _statements(self, text: str, journal: bool = True, plays: bool = True) -> Output:
        from mscript.syntax.parser import parse
        from mscript.syntax.printer import format_statement

        text = text.rstrip() + "\n"
        script = parse(text, "<input>")
        chunks = _chunks(text, script.statements)
        robot_stmt = self.robot_stmt
        entries = list(self.entries)
        new: list = []
        extra: list = []
        said: list[str] = []
        kept: list[str] = []
        play_sts = []
        for st, chunk, first in chunks:
            if isinstance(st, (A.RobotBuiltin, A.RobotUrdf)):
                robot_stmt = "\n".join(format_statement(st))
                said.append(f"robot {st.name.name}" if isinstance(st, A.RobotBuiltin) else "robot changed")
                kept.append(chunk)
            elif isinstance(st, A.Play):
                play_sts.append((st, chunk, first))
            else:
                name = st.name.name if isinstance(st, _DEFS) else None
                entry = _Entry(name, chunk)
                old = next((i for i, e in enumerate(entries) if name and e.name == name), None)
                if old is not None:
                    entries[old] = entry
                else:
                    entries.append(entry)
                new.append((entry, first))
                kept.append(chunk)
        for st, chunk, first in play_sts:
            extra.append((chunk, first))
        composed, where = self._compose(entries, robot_stmt, tuple(new), tuple(extra) if plays else ())
        t = time.perf_counter()
        checked = self._check(composed, where)
        self._last_check_s = time.perf_counter() - t
        # accepted
        redefined = {e.name for e in self.entries if e.name}
        self.entries = entries
        self.robot_stmt = robot_stmt
        if plays and play_sts:
            self.checked = self._check(self._compose(entries, robot_stmt)[0])
        else:
            self.checked = checked
        if kept and journal and self.journal is not None:
            self.journal.append({"kind": "input", "text": "\n".join(kept)})
        if kept:
            self._saved_since_change = False
        for entry, _ in new:
            if entry.name is None:
                said.append(f"using {entry.text.strip()}")
                continue
            d = checked.definitions[entry.name]
            limbs = ", ".join(sorted(d.limbs)).replace("_", " ") or "no limbs"
            verb = "redefined" if entry.name in redefined else "defined"
            said.append(f"{verb} {entry.name}: {d.level}, {limbs}")
        warnings = [self._remap(w, composed, where).render() for w in checked.warnings
                    if w.span is not None and w.span.file == self.filename and w.span.line in where]
        out = Output("\n".join(warnings + said))
        if plays:
            for st, chunk, first in play_sts:
                res = self._play(st.motion, checked, chunk.strip())
                out.text = "\n".join(t for t in (out.text, res.text) if t)
                out.timings, out.version = res.timings, res.version
                if res.error:
                    out.kind = "error"
        return out

    # -- play
    def _viewer(self):
        if self.viewer is None and self._viewer_opt is True:
            from mscript.repl.server import ViewerServer

            self.viewer = ViewerServer()
        return self.viewer

    def trajectory(self, motion: A.Motion, checked=None, timings: dict | None = None):
        """Build, time and validate ``motion`` on the session's robot."""
        from mscript.compose import BuildContext, fill, flatten
        from mscript.compose.timed import time_pieces
        from mscript.semantics.lower import lower_play

        checked = checked or self.checked
        timings = {} if timings is None else timings
        interp = self.interp
        robot = interp.robot(None, checked.robot)
        t = time.perf_counter()
        play = A.Play(motion)
        ir = lower_play(checked, play)
        interp.warnings = []
        ctx = BuildContext(robot=robot, cache=interp.cache(), progress=interp.progress, seed=interp.options.seed)
        pieces = fill(flatten(ir, ctx), robot.standing_q)
        interp.warnings.extend(ctx.warnings)
        timings["build"] = time.perf_counter() - t
        t = time.perf_counter()
        traj, timing_warnings = time_pieces(pieces, robot, rate=interp.options.rate,
                                            velocity_scale=interp.options.velocity_scale,
                                            fastest=interp.options.fastest)
        interp.warnings.extend(timing_warnings)
        interp.warnings = interp._dedupe(interp.warnings)
        timings["time"] = time.perf_counter() - t
        t = time.perf_counter()
        traj = interp._validate(traj, robot)
        timings["validate"] = time.perf_counter() - t
        return traj, robot

    def _play(self, motion: A.Motion, checked, source: str) -> Output:
        from mscript.repl import viewer as V
        from mscript.syntax.printer import format_motion

        timings: dict = {}
        t0 = time.perf_counter()
        # the check of the session text + the play line was done by the caller
        timings["check"] = getattr(self, "_last_check_s", 0.0)
        label = format_motion(motion)
        key = (self.robot_stmt, self._compose(self.entries, self.robot_stmt)[0], label,
               self.interp.options)
        hit = self._memo.get(key) if self.memo else None
        warnings: list[str] = []
        if hit is None:
            try:
                traj, robot = self.trajectory(motion, checked, timings)
            except MscriptError as exc:
                return Output("\n".join([w.render() for w in self.interp.warnings] + [exc.render()]), "error",
                              timings)
            warnings = [w.render() for w in self.interp.warnings]
            if self.memo:
                self._memo[key] = (traj, robot, warnings)
        else:
            traj, robot, warnings = hit
            timings["cached"] = True
        self.last_trajectory = traj
        t = time.perf_counter()
        server = self._viewer()
        version = None
        if server is not None:
            later = self.three_d and V.RENDERER == "auto" and V.has_3d()
            page = V.render(traj, robot, title=f"play {label}", source=source, later=later)
            timings["render"] = time.perf_counter() - t
            t = time.perf_counter()
            version = server.publish(page)
            timings["publish"] = time.perf_counter() - t
            if later:
                self._render_later(server, traj, robot, f"play {label}", version)
        timings["total"] = time.perf_counter() - t0
        self.last_timings = timings
        where = f" -> {server.url}" if server is not None else ""
        text = f"{label}: {traj.duration:.2f} s on {traj.robot}, validated{where}"
        return Output("\n".join(warnings + [text]), "ok", timings, version)

    def _render_later(self, server, traj, robot, title: str, version: int) -> None:
        """The 3-D page, made by one background thread: only the latest
        play's, published unless something newer was published first."""
        import threading

        with self._render_lock:
            self._render_job = (server, traj, robot, title, version)
            if self._render_thread is None or not self._render_thread.is_alive():
                self._render_thread = threading.Thread(target=self._render_worker, name="mscript-3d",
                                                       daemon=True)
                self._render_thread.start()

    def _render_worker(self) -> None:
        from mscript.repl import viewer as V

        while True:
            with self._render_lock:
                job, self._render_job = self._render_job, None
                if job is None:
                    self._render_thread = None
                    return
            server, traj, robot, title, version = job
            if server.version != version:
                continue
            try:
                html = V.render_3d(traj, robot, title)
            except Exception as exc:  # noqa: BLE001 - keep the summary page and say why
                self.background_error = f"the 3-D view failed: {exc}"
                continue
            server.publish_if(html, version)

    # -- commands
    def _command(self, line: str) -> Output:
        try:
            words = shlex.split(line)
        except ValueError as exc:
            return Output(f"error: {exc}", "error")
        cmd, args = words[0], words[1:]
        full = [c for c in COMMANDS if c.startswith(cmd)]
        if cmd not in COMMANDS and len(full) == 1:
            cmd = full[0]
        method = getattr(self, "_cmd_" + cmd[1:], None) if cmd in COMMANDS else None
        if method is None:
            hint = did_you_mean(cmd, COMMANDS) or "type :help for the commands"
            return Output(f"error: unknown command '{cmd}'\nhint: {hint}", "error")
        return method(args)

    def _usage(self, cmd: str) -> Output:
        return Output(f"error: usage: {COMMANDS[cmd]}", "error")

    def _cmd_help(self, args) -> Output:
        width = max(len(c) for c in COMMANDS)
        lines = ["Type a definition (action, behaviour, scenario, stochastic, use) to add it;",
                 "a line ending in ':' goes on until a blank line. 'play NAME' plays a motion.", ""]
        lines += [f"{c.ljust(width)}  {h}" for c, h in COMMANDS.items()]
        return Output("\n".join(lines), "info")

    def _cmd_quit(self, args) -> Output:
        if self.journal is not None:
            self.journal.append({"kind": "quit"})
        return Output("", "quit")

    def _cmd_robot(self, args) -> Output:
        if len(args) != 1:
            return self._usage(":robot")
        return self._statements(f"robot {args[0]}")

    def _cmd_list(self, args) -> Output:
        from mscript.models.hierarchy import entries

        rows = [("NAME", "LEVEL", "LIMBS", "WHERE")]
        for e in entries(self.checked):
            file, _, line = e.where.rpartition(":")
            where = "session" if file == self.filename else f"{Path(file).name}:{line}"
            rows.append((e.name, e.level, ", ".join(e.limbs).replace("_", " ") or "-", where))
        if len(rows) == 1:
            return Output("nothing defined yet", "info")
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        return Output("\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows), "info")

    def _name(self, name: str) -> None:
        if name not in self.checked.definitions:
            raise MscriptError(f"'{name}' is not defined", hint=did_you_mean(name, self.checked.definitions)
                               or "defined: " + (", ".join(self.names) or "nothing yet"))

    def _cmd_show(self, args) -> Output:
        from mscript.models.hierarchy import render_tree, tree

        if len(args) != 1:
            return self._usage(":show")
        self._name(args[0])
        return Output(render_tree(tree(self.checked, args[0])), "info")

    def _cmd_save(self, args) -> Output:
        from mscript.export import write_atomic
        from mscript.semantics.check import check_file
        from mscript.syntax.parser import parse
        from mscript.syntax.printer import format_script

        if len(args) > 1 or (not args and not self.file):
            return self._usage(":save")
        path = Path(args[0] if args else self.file)
        if path.suffix != ".motion":
            path = path.with_name(path.name + ".motion")
        text = format_script(parse(self.text, str(path)))
        write_atomic(path, text.encode("utf-8"))
        try:
            check_file(path, self._context())
        except MscriptError as exc:
            return Output(f"saved {path}, but it does not check there:\n{exc.render()}", "error")
        if self.journal is not None:
            self.journal.append({"kind": "saved", "path": str(path.resolve())})
        self._saved_since_change = True
        n = sum(1 for e in self.entries if e.name)
        return Output(f"saved {n} definition{'s' if n != 1 else ''} to {path}", "ok")

    def _cmd_load(self, args) -> Output:
        if len(args) != 1:
            return self._usage(":load")
        return self.load(args[0])

    def load(self, file: str, journal: bool = True) -> Output:
        """Take the definitions of script ``file`` into the session (its
        ``robot`` too, unless one was given; its ``play`` lines are left out)."""
        from mscript.syntax.parser import parse

        path = Path(file)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            return Output(f"{file}: error: cannot read: {getattr(exc, 'strerror', None) or exc}", "error")
        script = parse(text, str(path))
        keep: list[str] = []
        for st, chunk, _ in _chunks(text, script.statements):
            if isinstance(st, A.Play):
                continue
            if isinstance(st, (A.RobotBuiltin, A.RobotUrdf)) and self._robot_given:
                continue
            keep.append(chunk)
        if not keep:
            return Output(f"{file}: nothing to load", "info")
        out = self._statements("\n".join(keep), journal=journal, plays=False)
        out.text = f"loaded {file}\n{out.text}".rstrip()
        return out

    def _cmd_export(self, args) -> Output:
        from mscript.export import FORMATS, write_trajectory

        if len(args) != 2:
            return self._usage(":export")
        name, out = args
        self._name(name)
        path = Path(out)
        if path.suffix.lower() not in FORMATS:
            return Output(f"error: cannot write '{path}': unknown format; use one of "
                          f"{', '.join(sorted(FORMATS))}", "error")
        motion = A.Motion(A.Ident(name))
        traj, _ = self.trajectory(motion)
        write_trajectory(traj, path)
        return Output(f"{name}: {traj.duration:.2f} s on {traj.robot}, {traj.n_samples} samples -> {path}")

    # -- the journal
    def start_journal(self, restore: list[dict] | None = None) -> Output:
        """Begin this session's journal; replay ``restore`` (records of
        :meth:`Journal.unsaved`) first when given."""
        if self.journal is None:
            return Output("", "empty")
        self.journal.start({"folder": str(self.folder), "robot": self.robot_stmt, "file": self.file})
        if not restore:
            return Output("", "empty")
        texts, failed = [], []
        for rec in restore:
            if rec.get("kind") == "start" and rec.get("robot") and not self._robot_given:
                try:
                    self._statements(rec["robot"], journal=True, plays=False)
                except MscriptError:
                    pass
            elif rec.get("kind") == "input":
                try:
                    self._statements(rec["text"], journal=True, plays=False)
                    texts.append(rec["text"])
                except MscriptError as exc:
                    failed.append(exc.render())
        names = [e.name for e in self.entries if e.name]
        msg = f"restored {len(names)} definition{'s' if len(names) != 1 else ''}: {', '.join(names) or '-'}"
        return Output("\n".join(failed + [msg]), "error" if failed else "ok")

    def close(self) -> None:
        if self.journal is not None:
            self.journal.close()
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None
