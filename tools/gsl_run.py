"""gsl-run: fly one mission in the batch runtime and print its result record."""

from __future__ import annotations

import json
import sys

from swarm.errors import GslError
from tools.batch import run_mission
from tools.cli import ArgumentParser, show_progress_logs
from tools.mission import add_mission_arguments, mission_from_args, summary_lines
from tools.mission.record import record_notices


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="gsl-run", description=__doc__)
    add_mission_arguments(parser)
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the result record as one JSON object, the only thing on stdout (other lines go to stderr)",
    )
    parser.add_argument("--figure", default=None, help="write a mission figure (PNG) here")
    logs = parser.add_mutually_exclusive_group()
    logs.add_argument(
        "-q", "--quiet", action="store_true", help="no progress lines (first wind solve, plume table build)"
    )
    logs.add_argument("-v", "--verbose", action="store_true", help="every module's INFO log lines on stderr")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    show_progress_logs(verbose=args.verbose, quiet=args.quiet)
    try:
        record, mission = run_mission(mission_from_args(args), cache_dir=args.cache_dir)
    except GslError as exc:
        print(f"gsl-run: {exc}", file=sys.stderr)
        return 2
    if args.figure:
        from tools.figures import mission_figure

        mission_figure(mission, record, args.figure)
    if args.json:
        print(json.dumps(record))
    else:
        print("\n".join(summary_lines(record)))
    if args.figure:
        # with --json, stdout holds the record alone
        print(f"figure             {args.figure}", file=sys.stderr if args.json else sys.stdout)
    for line in record_notices(record):
        print(f"gsl-run: {line}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
