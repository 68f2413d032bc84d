"""Mission figures in the manner of the paper's Fig. 3: each robot's trajectory coloured by its
sensor output over its local belief, the fused belief, and the last region allocation with goals."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm import fusion

# the mission figure's size budget and each panel's overheads, in inches
FIGURE_BUDGET_IN = (14.0, 6.0)  # width, height the maps are scaled to fill
COLORBAR_IN = 0.9  # a robot panel's colorbar and its label, beside the map
TITLE_IN = 0.75  # a panel's two-line title and its tick labels
SUPTITLE_IN = 0.45
MIN_MAP_IN = 1.2  # the shortest side of a map panel


def draw_solid_mask(ax, spec, zorder: float = 4) -> None:
    """An imported map's solid cells (``spec.occupancy.solid``) as one image with their outline, not
    hundreds of rectangles."""
    from matplotlib.colors import ListedColormap

    solid = spec.occupancy.solid
    extent = (0, spec.width_m, 0, spec.height_m)
    shown = np.ma.masked_where(~solid, np.ones(solid.shape))
    ax.imshow(
        shown, origin="lower", extent=extent, cmap=ListedColormap(["0.25"]), interpolation="nearest", zorder=zorder
    )
    ax.contour(
        solid.astype(float), levels=[0.5], colors="k", linewidths=0.6, origin="lower", extent=extent, zorder=zorder
    )


def map_frame_ticks(ax, spec) -> None:
    """Tick labels in the map's own frame: the figure is drawn in the world frame (the area's
    lower-left corner at (0, 0)), and an imported map's ticks read its ROS or GADEN frame (docs/maps.md,
    "Frame"); a rectangle map's two frames are one."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator

    ox, oy = spec.frame_origin_m
    if (ox, oy) == (0.0, 0.0):
        return
    for axis, extent, offset in ((ax.xaxis, spec.width_m, ox), (ax.yaxis, spec.height_m, oy)):
        # round values of the map frame, placed where they fall on the world-frame axes
        ticks = MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]).tick_values(offset, offset + extent)
        ticks = ticks[(ticks >= offset - 1e-9) & (ticks <= offset + extent + 1e-9)]
        axis.set_major_locator(FixedLocator(ticks - offset))
        axis.set_major_formatter(FuncFormatter(lambda v, _, o=offset: f"{v + o:.4g}"))


def _draw_map(ax, spec):
    from matplotlib.patches import Rectangle

    if spec.occupancy is not None:
        draw_solid_mask(ax, spec, zorder=4)
    for ob in () if spec.occupancy is not None else spec.obstacles:
        ax.add_patch(
            Rectangle(
                (ob.x_min_m, ob.y_min_m),
                ob.x_max_m - ob.x_min_m,
                ob.y_max_m - ob.y_min_m,
                facecolor="0.3",
                edgecolor="k",
                zorder=4,
            )
        )
    ax.set_xlim(0, spec.width_m)
    ax.set_ylim(0, spec.height_m)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    map_frame_ticks(ax, spec)


def panel_grid(aspect: float, n_panels: int) -> tuple[int, int, float]:
    """(rows, columns, map width in inches) of the mission figure's grid for maps of ``aspect`` =
    width / height: the grid whose maps come out largest in ``FIGURE_BUDGET_IN`` (each cell a map
    plus a colorbar beside it and a title above it), no map shorter than ``MIN_MAP_IN`` (the figure
    grows taller instead); on a tie the shorter figure."""
    budget_w, budget_h = FIGURE_BUDGET_IN
    best: tuple[tuple[float, float], int, int, float] | None = None
    for cols in range(1, n_panels + 1):
        rows = -(-n_panels // cols)
        width = min(budget_w / cols - COLORBAR_IN, max(budget_h / rows - TITLE_IN, MIN_MAP_IN) * aspect)
        key = (round(width, 2), -rows * (width / aspect + TITLE_IN))
        if width > 0 and (best is None or key > best[0]):
            best = (key, rows, cols, width)
    if best is None:  # a budget too small for any grid: one row of small maps
        return 1, n_panels, 1.0
    return best[1], best[2], best[3]


def mission_axes(aspect: float, n_panels: int):
    """The figure and its ``n_panels`` map axes, in reading order, laid out by ``panel_grid``: the
    figure's size follows the maps' aspect, and a last row with fewer panels is centred (a grid of
    2 x cols half-columns), so no axes is left empty."""
    import matplotlib.pyplot as plt

    rows, cols, width = panel_grid(aspect, n_panels)
    figsize = (cols * (width + COLORBAR_IN) + 0.3, rows * (width / aspect + TITLE_IN) + SUPTITLE_IN)
    fig = plt.figure(figsize=figsize, constrained_layout=True)
    gs = fig.add_gridspec(rows, 2 * cols)
    axes = []
    for i in range(n_panels):
        row, col = divmod(i, cols)
        start = cols - min(cols, n_panels - row * cols) + 2 * col
        axes.append(fig.add_subplot(gs[row, start : start + 2]))
    return fig, axes


def _belief_image(ax, grid, spec, log_belief, cmap="Blues"):
    img = grid.to_image(fusion.probabilities(log_belief))
    return ax.imshow(
        img,
        origin="lower",
        extent=(0, spec.width_m, 0, spec.height_m),
        cmap=cmap,
        vmin=0,
        vmax=max(float(np.nanmax(img)), 1e-12),
    )


def _marks(ax, mission, record):
    ax.plot(*mission.source_xy, marker="*", ms=13, color="gold", mec="k", zorder=8, label="true source")
    label = "declared" if record.get("declared", True) else "estimate (not declared)"
    # the record's positions are in the map frame, the figure's data in the world frame
    declared = mission.spec.to_world_frame(record["declared_xy_m"])
    ax.plot(*declared, marker="X", ms=10, color="red", mec="k", zorder=8, label=label)


def _robot_panel(fig, ax, mission, record, m: int) -> None:
    robot, spec = mission.robots[m], mission.spec
    _draw_map(ax, spec)
    # the robot's own belief before fusion: the rank estimator's, infotaxis's, or none (surge-cast: flat)
    own = robot.local_belief()
    _belief_image(ax, mission.grid, spec, own)
    if robot.readings:
        r = np.array(robot.readings)
        sc = ax.scatter(r[:, 1], r[:, 2], c=r[:, 3], s=6, cmap="inferno", zorder=5)
        unit = "ppm" if mission.sensors[m].calibrated else "V"
        fig.colorbar(sc, ax=ax, shrink=0.7, label=f"sensor output ({unit})")
    _marks(ax, mission, record)
    kind = "calibrated" if mission.sensors[m].calibrated else f"R0 = {mission.sensors[m].baseline_ohm:g} Ω"
    ax.set_title(
        f"robot {m} ({kind}): local belief\n{len(robot.readings)} readings, {len(robot.history)} iterations",
        fontsize=8,
    )


def _fused_panel(ax, mission, record) -> None:
    lead = mission.robots[0]
    final = lead.final_belief()
    _draw_map(ax, mission.spec)
    _belief_image(ax, mission.grid, mission.spec, final, cmap="Greens")
    for m, traj in enumerate(mission.trajectories):
        t = np.array(traj)
        ax.plot(t[:, 0], t[:, 1], lw=1.0, label=f"robot {m}")
    _marks(ax, mission, record)
    ax.set_title(f"fused belief (H = {record['final_entropy']:.2f} nats)\nerror {record['error_m']:.2f} m", fontsize=8)
    ax.legend(fontsize=6, loc="upper left", framealpha=0.6)


def _allocation_panel(ax, mission, record) -> None:
    spec, grid = mission.spec, mission.grid
    _draw_map(ax, spec)
    last = next((h for h in reversed(mission.robots[0].history) if h.allocation is not None), None)
    if last is not None:
        labels = grid.to_image(last.allocation.labels.astype(float), fill=np.nan)
        labels[labels < 0] = np.nan
        ax.imshow(
            labels, origin="lower", extent=(0, spec.width_m, 0, spec.height_m), cmap="tab10", vmin=0, vmax=9, alpha=0.6
        )
        for robot in mission.robots:
            rec = next(
                (h for h in reversed(robot.history) if h.iteration == last.iteration and h.goal_xy is not None), None
            )
            if rec is not None:
                ax.plot(*rec.goal_xy, marker="D", ms=7, color="k", mfc="w", zorder=8)
        ax.set_title(f"allocation of iteration {last.iteration}\n(regions and goals ◇)", fontsize=8)
    else:
        ax.set_title("no allocation (no iteration finished)", fontsize=8)
    _marks(ax, mission, record)


def mission_figure(mission, record: dict, path: str | Path) -> Path:
    """Each robot's local belief with its readings, the fused belief with the trajectories, and the
    last allocation with its goals: one panel each, on a grid chosen from the map's aspect ratio."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = mission.spec
    n = len(mission.robots)
    fig, axes = mission_axes(spec.width_m / spec.height_m, n + 2)
    for m in range(n):
        _robot_panel(fig, axes[m], mission, record, m)
    _fused_panel(axes[n], mission, record)
    _allocation_panel(axes[n + 1], mission, record)
    fig.suptitle(
        f"{spec.name} · {record['method']} · {record['sensors']} · seed {record['seed']} · "
        f"{record['iterations']} iterations · {record['t_sim_s']:.0f} s",
        fontsize=10,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def swarm_figure(spec, poses: np.ndarray, record: dict, path: str | Path) -> Path:
    """What ``swarm-up`` saw: each robot's trajectory (from the world's per-tick poses, (T, M, 3)),
    its start, the true source and the declared cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 8 * spec.height_m / spec.width_m + 0.8))
    _draw_map(ax, spec)
    colors = plt.get_cmap("tab10")
    for m in range(poses.shape[1]):
        ax.plot(poses[:, m, 0], poses[:, m, 1], color=colors(m % 10), lw=1.2, label=f"robot {m}")
        ax.plot(poses[0, m, 0], poses[0, m, 1], "o", color=colors(m % 10), mec="k", ms=6)
    true_xy, declared = (spec.to_world_frame(record[k]) for k in ("true_source_xy_m", "declared_xy_m"))
    ax.plot(*true_xy, marker="*", ms=14, color="gold", mec="k", zorder=8, label="true source")
    ax.plot(*declared, marker="X", ms=10, color="red", mec="k", zorder=8, label="declared")
    ax.set_title(
        f"{spec.name} seed {record['seed']}: {record['method']}, {record['sensors']} — error "
        f"{record['error_m']:.2f} m, {record['iterations']} iterations, {record['t_sim_s']:.0f} s",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
