"""The mission figure (gsl-run --figure) and world-render lay out for any map aspect ratio: no axes
is empty, every map panel keeps the map's aspect ratio and is not squeezed into a sliver."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from knowledge.build import belief_grid  # noqa: E402
from tools.figures import draw_solid_mask, mission_figure, panel_grid  # noqa: E402
from tools.render import _axes, _figsize  # noqa: E402
from world.maps import load_map  # noqa: E402

# (width, height) in m: a long corridor, the built-in 10 x 4 maps, a square lab
SIZES = [(14.0, 3.0), (10.0, 4.0), (12.0, 12.0)]


def _rect_map(tmp_path: Path, w: float, h: float) -> Path:
    """A rectangle map of w x h m with one obstacle, inlet east, outlet west."""
    path = tmp_path / f"map_{w:g}x{h:g}.toml"
    path.write_text(
        f"""schema_version = 1
name = "m{w:g}x{h:g}"

[area]
width_m = {w}
height_m = {h}
cell_size_m = 0.05

[[obstacles]]
x_min_m = {w / 2 - 0.5}
y_min_m = 0.0
x_max_m = {w / 2 + 0.5}
y_max_m = {h / 2}

[[inlets]]
wall = "east"
start_m = 0.0
end_m = {h}
speed_mps = 0.7

[[outlets]]
wall = "west"
start_m = 0.0
end_m = {h}

[source_region]
x_min_m = {w - 1.5}
y_min_m = 0.4
x_max_m = {w - 0.4}
y_max_m = {h - 0.4}

[start_region]
x_min_m = 0.4
y_min_m = 0.4
x_max_m = 1.5
y_max_m = {h - 0.4}
"""
    )
    return path


def _fake_mission(spec, n_robots: int):
    """What mission_figure reads of a flown mission, with made-up beliefs, readings and an allocation."""
    grid = belief_grid(spec, 0.2)
    n_e = grid.n_candidates
    rng = np.random.default_rng(0)
    centers = grid.centers_m()
    source = np.array([spec.source_region.x_min_m + 0.3, spec.source_region.y_min_m + 0.3])
    log_b = -np.sum((centers - source) ** 2, axis=1)
    labels = np.arange(n_e) % n_robots
    robots = []
    for m in range(n_robots):
        start = np.array([0.8, 0.8 + 0.3 * m])
        traj = start + np.linspace(0, 1, 20)[:, None] * (source - start)
        readings = [(t, x, y, float(rng.random())) for t, (x, y) in enumerate(traj)]
        history = [
            SimpleNamespace(
                fused_log_belief=log_b,
                allocation=SimpleNamespace(labels=labels),
                iteration=4,
                goal_xy=tuple(traj[-1]),
            )
        ]
        robots.append(
            SimpleNamespace(local_belief=lambda: log_b, final_belief=lambda: log_b, readings=readings, history=history)
        )
    sensors = [SimpleNamespace(calibrated=False, baseline_ohm=10_000.0 * (m + 1)) for m in range(n_robots)]
    trajectories = [[tuple(r[1:3]) for r in robot.readings] for robot in robots]
    return SimpleNamespace(
        spec=spec, grid=grid, robots=robots, sensors=sensors, source_xy=tuple(source), trajectories=trajectories
    )


RECORD = {
    "declared_xy_m": [1.0, 1.0],
    "final_entropy": 1.23,
    "error_m": 0.2,
    "map": "m",
    "method": "belief-sharing",
    "sensors": "uncalibrated",
    "seed": 0,
    "iterations": 4,
    "t_sim_s": 60.0,
}


def _map_axes(fig):
    """The figure's map panels (colorbars excluded), with their size in inches."""
    fig.canvas.draw()
    w_in, h_in = fig.get_size_inches()
    out = []
    for ax in fig.axes:
        if ax.get_label() == "<colorbar>":
            continue
        box = ax.get_position()
        out.append((ax, box.width * w_in, box.height * h_in))
    return out


@pytest.mark.parametrize("n_robots", [3, 2, 5])
@pytest.mark.parametrize("size", SIZES)
def test_mission_figure_layout(tmp_path, monkeypatch, size, n_robots):
    import matplotlib.pyplot as plt

    spec = load_map(_rect_map(tmp_path, *size))
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))  # keep the figure to measure it
    path = mission_figure(_fake_mission(spec, n_robots), RECORD, tmp_path / "mission.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = figs
    panels = _map_axes(fig)
    assert len(panels) == n_robots + 2  # one per robot, the fused belief, the allocation: nothing more
    aspect = spec.width_m / spec.height_m
    for ax, w, h in panels:
        assert ax.axison and ax.has_data() and ax.get_images(), ax.get_title()  # no empty or unused axes
        assert w / h == pytest.approx(aspect, rel=0.03), ax.get_title()  # the map keeps its aspect ratio
        assert min(w, h) >= 1.0 and w * h >= 3.0, (ax.get_title(), w, h)  # readable, not a sliver
    sizes = [w * h for _, w, h in panels]
    assert max(sizes) / min(sizes) < 1.6  # the panels are about equally large
    monkeypatch.undo()
    plt.close(fig)


def test_panel_grid_follows_the_aspect_ratio():
    assert panel_grid(10 / 4, 5)[:2] == (2, 3)  # the built-in 10 x 4 maps keep their 3 + 2 layout
    rows, cols, _ = panel_grid(14 / 3, 5)
    assert cols < rows  # a long corridor stacks its panels
    rows, cols, _ = panel_grid(1.0, 5)
    assert cols >= rows  # a square lab spreads them


def test_imported_mask_is_one_image(tmp_path):
    """An imported map's solid cells are drawn as one image (and an outline), not as rectangles."""
    import matplotlib.pyplot as plt

    spec = load_map(Path(__file__).parents[2] / "configs/maps/examples/ros_lab.toml")
    assert spec.occupancy is not None and len(spec.obstacles) > 50
    fig, ax = plt.subplots()
    draw_solid_mask(ax, spec)
    assert len(ax.get_images()) == 1 and not ax.patches
    plt.close(fig)


@pytest.mark.parametrize("size", SIZES)
def test_render_axes_follow_the_aspect_ratio(tmp_path, size):
    """world-render's figures: the map fills its axes at the map's aspect ratio for any rectangle map."""
    import matplotlib.pyplot as plt

    spec = load_map(_rect_map(tmp_path, *size))
    fig, ax, draw = _axes(spec, "test")
    draw()
    ax.imshow(np.zeros((4, 4)), extent=(0, spec.width_m, 0, spec.height_m))
    ((_, w, h),) = _map_axes(fig)
    assert w / h == pytest.approx(spec.width_m / spec.height_m, rel=0.03)
    fig_w, fig_h = _figsize(spec)
    assert w * h >= 0.3 * fig_w * fig_h  # the map, not white space, fills the figure
    plt.close(fig)
