"""The parser every command line is built on: negative numbers are values, and --help states each
flag's default."""

from __future__ import annotations

import argparse
import logging
import re
from collections.abc import Callable
from pathlib import Path

# argparse takes a lone negative number (-3, -0.5) for a value but reads '-2.6,0,1,2' or '-1,2'
# as an unknown option ("expected one argument"); anything that starts like a negative number
# is a value here. A real option never does (no parser defines one such as -1).
_NEGATIVE_NUMBER = re.compile(r"-\.?\d")

# a help text that already states its default in words ("(default: all cores)") keeps it
_STATES_DEFAULT = re.compile(r"\(default\b|\bdefault:", re.IGNORECASE)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each flag that takes a value ends its help with ``(default: VALUE)`` — ``none`` when it is
    unset — unless the help states its default already; a switch or a required flag has none."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not action.option_strings or action.required or action.nargs == 0 or _STATES_DEFAULT.search(text):
            return text
        if action.default is None or (isinstance(action.default, (str, list, tuple)) and not action.default):
            return f"{text} (default: none)"
        return super()._get_help_string(action)


class RawDescriptionHelpFormatter(argparse.RawDescriptionHelpFormatter, HelpFormatter):
    """:class:`HelpFormatter` that keeps the description's own line breaks (a usage example)."""


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` with :class:`HelpFormatter` and negative numbers as values:
    ``--source-region -2.6,0,1,2`` parses as ``--source-region=-2.6,0,1,2`` does."""

    def __init__(self, *args, formatter_class: type[argparse.HelpFormatter] = HelpFormatter, **kwargs) -> None:
        super().__init__(*args, formatter_class=formatter_class, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER


def out_folder(name: str) -> Callable[[str], Path]:
    """The ``type`` of an ``--out`` flag (one meaning in every command: a folder): the file ``name``
    the command writes in the folder given; a path that ends with ``name``'s suffix (``.csv``,
    ``.toml``, ``.mcap``, ``.pt``) names that file itself, so ``--out runs/a.csv`` and ``--out runs``
    both work. Every command's file names are listed in docs/settings.md (Command lines)."""
    suffix = Path(name).suffix.lower()

    def resolve(value: str) -> Path:
        path = Path(value)
        return path if path.suffix.lower() == suffix else path / name

    resolve.__name__ = f"folder for {name}"  # argparse names the type in its error messages
    return resolve


def show_progress_logs(*, verbose: bool = False, quiet: bool = False) -> None:
    """A command line's logging on stderr: warnings, and the INFO lines of the work that is long
    only on a cache miss (the wind solve, the plume table build); ``verbose``: every module's INFO
    lines; ``quiet``: warnings only."""
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    for name in PROGRESS_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING if quiet else logging.INFO)


# the modules whose INFO lines report work that is long only on a cache miss
PROGRESS_LOGGERS = ("world.wind", "knowledge.plume")
