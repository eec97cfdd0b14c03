"""The REPL's terminal front end: prompt_toolkit around a :class:`Session`.

Thin on purpose: the session does everything; this module reads inputs
(multi-line blocks, highlighting, completion, history across sessions),
prints what the session answers, and asks whether to restore a session
that was not saved.
"""

from __future__ import annotations

import sys
from typing import Callable

from mscript.repl.journal import state_dir
from mscript.repl.lexer import STYLE, MotionCompleter, MotionLexer
from mscript.repl.session import COMMANDS, Output, Session, needs_more

__all__ = ["run_repl", "BANNER"]

BANNER = "mscript repl: type :help for the commands, :quit to leave."
PROMPT = "motion> "
MORE = "    ... "


def _indent_for(line: str) -> str:
    indent = line[: len(line) - len(line.lstrip(" "))]
    if line.split("#", 1)[0].rstrip().endswith(":"):
        indent += "    "
    return indent


def _bindings():
    from prompt_toolkit.key_binding import KeyBindings

    kb = KeyBindings()

    @kb.add("enter")
    def _(event):
        buf = event.current_buffer
        text = buf.document.text
        if buf.document.is_cursor_at_the_end and needs_more(text):
            buf.insert_text("\n" + _indent_for(text.split("\n")[-1]))
        else:
            buf.validate_and_handle()

    @kb.add("escape", "enter")
    def _(event):
        event.current_buffer.validate_and_handle()

    return kb


def run_repl(robot: str | None = None, file: str | None = None, *, input=None, output=None,
             session: Session | None = None, echo: Callable[[Output], None] | None = None,
             restore: bool | None = None) -> int:
    """Run the REPL until ``:quit`` or end of input; returns the exit status.

    ``input``/``output`` are prompt_toolkit ones (tests pass a pipe input and
    ``DummyOutput``); ``echo`` receives every :class:`Output` besides it
    being printed; ``restore`` answers the restore question (None: ask).
    """
    from prompt_toolkit import PromptSession, print_formatted_text
    from prompt_toolkit.formatted_text import FormattedText
    from prompt_toolkit.history import FileHistory, InMemoryHistory
    from prompt_toolkit.styles import Style

    from mscript.semantics.check import known_robots

    style = Style.from_dict(STYLE)
    session = session or Session(robot=robot, file=file)

    def show(out: Output) -> None:
        if echo is not None:
            echo(out)
        if out.text:
            cls = {"error": "class:error", "info": "class:info"}.get(out.kind, "")
            print_formatted_text(FormattedText([(cls, out.text)]), style=style, output=output)

    try:
        directory = state_dir()
        directory.mkdir(parents=True, exist_ok=True)
        history = FileHistory(str(directory / "history"))
    except OSError:
        history = InMemoryHistory()
    prompt = PromptSession(
        history=history, lexer=MotionLexer(lambda: session.names),
        completer=MotionCompleter(lambda: session.names, COMMANDS, known_robots),
        style=style, multiline=True, key_bindings=_bindings(), complete_while_typing=False,
        prompt_continuation=lambda width, line, wrap: MORE[:width].rjust(width),
        input=input, output=output)
    try:
        records = session.journal.unsaved() if session.journal is not None else []
        answer = False
        if records:
            n = sum(1 for r in records if r.get("kind") == "input")
            if restore is None:
                ask = PromptSession(input=input, output=output)
                try:
                    reply = ask.prompt(f"an unsaved session ({n} input{'s' if n != 1 else ''}) was left in "
                                       f"this folder.\nrestore previous session? [Y/n] ")
                except (EOFError, KeyboardInterrupt):
                    reply = "n"
                answer = reply.strip().lower() in ("", "y", "yes")
            else:
                answer = restore
        show(session.start_journal(records if answer else None))
        if file and not answer:
            show(session.load(file))
        print_formatted_text(BANNER, output=output)
        while True:
            try:
                text = prompt.prompt(PROMPT)
            except KeyboardInterrupt:
                continue
            except EOFError:
                show(session.handle(":quit"))
                break
            out = session.handle(text)
            show(out)
            if out.kind == "quit":
                break
    finally:
        session.close()
    return 0


def run_plain(session: Session, stream=None, echo: Callable[[Output], None] | None = None) -> int:
    """The REPL without a terminal (standard input is a pipe or a file): the
    same inputs and block rule, no prompt, no restore question."""
    stream = stream or sys.stdin
    session.start_journal(None)
    buf: list[str] = []

    def flush() -> bool:
        text = "\n".join(buf)
        buf.clear()
        out = session.handle(text)
        if echo is not None:
            echo(out)
        if out.text:
            print(out.text, file=sys.stderr if out.error else sys.stdout)
        return out.kind == "quit"

    try:
        for line in stream:
            buf.append(line.rstrip("\n"))
            if needs_more("\n".join(buf)):
                continue
            if flush():
                return 0
        if buf:
            flush()
    finally:
        session.close()
    return 0
