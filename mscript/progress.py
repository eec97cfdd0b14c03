"""A tiny progress bar on stderr, shown only when stderr is a terminal.

>>> bar = ProgressBar("retarget", total=10, stream=None)   # no stream: silent
>>> for i in range(10): bar(i + 1, 10)
>>> bar.close()
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar"]


class ProgressBar:
    """Callable ``bar(done, total)``; redraws at most every ``interval`` s.

    ``stream`` defaults to ``sys.stderr`` and the bar is drawn only when that
    stream is a TTY, so logs and pipes stay clean. Pass ``stream=None`` for a
    bar that never draws.
    """

    def __init__(self, label: str, total: int = 0, *, stream: TextIO | None | str = "stderr",
                 width: int = 30, interval: float = 0.1) -> None:
        self.label = label
        self.total = total
        self.width = width
        self.interval = interval
        self._stream = sys.stderr if stream == "stderr" else stream
        self._enabled = bool(self._stream is not None and getattr(self._stream, "isatty", lambda: False)())
        self._last = 0.0
        self._drawn = False

    @property
    def enabled(self) -> bool:
        return self._enabled

    def __call__(self, done: int, total: int | None = None) -> None:
        if not self._enabled:
            return
        if total is not None:
            self.total = total
        now = time.monotonic()
        if done < self.total and now - self._last < self.interval:
            return
        self._last = now
        frac = min(max(done / self.total, 0.0), 1.0) if self.total else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        self._stream.write(f"\r{self.label} [{bar}] {done}/{self.total}")
        self._stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the line the bar was drawn on (if it was drawn)."""
        if self._enabled and self._drawn:
            self._stream.write("\n")
            self._stream.flush()
            self._drawn = False

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
