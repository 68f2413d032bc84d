"""The filament gas model (world/filaments.py): determinism, dt-consistency, intermittency, the
closed-form 2-D plume, walls and outlets, and the concentration kernel."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, special

from world.filaments import FilamentParams, FilamentState, concentration, empty_state, simulate, step, warm_up
from world.flow import WindField
from world.geometry import OUTLET, rasterize
from world.maps import resolve_map
from world.wind import potential_flow

U = 0.7
SOURCE = (8.0, 2.0)


def channel(u_mps=-U, v_mps=0.0, map_name="wind_tunnel", clear=True):
    """The map's grid (obstacles removed when ``clear``) with a uniform wind, zero on faces that
    touch a solid cell."""
    grid = rasterize(resolve_map(map_name))
    if clear:
        grid = dataclasses.replace(grid, solid=np.zeros_like(grid.solid))
    ny, nx = grid.shape
    u = np.full((ny, nx + 1), u_mps)
    v = np.full((ny + 1, nx), v_mps)
    s = grid.solid
    u[:, 1:][s] = 0.0
    u[:, :-1][s] = 0.0
    v[1:, :][s] = 0.0
    v[:-1, :][s] = 0.0
    return WindField(grid.cell_size_m, grid.solid, u, v), grid


def plume_closed_form(points, params, source=SOURCE, u_mps=U):
    """Mean of the filament model in uniform westward flow: the 2-D point-source ADE solution
    c = Q/(2πK)·exp(u·x/2K)·K0(u·r/2K) with K = D + γ/2, from a virtual origin σ0²·u/(2K) upwind
    (the initial kernel width σ0² is the width a point source reaches after σ0²/(2K))."""
    K = params.effective_diffusivity_m2ps
    a0 = params.initial_width_m**2 / (2 * K)
    xd = source[0] + u_mps * a0 - points[:, 0]  # downwind distance from the virtual origin
    yd = points[:, 1] - source[1]
    r = np.hypot(xd, yd)
    z = u_mps * r / (2 * K)
    return params.release_ppm_m2ps / (2 * math.pi * K) * special.k0e(z) * np.exp(u_mps * xd / (2 * K) - z)


def test_closed_form_is_the_time_integral_of_the_gaussian_puffs():
    """The formula above equals Q∫ G(x − s − u·a; σ0² + 2K·a) da (exact mean in uniform flow)."""
    p = FilamentParams()
    K = p.effective_diffusivity_m2ps
    pts = np.array([[7.5, 2.0], [6.0, 2.0], [6.0, 2.15], [4.0, 1.9]])
    for q, cf in zip(pts, plume_closed_form(pts, p)):

        def puff(a):
            var = p.initial_width_m**2 + 2 * K * a
            d2 = (q[0] - (SOURCE[0] - U * a)) ** 2 + (q[1] - SOURCE[1]) ** 2
            return math.exp(-d2 / (2 * var)) / (2 * math.pi * var)

        centre = (SOURCE[0] - q[0]) / U
        val = p.release_ppm_m2ps * integrate.quad(puff, 0, 200, points=[centre], limit=400)[0]
        assert cf == pytest.approx(val, rel=1e-3)


def run_mean(params, seed, seconds, probes, warm_s=20.0, wind_grid=None):
    wind, grid = wind_grid or channel()
    rng = np.random.default_rng(seed)
    st = warm_up(wind, grid, SOURCE, params, rng, warm_s)
    st, series = simulate(st, wind, grid, SOURCE, params, rng, int(round(seconds / params.dt_s)), probes)
    return st, series


# --- determinism ---------------------------------------------------------------------------------


def test_same_seed_gives_identical_runs_and_another_seed_differs():
    wind, grid = channel()
    p = FilamentParams()
    probes = np.array([[6.0, 2.0], [6.0, 2.4], [4.0, 1.6]])

    def run(seed):
        rng = np.random.default_rng(seed)
        st, series = simulate(empty_state(), wind, grid, SOURCE, p, rng, 300, probes)
        return st, series

    a, sa = run(7)
    b, sb = run(7)
    c, sc = run(8)
    assert np.array_equal(a.positions_m, b.positions_m)
    assert np.array_equal(a.sigma2_m2, b.sigma2_m2) and np.array_equal(a.ids, b.ids)
    assert a.meander_rad == b.meander_rad
    assert np.array_equal(sa, sb)
    assert not np.array_equal(sa, sc)
    assert a.meander_rad != c.meander_rad


def test_release_count_is_deterministic_and_continuous():
    wind, grid = channel()
    p = FilamentParams(release_rate_hz=33.0)
    st = empty_state()
    rng = np.random.default_rng(0)
    for k in range(1, 31):
        st = step(st, wind, grid, SOURCE, p, rng)
        assert st.n_released == math.floor(33.0 * 0.1 * k + 1e-9)
    assert st.n_released == st.n_live + st.n_removed_outlet + st.n_removed_cap
    # new filaments were advanced only for the part of the step after their release
    p1 = FilamentParams(release_rate_hz=10.0, diffusivity_m2ps=0.0, meander=False, source_jitter_m=0.0)
    st = step(empty_state(), wind, grid, SOURCE, p1, rng)
    assert st.n_live == 1
    assert st.positions_m[0, 0] == pytest.approx(SOURCE[0], abs=1e-12)  # released at the very end
    st = step(st, wind, grid, SOURCE, p1, rng)
    assert st.positions_m[0, 0] == pytest.approx(SOURCE[0] - U * 0.1)


def test_advection_uses_the_bilinear_wind():
    grid = rasterize(resolve_map("wind_tunnel"))
    wind = potential_flow(grid)
    p = FilamentParams(diffusivity_m2ps=0.0, meander=False, advection="euler")
    rng = np.random.default_rng(3)
    free = np.argwhere(~grid.solid)
    cells = free[rng.choice(free.shape[0], 500)]
    pts = (cells[:, ::-1] + rng.uniform(0.2, 0.8, (500, 2))) * grid.cell_size_m
    st = FilamentState(positions_m=pts, sigma2_m2=np.full(500, 0.01), mass_ppm_m2=np.ones(500), ids=np.arange(500))
    new = step(st, wind, grid, SOURCE, p, rng, release=False)
    moved = np.isin(np.arange(500), new.ids)
    expected = pts + 0.1 * wind.velocity_at(pts)
    kept = new.positions_m
    ok = np.all(np.isclose(kept, expected[moved]), axis=1)
    assert ok.mean() > 0.97  # the rest met a wall and had a component dropped
    assert np.all(new.sigma2_m2 == pytest.approx(0.01 + 1e-4 * 0.1))


# --- dt-consistency ------------------------------------------------------------------------------

AXIS = np.array([[7.5, 2.0], [7.0, 2.0], [6.0, 2.0], [5.0, 2.0], [4.0, 2.0], [6.0, 2.12], [5.0, 1.85]])


@pytest.fixture(scope="module")
def no_meander_means():
    out = {}
    for dt in (0.05, 0.1):
        p = FilamentParams(dt_s=dt, meander=False)
        _, series = run_mean(p, seed=11, seconds=240.0, probes=AXIS)
        out[dt] = (p, series.mean(axis=0), series[:: int(round(1 / dt))])
    return out


def test_mean_plume_is_dt_consistent(no_meander_means):
    m05, m10 = no_meander_means[0.05][1], no_meander_means[0.1][1]
    np.testing.assert_allclose(m05, m10, rtol=0.10)


def test_mean_plume_matches_closed_form_2d_solution_with_K_equal_D_plus_half_gamma(no_meander_means):
    for p, mean, _ in no_meander_means.values():
        expected = plume_closed_form(AXIS, p)
        np.testing.assert_allclose(mean, expected, rtol=0.15)


def test_mean_plume_matches_closed_form_point_source_with_thin_filaments():
    """σ0 = 1 cm: the virtual origin is 1.7 cm, so this is the plain point-source K0 formula."""
    p = FilamentParams(meander=False, initial_width_m=0.01, kernel_cutoff_sigmas=5.0)
    probes = AXIS[[1, 2, 3, 4, 5]]
    _, series = run_mean(p, seed=5, seconds=200.0, probes=probes)
    K = p.effective_diffusivity_m2ps
    xd = SOURCE[0] - probes[:, 0]
    r = np.hypot(xd, probes[:, 1] - SOURCE[1])
    z = U * r / (2 * K)
    plain = p.release_ppm_m2ps / (2 * math.pi * K) * special.k0e(z) * np.exp(U * xd / (2 * K) - z)
    np.testing.assert_allclose(series.mean(axis=0), plain, rtol=0.15)


@pytest.mark.parametrize("meander", [False, True])
def test_cloud_spread_is_dt_consistent(meander):
    """A puff of 4000 filaments after 8 s: var = σ_jitter² + 2·D·t per axis at both dt (the meander
    only moves a uniform-flow cloud rigidly)."""
    wind, grid = channel()
    t_end = 8.0
    D = 0.002
    res = {}
    for dt in (0.05, 0.1):
        p = FilamentParams(dt_s=dt, diffusivity_m2ps=D, meander=meander)
        rng = np.random.default_rng(21)
        n = 4000
        pts = np.array(SOURCE) + rng.uniform(-0.01, 0.01, (n, 2))
        st = FilamentState(positions_m=pts, sigma2_m2=np.full(n, 0.01), mass_ppm_m2=np.ones(n), ids=np.arange(n))
        for _ in range(int(round(t_end / dt))):
            st = step(st, wind, grid, SOURCE, p, rng, release=False)
        assert st.n_live == n
        res[dt] = st.positions_m.var(axis=0)
        expected = 0.01**2 / 3 + 2 * D * t_end
        np.testing.assert_allclose(res[dt], expected, rtol=0.08)
        np.testing.assert_allclose(st.sigma2_m2, 0.01 + p.width_growth_m2ps * t_end)
        if not meander:
            assert st.positions_m[:, 0].mean() == pytest.approx(SOURCE[0] - U * t_end, abs=0.01)
    np.testing.assert_allclose(res[0.05], res[0.1], rtol=0.10)


def test_meander_statistics_are_dt_consistent():
    """The OU angle seen through step(): its stationary std and autocorrelation e^-1 at 3 s."""
    wind, grid = channel()
    std = FilamentParams().meander_std_rad
    for dt in (0.05, 0.1):
        p = FilamentParams(dt_s=dt)
        rng = np.random.default_rng(4)
        st = FilamentState(meander_rad=std * rng.standard_normal())
        n = int(round(2400.0 / dt))
        theta = np.empty(n)
        for k in range(n):
            st = step(st, wind, grid, SOURCE, p, rng, release=False)
            theta[k] = st.meander_rad
        assert theta.std() == pytest.approx(std, rel=0.1)
        lag = int(round(3.0 / dt))
        rho = np.corrcoef(theta[:-lag], theta[lag:])[0, 1]
        assert rho == pytest.approx(math.exp(-1.0), abs=0.1)


# --- intermittency -------------------------------------------------------------------------------


def test_signal_is_intermittent_off_the_plume_axis_with_meander():
    probes = np.array([[6.0, 2.3], [6.0, 2.4], [6.0, 1.5]])  # 2 m downwind, 0.3-0.5 m crosswind
    p = FilamentParams()
    _, series = run_mean(p, seed=2, seconds=240.0, probes=probes, warm_s=60.0)
    hz1 = series[9::10]  # 1 Hz samples
    cv = hz1.std(axis=0) / hz1.mean(axis=0)
    assert np.all(cv > 0.5), cv
    assert np.all(hz1.mean(axis=0) > 0.1)  # the plume does reach the probes


def test_without_meander_the_axis_signal_is_steadier(no_meander_means):
    _, mean, hz1 = no_meander_means[0.1]
    cv = hz1.std(axis=0) / hz1.mean(axis=0)
    assert cv[2] < 0.5  # on the axis, 2 m downwind


# --- walls, obstacles, outlet --------------------------------------------------------------------


def _check_walls(wind, grid, params, seconds, seed, source):
    rng = np.random.default_rng(seed)
    st = empty_state()
    h = grid.cell_size_m
    ny, nx = grid.shape
    W, H = nx * h, ny * h
    vmax = float(np.abs(wind.cell_velocity_mps()).max())
    reach = 1.5 * vmax * params.dt_s + 6 * math.sqrt(2 * params.diffusivity_m2ps * params.dt_s) + 1e-9
    outlet_faces = []
    for kind, side in (
        (grid.west_kind, "west"),
        (grid.east_kind, "east"),
        (grid.south_kind, "south"),
        (grid.north_kind, "north"),
    ):
        for k in np.flatnonzero(kind == OUTLET):
            outlet_faces.append((side, k * h, (k + 1) * h))
    n_exits = 0
    for _ in range(int(round(seconds / params.dt_s))):
        before = dict(zip(st.ids.tolist(), st.positions_m))
        st = step(st, wind, grid, source, params, rng)
        pos = st.positions_m
        assert np.all((pos[:, 0] >= 0) & (pos[:, 0] < W) & (pos[:, 1] >= 0) & (pos[:, 1] < H))
        j, i = grid.cell_of(pos)
        assert not grid.solid[j, i].any()
        assert st.n_released == st.n_live + st.n_removed_outlet + st.n_removed_cap
        gone = set(before) - set(st.ids.tolist())
        for fid in gone:
            x, y = before[fid]
            near = False
            for side, a, b in outlet_faces:
                dist_wall = {"west": x, "east": W - x, "south": y, "north": H - y}[side]
                along = y if side in ("west", "east") else x
                near |= dist_wall <= reach and a - reach <= along <= b + reach
            assert near, (fid, x, y)
        n_exits += len(gone)
    assert n_exits == st.n_removed_outlet
    return st


def test_office_potential_flow_no_filament_in_solids_exits_only_at_the_outlet():
    grid = rasterize(resolve_map("office"))
    wind = potential_flow(grid)
    st = _check_walls(wind, grid, FilamentParams(), 90.0, seed=1, source=(9.0, 3.1))
    assert st.n_removed_outlet > 0 and st.n_removed_cap == 0


def test_wind_into_walls_and_obstacles_never_puts_filaments_in_solids():
    # a uniform wind pushing north-west: filaments slide along the north wall and the obstacles,
    # and leave only through the office map's 0.4-1.6 m outlet on the west wall
    wind, grid = channel(u_mps=-0.5, v_mps=0.4, map_name="office", clear=False)
    st = _check_walls(wind, grid, FilamentParams(), 40.0, seed=3, source=(9.0, 1.0))
    assert st.n_live > 0
    # wind blowing east into the inlet: nothing may leave (the inlet is not an outlet)
    wind, grid = channel(u_mps=0.6, v_mps=-0.1, map_name="office", clear=False)
    st = _check_walls(wind, grid, FilamentParams(), 20.0, seed=4, source=(8.5, 3.0))
    assert st.n_removed_outlet == 0 and st.n_live == st.n_released


def test_cap_drops_the_oldest_filaments():
    wind, grid = channel(u_mps=0.0)
    p = FilamentParams(max_filaments=120)
    rng = np.random.default_rng(0)
    st = empty_state()
    for _ in range(50):
        st = step(st, wind, grid, SOURCE, p, rng)
        assert st.n_live <= 120
    assert st.n_removed_cap == st.n_released - 120
    assert np.array_equal(st.ids, np.arange(st.n_released - 120, st.n_released))


def test_source_in_a_solid_is_rejected():
    grid = rasterize(resolve_map("wind_tunnel"))
    wind = potential_flow(grid)
    with pytest.raises(ValueError, match="fluid"):
        step(empty_state(), wind, grid, (4.0, 3.0), FilamentParams(), np.random.default_rng(0))


# --- concentration -------------------------------------------------------------------------------


@pytest.mark.parametrize("cutoff", [math.inf, 4.0])
@pytest.mark.parametrize("n_points", [25, 70])  # 70: the x-culled path for many queries
def test_concentration_matches_brute_force(cutoff, n_points):
    rng = np.random.default_rng(9)
    n = 60
    st = FilamentState(
        positions_m=rng.uniform(0, 2, (n, 2)),
        sigma2_m2=rng.uniform(0.005, 0.05, n),
        mass_ppm_m2=rng.uniform(0.1, 1.0, n),
        ids=np.arange(n),
    )
    pts = rng.uniform(-0.5, 2.5, (n_points, 2))
    p = FilamentParams(kernel_cutoff_sigmas=cutoff)
    got = concentration(st, pts, p)
    want = np.zeros(len(pts))
    for a, q in enumerate(pts):
        for f in range(n):
            d2 = float(np.sum((q - st.positions_m[f]) ** 2))
            if d2 <= cutoff**2 * st.sigma2_m2[f]:
                want[a] += st.mass_ppm_m2[f] / (2 * math.pi * st.sigma2_m2[f]) * math.exp(-d2 / (2 * st.sigma2_m2[f]))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)
    assert np.all(got >= 0)
    assert concentration(empty_state(), pts, p).tolist() == [0.0] * len(pts)


def test_kernel_carries_the_filament_mass():
    """∫C dA over a fine grid = Σ M (mass normalisation of the 2-D kernel)."""
    st = FilamentState(
        positions_m=np.array([[1.0, 1.0], [1.3, 0.8]]),
        sigma2_m2=np.array([0.01, 0.03]),
        mass_ppm_m2=np.array([0.2, 0.5]),
        ids=np.arange(2),
    )
    xs = np.arange(0.0, 2.5, 0.01) + 0.005
    X, Y = np.meshgrid(xs, xs)
    c = concentration(st, np.column_stack([X.ravel(), Y.ravel()]), FilamentParams())
    assert c.sum() * 1e-4 == pytest.approx(0.7, rel=1e-3)


def test_warm_up_establishes_the_plume():
    wind, grid = channel()
    p = FilamentParams()
    st = warm_up(wind, grid, SOURCE, p, np.random.default_rng(1))
    assert st.time_s == pytest.approx(p.warm_up_s)
    assert st.positions_m[:, 0].min() < 1.0  # the plume has crossed the 8 m to the outlet
    assert st.n_removed_outlet > 0
