"""Files written whole or not at all.

Every file mscript writes (outputs, caches) goes to a temporary file in the
target's folder and is then renamed over the target (``os.replace``, atomic
on POSIX): an interrupted or failed write never leaves a partial file, and
an existing file is only ever replaced by a complete one.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["replace_atomically", "write_atomic", "write_output", "save_npz_atomic"]


def replace_atomically(target: str | os.PathLike, write: Callable[[str], None], *,
                       fsync: bool = False) -> Path:
    """Call ``write(tmp_path)`` to fill a temporary file, then rename it to ``target``.

    The temporary file is removed if ``write`` fails. ``fsync`` flushes it to
    disk before the rename (for user outputs; caches skip it).
    """
    target = Path(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        # mkstemp makes the file private (0600): give it the mode a new file
        # gets here (or the mode of the file it replaces), as the user expects
        try:
            mode = target.stat().st_mode & 0o7777
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        write(tmp)
        if fsync:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return target


def write_atomic(path: str | os.PathLike, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` whole or not at all."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            fh.write(data)

    return replace_atomically(path, write, fsync=fsync)


def write_output(path: str | os.PathLike, data: bytes) -> Path:
    """A user's output file, whole or not at all; its folder is created, and
    a failure is an :class:`~mscript.errors.MscriptError` naming the file."""
    from mscript.errors import MscriptError

    path = Path(path)
    try:
        (path.parent if str(path.parent) else Path(".")).mkdir(parents=True, exist_ok=True)
        return write_atomic(path, data)
    except OSError as exc:
        raise MscriptError(f"cannot write '{path}': {exc.strerror or exc}") from None


def save_npz_atomic(path: str | os.PathLike, **arrays: np.ndarray) -> Path:
    """``numpy.savez`` to ``path`` whole or not at all (the parent folder is created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    return replace_atomically(path, write)
