"""What docs/protocol.md answers for a reader without our code (issue 30), held against the code:
the order the keys are written in, the ranges of ids and of the belief grid, the goal's NaN rule,
the credible region's order, a report's link-loss entries, the candidate mask of the recording's
metadata and the rule that makes it from a map file, the link-loss tool's lifetime and how finely
the world measures a path. The recorded mission's side (sequence numbers, the end of a mission,
what a recording holds, the prefix) is tests/integration/test_independent_reader.py."""

from __future__ import annotations

import ast
import base64
import math
import re
import tomllib
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from wire_helpers import CELL_M, FREE, ROOT, clock_with_readings, make_wire, messages, pack, unpack

from swarm import fusion
from swarm.wire import BELIEF_CODECS, Keys, LinkLossSpec, ProtocolError, StateMessage

PROTOCOL = (ROOT / "docs" / "protocol.md").read_text()
TRAFFIC = (ROOT / "docs" / "traffic.md").read_text()
WORDS = " ".join(PROTOCOL.split())  # the doc's text with its line breaks as spaces
FIELD_ROW = re.compile(r"^\| `(\w+)` \|(.*)$")


def table_after(heading: re.Pattern) -> list[tuple[str, str]]:
    """(field, rest of the row) of the first table after the heading that matches."""
    found = heading.search(PROTOCOL)
    assert found, heading.pattern
    rows, started = [], False
    for line in PROTOCOL[found.end() :].splitlines():
        m = FIELD_ROW.match(line)
        if m:
            rows.append((m.group(1), m.group(2)))
            started = True
        elif started:
            return rows
    return rows


def documented_order(mtype: str) -> tuple[list[str], set[str]]:
    """(header + the §3 table's fields in order, the optional ones) of a message type."""
    header = [f for f, _ in table_after(re.compile(r"^## 2\. Common header$", re.M))]
    fields = table_after(re.compile(rf"^### `{mtype}` ", re.M))
    optional = {f for f, rest in fields if re.match(r" (optional|`[\w-]+` only)", rest.split("|")[-2])}
    return header + [f for f, _ in fields], optional


def assert_documented_order(mtype: str, keys: list[str]) -> None:
    order, optional = documented_order(mtype)
    assert keys == [f for f in order if f in keys], (mtype, keys, order)
    assert set(order) - set(keys) <= optional, (mtype, set(order) - set(keys))


# -------------------------------------------------------------------- 2. the order of the keys
@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_every_message_is_written_in_the_documented_key_order(codec):
    """§2: the header's keys in its table's order, then each message's §3 table in order (a
    belief's step0 and width before data) — read from the msgpack map as it was written."""
    wire = make_wire(codec)
    belief_keys = list(unpack(wire.encode(messages()["belief"])))
    assert belief_keys[-1] == "data"
    assert ("step0" in belief_keys) == (codec == "logkl-zstd")
    sample = {**messages(), "clock": clock_with_readings()}
    for mtype, msg in sample.items():
        assert_documented_order(mtype, list(unpack(wire.encode(msg))))
    with_wind = replace(sample["sense"], wind_mps=np.ones((5, 2)))
    assert list(unpack(wire.encode(with_wind)))[-1] == "wind"
    readings = unpack(wire.encode(replace(sample["clock"], readings={2: with_wind})))["readings"]
    reading_fields = [f for f in documented_order("sense")[0] if f not in ("tick", "robot") and f in readings["2"]]
    assert list(readings["2"]) == reading_fields == ["pose", "n", "t", "positions", "conc", "wind"]
    assert "`pose`, `n`, `t`, `positions`, `conc` and (optional) `wind`" in WORDS


# ------------------------------------------------------------------------------- 7. ranges
def test_ids_and_grid_ranges_are_the_documented_ones():
    """§1/§2: a key id has up to 6 digits, a sender at most 4096, so a robot key above 4096
    carries no valid message; §3: a belief's shape and cell size must be the receiver's."""
    keys, wire = Keys(), make_wire()
    assert keys.robot_id("gsl/state/999999") == 999999 and keys.robot_id("gsl/state/1000000") is None
    state = messages()["state"]
    for rid, valid in ((4096, True), (4097, False), (999999, False)):
        payload = wire.encode(replace(state, sender=rid))
        if valid:
            assert wire.decode(keys.state(rid), payload).sender == rid
        else:
            with pytest.raises(ProtocolError, match="sender"):
                wire.decode(keys.state(rid), payload)
    belief = unpack(wire.encode(messages()["belief"]))
    for bad in ({"shape": [6, 11]}, {"shape": [0, 10]}, {"cell_m": CELL_M * 2}, {"cell_m": -CELL_M}):
        with pytest.raises(ProtocolError):
            wire.decode(keys.belief(2), pack({**belief, **bad}))
    assert "each ≥ 1; must equal the receiver's grid" in WORDS
    assert "belief cell size, finite, > 0" in WORDS
    assert "above 4096 no message is valid" in WORDS


# ---------------------------------------------------------------------------------- 5. goal
def test_a_goal_may_have_one_nan_coordinate_and_nothing_else_may():
    """§3 state: each coordinate of the goal is checked alone (one NaN decodes), ±inf never,
    NaN nowhere else; our robots send [NaN, NaN] for no goal."""
    wire, key = make_wire(), Keys().state(2)
    state = unpack(wire.encode(messages()["state"]))
    for goal in ([math.nan, math.nan], [1.5, math.nan], [math.nan, 0.25]):
        got = wire.decode(key, pack({**state, "goal": goal})).goal_xy
        assert np.array_equal(np.isnan(got), np.isnan(goal))
    for bad in ({"goal": [math.inf, 0.0]}, {"pose": [math.nan, 0.0, 0.0]}):
        with pytest.raises(ProtocolError, match="non-finite"):
            wire.decode(key, pack({**state, **bad}))
    sent = unpack(wire.encode(StateMessage(2, 1, 0.0, 0, np.zeros(3), np.full(2, np.nan), "searching")))
    assert all(math.isnan(g) for g in sent["goal"])
    assert "it also accepts one NaN (`[1.5, NaN]`)" in WORDS


# ----------------------------------------------------------------------------- 4. credible
def test_the_credible_region_is_sent_in_ascending_index_order():
    """§3 report: the fewest most probable cells, sent ascending (not by probability); the
    decoder keeps whatever order it gets."""
    rng = np.random.default_rng(4)
    log_b = rng.normal(0.0, 3.0, 200)
    region = fusion.credible_region(log_b, 0.9)
    p = fusion.probabilities(log_b)
    assert np.all(np.diff(region) > 0)
    assert p[region].sum() >= 0.9 - 1e-12 and np.sort(p)[::-1][: len(region) - 1].sum() < 0.9
    assert not np.all(np.diff(np.argsort(-p)[: len(region)]) > 0)  # by probability it would differ
    wire, report = make_wire(), messages()["report"]
    out = unpack(wire.encode(replace(report, credible_cells=np.asarray(region))))
    assert out["credible"] == [int(i) for i in region] and out["n_credible"] == len(region)
    shuffled = wire.decode(Keys().report(2), pack({**out, "credible": out["credible"][::-1]}))
    assert list(shuffled.credible_cells) == [int(i) for i in region[::-1]]
    assert "They are sent **in ascending index order**" in WORDS


# --------------------------------------------------------------------- 6. a report's linkloss
def test_a_reports_linkloss_entries_hold_the_specs_fields_without_a_header():
    wire, report = make_wire(), messages()["report"]
    spec = LinkLossSpec(0.2, {"0->1": 0.5})
    out = unpack(wire.encode(replace(report, linkloss_applied=((3.5, spec),))))
    [[t, entry]] = out["linkloss"]
    assert t == 3.5 and list(entry) == ["default", "links", "partitions", "burst"]
    documented = [f for f, _ in table_after(re.compile(r"^### `linkloss` ", re.M))]
    assert documented[:4] == list(entry) and documented[4:] == ["range_m", "wall_factor"]
    assert "spec a map of the fields of a `linkloss` message after its header" in WORDS
    radio = replace(spec, range_m=3.0, wall_factor=0.5)
    [[_, entry]] = unpack(wire.encode(replace(report, linkloss_applied=((3.5, radio),))))["linkloss"]
    assert list(entry) == documented and wire.decode(
        wire.keys.report(2), wire.encode(replace(report, linkloss_applied=((3.5, radio),)))
    ).linkloss_applied == ((3.5, radio),)


# ------------------------------------------------------------------ 1. the candidate mask
def candidates_by_the_documented_rule(path) -> np.ndarray:
    """§3 belief, from the map file alone: cells of 0.2 m whose centre is in the area and in no
    closed obstacle rectangle."""
    doc = tomllib.loads(path.read_text())
    h = 0.2
    nx, ny = round(doc["area"]["width_m"] / h), round(doc["area"]["height_m"] / h)
    x = (np.arange(nx) + 0.5) * h
    y = (np.arange(ny) + 0.5) * h
    xx, yy = np.meshgrid(x, y)
    free = (xx <= doc["area"]["width_m"]) & (yy <= doc["area"]["height_m"])
    for ob in doc.get("obstacles", []):
        free &= ~((ob["x_min_m"] <= xx) & (xx <= ob["x_max_m"]) & (ob["y_min_m"] <= yy) & (yy <= ob["y_max_m"]))
    return free


@pytest.mark.parametrize("name", ["office", "warehouse", "wind_tunnel", "lab"])
def test_the_recordings_candidate_mask_is_the_grids_and_the_documented_rule(name):
    """The ``run`` metadata's belief_candidates, unpacked as §3 says (base64, packbits with the
    first cell in the top bit, row-major), is the robots' grid; so is the rule on the map file."""
    from knowledge.build import belief_grid
    from tools.mission import MissionConfig
    from tools.record_node import _run_metadata
    from world.maps import resolve_map

    config = MissionConfig(map=name)
    grid = belief_grid(resolve_map(name), config.belief_cell_m)
    settings = SimpleNamespace(mode="peer", connect=[], listen=[])
    meta = _run_metadata(config, grid, "lab/run7", Keys("lab/run7"), settings, 0)
    assert all(isinstance(v, str) for v in meta.values())
    ny, nx = (int(v) for v in re.findall(r"\d+", meta["belief_shape"]))
    packed = base64.b64decode(meta["belief_candidates"], validate=True)
    assert len(packed) == math.ceil(ny * nx / 8) and meta["belief_candidates_format"] == "packbits-msb-base64"
    bits = np.unpackbits(np.frombuffer(packed, dtype=np.uint8), bitorder="big")
    assert not bits[ny * nx :].any()
    mask = bits[: ny * nx].astype(bool).reshape(ny, nx)
    assert np.array_equal(mask, grid.free) and int(meta["belief_candidates_count"]) == grid.n_candidates
    assert float(meta["belief_cell_m"]) == grid.cell_size_m and meta["prefix"] == "lab/run7"
    first = [i for i in range(ny * nx) if mask.reshape(-1)[i]][:1]
    assert first and (packed[first[0] // 8] >> (7 - first[0] % 8)) & 1  # the first cell: the top bit
    path = ROOT / "configs" / "maps" / f"{name}.toml"
    if "occupancy" not in tomllib.loads(path.read_text()):
        assert np.array_equal(candidates_by_the_documented_rule(path), grid.free)
    assert "`belief_candidates` the candidate mask" in WORDS and "`belief_candidates`" in TRAFFIC


def test_a_belief_is_minus_inf_off_the_metadatas_candidates():
    """What the reader relies on: a belief's finite cells are candidates of the mask."""
    wire = make_wire("logkl-zstd")
    from tools.record_node import candidate_mask_text

    mask = np.unpackbits(np.frombuffer(base64.b64decode(candidate_mask_text(FREE)), np.uint8))[: FREE.size]
    full = wire.decode(Keys().belief(2), wire.encode(messages()["belief"]))
    assert mask.reshape(FREE.shape).sum() == full.log_belief.size == FREE.sum()


# ------------------------------------------------------------------- 9. the link-loss tool
def test_the_link_loss_tool_runs_as_documented():
    """Its re-publish period is 2 s by default and --duration-s ends it (the doc says both);
    robots ignore a re-publication of the specification they hold."""
    tree = ast.parse((ROOT / "tools" / "linkloss_node.py").read_text())
    flags = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument":
            name = node.args[0].value if node.args and isinstance(node.args[0], ast.Constant) else None
            defaults = [ast.literal_eval(k.value) for k in node.keywords if k.arg == "default"]
            flags[name] = defaults[0] if defaults else None
    assert flags["--republish-s"] == 2.0 and flags["--duration-s"] is None
    machine = (ROOT / "swarm" / "node" / "machine.py").read_text()
    assert "self.links.spec == msg.spec" in machine  # a re-publication changes nothing
    assert "until the tool exits: after `--duration-s` or on SIGTERM" in WORDS
    assert "Exiting withdraws nothing: every robot keeps the last specification it took" in WORDS


# --------------------------------------------------------------------------- 12. path length
def test_the_path_is_measured_per_gas_step_along_the_arc():
    """§3 result: the world sums the chord of each 0.1 s gas step (one motion substep at the
    default speed and radius), so a turning robot's path is longer than the sum of its per-tick
    (0.2 s) chords by exactly the arc's finer sampling."""
    from world.flow import WindField
    from world.maps import parse_map
    from world.simulation import World, WorldParams

    doc = {
        "schema_version": 1,
        "name": "room",
        "area": {"width_m": 6.0, "height_m": 6.0, "cell_size_m": 0.1},
        "inlets": [{"wall": "east", "start_m": 0.0, "end_m": 6.0, "speed_mps": 0.5}],
        "outlets": [{"wall": "west", "start_m": 0.0, "end_m": 6.0}],
        "source_region": {"x_min_m": 5.0, "y_min_m": 5.0, "x_max_m": 5.5, "y_max_m": 5.5},
        "start_region": {"x_min_m": 2.5, "y_min_m": 2.5, "x_max_m": 3.5, "y_max_m": 3.5},
    }
    spec = parse_map(doc, "room.toml")
    ny, nx = spec.shape
    wind = WindField(0.1, np.zeros((ny, nx), bool), np.full((ny, nx + 1), -0.5), np.zeros((ny + 1, nx)))
    params = WorldParams(warm_up_s=0.0)
    assert params.gas.dt_s == 0.1
    world = World(spec, wind, (5.2, 5.2), np.array([[3.0, 2.5, 0.0]]), np.random.default_rng(0), params)
    v, w, ticks = 0.25, 1.5, 20
    poses = [world.poses]
    for _ in range(ticks):
        world.step(np.array([[v, w]]), 0.2)
        poses.append(world.poses)
    chords = np.hypot(*np.diff(np.array(poses)[:, 0, :2], axis=0).T)
    chord_of = lambda dt: 2 * v / w * math.sin(w * dt / 2)  # noqa: E731 - the unicycle arc's chord
    assert np.allclose(chords, chord_of(0.2))
    assert world.collisions[0] == 0
    assert world.path_length_m[0] == pytest.approx(2 * ticks * chord_of(0.1), rel=1e-12)
    assert world.path_length_m[0] > chords.sum()
    assert "every gas step (`gas.dt_s`, 0.1 s by default: 2 per 0.2 s tick)" in WORDS


# ------------------------------------------------------------- 3, 8, 10, 11: the doc's words
def test_the_doc_states_counters_the_end_the_recording_and_the_prefix():
    """The recorded side of these (and of a result's ``steps``) is
    tests/integration/test_independent_reader.py."""
    assert "increasing per sender and stream" not in WORDS
    assert "increasing per sender and **counter**" in WORDS
    assert "the result's `seq` is lower than theirs though it is published after them" in WORDS
    assert "End (the same in lockstep and in real time)" in WORDS
    assert "**no recovery requests or replies** (`gsl/recover/<id>`" in WORDS
    assert "not the recovery requests and replies" in TRAFFIC
    assert "How a reader learns the prefix" in WORDS
    assert "S = ticks + 2 when the mission ran out of time" in WORDS  # found by the reader's test
