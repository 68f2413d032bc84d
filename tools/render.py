"""world-render: PNG figures of a map — wind speed and streamlines, a filament snapshot, the
time-averaged concentration, and the plume model's field for a source."""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np

from knowledge.mixing import matched_plume_model
from swarm.errors import GslError
from tools.cli import ArgumentParser
from tools.figures import draw_solid_mask, map_frame_ticks
from tools.mission import assumed_mixing
from world import filaments
from world.geometry import rasterize
from world.maps import MapSpec, builtin_map_names, resolve_map
from world.physics import world_params
from world.wind import load_wind

log = logging.getLogger("world-render")


def _figsize(spec: MapSpec) -> tuple[float, float]:
    """10 in wide; the height follows the map's aspect ratio (the 10 x 4 m maps: 4.6 in), so a
    nearly square lab is not squeezed into a wide strip, nor a corridor padded with white space."""
    return (10, round(min(11.0, max(3.5, 8.4 * spec.height_m / spec.width_m + 1.24)), 2))


def _legend_drop(spec: MapSpec) -> float:
    """How far below the axes the legend goes, as a fraction of the axes' height: 0.437 in, below the
    x label, whatever the map's height (0.13 on the 10 x 4 m maps, where the map is 3.36 in tall)."""
    fig_w, fig_h = _figsize(spec)
    map_h_in = min((fig_w - 1.6) * spec.height_m / spec.width_m, fig_h - 1.24)
    return 0.437 / map_h_in


def _axes(spec: MapSpec, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=_figsize(spec), constrained_layout=True)
    ax.set_xlim(0, spec.width_m)
    ax.set_ylim(0, spec.height_m)
    ax.set_aspect("equal")
    frame = "" if spec.frame_origin_m == (0.0, 0.0) else ", map frame"
    ax.set_xlabel(f"x (m{frame})")
    ax.set_ylabel(f"y (m{frame})")
    map_frame_ticks(ax, spec)  # an imported map's ticks read its own frame
    ax.set_title(title)

    def draw_geometry():
        if spec.occupancy is not None:
            draw_solid_mask(ax, spec, zorder=5)
        for ob in () if spec.occupancy is not None else spec.obstacles:
            ax.add_patch(
                Rectangle(
                    (ob.x_min_m, ob.y_min_m),
                    ob.x_max_m - ob.x_min_m,
                    ob.y_max_m - ob.y_min_m,
                    facecolor="0.25",
                    edgecolor="k",
                    zorder=5,
                )
            )
        for ops, colour, label in ((spec.inlets, "tab:blue", "inlet"), (spec.outlets, "tab:red", "outlet")):
            for n, op in enumerate(ops):
                if op.wall in ("east", "west"):
                    x = spec.width_m if op.wall == "east" else 0.0
                    ax.plot(
                        [x, x],
                        [op.start_m, op.end_m],
                        color=colour,
                        lw=6,
                        zorder=6,
                        label=label if n == 0 else None,
                        clip_on=False,
                    )
                else:
                    y = spec.height_m if op.wall == "north" else 0.0
                    ax.plot(
                        [op.start_m, op.end_m],
                        [y, y],
                        color=colour,
                        lw=6,
                        zorder=6,
                        label=label if n == 0 else None,
                        clip_on=False,
                    )
        for reg, colour, label in (
            (spec.source_region, "tab:orange", "source region"),
            (spec.start_region, "tab:green", "start region"),
        ):
            ax.add_patch(
                Rectangle(
                    (reg.x_min_m, reg.y_min_m),
                    reg.x_max_m - reg.x_min_m,
                    reg.y_max_m - reg.y_min_m,
                    fill=False,
                    ls="--",
                    ec=colour,
                    lw=1.2,
                    zorder=6,
                    label=label,
                )
            )

    return fig, ax, draw_geometry


def render_wind(spec, wind, path: Path) -> None:
    fig, ax, draw = _axes(spec, f"{spec.name}: mean wind speed and streamlines")
    vel = wind.cell_velocity_mps()
    speed = np.linalg.norm(vel, axis=-1)
    speed = np.ma.masked_where(wind.solid, speed)
    im = ax.imshow(speed, origin="lower", extent=(0, spec.width_m, 0, spec.height_m), cmap="viridis")
    ny, nx = wind.shape
    h = wind.cell_size_m
    xs, ys = (np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h
    ax.streamplot(xs, ys, vel[..., 0], vel[..., 1], color="w", density=1.6, linewidth=0.6, arrowsize=0.7)
    reversed_x = (vel[..., 0] > 0.02) & ~wind.solid  # eastward, against the mean flow
    ax.contour(xs, ys, reversed_x.astype(float), levels=[0.5], colors="tab:pink", linewidths=1.0)
    draw()
    fig.colorbar(im, ax=ax, label="speed (m/s); pink: reversed (eastward) flow", shrink=0.85)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -_legend_drop(spec)), ncol=4, fontsize=8, frameon=False)
    fig.savefig(path, dpi=110)


def _field_image(ax, spec, field, label, fig, vmin_frac=1e-3):
    from matplotlib.colors import LogNorm

    top = float(np.nanmax(field)) if np.isfinite(np.nanmax(field)) and np.nanmax(field) > 0 else 1.0
    shown = np.ma.masked_where(~(field > top * vmin_frac), field)
    im = ax.imshow(
        shown,
        origin="lower",
        extent=(0, spec.width_m, 0, spec.height_m),
        cmap="inferno",
        norm=LogNorm(vmin=top * vmin_frac, vmax=top),
    )
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)


def render_gas(spec, wind, source_xy, seed: int, average_s: float, out: Path) -> list[Path]:
    params = world_params(spec)
    gas = params.gas
    grid = rasterize(spec)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    state = filaments.warm_up(wind, grid, source_xy, gas, rng, duration_s=params.warm_up_s)
    h = 0.05
    xs = (np.arange(round(spec.width_m / h)) + 0.5) * h
    ys = (np.arange(round(spec.height_m / h)) + 0.5) * h
    pts = np.column_stack([np.repeat(xs[None, :], len(ys), 0).ravel(), np.repeat(ys[:, None], len(xs), 1).ravel()])
    snapshot = filaments.concentration(state, pts, gas).reshape(len(ys), len(xs))
    snap_state = state
    total = np.zeros(len(pts))
    n_avg = max(1, round(average_s))
    per_second = round(1.0 / gas.dt_s)
    for _ in range(n_avg):
        for _ in range(per_second):
            state = filaments.step(state, wind, grid, source_xy, gas, rng)
        total += filaments.concentration(state, pts, gas)
    mean = (total / n_avg).reshape(len(ys), len(xs))
    log.info(
        "gas: %.0f s warm-up + %d s average in %.1f s wall (%d live filaments)",
        params.warm_up_s,
        n_avg,
        time.perf_counter() - t0,
        state.n_live,
    )

    paths = []
    fig, ax, draw = _axes(
        spec,
        f"{spec.name}: filaments after {params.warm_up_s:.0f} s "
        f"(instantaneous concentration, {snap_state.n_live} filaments)",
    )
    _field_image(ax, spec, snapshot, "concentration (ppm)", fig)
    ax.scatter(snap_state.positions_m[:, 0], snap_state.positions_m[:, 1], s=1.0, c="c", alpha=0.35, lw=0)
    ax.plot(*source_xy, marker="*", color="lime", ms=14, mec="k", zorder=8)
    draw()
    paths.append(out / f"{spec.name}_filaments.png")
    fig.savefig(paths[-1], dpi=110)

    fig, ax, draw = _axes(spec, f"{spec.name}: concentration averaged over {n_avg} s (1 Hz samples)")
    _field_image(ax, spec, mean, "mean concentration (ppm)", fig)
    ax.plot(*source_xy, marker="*", color="lime", ms=14, mec="k", zorder=8)
    draw()
    paths.append(out / f"{spec.name}_mean_concentration.png")
    fig.savefig(paths[-1], dpi=110)
    return paths


def render_plume(spec, wind, source_xy, path: Path) -> None:
    params = world_params(spec)
    model = matched_plume_model(wind, assumed_mixing(params.gas))
    field = model.forward(source_xy, params.gas.release_ppm_m2ps)
    field = np.where(model.wind.solid, np.nan, field)
    fig, ax, draw = _axes(spec, f"{spec.name}: plume model (steady ADE, {model.h:.2f} m cells) for the source")
    _field_image(ax, spec, field, "predicted mean concentration (ppm)", fig)
    ax.plot(*source_xy, marker="*", color="lime", ms=14, mec="k", zorder=8)
    draw()
    fig.savefig(path, dpi=110)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="world-render", description=__doc__)
    parser.add_argument(
        "--map",
        default="wind_tunnel",
        help=f"built-in map ({', '.join(builtin_map_names())}) or a .toml path; 'all' for every built-in",
    )
    parser.add_argument("--out", default="out/render", help="output folder")
    parser.add_argument(
        "--source",
        default=None,
        help="source position 'x,y' in m in the map's own frame, e.g. -1,2 (default: centre of the source region)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the gas simulation")
    parser.add_argument("--average-s", type=float, default=300.0, help="length of the time average (s)")
    parser.add_argument(
        "--only",
        choices=("wind", "gas", "plume"),
        action="append",
        help="render only these figures (repeatable; default: all three)",
    )
    parser.add_argument(
        "--cache-dir", default=None, help="wind cache folder (default: $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    names = builtin_map_names() if args.map == "all" else [args.map]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wanted = set(args.only or ("wind", "gas", "plume"))
    try:
        specs = [resolve_map(n) for n in names]
    except GslError as exc:
        print(f"world-render: {exc}", file=sys.stderr)
        return 2
    for spec in specs:
        if args.source:
            try:
                source = np.array([float(v) for v in args.source.split(",")])
                if source.shape != (2,):
                    raise ValueError
            except ValueError:
                print(f"world-render: --source: expected 'x,y' in m, got {args.source!r}", file=sys.stderr)
                return 2
            source = spec.to_world_frame(source)  # given in the map's own frame
            if not spec.is_free(*source):
                print(
                    f"world-render: --source: {args.source} (map frame) is not in free space of map {spec.name!r}",
                    file=sys.stderr,
                )
                return 2
        else:
            r = spec.source_region
            source = np.array([(r.x_min_m + r.x_max_m) / 2, (r.y_min_m + r.y_max_m) / 2])
        wind = load_wind(spec, cache_dir=args.cache_dir)
        written = []
        if "wind" in wanted:
            written.append(out / f"{spec.name}_wind.png")
            render_wind(spec, wind, written[-1])
        if "gas" in wanted:
            written += render_gas(spec, wind, source, args.seed, args.average_s, out)
        if "plume" in wanted:
            written.append(out / f"{spec.name}_plume_model.png")
            render_plume(spec, wind, source, written[-1])
        for p in written:
            print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
