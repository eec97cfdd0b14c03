"""mscript: human demonstrations into safe motions for humanoid robots.

The embedding API::

    import mscript
    script = mscript.parse(text, filename="welcome.motion")   # syntax only
    checked = mscript.check_file("welcome.motion")            # everything
    try:
        mscript.check_file("broken.motion")
    except mscript.MscriptError as err:
        print(err.render())     # file:line:col: error: ... with a caret

Importing ``mscript`` is light: stages load when they are first used.
"""

from __future__ import annotations

__version__ = "0.1.0"

from mscript.errors import (  # noqa: E402
    DemoError,
    Diagnostic,
    MscriptError,
    RobotError,
    ScriptError,
    Span,
)

__all__ = [
    "__version__",
    "parse",
    "format_script",
    "check_file",
    "check_text",
    "CheckContext",
    "CheckedScript",
    "run_file",
    "Interpreter",
    "RunOptions",
    "Trajectory",
    "MscriptError",
    "ScriptError",
    "DemoError",
    "RobotError",
    "Diagnostic",
    "Span",
]

_LAZY = {
    "parse": ("mscript.syntax.parser", "parse"),
    "format_script": ("mscript.syntax.printer", "format_script"),
    "check_file": ("mscript.semantics.check", "check_file"),
    "check_text": ("mscript.semantics.check", "check_text"),
    "CheckContext": ("mscript.semantics.check", "CheckContext"),
    "CheckedScript": ("mscript.semantics.check", "CheckedScript"),
    "run_file": ("mscript.interpreter", "run_file"),
    "Interpreter": ("mscript.interpreter", "Interpreter"),
    "RunOptions": ("mscript.interpreter", "RunOptions"),
    "Trajectory": ("mscript.timing.trajectory", "Trajectory"),
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'mscript' has no attribute {name!r}")
