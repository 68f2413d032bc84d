"""The command lines (tools/cli.py): every parser describes every flag and states its default,
negative numbers parse as plain values, gsl-report writes under out/, and the first run's
progress lines are on by default."""

from __future__ import annotations

import argparse
import importlib
import logging
import tomllib
from pathlib import Path

import pytest

from tools import cli, report
from tools.gaden_import import build_parser as gaden_parser
from tools.gsl_run import build_parser as gsl_run_parser
from tools.render import build_parser as render_parser

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def builder_of(target: str):
    """The parser builder of an entry point ``module:xyz_main``: ``module.build_xyz_parser``."""
    module, function = target.split(":")
    return getattr(importlib.import_module(module), "build_" + function.removesuffix("main") + "parser")


def parsers_of(name: str, parser: argparse.ArgumentParser):
    """(name, parser) of the parser and of each of its sub-commands."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for role, sub in action.choices.items():
                yield from parsers_of(f"{name} {role}", sub)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_flag_of_every_command_is_described_with_its_default(script):
    for name, parser in parsers_of(script, builder_of(SCRIPTS[script])()):
        assert isinstance(parser, cli.ArgumentParser), f"{name}: not built on tools.cli.ArgumentParser"
        assert issubclass(parser.formatter_class, cli.HelpFormatter), name
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            what = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help and action.help.strip(), f"{what} has no help"
        assert parser.format_help()  # every help string formats (a stray % would raise)


def test_help_states_defaults_once():
    parser = cli.ArgumentParser(prog="x")
    parser.add_argument("--robots", type=int, default=3, help="team size")
    parser.add_argument("--figure", default=None, help="write a figure here")
    parser.add_argument("--links", default="", help="per-link loss")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--jobs", type=int, default=16, help="workers (default: all cores)")
    parser.add_argument("--out", required=True, help="the file to write")
    text = " ".join(parser.format_help().split())
    assert "team size (default: 3)" in text
    assert "write a figure here (default: none)" in text and "per-link loss (default: none)" in text
    assert "print JSON (default" not in text
    assert "workers (default: all cores)" in text and "16" not in text
    assert "the file to write" in text and "write (default" not in text


# ------------------------------------------------------------------------------ negative numbers
GADEN = ["scenario", "--height", "0.5", "--out", "x.toml"]


@pytest.mark.parametrize(
    "parser, argv, flag, value, dest",
    [
        (gaden_parser, GADEN + ["--start-region", "0,0,1,1"], "--source-region", "-2.6,0,1,2", "source_region"),
        (gaden_parser, GADEN + ["--source-region", "0,0,1,1"], "--start-region", "-2.6,-0.6,-1.4,0.9", "start_region"),
        (render_parser, [], "--source", "-1,2", "source"),
        (render_parser, [], "--source", "-.5,-3", "source"),
        (render_parser, [], "--average-s", "-3", "average_s"),
        (gsl_run_parser, [], "--max-time-s", "-0.5", "max_time_s"),
    ],
)
def test_a_negative_value_parses_as_a_plain_argument(parser, argv, flag, value, dest):
    plain = parser().parse_args([*argv, flag, value])
    joined = parser().parse_args([*argv, f"{flag}={value}"])
    assert getattr(plain, dest) == getattr(joined, dest) and vars(plain) == vars(joined)


def test_options_stay_options_next_to_negative_values(capsys):
    args = gsl_run_parser().parse_args(["--max-time-s", "-5", "--json", "-q"])
    assert args.max_time_s == -5.0 and args.json and args.quiet
    with pytest.raises(SystemExit) as exc:
        render_parser().parse_args(["--source", "-x"])  # not a number: an unknown option
    assert exc.value.code == 2
    assert "--source: expected one argument" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        render_parser().parse_args(["-h"])
    assert exc.value.code == 0


# ---------------------------------------------------------------------------------- gsl-report
def test_gsl_report_writes_under_out_by_default():
    assert report.build_parser().parse_args(["results.csv"]).out == report.DEFAULT_OUT
    assert report.DEFAULT_OUT.startswith("out/")
    assert "out/" in (ROOT / ".gitignore").read_text().split()


# ------------------------------------------------------------------------------------- logging
@pytest.fixture
def progress_levels():
    """Restore the progress loggers' levels after a test sets them."""
    saved = {name: logging.getLogger(name).level for name in cli.PROGRESS_LOGGERS}
    yield
    for name, level in saved.items():
        logging.getLogger(name).setLevel(level)


@pytest.mark.usefixtures("progress_levels")
def test_progress_lines_are_shown_by_default_and_not_with_quiet():
    cli.show_progress_logs()
    assert all(logging.getLogger(n).isEnabledFor(logging.INFO) for n in cli.PROGRESS_LOGGERS)
    cli.show_progress_logs(quiet=True)
    assert not any(logging.getLogger(n).isEnabledFor(logging.INFO) for n in cli.PROGRESS_LOGGERS)
    assert all(logging.getLogger(n).isEnabledFor(logging.WARNING) for n in cli.PROGRESS_LOGGERS)


# ---------------------------------------------------------------------------------------- --out
def _out_action(parser: argparse.ArgumentParser):
    return next((a for a in parser._actions if "--out" in a.option_strings), None)


def test_out_is_a_folder_in_every_command_and_each_is_listed_with_its_file_names():
    table = (ROOT / "docs" / "settings.md").read_text().split("## Command lines", 1)[1]
    seen = 0
    for script, target in sorted(SCRIPTS.items()):
        for name, parser in parsers_of(script, builder_of(target)()):
            action = _out_action(parser)
            if action is None:
                continue
            seen += 1
            assert "folder" in action.help, f"{name} --out: {action.help}"
            assert f"`{name}`" in table, f"{name} has --out but docs/settings.md (Command lines) does not list it"
            if action.type is not None:  # a command that writes one file: the folder holds it
                inner = action.type("runs/here")
                assert inner.parent == Path("runs/here") and inner.suffix, name
                assert action.type(f"runs/a{inner.suffix}") == Path(f"runs/a{inner.suffix}"), name
                assert inner.name in table, f"docs/settings.md does not name {name}'s file {inner.name}"
    assert seen >= 8


def test_out_folder_names_the_file_in_a_folder_or_takes_a_path_with_its_suffix():
    resolve = cli.out_folder("results.csv")
    assert resolve("out/bench") == Path("out/bench/results.csv")
    assert resolve("out/bench/") == Path("out/bench/results.csv")
    assert resolve("elsewhere/mine.CSV") == Path("elsewhere/mine.CSV")
    assert resolve("runs.v2") == Path("runs.v2/results.csv")  # a folder with a dot is still a folder
