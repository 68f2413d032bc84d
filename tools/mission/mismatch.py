"""The model-mismatch suite: named ways in which the robots' model of the airflow departs from the
truth, each a (truth map, model map, truth settings) triple, split like the seeds into *dev* kinds
(the estimator's settings may be chosen on them) and *test* kinds (reported, never tuned on)
(docs/mismatch.md).

A kind changes the robots' side (``model_map``: a map file under configs/maps/mismatch/, derived
from the truth's map by :attr:`MismatchKind.derive` and checked against it by a test) or the
truth's side (``truth``: mission overrides of ``truth.*``, the world's departures from its map
file), or both. ``gsl-bench --mismatch`` flies every kind it names as one design axis.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from world.maps import WALLS, MapSpec, Opening, Rect, builtin_map_dir, resolve_map

SPLITS = ("dev", "test")
MISMATCH_DIR = "mismatch"  # under the built-in maps: a model map's name is "mismatch/<kind>"


# ------------------------------------------------------------------------------ map derivations
def _openings(spec: MapSpec, inlets: bool) -> tuple[Opening, ...]:
    return spec.inlets if inlets else spec.outlets


def inlet_speed(factor: float) -> Callable[[MapSpec], MapSpec]:
    """Every inlet's speed × ``factor`` (the model's guess of the supply rate)."""

    def derive(spec: MapSpec) -> MapSpec:
        return replace(spec, inlets=tuple(replace(op, speed_mps=round(op.speed_mps * factor, 6)) for op in spec.inlets))

    return derive


def inlet_shift(by_m: float) -> Callable[[MapSpec], MapSpec]:
    """The first inlet moved ``by_m`` along its wall (negative: towards the wall's start)."""

    def derive(spec: MapSpec) -> MapSpec:
        op = spec.inlets[0]
        moved = replace(op, start_m=round(op.start_m + by_m, 6), end_m=round(op.end_m + by_m, 6))
        return replace(spec, inlets=(moved, *spec.inlets[1:]))

    return derive


def inlet_to_wall(wall: str, start_m: float) -> Callable[[MapSpec], MapSpec]:
    """The first inlet, same length and speed, on ``wall`` from ``start_m``."""
    assert wall in WALLS

    def derive(spec: MapSpec) -> MapSpec:
        op = spec.inlets[0]
        moved = Opening(wall, start_m, round(start_m + op.length_m, 6), op.speed_mps)
        return replace(spec, inlets=(moved, *spec.inlets[1:]))

    return derive


def without_obstacle(index: int) -> Callable[[MapSpec], MapSpec]:
    """Obstacle ``index`` of the map left out (furniture the model does not know of)."""

    def derive(spec: MapSpec) -> MapSpec:
        return replace(spec, obstacles=spec.obstacles[:index] + spec.obstacles[index + 1 :])

    return derive


def with_obstacle(rect: Rect) -> Callable[[MapSpec], MapSpec]:
    """An obstacle the truth lacks (furniture since moved out)."""

    def derive(spec: MapSpec) -> MapSpec:
        return replace(spec, obstacles=(*spec.obstacles, rect))

    return derive


def obstacle_moved(index: int, dx_m: float, dy_m: float) -> Callable[[MapSpec], MapSpec]:
    """Obstacle ``index`` shifted by (dx, dy) (furniture moved since the map was drawn)."""

    def derive(spec: MapSpec) -> MapSpec:
        ob = spec.obstacles[index]
        moved = Rect(
            round(ob.x_min_m + dx_m, 6),
            round(ob.y_min_m + dy_m, 6),
            round(ob.x_max_m + dx_m, 6),
            round(ob.y_max_m + dy_m, 6),
        )
        return replace(spec, obstacles=spec.obstacles[:index] + (moved,) + spec.obstacles[index + 1 :])

    return derive


def with_outlet(op: Opening) -> Callable[[MapSpec], MapSpec]:
    """An extra outlet: a door open to the corridor."""

    def derive(spec: MapSpec) -> MapSpec:
        return replace(spec, outlets=(*spec.outlets, op))

    return derive


def without_outlet(index: int) -> Callable[[MapSpec], MapSpec]:
    """Outlet ``index`` closed (a door shut)."""

    def derive(spec: MapSpec) -> MapSpec:
        return replace(spec, outlets=spec.outlets[:index] + spec.outlets[index + 1 :])

    return derive


# the lab's door: 0.9 m on the east wall, low, between the bench and the south-east corner
LAB_DOOR = Opening("east", 0.6, 1.5)
# a lab whose door stands open (the truth of "door-closed-in-model", the model of the reverse)
LAB_DOOR_OPEN = "mismatch/lab-door-open"


# ------------------------------------------------------------------------------------- the kinds
@dataclass(frozen=True)
class MismatchKind:
    """One way the robots' model departs from the truth.

    name: the kind's name (a CSV's ``mismatch`` column).
    split: "dev" (settings may be chosen on it) or "test" (reported only).
    map: the truth's map (a built-in name, or ``mismatch/<name>`` for a derived truth).
    model_map: the map the robots believe ("" = the truth's own).
    truth: overrides of the mission's ``truth.*`` keys (the world's departures from its map file).
    what: one line for the docs and the report.
    derive: (base map name, derivation) when ``model_map`` (or a derived truth ``map``) is a file of
        configs/maps/mismatch/ made from a built-in map; None for hand-written files.
    """

    name: str
    split: str
    map: str
    model_map: str
    what: str
    truth: dict[str, object] = field(default_factory=dict)
    derive: tuple[str, Callable[[MapSpec], MapSpec]] | None = None

    def overrides(self) -> dict[str, object]:
        """The mission keys the kind sets besides ``map``: ``model_map`` and ``truth.*``."""
        out: dict[str, object] = {"model_map": self.model_map} if self.model_map else {}
        return {**out, **self.truth}


# a truth whose inflow speed varies ±30 % (300 s) and whose direction swings ±15° (600 s): a dev
# kind on the office, a test kind on the wind tunnel
SWINGING_TRUTH: dict[str, object] = {
    "truth.inflow_speed_amplitude": 0.3,
    "truth.inflow_speed_period_s": 300.0,
    "truth.inflow_swing_deg": 15.0,
    "truth.inflow_swing_period_s": 600.0,
}


def _model(name: str) -> str:
    return f"{MISMATCH_DIR}/{name}"


KINDS: tuple[MismatchKind, ...] = (
    # ---------------------------------------------------------------- dev: settings chosen on these
    MismatchKind(
        "inlet-slow",
        "dev",
        "lab",
        _model("lab-inlet-slow"),
        "the model's inlet speed is half the true one",
        derive=("lab", inlet_speed(0.5)),
    ),
    MismatchKind(
        "inlet-shift-0.5",
        "dev",
        "office",
        _model("office-inlet-shift-0.5"),
        "the model's inlet is 0.5 m from its true place along its wall",
        derive=("office", inlet_shift(-0.5)),
    ),
    MismatchKind(
        "inlet-shift-0.8",
        "dev",
        "office",
        _model("office-inlet-shift-0.8"),
        "the model's inlet is 0.8 m from its true place along its wall",
        derive=("office", inlet_shift(-0.8)),
    ),
    MismatchKind(
        "table-missing",
        "dev",
        "office",
        _model("office-table-missing"),
        "a free-standing table is missing from the model",
        derive=("office", without_obstacle(0)),
    ),
    MismatchKind(
        "door-closed-in-model",
        "dev",
        LAB_DOOR_OPEN,
        "lab",
        "a door open in the truth is closed in the model",
        derive=None,
    ),
    MismatchKind(
        "viscous-truth",
        "dev",
        "wind_tunnel",
        "",
        "the truth's wind from the LBM at 5/3 of the model's eddy viscosity",
        truth={"truth.eddy_viscosity_m2ps": 0.05},
    ),
    MismatchKind(
        "pulsing-inflow",
        "dev",
        "office",
        "",
        "the truth's inflow speed varies ±30 % (240 s period); the model is steady",
        truth={"truth.inflow_speed_amplitude": 0.3, "truth.inflow_speed_period_s": 240.0},
    ),
    # dev kinds added after the first test report (docs/mismatch.md §6): the first seven were
    # saturated by the ensemble, so they could no longer choose between estimators
    MismatchKind(
        "inlet-shift-1.4",
        "dev",
        "office",
        _model("office-inlet-shift-1.4"),
        "the model's inlet is 1.4 m from its true place along its wall (beyond the ensemble's shifts)",
        derive=("office", inlet_shift(-1.4)),
    ),
    MismatchKind(
        "inlet-south-wall",
        "dev",
        "office",
        _model("office-inlet-south-wall"),
        "the model puts the inlet on the south wall by the east corner; the truth's is on the east wall",
        derive=("office", inlet_to_wall("south", 8.6)),
    ),
    MismatchKind(
        "swaying-inflow",
        "dev",
        "office",
        "",
        "the truth's inflow speed varies ±30 % (300 s) and its direction swings ±15° (600 s); the model is steady",
        truth=SWINGING_TRUTH,
    ),
    # dev kind added after the third test report (docs/mismatch.md §8): the imported flow's twin
    # on another GADEN scenario, since no dev kind had a truth from another solver in 3-D
    MismatchKind(
        "imported-flow-building",
        "dev",
        "examples/gaden_real/gaden_real",
        _model("gaden_real-lbm"),
        "the truth's wind is the GADEN building scenario's imported 3-D flow; the model solves the LBM on its geometry",
        derive=None,
    ),
    # ------------------------------------------------------------ test: reported, never tuned on
    MismatchKind(
        "inlet-fast",
        "test",
        "office",
        _model("office-inlet-fast"),
        "the model's inlet speed is 1.5 × the true one",
        derive=("office", inlet_speed(1.5)),
    ),
    MismatchKind(
        "inlet-shift-1.0",
        "test",
        "lab",
        _model("lab-inlet-shift-1.0"),
        "the model's inlet is 1 m from its true place along its wall",
        derive=("lab", inlet_shift(-1.0)),
    ),
    MismatchKind(
        "inlet-other-wall",
        "test",
        "lab",
        _model("lab-inlet-other-wall"),
        "the model puts the inlet on the east wall by the corner; the truth's is on the north wall",
        derive=("lab", inlet_to_wall("east", 4.4)),
    ),
    MismatchKind(
        "obstacle-extra",
        "test",
        "warehouse",
        _model("warehouse-obstacle-extra"),
        "the model has a pallet stack the truth lacks",
        derive=("warehouse", with_obstacle(Rect(4.6, 0.6, 5.4, 1.2))),
    ),
    MismatchKind(
        "obstacle-moved",
        "test",
        "lab",
        _model("lab-bench-moved"),
        "the island bench stands 0.8 m further east",
        derive=("lab", obstacle_moved(1, 0.8, 0.0)),
    ),
    MismatchKind(
        "door-open-in-model",
        "test",
        "lab",
        LAB_DOOR_OPEN,
        "a door closed in the truth is open in the model",
        derive=None,
    ),
    MismatchKind(
        "imported-flow",
        "test",
        "examples/gaden_example",
        _model("gaden_example-lbm"),
        "the truth's wind is the GADEN example's imported 3-D flow; the model solves the LBM on its geometry",
        derive=None,
    ),
    MismatchKind(
        "swinging-inflow",
        "test",
        "wind_tunnel",
        "",
        "the truth's inflow speed varies ±30 % (300 s) and its direction swings ±15° (600 s); the model is steady",
        truth=SWINGING_TRUTH,
    ),
)

# the lab with its door open: a derived truth (and, for the reverse kind, a derived model)
DERIVED_MAPS: dict[str, tuple[str, Callable[[MapSpec], MapSpec]]] = {
    LAB_DOOR_OPEN: ("lab", with_outlet(LAB_DOOR)),
    **{k.model_map: k.derive for k in KINDS if k.derive is not None},
}


def kind(name: str) -> MismatchKind:
    for k in KINDS:
        if k.name == name:
            return k
    raise KeyError(name)


def kind_names(split: str | None = None) -> list[str]:
    """The kinds' names, of one split or all."""
    return [k.name for k in KINDS if split is None or k.split == split]


def select(text: str) -> list[MismatchKind]:
    """``dev``, ``test``, ``all``, ``none`` or a comma list of kind names (ValueError names an unknown one)."""
    text = text.strip()
    if text in ("", "none"):
        return []
    if text == "all":
        return list(KINDS)
    if text in SPLITS:
        return [k for k in KINDS if k.split == text]
    out = []
    for name in filter(None, (t.strip() for t in text.split(","))):
        try:
            out.append(kind(name))
        except KeyError:
            raise ValueError(
                f"unknown mismatch kind {name!r}; known: dev, test, all, {', '.join(kind_names())}"
            ) from None
    return out


# ----------------------------------------------------------------------------------- map files
def _fmt(value: float) -> str:
    return repr(float(value)) if value != int(value) else f"{value:.1f}"


def map_toml(spec: MapSpec, header: str) -> str:
    """A rectangle map as the TOML text ``world.maps.load_map`` reads back to an equal spec."""
    if spec.occupancy is not None or spec.wind_file is not None:
        raise ValueError(f"map {spec.name!r}: only rectangle maps are written (no occupancy image, no imported wind)")
    lines = [
        *(f"# {line}" for line in header.splitlines()),
        "schema_version = 1",
        f"name = {spec.name!r}".replace("'", '"'),
    ]
    lines.append(f"description = {spec.description!r}".replace("'", '"'))
    lines += ["", "[area]", f"width_m = {_fmt(spec.width_m)}", f"height_m = {_fmt(spec.height_m)}"]
    lines.append(f"cell_size_m = {_fmt(spec.cell_size_m)}")

    def rect(table: str, r: Rect, array: bool) -> list[str]:
        head = f"[[{table}]]" if array else f"[{table}]"
        return ["", head] + [f"{k} = {_fmt(getattr(r, k))}" for k in ("x_min_m", "y_min_m", "x_max_m", "y_max_m")]

    for ob in spec.obstacles:
        lines += rect("obstacles", ob, True)
    for table, ops in (("inlets", spec.inlets), ("outlets", spec.outlets)):
        for op in ops:
            lines += [
                "",
                f"[[{table}]]",
                f'wall = "{op.wall}"',
                f"start_m = {_fmt(op.start_m)}",
                f"end_m = {_fmt(op.end_m)}",
            ]
            if table == "inlets":
                lines.append(f"speed_mps = {_fmt(op.speed_mps)}")
    lines += rect("source_region", spec.source_region, False)
    lines += rect("start_region", spec.start_region, False)
    return "\n".join(lines) + "\n"


def derived_map(name: str) -> MapSpec:
    """The map ``name`` of DERIVED_MAPS as its derivation makes it (named after its file)."""
    base, derive = DERIVED_MAPS[name]
    spec = derive(resolve_map(base))
    return replace(spec, name=Path(name).name, description=f"{base}, changed: {Path(name).name}")


def write_derived_maps(folder: Path | None = None) -> list[Path]:
    """Write every derived map's TOML under ``folder`` (default: the built-in maps' folder)."""
    root = builtin_map_dir() if folder is None else Path(folder)
    written = []
    for name, (base, _) in sorted(DERIVED_MAPS.items()):
        path = root / f"{name}.toml"
        path.parent.mkdir(parents=True, exist_ok=True)
        header = (
            f"Made by tools/mission/mismatch.py (write_derived_maps) from the built-in map {base!r};\n"
            "do not edit: tests/tools/test_mismatch.py checks it against its derivation."
        )
        path.write_text(map_toml(derived_map(name), header))
        written.append(path)
    return written
