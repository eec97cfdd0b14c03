"""The REPL's journal: nothing typed is ever lost.

One JSON record a line, appended and ``fsync``\\ ed as soon as an input is
accepted, in ``$MSCRIPT_STATE`` (default ``~/.local/state/mscript/``), one
journal per working folder. A REPL that is killed leaves its journal behind;
the next one started in the same folder offers to replay it. Records:

``{"kind": "start", "folder": ..., "robot": ..., "file": ...}``
    a session began.
``{"kind": "input", "text": ...}``
    definitions (or ``use`` / ``robot`` lines) that were accepted.
``{"kind": "saved", "path": ...}``
    everything so far was written to a file by ``:save``.

A session is worth restoring when it has inputs after its last ``saved``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

__all__ = ["Journal", "state_dir"]


def state_dir() -> Path:
    """``$MSCRIPT_STATE``, else ``~/.local/state/mscript``."""
    env = os.environ.get("MSCRIPT_STATE")
    return Path(env) if env else Path.home() / ".local" / "state" / "mscript"


class Journal:
    """The journal of the sessions started in ``folder``."""

    def __init__(self, folder: Path, directory: Path | None = None) -> None:
        self.directory = Path(directory) if directory else state_dir()
        key = hashlib.sha1(str(Path(folder).resolve()).encode()).hexdigest()[:12]
        self.path = self.directory / f"journal-{key}.jsonl"
        self._file = None

    def records(self) -> list[dict]:
        """The records of the journal on disk (a torn last line is skipped)."""
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError):
            return []
        out = []
        for line in lines:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict):
                out.append(rec)
        return out

    def unsaved(self) -> list[dict]:
        """The records of the previous session worth restoring: the start
        record and every input, when some input came after the last save."""
        recs = self.records()
        last_saved = max((i for i, r in enumerate(recs) if r.get("kind") == "saved"), default=-1)
        if not any(r.get("kind") == "input" for r in recs[last_saved + 1:]):
            return []
        return [r for r in recs if r.get("kind") in ("start", "input")]

    def start(self, header: dict) -> None:
        """Begin a new session: the old journal is kept as ``.prev``."""
        self.directory.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            os.replace(self.path, self.path.with_suffix(".prev"))
        self._file = open(self.path, "a", encoding="utf-8")
        self.append({"kind": "start", **header})

    def append(self, record: dict) -> None:
        """Write one record and force it to disk."""
        if self._file is None:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a", encoding="utf-8")
        self._file.write(json.dumps(record, ensure_ascii=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
