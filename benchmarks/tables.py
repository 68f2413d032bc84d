"""Shared tail of the benchmark scripts: print the markdown report and write it where asked."""

from __future__ import annotations

import statistics
import time
from pathlib import Path


def median_time(fn, repeat: int) -> float:
    """Median wall seconds of ``fn()`` over ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def emit(lines: list[str], out: str | Path | None) -> int:
    """Print ``lines`` as one markdown text and write it to ``out`` when given; returns 0."""
    text = "\n".join(lines) + "\n"
    print(text)
    if out:
        Path(out).write_text(text)
    return 0
