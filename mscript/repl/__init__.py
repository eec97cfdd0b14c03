"""``mscript repl``: live composition of motions.

The core is :class:`~mscript.repl.session.Session` (state, checking,
commands, journal; no terminal needed: ``Session(...).handle(text)``
returns an :class:`~mscript.repl.session.Output`); the prompt_toolkit front
end is :func:`mscript.repl.app.run_repl`; the live viewer page is served by
:class:`mscript.repl.server.ViewerServer` on 127.0.0.1. See ``docs/repl.md``.
"""

from mscript.repl.session import COMMANDS, Output, Session, needs_more

__all__ = ["Session", "Output", "COMMANDS", "needs_more"]
