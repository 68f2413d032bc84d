"""gsl-run: fly one mission in the batch runtime and print its result record."""

from __future__ import annotations

import argparse
import json
import logging
import sys

from swarm.errors import GslError
from tools.batch import run_mission
from tools.mission import add_mission_arguments, mission_from_args, summary_lines
from tools.mission.record import model_fit_warning


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gsl-run", description=__doc__)
    add_mission_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the result record as one JSON object")
    parser.add_argument("--figure", default=None, help="write a mission figure (PNG) here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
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
        print(f"figure             {args.figure}")
    warning = model_fit_warning(record)
    if warning:
        print(f"gsl-run: {warning}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
