"""swarm-linkloss: publish a link-loss specification on gsl/ctl/linkloss and serve it to robots
that start later (a queryable on the same key). Every robot applies it on its receive path
(swarm.linkloss); re-run with other flags to change it during a mission.

    swarm-linkloss --connect tcp/127.0.0.1:7447 --default 0.3 --links '0->2=0.8' --partition '1@60-120'
    swarm-linkloss --connect tcp/127.0.0.1:7447 --range-m 3 --wall-factor 0.5   # a radio of 3 m (docs/radio.md)
"""

from __future__ import annotations

import argparse
import sys
import time

import zenoh

from swarm.errors import ConfigError, GslError
from swarm.linkloss import parse_burst, parse_links, parse_partitions
from swarm.transport import add_zenoh_arguments, exit_on_sigterm, open_session, settings_from_args, setup_logging
from swarm.wire import TOOL_SENDER, Keys, LinkLossMessage, LinkLossSpec, Wire
from tools.cli import ArgumentParser, RawDescriptionHelpFormatter


def spec_from_args(args: argparse.Namespace) -> LinkLossSpec:
    try:
        return LinkLossSpec(
            args.default,
            parse_links(args.links),
            parse_partitions(args.partition),
            parse_burst(args.burst),
            range_m=args.range_m or None,
            wall_factor=args.wall_factor,
        )
    except ValueError as exc:
        raise ConfigError(
            "swarm-linkloss", "--default/--links/--partition/--burst/--range-m/--wall-factor", str(exc)
        ) from None


def build_linkloss_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="swarm-linkloss", description=__doc__, formatter_class=RawDescriptionHelpFormatter)
    parser.add_argument("--default", type=float, default=0.0, help="loss probability of every directed link")
    parser.add_argument(
        "--links",
        action="append",
        default=[],
        metavar="I->J=P",
        help="per-link loss (repeatable or comma separated; ids or *)",
    )
    parser.add_argument("--partition", default="", help="robots cut off, e.g. '1@60-120' (simulated seconds)")
    parser.add_argument("--burst", default="", help="Gilbert–Elliott bursts 'p_enter,p_leave[,loss_bad]'")
    parser.add_argument(
        "--range-m",
        type=float,
        default=0.0,
        help="a radio of this range: robots hear only peers this close, the rest by relays (0: everywhere)",
    )
    parser.add_argument(
        "--wall-factor", type=float, default=1.0, help="the radio range is multiplied by this for every wall (0..1)"
    )
    parser.add_argument("--prefix", default="", help="run prefix of the keys (as the swarm's --prefix)")
    parser.add_argument("--republish-s", type=float, default=2.0, help="re-publish period (robots keep the latest)")
    parser.add_argument(
        "--duration-s", type=float, default=None, help="exit after this many seconds (default: run until stopped)"
    )
    parser.add_argument("--log-level", default="INFO", help="log level on stderr (DEBUG, INFO, WARNING, ERROR)")
    add_zenoh_arguments(parser)
    return parser


def linkloss_main(argv: list[str] | None = None) -> int:
    args = build_linkloss_parser().parse_args(argv)
    log = setup_logging("linkloss", args.log_level)
    try:
        spec = spec_from_args(args)
        settings = settings_from_args(args)
        keys = Keys(args.prefix)
    except GslError as exc:
        print(f"swarm-linkloss: {exc}", file=sys.stderr)
        return 2
    exit_on_sigterm()
    wire = Wire(keys=keys)
    seq = 0

    def payload() -> bytes:
        nonlocal seq
        seq += 1
        return wire.encode(LinkLossMessage(TOOL_SENDER, seq, 0.0, spec))

    def on_query(query) -> None:
        # answering a late joiner is the whole job of this queryable; the reply is tiny
        with query:
            query.reply(query.key_expr, payload())

    with open_session(settings, what="swarm-linkloss") as session:
        pub = session.declare_publisher(keys.linkloss, congestion_control=zenoh.CongestionControl.BLOCK)
        queryable = session.declare_queryable(keys.linkloss, on_query)
        log.info("serving %s on %s", spec, keys.linkloss)
        log.info("ready")
        end = None if args.duration_s is None else time.monotonic() + args.duration_s
        try:
            while end is None or time.monotonic() < end:
                pub.put(payload())
                # the period of a periodic re-publish; SIGTERM/Ctrl-C interrupt it
                time.sleep(args.republish_s if end is None else min(args.republish_s, max(0.0, end - time.monotonic())))
        except KeyboardInterrupt:
            pass
        finally:
            queryable.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(linkloss_main())
