"""Shared tail of the benchmark scripts: print the markdown report and write it where asked."""

from __future__ import annotations

from pathlib import Path


def emit(lines: list[str], out: str | Path | None) -> int:
    """Print ``lines`` as one markdown text and write it to ``out`` when given; returns 0."""
    text = "\n".join(lines) + "\n"
    print(text)
    if out:
        Path(out).write_text(text)
    return 0
