"""Mission figures in the manner of the paper's Fig. 3: each robot's trajectory coloured by its
sensor output over its local belief, the fused belief, and the last region allocation with goals."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm import fusion


def _draw_map(ax, spec):
    from matplotlib.patches import Rectangle

    for ob in spec.obstacles:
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
    ax.plot(*record["declared_xy_m"], marker="X", ms=10, color="red", mec="k", zorder=8, label="declared")


def mission_figure(mission, record: dict, path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec, grid = mission.spec, mission.grid
    n = len(mission.robots)
    cols = max(n, 2)
    fig, axes = plt.subplots(2, cols, figsize=(4.2 * cols, 4.4), constrained_layout=True, squeeze=False)
    for m, robot in enumerate(mission.robots):
        ax = axes[0, m]
        _draw_map(ax, spec)
        shares = [h for h in robot.history]
        local = robot.estimator.log_belief()
        _belief_image(ax, grid, spec, local)
        if robot.readings:
            r = np.array(robot.readings)
            sc = ax.scatter(r[:, 1], r[:, 2], c=r[:, 3], s=6, cmap="inferno", zorder=5)
            unit = "ppm" if mission.sensors[m].calibrated else "V"
            fig.colorbar(sc, ax=ax, shrink=0.7, label=f"sensor output ({unit})")
        _marks(ax, mission, record)
        kind = "calibrated" if mission.sensors[m].calibrated else f"R0 = {mission.sensors[m].baseline_ohm:g} Ω"
        ax.set_title(
            f"robot {m} ({kind}): local belief, {len(robot.readings)} readings, {len(shares)} iterations", fontsize=8
        )
    for ax in axes[0, n:]:
        ax.axis("off")

    lead = mission.robots[0]
    final = lead.history[-1].fused_log_belief if lead.history else lead.estimator.log_belief()
    ax = axes[1, 0]
    _draw_map(ax, spec)
    _belief_image(ax, grid, spec, final, cmap="Greens")
    for m, traj in enumerate(mission.trajectories):
        t = np.array(traj)
        ax.plot(t[:, 0], t[:, 1], lw=1.0, label=f"robot {m}")
    _marks(ax, mission, record)
    ax.set_title(f"fused belief (H = {record['final_entropy']:.2f} nats), error {record['error_m']:.2f} m", fontsize=8)
    ax.legend(fontsize=6, loc="upper left", framealpha=0.6)

    ax = axes[1, 1]
    _draw_map(ax, spec)
    last = next((h for h in reversed(lead.history) if h.allocation is not None), None)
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
        ax.set_title(f"allocation of iteration {last.iteration} (regions and goals ◇)", fontsize=8)
    _marks(ax, mission, record)
    for ax in axes[1, 2:]:
        ax.axis("off")
    fig.suptitle(
        f"{record['map']} · {record['method']} · {record['sensors']} · seed {record['seed']} · "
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
    ax.plot(*record["true_source_xy_m"], marker="*", ms=14, color="gold", mec="k", zorder=8, label="true source")
    ax.plot(*record["declared_xy_m"], marker="X", ms=10, color="red", mec="k", zorder=8, label="declared")
    ax.set_title(
        f"{record['map']} seed {record['seed']}: {record['method']}, {record['sensors']} — error "
        f"{record['error_m']:.2f} m, {record['iterations']} iterations, {record['t_sim_s']:.0f} s",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
