"""swarm-report run.mcap: the traffic of one recorded swarm run, from the MCAP file alone.

Reads the raw channels swarm-record wrote (one per Zenoh key, msgpack payloads, ``log_time`` =
receive time, ``publish_time`` = the sender's stamp) and prints a markdown summary:

- messages and bytes per key, per robot and per iteration (the messages that carry one);
- latency (``log_time − publish_time``) per key type: p50, p99, max;
- gaps in sequence numbers per sender: a robot's core numbers its belief, meas, state and report
  messages from one counter, so the gaps are counted over the union of those keys (a repeated
  report is a duplicate, not a gap); commands have the robot node's counter, which also numbers
  the sensor queries a subscriber never sees, so their gaps are expected (about one per tick);
- belief bytes per iteration measured against the analysis of the paper's §4.3: a full mesh of M
  robots carries M·(M−1) copies of one belief per iteration. measured = Σ size × (M−1) over the
  belief messages of an iteration; analysis = M·(M−1)·S with S the mean belief message size, and
  for reference S = 4·cells + header (the raw float32 belief);
- a cross-check with the robots' own reports (``bytes_sent`` counts each belief/meas/state
  payload once per receiver);
- recovery of lost messages (docs/protocol.md §5.1), from the robots' reports: its exchanges are
  Zenoh queries, which a subscriber never sees, so each robot counts its requests, the replies it
  got and the bytes of both; shown next to the recorded belief traffic (× (M−1)).

``--out DIR`` gets ``report.md``, ``bytes_per_iteration.png`` and ``latency.png``.
"""

from __future__ import annotations

import itertools
import json
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from swarm.wire import Keys, belief_header_bytes, peek_fields
from tools.cli import ArgumentParser

ROBOT_STREAM = ("belief", "meas", "state", "report")  # one counter in the robot's core
ITERATION_KINDS = ("belief", "meas", "state")  # robot-to-robot messages with an iteration


@dataclass
class Row:
    key: str
    kind: str
    robot: int | None
    size: int
    log_time: int
    publish_time: int
    sequence: int
    fields: dict | None  # the decoded msgpack map, without bulky bins


@dataclass
class Recording:
    rows: list[Row] = field(default_factory=list)
    derived: dict[str, list[int]] = field(default_factory=lambda: defaultdict(lambda: [0, 0]))  # topic: [n, bytes]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    file_bytes: int = 0


def load(path: str | Path) -> Recording:
    """Every raw message of the file (and the derived channels' counts)."""
    path = Path(path)
    rec = Recording(file_bytes=path.stat().st_size)
    with open(path, "rb") as f:
        reader = make_reader(f)
        for m in reader.iter_metadata():
            rec.metadata[m.name] = dict(m.metadata)
        prefix = rec.metadata.get("run", {}).get("prefix", "")
        keys = Keys(prefix)
        for _schema, channel, msg in reader.iter_messages(log_time_order=True):
            if channel.message_encoding != "msgpack":
                d = rec.derived[channel.topic]
                d[0] += 1
                d[1] += len(msg.data)
                continue
            key = channel.topic
            fields = peek_fields(msg.data)  # None: a garbage payload (kept as raw bytes by the recorder)
            if fields is not None:
                fields = {k: v for k, v in fields.items() if not isinstance(v, bytes)}
            rec.rows.append(
                Row(
                    key,
                    keys.kind(key) or "other",
                    keys.robot_id(key),
                    len(msg.data),
                    msg.log_time,
                    msg.publish_time,
                    msg.sequence,
                    fields,
                )
            )
    return rec


def _int(d: dict | None, name: str) -> int | None:
    v = None if d is None else d.get(name)
    return v if isinstance(v, int) and not isinstance(v, bool) else None


def _pct(values) -> dict:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    p50, p99, mx = np.percentile(a, [50, 99, 100])
    return {"n": int(a.size), "p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(mx)}


def _gaps(seqs: list[int], first: int = 1) -> dict:
    """Missing numbers in a counter that starts at ``first``; repeats are duplicates."""
    if not seqs:
        return {"messages": 0, "unique": 0, "first": None, "last": None, "missing": 0, "duplicates": 0, "reordered": 0}
    uniq = sorted(set(seqs))
    lo = min(first, uniq[0])
    reordered = sum(1 for a, b in itertools.pairwise(seqs) if b < a)
    return {
        "messages": len(seqs),
        "unique": len(uniq),
        "first": uniq[0],
        "last": uniq[-1],
        "missing": (uniq[-1] - lo + 1) - len(uniq),
        "duplicates": len(seqs) - len(uniq),
        "reordered": reordered,
    }


def analyse(rec: Recording) -> dict:
    run = rec.metadata.get("run", {})
    rows = rec.rows
    belief_rows = [r for r in rows if r.kind == "belief"]
    m = int(run["robots"]) if run.get("robots", "").isdigit() else len({r.robot for r in belief_rows})
    shape = json.loads(run["belief_shape"]) if "belief_shape" in run else None
    cells = int(np.prod(shape)) if shape else None
    per_iteration = _per_iteration(rows)
    return {
        "file": _file_stats(rec),
        "run": {k: v for k, v in run.items() if k != "mission"},
        "per_key": _per_key(rows),
        "per_robot": _per_robot(rows),
        "per_iteration": per_iteration,
        "latency_ms": _latency(rows),
        "sequence_gaps": _sequence_gaps(rows),
        "paper_4_3": _paper_4_3(rec, belief_rows, per_iteration, m, cells),
        "reports_cross_check": _reports_cross_check(rows, m),
        "recovery": _recovery(rows, m),
    }


def _file_stats(rec: Recording) -> dict:
    """Size, raw message count and duration of the file, and the derived channels' counts."""
    rows = rec.rows
    t = [r.log_time for r in rows]
    return {
        "bytes": rec.file_bytes,
        "raw_messages": len(rows),
        "raw_payload_bytes": sum(r.size for r in rows),
        "duration_s": (max(t) - min(t)) / 1e9 if t else 0.0,
        "derived": {k: {"messages": v[0], "bytes": v[1]} for k, v in sorted(rec.derived.items())},
    }


def _per_key(rows: list[Row]) -> dict[str, dict]:
    """Messages, bytes and mean size per Zenoh key, in key order."""
    per_key: dict[str, dict] = {}
    for r in rows:
        e = per_key.setdefault(r.key, {"kind": r.kind, "messages": 0, "bytes": 0})
        e["messages"] += 1
        e["bytes"] += r.size
    for e in per_key.values():
        e["mean_bytes"] = e["bytes"] / e["messages"]
    return dict(sorted(per_key.items()))


def _per_robot(rows: list[Row]) -> dict[int, dict]:
    """Messages and bytes per robot, in total and per key kind, in robot order."""
    per_robot: dict[int, dict] = {}
    for r in rows:
        if r.robot is None:
            continue
        e = per_robot.setdefault(r.robot, {"messages": 0, "bytes": 0, "by_kind": defaultdict(lambda: [0, 0])})
        e["messages"] += 1
        e["bytes"] += r.size
        e["by_kind"][r.kind][0] += 1
        e["by_kind"][r.kind][1] += r.size
    for e in per_robot.values():
        e["by_kind"] = {k: {"messages": v[0], "bytes": v[1]} for k, v in sorted(e["by_kind"].items())}
    return dict(sorted(per_robot.items()))


def _per_iteration(rows: list[Row]) -> dict[int, dict]:
    """Per iteration: the robot-to-robot messages (reports repeat the last iteration: left out)."""
    per_iter: dict[int, dict] = defaultdict(
        lambda: {k: {"messages": 0, "bytes": 0, "robots": set()} for k in ITERATION_KINDS}
    )
    for r in rows:
        it = _int(r.fields, "iteration")
        if r.kind in ITERATION_KINDS and it is not None:
            e = per_iter[it][r.kind]
            e["messages"] += 1
            e["bytes"] += r.size
            e["robots"].add(r.robot)
    return {
        it: {
            k: {"messages": v["messages"], "bytes": v["bytes"], "robots": sorted(v["robots"])} for k, v in kinds.items()
        }
        for it, kinds in sorted(per_iter.items())
    }


def _latency(rows: list[Row]) -> dict[str, dict]:
    """Receive time − sender stamp (ms) per key kind: n, p50, p99, max."""
    latency: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        if _int(r.fields, "stamp_ns") is not None:
            latency[r.kind].append((r.log_time - r.publish_time) / 1e6)
    return {k: _pct(v) for k, v in sorted(latency.items())}


def _sequence_gaps(rows: list[Row]) -> dict[str, dict]:
    """Sequence gaps per sender and counter (a robot's core, its node's commands, the world)."""
    streams: dict[tuple[str, int], list[int]] = defaultdict(list)
    for r in rows:
        seq, sender = _int(r.fields, "seq"), _int(r.fields, "sender")
        if seq is None or sender is None:
            continue
        if r.kind in ROBOT_STREAM:
            streams[("core", sender)].append(seq)
        elif r.kind == "cmd":
            streams[("cmd", sender)].append(seq)
        elif r.kind in ("clock", "result"):
            streams[("world", sender)].append(seq)
    return {f"{name} {sender}": _gaps(seqs) for (name, sender), seqs in sorted(streams.items())}


def _paper_4_3(
    rec: Recording, belief_rows: list[Row], per_iteration: dict[int, dict], m: int, cells: int | None
) -> dict:
    """§4.3: belief bytes per iteration, full mesh of M robots, measured against the analysis."""
    sizes = np.array([r.size for r in belief_rows], dtype=float)
    mean_s = float(sizes.mean()) if sizes.size else 0.0
    header_b = _belief_header_bytes(rec)
    raw_s = 4 * cells + header_b if cells else None
    mesh = m * (m - 1)
    iters = []
    for it, kinds in per_iteration.items():
        b = kinds["belief"]
        if not b["messages"]:
            continue
        iters.append(
            {
                "iteration": it,
                "messages": b["messages"],
                "complete": b["messages"] == m,
                "measured": b["bytes"] * (m - 1),
                "analysis": mesh * mean_s,
                "analysis_raw_f32": mesh * raw_s if raw_s else None,
            }
        )
    measured_total = sum(i["measured"] for i in iters)
    analysis_total = len(iters) * mesh * mean_s
    complete = [i for i in iters if i["complete"]]
    return {
        "robots": m,
        "cells": cells,
        "belief_messages": int(sizes.size),
        "mean_belief_bytes": mean_s,
        "belief_header_bytes": header_b,
        "raw_f32_belief_bytes": raw_s,
        "iterations": len(iters),
        "complete_iterations": len(complete),
        "per_iteration": iters,
        "measured_total": measured_total,
        "analysis_total": analysis_total,
        "ratio": measured_total / analysis_total if analysis_total else None,
        "analysis_raw_f32_total": len(iters) * mesh * raw_s if raw_s else None,
        "compression_vs_raw_f32": raw_s / mean_s if raw_s and mean_s else None,
    }


def _reports_cross_check(rows: list[Row], m: int) -> dict[str, dict]:
    """The robots' own count of bytes sent to peers (last report of each robot) next to the
    recorded robot-to-robot bytes × (M−1)."""
    robots_seen = sorted({r.robot for r in rows if r.robot is not None})
    reports = {}
    for r in rows:
        if r.kind == "report" and _int(r.fields, "bytes_sent") is not None:
            reports[r.robot] = r.fields
    p2p = {}
    for rid in robots_seen:
        p2p[rid] = sum(r.size for r in rows if r.robot == rid and r.kind in ITERATION_KINDS) * (m - 1)
    return {
        str(rid): {"report_bytes_sent": int(rep["bytes_sent"]), "recorded_x_receivers": p2p.get(rid, 0)}
        for rid, rep in sorted(reports.items())
    }


RECOVERY_FIELDS = ("recovery_requests", "recovery_replies", "recovery_bytes", "share_timeouts")


def _recovery(rows: list[Row], m: int) -> dict:
    """Per robot, the recovery counters of its last report; in total, their bytes against the
    recorded belief traffic (every belief × its M − 1 receivers)."""
    reports = {r.robot: r.fields for r in rows if r.kind == "report" and r.fields is not None}
    per_robot = {str(rid): {f: _int(rep, f) or 0 for f in RECOVERY_FIELDS} for rid, rep in sorted(reports.items())}
    belief = sum(r.size for r in rows if r.kind == "belief") * max(m - 1, 0)
    total = sum(e["recovery_bytes"] for e in per_robot.values())
    return {
        "per_robot": per_robot,
        "recovery_bytes": total,
        "belief_bytes_x_receivers": belief,
        "ratio": total / belief if belief else None,
    }


def _belief_header_bytes(rec: Recording) -> int:
    """Mean size of a belief message without its belief data (the msgpack header and fields)."""
    # load() dropped the data bin: re-pack the other fields with an empty one
    sizes = [belief_header_bytes(r.fields) for r in rec.rows if r.kind == "belief" and r.fields is not None]
    return round(float(np.mean(sizes))) if sizes else 0


# ------------------------------------------------------------------------------- rendering
def _f(v, fmt="{:.2f}") -> str:
    return "–" if v is None else fmt.format(v)


def _md_header(a: dict, path: str) -> list[str]:
    run, f = a["run"], a["file"]
    return [
        f"# Traffic report: {Path(path).name}",
        "",
        f"Map {run.get('map', '?')}, {run.get('robots', '?')} robots, {run.get('method', '?')}, "
        f"{run.get('sensors', '?')} sensors, seed {run.get('seed', '?')}, codec {run.get('belief_codec', '?')}, "
        f"recorded {run.get('start_time_utc', '?')} (gsl-swarm {run.get('gsl_swarm_version', '?')}, "
        f"zenoh {run.get('zenoh_version', '?')}, Python {run.get('python_version', '?')}).",
        f"File: {f['bytes']} bytes; {f['raw_messages']} raw messages, {f['raw_payload_bytes']} payload bytes "
        f"over {f['duration_s']:.1f} s; derived: "
        + ", ".join(f"{k} {v['messages']}" for k, v in f["derived"].items())
        + ".",
    ]


def _md_per_key(a: dict) -> list[str]:
    out = ["", "## Messages per key", "", "| key | kind | messages | bytes | mean bytes |", "|---|---|---:|---:|---:|"]
    for k, e in a["per_key"].items():
        out.append(f"| `{k}` | {e['kind']} | {e['messages']} | {e['bytes']} | {e['mean_bytes']:.0f} |")
    return out


def _md_per_robot(a: dict) -> list[str]:
    out = ["", "## Per robot", "", "| robot | messages | bytes | by kind (messages / bytes) |", "|---:|---:|---:|---|"]
    for rid, e in a["per_robot"].items():
        kinds = ", ".join(f"{k} {v['messages']}/{v['bytes']}" for k, v in e["by_kind"].items())
        out.append(f"| {rid} | {e['messages']} | {e['bytes']} | {kinds} |")
    return out


def _md_per_iteration(a: dict) -> list[str]:
    out = [
        "",
        "## Per iteration (robot-to-robot messages)",
        "",
        "| iteration | belief msgs | belief bytes | meas msgs | meas bytes | state msgs | state bytes |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for it, k in a["per_iteration"].items():
        out.append(
            f"| {it} | {k['belief']['messages']} | {k['belief']['bytes']} | {k['meas']['messages']} | "
            f"{k['meas']['bytes']} | {k['state']['messages']} | {k['state']['bytes']} |"
        )
    return out


def _md_latency(a: dict) -> list[str]:
    out = [
        "",
        "## Latency (receive − sender stamp)",
        "",
        "| kind | n | p50 ms | p99 ms | max ms |",
        "|---|---:|---:|---:|---:|",
    ]
    for k, s in a["latency_ms"].items():
        out.append(f"| {k} | {s['n']} | {_f(s['p50_ms'])} | {_f(s['p99_ms'])} | {_f(s['max_ms'])} |")
    return out


def _md_sequence_gaps(a: dict) -> list[str]:
    out = [
        "",
        "## Sequence numbers per sender",
        "",
        (
            "`core r`: robot r's belief/meas/state/report counter (gaps are lost messages; duplicates are the "
            "re-sent report). `cmd r`: the node's counter, shared with sensor queries a subscriber does not see "
            "(gaps expected, about one per tick). `world -1`: clock and result, shared with sensor replies."
        ),
        "",
        "| stream | messages | unique | first | last | missing | duplicates | reordered |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, g in a["sequence_gaps"].items():
        out.append(
            f"| {name} | {g['messages']} | {g['unique']} | {g['first']} | {g['last']} | {g['missing']} | "
            f"{g['duplicates']} | {g['reordered']} |"
        )
    return out


def _md_paper_4_3(a: dict) -> list[str]:
    p = a["paper_4_3"]
    out = [
        "",
        "## Belief bytes per iteration vs the analysis (paper §4.3)",
        "",
        (
            f"M = {p['robots']} robots, full mesh: M·(M−1) = {p['robots'] * (p['robots'] - 1)} copies of one "
            f"belief per iteration. Mean belief message S = {p['mean_belief_bytes']:.1f} B over "
            f"{p['belief_messages']} messages; raw float32 reference S = 4·{p['cells']} + "
            f"{p['belief_header_bytes']} = {_f(p['raw_f32_belief_bytes'], '{:.0f}')} B "
            f"(compression {_f(p['compression_vs_raw_f32'])}×)."
        ),
        "",
        (
            "| iteration | belief msgs | measured B (Σ size·(M−1)) | analysis B (M(M−1)·S) | measured / analysis | "
            "raw f32 analysis B |"
        ),
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for i in p["per_iteration"]:
        ratio = i["measured"] / i["analysis"] if i["analysis"] else None
        out.append(
            f"| {i['iteration']}{'' if i['complete'] else ' (partial)'} | {i['messages']} | {i['measured']} | "
            f"{i['analysis']:.0f} | {_f(ratio, '{:.3f}')} | {_f(i['analysis_raw_f32'], '{:.0f}')} |"
        )
    out.append(
        f"| **total** | {p['belief_messages']} | {p['measured_total']} | {p['analysis_total']:.0f} | "
        f"{_f(p['ratio'], '{:.3f}')} | {_f(p['analysis_raw_f32_total'], '{:.0f}')} |"
    )
    note = f"{p['complete_iterations']} of {p['iterations']} iterations have a belief from every robot"
    if p["complete_iterations"] < p["iterations"]:
        note += (
            " (a last partial iteration: the mission ended while some robots were still moving; elsewhere a "
            "missing belief is a lost message)"
        )
    return out + ["", note + "."]


def _md_cross_check(a: dict) -> list[str]:
    if not a["reports_cross_check"]:
        return []
    out = [
        "",
        "## Cross-check with the robots' reports",
        "",
        "| robot | bytes_sent (report) | recorded belief+meas+state bytes × (M−1) |",
        "|---:|---:|---:|",
    ]
    for rid, c in a["reports_cross_check"].items():
        out.append(f"| {rid} | {c['report_bytes_sent']} | {c['recorded_x_receivers']} |")
    return out


def _md_recovery(a: dict) -> list[str]:
    rec = a.get("recovery") or {}
    if not rec.get("per_robot"):
        return []
    out = [
        "",
        "## Recovery of lost messages (the robots' reports)",
        "",
        "| robot | requests | replies | bytes | share timeouts |",
        "|---:|---:|---:|---:|---:|",
    ]
    for rid, e in rec["per_robot"].items():
        out.append(
            f"| {rid} | {e['recovery_requests']} | {e['recovery_replies']} | {e['recovery_bytes']} "
            f"| {e['share_timeouts']} |"
        )
    ratio = "—" if rec["ratio"] is None else f"{100 * rec['ratio']:.1f} %"
    out += [
        "",
        f"Recovery bytes {rec['recovery_bytes']} against the recorded belief traffic × (M−1) "
        f"{rec['belief_bytes_x_receivers']}: {ratio}.",
    ]
    return out


def markdown(a: dict, path: str) -> str:
    out = _md_header(a, path)
    out += _md_per_key(a)
    out += _md_per_robot(a)
    out += _md_per_iteration(a)
    out += _md_latency(a)
    out += _md_sequence_gaps(a)
    out += _md_paper_4_3(a)
    out += _md_cross_check(a)
    out += _md_recovery(a)
    return "\n".join(out) + "\n"


def plots(rec: Recording, a: dict, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    its = list(a["per_iteration"])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    bottom = np.zeros(len(its))
    for kind in ITERATION_KINDS:
        vals = np.array([a["per_iteration"][it][kind]["bytes"] for it in its], dtype=float)
        if vals.any():
            ax.bar(its, vals, bottom=bottom, label=f"gsl/{kind}/*")
            bottom += vals
    p = a["paper_4_3"]
    if p["per_iteration"] and p["robots"] > 0:
        ax.axhline(p["robots"] * p["mean_belief_bytes"], color="k", ls="--", lw=1, label="belief analysis / (M−1): M·S")
    ax.set_xlabel("iteration")
    ax.set_ylabel("bytes published (one copy)")
    ax.set_title("Bytes per iteration per key type")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "bytes_per_iteration.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    by_kind = defaultdict(list)
    for r in rec.rows:
        if _int(r.fields, "stamp_ns") is not None:
            by_kind[r.kind].append(max((r.log_time - r.publish_time) / 1e6, 1e-3))
    if by_kind:
        hi = max(max(v) for v in by_kind.values())
        bins = np.logspace(-2, np.log10(max(hi, 0.1)) + 0.1, 40)
        for kind, v in sorted(by_kind.items()):
            ax.hist(v, bins=bins, histtype="step", lw=1.5, label=f"{kind} (n={len(v)})")
        ax.set_xscale("log")
        ax.legend()
    ax.set_xlabel("latency: receive − sender stamp (ms)")
    ax.set_ylabel("messages")
    ax.set_title("Latency per key type")
    fig.tight_layout()
    paths.append(out_dir / "latency.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def build_report_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="swarm-report", description=report_main.__doc__)
    parser.add_argument("mcap", help="the MCAP file swarm-record wrote")
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="folder for report.md, report.json and the PNGs (default: none, print only)",
    )
    return parser


def report_main(argv: list[str] | None = None) -> int:
    """swarm-report: traffic statistics and plots of one recorded run (an MCAP file from swarm-record)."""
    args = build_report_parser().parse_args(argv)
    try:
        rec = load(args.mcap)
    except (OSError, ValueError) as exc:
        print(f"swarm-report: cannot read {args.mcap}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the mcap reader raises its own errors on a damaged file
        print(f"swarm-report: {args.mcap} is not a readable MCAP file: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    if not rec.rows:
        print(f"swarm-report: {args.mcap} holds no raw (msgpack) channel: not a swarm-record file?", file=sys.stderr)
        return 1
    a = analyse(rec)
    md = markdown(a, args.mcap)
    print(md, end="")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.md").write_text(md)
        (out / "report.json").write_text(json.dumps(a, indent=1, default=str) + "\n")
        for pth in plots(rec, a, out):
            print(f"swarm-report: wrote {pth}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(report_main())
