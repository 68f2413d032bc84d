"""swarm check: which robots are alive, as seen from this host's router.

    python -m tools.check_node --robots 3 --zenoh-config /etc/gsl-swarm/tool.json5 [--wait-s 10]

Opens a Zenoh session (the standard flags; with access control it connects as ``tool``), asks for
the liveliness tokens ``gsl/alive/*`` until every robot 0 … robots−1 is there or the wait is over,
and prints one line per robot plus the routers/peers this session is connected to. Exit code 0
when every robot is alive, 1 otherwise. Run it on every host: each host's router must see every
robot's token for the robots to see each other.
"""

from __future__ import annotations

import sys
import time

import zenoh

from swarm.errors import GslError
from swarm.transport import (
    add_zenoh_arguments,
    open_session,
    settings_from_args,
    setup_logging,
)
from swarm.wire import Keys
from tools.cli import ArgumentParser


def alive_robots(session: zenoh.Session, keys: Keys, timeout_s: float = 1.0) -> set[int]:
    """Robot ids whose liveliness token the network knows now."""
    found = set()
    for reply in session.liveliness().get(keys.alive("*"), timeout=timeout_s):
        if reply.ok is not None:
            rid = keys.robot_id(str(reply.ok.key_expr))
            if rid is not None:
                found.add(rid)
    return found


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m tools.check_node", description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, required=True, help="team size M: expects robots 0 … M−1")
    parser.add_argument("--prefix", default="", help="run prefix of the keys (as the swarm's --prefix)")
    parser.add_argument("--wait-s", type=float, default=10.0, help="how long to wait for every robot (s)")
    add_zenoh_arguments(parser, default_mode=None)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging("check", "WARNING")
    try:
        settings = settings_from_args(args)
        keys = Keys(args.prefix)
    except GslError as exc:
        print(f"swarm check: {exc}", file=sys.stderr)
        return 2
    team = set(range(args.robots))
    with open_session(settings, deadline_s=args.wait_s, what="swarm check") as session:
        deadline = time.monotonic() + args.wait_s
        while True:
            alive = alive_robots(session, keys)
            if team <= alive or time.monotonic() > deadline:
                break
            time.sleep(0.2)  # re-ask until the deadline
        info = session.info
        print(
            f"session {session.zid()}: routers {[str(z) for z in info.routers_zid()]}, "
            f"peers {[str(z) for z in info.peers_zid()]}"
        )
        for rid in sorted(team | alive):
            state = "alive" if rid in alive else "MISSING"
            extra = "" if rid in team else " (not in the team)"
            print(f"robot {rid}: {state}{extra}")
    missing = sorted(team - alive)
    print(f"all {len(team)} robots alive" if not missing else f"missing robots: {missing}")
    return 0 if not missing else 1


if __name__ == "__main__":
    sys.exit(main())
