"""A done/total progress line with elapsed time and ETA on stderr, redrawn in place on a terminal
(one line per ``every`` steps in a log file). Used by gsl-bench, gsl-plume-dataset and
gsl-train-plume."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO


def duration(seconds: float) -> str:
    """``75`` → ``1m15s``; ``4000`` → ``1h06m``; not finite → ``--``."""
    if not math.isfinite(seconds):
        return "--"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


class LineProgress:
    """``[####....] done/total WHAT elapsed … ETA … NOTE`` on one line of ``stream``."""

    def __init__(self, total: int, what: str = "", stream: TextIO = sys.stderr, width: int = 28, every: int = 1):
        self.total, self.what, self.stream, self.width, self.every = total, what, stream, width, every
        self.done = 0
        self.t0 = time.monotonic()
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, note: str = "", step: int = 1) -> None:
        self.done += step
        if not self.tty and self.done % self.every and self.done != self.total:
            return  # a log file gets one line every ``every`` steps
        self.draw(note)

    def draw(self, note: str = "") -> None:
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        elapsed = time.monotonic() - self.t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else math.nan
        parts = [
            f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total}",
            self.what,
            f"elapsed {duration(elapsed)} ETA {duration(eta)}",
            note,
        ]
        line = " ".join(p for p in parts if p)
        self.stream.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
