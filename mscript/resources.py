"""Where the files that ship with mscript are: grammar, library, stdlib.

In a checkout they are the top-level ``grammar/``, ``library/`` and
``stdlib_motions/``; in an installed wheel they are mapped into
``mscript/_data/`` (see ``pyproject.toml``). The checkout wins when both
exist, so a developer's edits (a profile, a demo) are seen at once.

(Shared by every stage: the language front end and the robot loader.)
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

__all__ = ["grammar_path", "library_dir", "stdlib_dir", "robots_dir", "library_roots"]

_PKG = Path(__file__).resolve().parent
_CHECKOUT = _PKG.parent


def _find(name: str) -> Path:
    checkout = _CHECKOUT / name
    if checkout.is_dir() and (_CHECKOUT / "pyproject.toml").is_file():
        return checkout
    return _PKG / "_data" / name


@lru_cache(maxsize=None)
def grammar_path() -> Path:
    """The path of ``motion.lark``."""
    return _find("grammar") / "motion.lark"


@lru_cache(maxsize=None)
def library_dir() -> Path:
    """The bundled ``library/`` folder: robot profiles and bundled demos."""
    return _find("library")


@lru_cache(maxsize=None)
def stdlib_dir() -> Path:
    """The bundled ``stdlib_motions/``."""
    return _find("stdlib_motions")


def robots_dir() -> Path:
    """The folder of the built-in robot profiles (one TOML each)."""
    return library_dir() / "robots"


def library_roots(env_path: str | None = None) -> tuple[Path, ...]:
    """The library roots searched after a script's own folder, in order.

    The bundled ``library/`` and ``stdlib_motions/``, then each folder in
    ``env_path`` (the value of ``MSCRIPT_PATH``, ``os.pathsep``-separated).
    """
    roots = [library_dir(), stdlib_dir()]
    if env_path:
        roots.extend(Path(p) for p in env_path.split(os.pathsep) if p)
    return tuple(roots)
