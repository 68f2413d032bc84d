"""gsl-plume-dataset: the DDPM's training data — exact plume solutions on the built-in maps and on
seeded random layouts (docs/plume-model.md, DDPM).

Each layout contributes its encoding inputs (rebuilt from the map at training time), the candidate
sources and, per source, the exact solver's field as t = log10(c / c_max) floored at −6. The
built-in maps contribute all their candidate sources; random layouts a seeded subset. Every source
carries a split: 0 train, 1 validation (held-out sources, for early stopping and the field-error
report), 2 test (every source of the held-out layout).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from knowledge.build import belief_grid
from knowledge.ddpm import DDPM_VERSION, DDPMConfig, log_target
from knowledge.plume import PLUME_VERSION, PlumeParams
from knowledge.plume_models import ExactPlume
from swarm.errors import ConfigError, GslError
from tools.cli import ArgumentParser
from tools.mission import assumed_mixing
from tools.progress import LineProgress
from world.cache import _digest, content_key, default_cache_dir, load_arrays, save_arrays
from world.maps import MapSpec, builtin_map_names, parse_map, resolve_map
from world.physics import world_params
from world.wind import SOLVER_VERSION, WindSolveError, load_wind

DATASET_VERSION = "ddpm-data-1"
TRAIN, VAL, TEST = 0, 1, 2
BELIEF_CELL_M = 0.2


# ------------------------------------------------------------------------------ random layouts


def random_layout_dict(rng: np.random.Generator, name: str) -> dict:
    """A random 10 m × 4 m map in the built-in maps' manner, as the TOML structure parse_map reads.

    1–5 rectangular obstacles in the middle 1.6–7.8 m (some attached to the north or south wall),
    at least 0.5 m apart; one inlet on the east wall (1–4 m long, 0.4–1.0 m/s) and one outlet on
    the west wall (1–4 m long) at random positions; source and start regions as the built-in maps'.
    """
    width, height, cell = 10.0, 4.0, 0.05
    gap = 0.5

    def grid(v: float) -> float:
        return round(round(v / cell) * cell, 2)

    obstacles: list[dict] = []
    n_obstacles = int(rng.integers(1, 6))
    for _ in range(200):
        if len(obstacles) == n_obstacles:
            break
        w = grid(rng.uniform(0.3, 1.2))
        attach = rng.choice(["none", "north", "south"], p=[0.5, 0.25, 0.25])
        h = grid(rng.uniform(0.3, 2.6 if attach != "none" else 1.6))
        x0 = grid(rng.uniform(1.6, 7.8 - w))
        if attach == "north":
            y0 = height - h
        elif attach == "south":
            y0 = 0.0
        else:
            y0 = grid(rng.uniform(0.3, height - 0.3 - h))
        box = {"x_min_m": x0, "y_min_m": grid(y0), "x_max_m": grid(x0 + w), "y_max_m": grid(y0 + h)}
        if any(
            box["x_min_m"] < o["x_max_m"] + gap
            and o["x_min_m"] < box["x_max_m"] + gap
            and box["y_min_m"] < o["y_max_m"] + gap
            and o["y_min_m"] < box["y_max_m"] + gap
            for o in obstacles
        ):
            continue
        obstacles.append(box)

    def opening(wall: str, speed: float | None) -> dict:
        length = grid(rng.uniform(1.0, height))
        start = grid(rng.uniform(0.0, height - length))
        out = {"wall": wall, "start_m": start, "end_m": grid(start + length)}
        if speed is not None:
            out["speed_mps"] = speed
        return out

    speed = round(float(rng.uniform(0.4, 1.0)), 2)
    return {
        "schema_version": 1,
        "name": name,
        "description": "random layout for DDPM training (tools/plume_dataset.py)",
        "area": {"width_m": width, "height_m": height, "cell_size_m": cell},
        "obstacles": obstacles,
        "inlets": [opening("east", speed)],
        "outlets": [opening("west", None)],
        "source_region": {"x_min_m": 8.2, "y_min_m": 0.4, "x_max_m": 9.6, "y_max_m": 3.6},
        "start_region": {"x_min_m": 0.4, "y_min_m": 0.4, "x_max_m": 1.4, "y_max_m": 3.6},
    }


# ----------------------------------------------------------------------------------- dataset


@dataclass(frozen=True)
class DatasetParams:
    """What a dataset is made of (all of it goes into the dataset's cache key)."""

    builtin_maps: tuple[str, ...] = tuple(builtin_map_names())
    random_layouts: int = 7  # the last one is the held-out test layout
    sources_per_random_layout: int = 100
    val_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self):
        if self.random_layouts < 0:
            raise ConfigError("<dataset>", "random_layouts", f"must be >= 0, got {self.random_layouts}")
        if self.sources_per_random_layout < 1:
            raise ConfigError(
                "<dataset>", "sources_per_random_layout", f"must be >= 1, got {self.sources_per_random_layout}"
            )
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError("<dataset>", "val_fraction", f"must be in [0, 1), got {self.val_fraction}")


@dataclass(frozen=True, eq=False)
class Layout:
    """One layout of a dataset: its map, role, sources (N, 2) m, targets (N, ny, nx), splits (N,)."""

    spec: MapSpec
    map_data: dict
    role: str  # "builtin" | "random" | "test"
    sources_xy: np.ndarray
    targets: np.ndarray
    split: np.ndarray


@dataclass(frozen=True, eq=False)
class Dataset:
    layouts: list[Layout]
    data_hash: str
    params: dict
    path: str = "<memory>"

    def count(self, split: int) -> int:
        return int(sum((lay.split == split).sum() for lay in self.layouts))


def layout_specs(params: DatasetParams, max_draws: int = 50) -> list[tuple[MapSpec, dict, str]]:
    """The dataset's maps: the built-in ones, then ``random_layouts`` drawn from the seed."""
    out = []
    for name in params.builtin_maps:
        spec = resolve_map(name)
        out.append((spec, {"builtin": name}, "builtin"))
    rng = np.random.default_rng(np.random.SeedSequence([params.seed, 1]))
    for k in range(params.random_layouts):
        data = random_layout_dict(rng, f"random{k:02d}")
        spec = parse_map(data, f"<random layout {k}>")
        out.append((spec, data, "test" if k == params.random_layouts - 1 else "random"))
    return out


def _layout_data(
    spec: MapSpec, role: str, params: DatasetParams, rng: np.random.Generator, config: DDPMConfig, cache_dir
) -> dict[str, np.ndarray]:
    wind = load_wind(spec, cache_dir=cache_dir)
    cands = belief_grid(spec, BELIEF_CELL_M).centers_m()
    if role != "builtin" and len(cands) > params.sources_per_random_layout:
        cands = cands[np.sort(rng.choice(len(cands), params.sources_per_random_layout, replace=False))]
    # the targets: the exact model matched to the gas the world releases on this layout
    mixing = assumed_mixing(world_params(spec).gas)
    table = ExactPlume(PlumeParams()).table(spec, wind, cands, mixing, cache_dir=cache_dir)
    ny, nx = wind.coarsen(round(config.cell_size_m / wind.cell_size_m)).shape
    targets = log_target(table.T.reshape(len(cands), ny, nx), config)
    if role == "test":
        split = np.full(len(cands), TEST, dtype=np.int8)
    else:
        split = np.full(len(cands), TRAIN, dtype=np.int8)
        n_val = int(round(params.val_fraction * len(cands)))
        split[rng.choice(len(cands), n_val, replace=False)] = VAL
    return {"sources_xy": cands, "targets": targets, "split": split}


def dataset_key(params: DatasetParams, config: DDPMConfig) -> str:
    from dataclasses import asdict

    maps = [resolve_map(m).content_hash() for m in params.builtin_maps]
    return content_key(
        DATASET_VERSION,
        DDPM_VERSION,
        PLUME_VERSION,
        SOLVER_VERSION,
        asdict(params),
        maps,
        config.cell_size_m,
        config.log_floor,
    )


def dataset_path(params: DatasetParams, config: DDPMConfig = DDPMConfig(), cache_dir=None) -> Path:
    return default_cache_dir(cache_dir) / "ddpm-data" / f"dataset-{dataset_key(params, config)[:16]}.npz"


def build_dataset(
    params: DatasetParams = DatasetParams(), config: DDPMConfig = DDPMConfig(), cache_dir=None, progress: bool = True
) -> Dataset:
    """The dataset for ``params``: from the cache, or solved (wind + exact tables) and stored."""
    path = dataset_path(params, config, cache_dir)
    key = dataset_key(params, config)
    arrays = load_arrays(path, key)
    if arrays is None:
        specs = layout_specs(params)
        bar = LineProgress(len(specs), "layouts") if progress else None
        rng = np.random.default_rng(np.random.SeedSequence([params.seed, 2]))
        arrays = {}
        for i, (spec, data, role) in enumerate(specs):
            try:
                part = _layout_data(spec, role, params, rng, config, cache_dir)
            except WindSolveError as exc:
                raise RuntimeError(f"layout {spec.name}: wind solve failed ({exc}); change --seed") from exc
            for name, value in part.items():
                arrays[f"L{i:03d}_{name}"] = value
            arrays[f"L{i:03d}_map"] = np.frombuffer(json.dumps(data, sort_keys=True).encode(), dtype=np.uint8)
            arrays[f"L{i:03d}_role"] = np.frombuffer(role.encode(), dtype=np.uint8)
            if bar:
                bar.update(f"{spec.name} ({len(part['split'])} sources)")
        if bar:
            bar.close()
        save_arrays(path, key, arrays)
    return dataset_from_arrays(arrays, params, str(path))


def dataset_from_arrays(arrays: dict[str, np.ndarray], params: DatasetParams | None, path: str) -> Dataset:
    from dataclasses import asdict

    layouts = []
    ids = sorted({name.split("_", 1)[0] for name in arrays})
    for lid in ids:
        data = json.loads(bytes(arrays[f"{lid}_map"]).decode())
        spec = resolve_map(data["builtin"]) if "builtin" in data else parse_map(data, f"<{data['name']}>")
        layouts.append(
            Layout(
                spec=spec,
                map_data=data,
                role=bytes(arrays[f"{lid}_role"]).decode(),
                sources_xy=arrays[f"{lid}_sources_xy"],
                targets=arrays[f"{lid}_targets"],
                split=arrays[f"{lid}_split"],
            )
        )
    return Dataset(layouts=layouts, data_hash=_digest(arrays), params=asdict(params) if params else {}, path=path)


def add_dataset_arguments(parser: argparse.ArgumentParser, seed_flag: str) -> None:
    """The dataset's command-line options (gsl-plume-dataset, gsl-train-plume); read back with
    :func:`dataset_params`. ``seed_flag`` names the dataset seed's option."""
    defaults = DatasetParams()
    parser.add_argument(
        "--random-layouts",
        type=int,
        default=defaults.random_layouts,
        help="random layouts after the built-in maps; the last is held out for testing",
    )
    parser.add_argument(
        "--sources-per-random-layout",
        type=int,
        default=defaults.sources_per_random_layout,
        help="source positions drawn on each random layout (at most its belief cells)",
    )
    parser.add_argument(
        "--val-fraction",
        type=float,
        default=defaults.val_fraction,
        help="share of each training layout's sources held out for validation",
    )
    parser.add_argument(seed_flag, dest="data_seed", type=int, default=defaults.seed, help="dataset seed")


def dataset_params(args: argparse.Namespace) -> DatasetParams:
    """DatasetParams from options added by :func:`add_dataset_arguments` (ConfigError on bad values)."""
    return DatasetParams(
        random_layouts=args.random_layouts,
        sources_per_random_layout=args.sources_per_random_layout,
        val_fraction=args.val_fraction,
        seed=args.data_seed,
    )


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="gsl-plume-dataset", description=__doc__.split("\n\n")[0])
    add_dataset_arguments(parser, seed_flag="--seed")
    parser.add_argument("--cache-dir", default=None, help="cache (default: $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        params = dataset_params(args)
    except GslError as exc:
        print(f"gsl-plume-dataset: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    ds = build_dataset(params, cache_dir=args.cache_dir)
    print(
        f"gsl-plume-dataset: {len(ds.layouts)} layouts, {ds.count(TRAIN)} train / {ds.count(VAL)} validation / "
        f"{ds.count(TEST)} test sources, data hash {ds.data_hash[:16]}, {time.perf_counter() - t0:.1f} s",
        file=sys.stderr,
    )
    print(ds.path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
