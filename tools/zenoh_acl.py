"""Zenoh configs for a deployment: the router config with access control for a team of N robots,
and the matching client configs (plain TCP, TLS, mutual TLS, user/password).

    python -m tools.zenoh_acl router --robots 3 --listen tcp/0.0.0.0:7447 \\
        --connect tcp/10.77.0.2:7447 --usrpwd-dictionary /etc/gsl-swarm/passwords -o router.json5
    python -m tools.zenoh_acl client --user robot0 --password ... -o robot0.json5

Access control (zenoh 1.x ``access_control``, enforced by every router on its clients' links):
``default_permission`` is **deny**, and because an explicit deny beats an explicit allow, each
subject gets only allow rules, plus explicit denies that document what nobody but the world may do.

- every client (world, robots, tools) may subscribe, declare liveliness subscribers and query
  liveliness anywhere under ``gsl/**``, and receives (egress) everything under ``gsl/**``;
- robot N (username ``robotN``, or certificate common name ``robotN`` with ``--by cn``) may put
  ``gsl/belief/N``, ``gsl/state/N``, ``gsl/meas/N``, ``gsl/report/N``, ``gsl/robot/N/cmd``, declare
  the liveliness token ``gsl/alive/N``, query ``gsl/world/sense/N``, ``gsl/ctl/linkloss`` and the
  peers' ``gsl/recover/*``, declare the queryable ``gsl/recover/N`` and reply on it;
- the world (``world``) may put ``gsl/world/clock`` and ``gsl/world/result``, declare the
  queryable ``gsl/world/sense/**`` and reply on it;
- tools (``tool``: recorder, link-loss injector, swarm check) may put, declare a queryable on and
  reply on ``gsl/ctl/**``;
- other routers (``router``, or the subjects given by ``--router-*``) may do everything.

The annotated examples of every variant ship with the package (:func:`builtin_zenoh_config`,
``configs/zenoh/*.json5`` in a checkout). This module writes JSON (which is JSON5) and never
imports zenoh.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import configs
from swarm.errors import ConfigError, GslError, UnknownNameError
from tools.cli import ArgumentParser

ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")


def _key(prefix: str, rest: str) -> str:
    return f"{prefix}/gsl/{rest}" if prefix else f"gsl/{rest}"


def _subject(sid: str, name: str, by: str, interfaces: list[str] | None = None) -> dict:
    s = {"id": sid, ("usernames" if by == "username" else "cert_common_names"): [name]}
    if interfaces:
        s["interfaces"] = list(interfaces)
    return s


def _rule(rule_id: str, messages, key_exprs: list[str], permission: str = "allow", flows=("ingress",)) -> dict:
    return {
        "id": rule_id,
        "permission": permission,
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": list(key_exprs),
    }


def _client_rules(k: Callable[[str], str]) -> list[dict]:
    """What every client may do: read and receive anything under gsl/**."""
    everything = k("**")
    return [
        _rule("clients-read", READ_MESSAGES, [everything]),
        _rule("clients-receive", ALL_MESSAGES, [everything], flows=["egress"]),
    ]


def _world_rules(k: Callable[[str], str]) -> list[dict]:
    return [
        _rule("world-publish", ["put"], [k("world/clock"), k("world/result")]),
        _rule("world-serve-sense", ["declare_queryable", "reply"], [k("world/sense/**")]),
    ]


def _tool_rules(k: Callable[[str], str]) -> list[dict]:
    return [_rule("tool-control", ["put", "declare_queryable", "reply"], [k("ctl/**")])]


def _not_the_world_rules(k: Callable[[str], str]) -> list[dict]:
    # explicit denies beat any allow: only the world serves sensor data, publishes the clock and result
    messages = ["put", "delete", "declare_queryable", "reply", "liveliness_token"]
    return [_rule("not-the-world", messages, [k("world/**")], permission="deny")]


def _robot_acl(
    rid: int, k: Callable[[str], str], by: str, client_interfaces: list[str] | None
) -> tuple[list[dict], dict, dict]:
    """Robot ``rid``'s rules, subject and policy."""
    name = f"robot{rid}"
    own = [k(f"belief/{rid}"), k(f"state/{rid}"), k(f"meas/{rid}"), k(f"report/{rid}"), k(f"robot/{rid}/cmd")]
    rules = [
        _rule(f"{name}-own", ["put"], own),
        _rule(f"{name}-alive", ["liveliness_token"], [k(f"alive/{rid}")]),
        _rule(f"{name}-sense", ["query"], [k(f"world/sense/{rid}"), k("ctl/linkloss"), k("recover/*")]),
        _rule(f"{name}-recover", ["declare_queryable", "reply"], [k(f"recover/{rid}")]),
    ]
    policy = {
        "id": name,
        "rules": [
            "clients-read",
            "clients-receive",
            f"{name}-own",
            f"{name}-alive",
            f"{name}-sense",
            f"{name}-recover",
        ],
        "subjects": [name],
    }
    return rules, _subject(name, name, by, client_interfaces), policy


def _router_acl(
    router_users: list[str] | None, router_cns: list[str] | None, router_interfaces: list[str] | None
) -> tuple[list[dict], list[dict], list[dict]]:
    """The other routers' rules, subjects and policies (none when no router subject is given:
    by default, the username ``router``)."""
    if router_users is None and router_cns is None and router_interfaces is None:
        router_users = ["router"]
    subjects = []
    for i, name in enumerate(router_users or []):
        subjects.append({"id": f"router-user-{i}", "usernames": [name]})
    for i, name in enumerate(router_cns or []):
        subjects.append({"id": f"router-cn-{i}", "cert_common_names": [name]})
    if router_interfaces:
        subjects.append({"id": "router-links", "interfaces": list(router_interfaces)})
    if not subjects:
        return [], [], []
    rules = [_rule("routers-everything", ALL_MESSAGES, ["**"], flows=["ingress", "egress"])]
    policies = [{"id": "routers", "rules": ["routers-everything"], "subjects": [s["id"] for s in subjects]}]
    return rules, subjects, policies


def access_control(
    robots: int,
    prefix: str = "",
    by: str = "username",
    router_users: list[str] | None = None,
    router_cns: list[str] | None = None,
    router_interfaces: list[str] | None = None,
    client_interfaces: list[str] | None = None,
) -> dict:
    """The ``access_control`` section for robots 0 … robots−1 (see the module docstring)."""
    if robots < 1:
        raise ConfigError("<access_control>", "robots", f"must be >= 1, got {robots}")
    if by not in ("username", "cn"):
        raise ConfigError("<access_control>", "by", f"must be 'username' or 'cn', got {by!r}")

    def k(rest: str) -> str:
        return _key(prefix, rest)

    rules = _client_rules(k) + _world_rules(k) + _tool_rules(k) + _not_the_world_rules(k)
    subjects = [_subject("world", "world", by, client_interfaces), _subject("tool", "tool", by, client_interfaces)]
    policies = [
        {
            "id": "world",
            "rules": ["clients-read", "clients-receive", "world-publish", "world-serve-sense"],
            "subjects": ["world"],
        },
        {"id": "tool", "rules": ["clients-read", "clients-receive", "tool-control"], "subjects": ["tool"]},
    ]
    robot_subjects = []
    for rid in range(robots):
        robot_rules, subject, policy = _robot_acl(rid, k, by, client_interfaces)
        rules += robot_rules
        subjects.append(subject)
        robot_subjects.append(subject["id"])
        policies.append(policy)
    policies.append({"id": "robots-are-not-the-world", "rules": ["not-the-world"], "subjects": robot_subjects})
    router_rules, router_subjects, router_policies = _router_acl(router_users, router_cns, router_interfaces)
    rules += router_rules
    subjects += router_subjects
    policies += router_policies
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _tls(cfg: dict, ca: str | None, cert: str | None, key: str | None, mtls: bool, listen_side: bool) -> None:
    tls = {}
    if ca:
        tls["root_ca_certificate"] = ca
    if cert and key:
        if listen_side:
            tls["listen_certificate"], tls["listen_private_key"] = cert, key
        if not listen_side or mtls:
            # a router also presents its certificate when it connects to another router (mTLS)
            tls["connect_certificate"], tls["connect_private_key"] = cert, key
    if mtls:
        tls["enable_mtls"] = True
    if tls:
        cfg.setdefault("transport", {}).setdefault("link", {})["tls"] = tls
        cfg["transport"]["link"]["protocols"] = ["tls"]


def router_config(
    listen: list[str],
    connect: list[str] = (),
    robots: int | None = None,
    prefix: str = "",
    by: str = "username",
    usrpwd_dictionary: str | None = None,
    user: str | None = None,
    password: str | None = None,
    ca: str | None = None,
    cert: str | None = None,
    key: str | None = None,
    mtls: bool = False,
    lease_ms: int | None = None,
    **acl,
) -> dict:
    """A full router config: listen on ``listen``, link to the other routers in ``connect``;
    with ``robots`` the access control for that team; ``user``/``password`` is what this router
    presents to the routers it connects to."""
    cfg: dict = {
        "mode": "router",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
    }
    _tls(cfg, ca, cert, key, mtls, listen_side=True)
    usrpwd = {}
    if usrpwd_dictionary:
        usrpwd["dictionary_file"] = usrpwd_dictionary
    if user is not None:
        usrpwd["user"], usrpwd["password"] = user, password or ""
    if usrpwd:
        cfg.setdefault("transport", {})["auth"] = {"usrpwd": usrpwd}
    if lease_ms is not None:
        cfg.setdefault("transport", {}).setdefault("link", {})["tx"] = {"lease": int(lease_ms)}
    if robots is not None:
        cfg["access_control"] = access_control(robots, prefix, by, **acl)
    return cfg


def client_config(
    connect: list[str],
    user: str | None = None,
    password: str | None = None,
    ca: str | None = None,
    cert: str | None = None,
    key: str | None = None,
    mtls: bool = False,
    lease_ms: int | None = None,
) -> dict:
    """A client of its local router (a robot, the world, a tool)."""
    cfg: dict = {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}},
        "connect": {"endpoints": list(connect)},
        "listen": {"endpoints": []},
    }
    _tls(cfg, ca, cert, key, mtls, listen_side=False)
    if user is not None:
        cfg.setdefault("transport", {})["auth"] = {"usrpwd": {"user": user, "password": password or ""}}
    if lease_ms is not None:
        cfg.setdefault("transport", {}).setdefault("link", {})["tx"] = {"lease": int(lease_ms)}
    return cfg


def dumps(cfg: dict, header: str = "") -> str:
    lines = [f"// {line}" for line in header.splitlines()] if header else []
    return "\n".join(lines + [json.dumps(cfg, indent=2)]) + "\n"


def write(path: str | Path, cfg: dict, header: str = "") -> Path:
    path = Path(path)
    path.write_text(dumps(cfg, header))
    return path


def builtin_zenoh_config_names() -> list[str]:
    """The example Zenoh configs shipped with the package (``peer``, ``router-acl``, …)."""
    return sorted(p.name.removesuffix(".json5") for p in configs.builtin_dir("zenoh").glob("*.json5"))


def builtin_zenoh_config(name: str) -> Path:
    """The file of the shipped example config ``name`` (``router-acl`` or ``router-acl.json5``);
    an UnknownNameError for a name that is not shipped."""
    path = configs.builtin_dir("zenoh") / f"{name.removesuffix('.json5')}.json5"
    if not path.is_file():
        raise UnknownNameError("built-in Zenoh config", name, builtin_zenoh_config_names())
    return path


def _csv(values: list[str]) -> list[str]:
    return [e.strip() for v in values for e in v.split(",") if e.strip()]


def _add_router_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="EP",
        help="endpoint to listen on (repeatable or comma separated)",
    )
    p.add_argument("--robots", type=int, default=None, help="write the access control for this team size")
    p.add_argument("--prefix", default="", help="run prefix of the keys (as swarm --prefix)")
    p.add_argument(
        "--by",
        choices=("username", "cn"),
        default="username",
        help="identify robots by username (usrpwd) or by certificate common name (mTLS)",
    )
    p.add_argument("--usrpwd-dictionary", default=None, help="file of user:password lines")
    p.add_argument(
        "--router-user", action="append", default=None, help="username of the other routers (default: router)"
    )
    p.add_argument("--router-cn", action="append", default=None, help="certificate CN of the other routers")
    p.add_argument(
        "--router-interface",
        action="append",
        default=None,
        help="network interfaces the other routers are reached on",
    )


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m tools.zenoh_acl", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="role", required=True)
    for role in ("router", "client"):
        p = sub.add_parser(role, help=f"write a {role} config")
        p.add_argument("-o", "--output", default="-", help="file to write (default: stdout)")
        p.add_argument(
            "--connect",
            action="append",
            default=[],
            metavar="EP",
            help="router: the other routers; client: its local router (repeatable or comma separated)",
        )
        p.add_argument("--user", default=None, help="username this process presents (robot<N>, world, tool, router)")
        p.add_argument("--password", default=None, help="its password (usrpwd authentication)")
        p.add_argument("--ca", default=None, help="CA certificate (PEM): enables TLS (only tls/ endpoints)")
        p.add_argument("--cert", default=None, help="this host's / client's certificate (PEM)")
        p.add_argument("--key", default=None, help="its private key (PEM)")
        p.add_argument("--mtls", action="store_true", help="mutual TLS: both sides present certificates")
        p.add_argument(
            "--lease-ms",
            type=int,
            default=None,
            help="transport lease: how fast a hung peer is noticed (default: Zenoh's)",
        )
        if role == "router":
            _add_router_arguments(p)
    return parser


def _config_of_args(args: argparse.Namespace) -> dict:
    """The router or client config the flags ask for; raises GslError on a bad value."""
    common = {
        "connect": _csv(args.connect),
        "user": args.user,
        "password": args.password,
        "ca": args.ca,
        "cert": args.cert,
        "key": args.key,
        "mtls": args.mtls,
        "lease_ms": args.lease_ms,
    }
    if args.role != "router":
        return client_config(**common)
    return router_config(
        listen=_csv(args.listen),
        robots=args.robots,
        prefix=args.prefix,
        by=args.by,
        usrpwd_dictionary=args.usrpwd_dictionary,
        router_users=_csv(args.router_user) if args.router_user else None,
        router_cns=_csv(args.router_cn) if args.router_cn else None,
        router_interfaces=_csv(args.router_interface) if args.router_interface else None,
        **common,
    )


def _header(argv: list[str] | None, args: argparse.Namespace) -> str:
    """The command line that wrote the file, less its password and output file."""
    shown = list(sys.argv[1:] if argv is None else argv)
    for i, a in enumerate(shown[:-1]):
        if a == "--password" and args.password:
            shown[i + 1] = "<password>"  # never echo a password into the header
    shown = [
        a
        for i, a in enumerate(shown)
        if a not in ("-o", "--output") and (i == 0 or shown[i - 1] not in ("-o", "--output"))
    ]
    return "generated by (see docs/deployment.md):\n  python -m tools.zenoh_acl " + " ".join(shown)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = _config_of_args(args)
    except GslError as exc:
        print(f"swarm-acl: {exc}", file=sys.stderr)
        return 2
    text = dumps(cfg, _header(argv, args))
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
