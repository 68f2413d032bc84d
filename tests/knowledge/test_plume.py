"""The exact plume model (knowledge/plume.py): accuracy against the closed-form 2-D solution,
positivity, conservation, forward/adjoint duality, the relative floor, the table and its cache."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest
from scipy.special import k0

from knowledge.plume import (
    PlumeModel,
    PlumeParams,
    eddy_diffusivity_m2ps,
    load_plume_table,
    plume_table_key,
)
from world.cache import load_arrays, save_arrays
from world.flow import WindField
from world.geometry import rasterize
from world.maps import parse_map
from world.wind import potential_flow


# ------------------------------------------------------------------ synthetic winds
def channel_wind(length_m: float, width_m: float, h: float, speed_mps: float) -> WindField:
    """Uniform westward flow u = −U in an open east→west channel with walls north and south."""
    nx, ny = round(length_m / h), round(width_m / h)
    return WindField(h, np.zeros((ny, nx), bool), np.full((ny, nx + 1), -speed_mps), np.zeros((ny + 1, nx)))


def vortex_wind(
    h: float = 0.05, length_m: float = 4.0, width_m: float = 2.0, speed_mps: float = 0.2, strength_m2ps: float = 0.6
) -> WindField:
    """Westward channel flow plus a strong vortex (closed streamlines: a recirculation cell).

    Built from a stream function on cell corners, so it is exactly divergence-free cell by cell.
    """
    nx, ny = round(length_m / h), round(width_m / h)
    x = np.arange(nx + 1) * h
    y = np.arange(ny + 1) * h
    psi = -speed_mps * y[:, None] + strength_m2ps * np.sin(np.pi * y[:, None] / width_m) ** 2 * np.exp(
        -((x[None, :] - 0.5 * length_m) ** 2) / (2 * 0.4**2)
    )
    u = (psi[1:, :] - psi[:-1, :]) / h  # (ny, nx+1)
    v = -(psi[:, 1:] - psi[:, :-1]) / h  # (ny+1, nx)
    return WindField(h, np.zeros((ny, nx), bool), u, v)


BOX_MAP = {
    "schema_version": 1,
    "name": "box",
    "description": "channel with a free-standing box",
    "area": {"width_m": 4.0, "height_m": 2.0, "cell_size_m": 0.05},
    "obstacles": [
        {"x_min_m": 1.5, "y_min_m": 0.6, "x_max_m": 2.0, "y_max_m": 1.4},
        {"x_min_m": 2.8, "y_min_m": 0.0, "x_max_m": 3.0, "y_max_m": 0.8},
    ],
    "inlets": [{"wall": "east", "start_m": 0.4, "end_m": 1.8, "speed_mps": 0.5}],
    "outlets": [{"wall": "west", "start_m": 0.2, "end_m": 1.2}],
    "source_region": {"x_min_m": 3.2, "y_min_m": 0.2, "x_max_m": 3.8, "y_max_m": 1.8},
    "start_region": {"x_min_m": 0.2, "y_min_m": 0.2, "x_max_m": 1.0, "y_max_m": 1.8},
}


@pytest.fixture(scope="module")
def box_wind() -> WindField:
    """Potential flow around two obstacles on the 0.05 m physics grid (divergence-free)."""
    return potential_flow(rasterize(parse_map(BOX_MAP)))


@pytest.fixture(scope="module")
def box_model(box_wind) -> PlumeModel:
    """0.1 m plume grid (the wind coarsened by 2), K = 0.01 m²/s."""
    return PlumeModel(box_wind, PlumeParams(diffusivity_m2ps=0.01))


def outflow_through_boundary(wind: WindField, field: np.ndarray) -> float:
    """Σ over boundary faces with outflow of u_out·h·c (computed here, not by the model)."""
    h = wind.cell_size_m
    out = 0.0
    for vel, cells in (
        (-wind.u_face_mps[:, 0], field[:, 0]),
        (wind.u_face_mps[:, -1], field[:, -1]),
        (-wind.v_face_mps[0, :], field[0, :]),
        (wind.v_face_mps[-1, :], field[-1, :]),
    ):
        out += float(np.sum(np.maximum(vel, 0.0) * h * cells))
    return out


# ------------------------------------------------------------------ the synthetic winds themselves
def test_synthetic_winds_are_divergence_free(box_wind):
    for wind in (box_wind, box_wind.coarsen(2), vortex_wind()):
        assert np.abs(wind.divergence_per_s()).max() < 1e-9
    inflow, outflow = box_wind.boundary_fluxes_m2ps()
    assert inflow == pytest.approx(0.5 * 1.4, rel=1e-9) and outflow == pytest.approx(inflow, rel=1e-9)
    assert np.all(box_wind.u_face_mps[:, 1:][box_wind.solid] == 0)
    vort = vortex_wind()
    assert (vort.u_face_mps > 0.05).any(), "the vortex must reverse the flow somewhere (recirculation)"


# ------------------------------------------------------------------ accuracy
def closed_form(model: PlumeModel, src: tuple[float, float], u_mps: float, k_m2ps: float, q: float):
    """c = Q/(2πK) exp(u·x/2K) K0(u·r/2K), x downwind (here −(X − x_s)), at the cell centres."""
    ny, nx = model.shape
    h = model.h
    xd = -((np.arange(nx) + 0.5) * h - src[0])[None, :] + np.zeros((ny, 1))
    yd = ((np.arange(ny) + 0.5) * h - src[1])[:, None] + np.zeros((1, nx))
    r = np.hypot(xd, yd)
    with np.errstate(divide="ignore"):
        exact = (
            q
            / (2 * np.pi * k_m2ps)
            * np.exp(u_mps * xd / (2 * k_m2ps))
            * k0(np.maximum(u_mps * r / (2 * k_m2ps), 1e-300))
        )
    return exact, xd, yd


def test_matches_closed_form_point_source_in_uniform_flow():
    # U = 0.5 m/s is the inlet jet's speed; K = 0.05 m²/s is GADEN's default filament noise
    # (σ 0.1 m/step ≈ D 0.05) and the top of the project's K range once meander broadening is
    # counted; h = 0.05 m is the physics grid. Cell Péclet U·h/K = 0.5: plain upwind's numerical
    # diffusion U·h/2 = 0.0125 m²/s (25 % of K) is far outside 5 % here (asserted below), while the
    # exponential flux stays within 3 %. The domain (5 m × 4 m, source 1 m from the inlet and 2 m
    # from each wall) keeps the inflow/outflow/wall boundaries out of the compared window
    # (0.5 m upwind to 2.5 m downwind, ±1 m cross-wind: the whole plume down to ~1e-8 of its peak).
    u, k, h, q = 0.5, 0.05, 0.05, 2.0
    wind = channel_wind(5.0, 4.0, h, u)
    src = (4.0 - 0.5 * h, 2.0 + 0.5 * h)  # a cell centre: the release is that cell's average
    results = {}
    for scheme in ("exponential", "upwind"):
        model = PlumeModel(wind, PlumeParams(cell_size_m=h, diffusivity_m2ps=k, relative_floor=0.0, scheme=scheme))
        field = model.forward(src, q, floor=False)
        exact, xd, yd = closed_form(model, src, u, k, q)
        beyond = np.maximum(np.abs(xd), np.abs(yd)) > 2 * h + 1e-9
        window = beyond & (xd >= -0.5) & (xd <= 2.5) & (np.abs(yd) <= 1.0)
        assert window.sum() > 2000
        results[scheme] = np.abs(field[window] / exact[window] - 1.0).max()
    assert results["exponential"] < 0.05, results
    assert results["upwind"] > 0.5, results  # the test can tell a diffusive scheme apart


def test_second_order_convergence_on_the_plume_core():
    # Same flow, h = 0.1 and 0.05 m (cell Péclet 1.0 and 0.5): the error on the downstream plume
    # core (within 10 % of the column's peak, 0.5–2.5 m downwind) drops about 4x per halving.
    # The channel is 6 m wide here so that the walls stay out of the plume's flanks.
    u, k = 0.5, 0.05
    errs = []
    for h in (0.1, 0.05):
        model = PlumeModel(
            channel_wind(5.0, 6.0, h, u), PlumeParams(cell_size_m=h, diffusivity_m2ps=k, relative_floor=0.0)
        )
        src = (4.0 - 0.5 * h, 3.0 + 0.5 * h)
        field = model.forward(src, 1.0, floor=False)
        exact, xd, yd = closed_form(model, src, u, k, 1.0)
        win = (xd >= 0.5) & (xd <= 2.5) & (np.abs(yd) <= 1.0)
        colmax = np.where(win, exact, 0).max(axis=0, keepdims=True)
        sel = win & (exact >= 0.1 * colmax)
        errs.append(np.abs(field[sel] / exact[sel] - 1).max())
    assert errs[0] < 0.05 and errs[1] < errs[0] / 3, errs


# ------------------------------------------------------------------ structure: M-matrix, positivity, conservation
def test_matrix_is_an_m_matrix_and_conservative(box_model):
    a = box_model.matrix.tocoo()
    off = a.row != a.col
    assert np.all(a.data[off] <= 0)
    assert np.all(a.diagonal() > 0)
    col_sums = np.asarray(box_model.matrix.sum(axis=0)).ravel()
    assert np.all(col_sums >= -1e-12)  # Σ outflow coefficient per column
    assert col_sums.max() > 0


@pytest.mark.parametrize("which", ["box", "vortex"])
def test_non_negative_and_mass_balance(which, box_wind):
    if which == "box":
        wind = box_wind
        model = PlumeModel(wind, PlumeParams(diffusivity_m2ps=0.005))
        sources = [(3.5, 1.0), (2.4, 1.0), (1.0, 0.5), (3.15, 0.3)]
    else:
        wind = vortex_wind()
        model = PlumeModel(wind, PlumeParams(diffusivity_m2ps=0.003))
        sources = [(3.5, 1.0), (2.0, 1.0), (2.2, 0.4), (1.0, 1.7)]
    q = 3.0
    for src in sources:
        raw = model.forward(src, q, floor=False)
        assert raw.min() >= 0.0
        assert raw[model.wind.solid].max(initial=0.0) == 0.0
        assert outflow_through_boundary(model.wind, raw) == pytest.approx(q, rel=1e-2)
        assert model.outflow_ppm_m2ps(raw) == pytest.approx(q, rel=1e-9)


def test_per_cell_diffusivity_and_face_means(box_wind):
    k = 0.01
    base = PlumeModel(box_wind, PlumeParams(diffusivity_m2ps=k))
    arr = PlumeModel(box_wind, PlumeParams(diffusivity_m2ps=k), diffusivity_m2ps=np.full(base.shape, k))
    ari = PlumeModel(box_wind, PlumeParams(diffusivity_m2ps=k, face_mean="arithmetic"))
    src = (3.5, 1.0)
    ref = base.forward(src, floor=False)
    np.testing.assert_allclose(arr.forward(src, floor=False), ref, rtol=1e-10, atol=0)
    np.testing.assert_allclose(ari.forward(src, floor=False), ref, rtol=1e-10, atol=0)
    # a varying K still conserves mass and stays non-negative
    kc = np.full(base.shape, k)
    kc[:, : base.shape[1] // 2] = 0.05
    var = PlumeModel(box_wind, PlumeParams(), diffusivity_m2ps=kc)
    c = var.forward(src, 2.0, floor=False)
    assert c.min() >= 0 and var.outflow_ppm_m2ps(c) == pytest.approx(2.0, rel=1e-9)
    with pytest.raises(ValueError):
        PlumeModel(box_wind, PlumeParams(), diffusivity_m2ps=np.zeros(base.shape))


def test_source_weights_are_bilinear_and_renormalised_near_solids(box_model):
    w = box_model.source_weights(np.array([[3.5, 1.0], [3.52, 1.03], [1.45, 1.0]])).toarray()
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    assert (w[:, 0] > 0).sum() == 4  # on a corner of four fluid cells: 4 × 0.25
    np.testing.assert_allclose(w[:, 0][w[:, 0] > 0], 0.25)
    assert (w[:, 1] > 0).sum() == 4
    # next to the box's west face: the solid cells get no weight, the rest is renormalised
    flat_solid = box_model.index[box_model.wind.solid]
    assert np.all(flat_solid == -1)
    with pytest.raises(ValueError, match="no fluid cell"):
        box_model.source_weights(np.array([[1.75, 1.0]]))  # the middle of the box


# ------------------------------------------------------------------ forward / adjoint / floor / table
def test_forward_and_adjoint_agree(box_model):
    sources = np.array([[3.5, 1.0], [3.3, 1.7], [2.3, 0.5], [1.0, 1.0], [3.45, 0.25]])
    positions = np.array([[0.3, 0.7], [1.2, 1.6], [2.6, 1.0], [3.6, 1.2], [3.1, 1.9]])
    model = PlumeModel(box_model.wind, box_model.params, candidates_xy=sources)
    adj = model.adjoint(positions, floor=False)  # (5 positions, 5 sources)
    assert adj.shape == (5, 5)
    cells = model.cell_index(positions)
    for i, src in enumerate(sources):
        fwd = model.forward(src, floor=False).ravel()[cells]
        assert np.all(fwd > 0)
        np.testing.assert_allclose(adj[:, i], fwd, rtol=1e-6, atol=0)
    one = model.adjoint(positions[2], release_ppm_m2ps=2.5, floor=False)
    assert one.shape == (5,)
    np.testing.assert_allclose(one, 2.5 * adj[2], rtol=1e-12)


def test_relative_floor_zeroes_only_the_tail(box_model):
    src = (3.5, 1.0)
    raw = box_model.forward(src, 4.0, floor=False)
    floored = box_model.forward(src, 4.0)
    cut = raw < 1e-6 * raw.max()
    assert np.any(cut & (raw > 0)), "there must be a tail to clamp for this test to mean anything"
    assert np.all(floored[cut] == 0.0)
    np.testing.assert_array_equal(floored[~cut], raw[~cut])
    # the same rule on adjoint rows (relative to each candidate's field maximum)
    cands = np.array([[3.5, 1.0], [0.7, 1.0]])
    model = PlumeModel(box_model.wind, box_model.params, candidates_xy=cands)
    pos = np.array([[3.5, 1.9], [3.9, 1.0], [0.5, 0.5]])
    raw_rows = model.adjoint(pos, floor=False)
    rows = model.adjoint(pos)
    maxima = model.candidate_maxima()
    for i in range(2):
        np.testing.assert_allclose(maxima[i], model.forward(cands[i], floor=False).max(), rtol=1e-12)
    cut = raw_rows < 1e-6 * maxima[None, :]
    assert np.any(cut)
    assert np.all(rows[cut] == 0.0)
    np.testing.assert_array_equal(rows[~cut], raw_rows[~cut])


def test_table_columns_equal_forward_solves_and_predict_picks_rows(box_model):
    rng = np.random.default_rng(3)
    cands = np.column_stack([rng.uniform(2.2, 3.9, 40), rng.uniform(0.1, 1.9, 40)])
    cands = cands[[box_model.index.ravel()[c] >= 0 for c in box_model.cell_index(cands)]]
    params = PlumeParams(diffusivity_m2ps=0.01, batch_columns=7)  # several batches
    model = PlumeModel(box_model.wind, params)
    table = model.table(cands, 1.5)
    assert table.dtype == np.float32 and table.shape == (model.n_cells, len(cands))
    assert np.all(table[model.wind.solid.ravel()] == 0)
    for i in (0, 5, len(cands) - 1):
        np.testing.assert_allclose(table[:, i], model.forward(cands[i], 1.5).ravel().astype(np.float32), rtol=1e-6)
    pts = np.array([[0.31, 0.77], [3.99, 1.99], [0.0, 0.0], [2.55, 1.04]])
    rows = model.predict(table, pts)
    ny, nx = model.shape
    expect = [int(np.floor(y / 0.1)) * nx + int(np.floor(x / 0.1)) for x, y in pts]
    expect[1] = (ny - 1) * nx + (nx - 1)
    np.testing.assert_array_equal(rows, table[expect])
    # and the adjoint gives the same rows (to float32 precision)
    model.set_candidates(cands)
    np.testing.assert_allclose(model.adjoint(pts, 1.5), rows, rtol=1e-5, atol=1e-30)


# ------------------------------------------------------------------ cache
def test_table_cache_reload_stale_and_corrupted(tmp_path, box_wind):
    cands = np.array([[3.5, 1.0], [3.3, 1.5], [3.7, 0.5]])
    params = PlumeParams(diffusivity_m2ps=0.01)
    parts = ("box-map-hash",)
    first = load_plume_table(box_wind, cands, params, key_parts=parts, label="box", cache_dir=tmp_path)
    files = list((tmp_path / "plume").glob("box-*.npz"))
    assert len(files) == 1
    path = files[0]
    key = plume_table_key(box_wind, cands, params, key_parts=parts)
    assert load_arrays(path, key) is not None
    np.testing.assert_array_equal(
        load_plume_table(box_wind, cands, params, key_parts=parts, label="box", cache_dir=tmp_path), first
    )
    # stale: a file at that path made for other inputs is rebuilt
    save_arrays(path, "some-other-key", {"table": np.zeros_like(first)})
    again = load_plume_table(box_wind, cands, params, key_parts=parts, label="box", cache_dir=tmp_path)
    np.testing.assert_array_equal(again, first)
    assert load_arrays(path, key) is not None
    # corrupted: garbage bytes are rebuilt
    path.write_bytes(b"not a zip file at all")
    np.testing.assert_array_equal(
        load_plume_table(box_wind, cands, params, key_parts=parts, label="box", cache_dir=tmp_path), first
    )
    assert load_arrays(path, key) is not None
    # other inputs get another key
    assert plume_table_key(box_wind, cands, PlumeParams(diffusivity_m2ps=0.02), key_parts=parts) != key
    assert plume_table_key(box_wind, cands[:2], params, key_parts=parts) != key
    assert plume_table_key(box_wind, cands, params, 2.0, key_parts=parts) != key


# ------------------------------------------------------------------ K matching
def test_eddy_diffusivity_matching():
    assert eddy_diffusivity_m2ps(0.002, 1e-4) == pytest.approx(0.00205)
    assert PlumeParams().diffusivity_m2ps == pytest.approx(eddy_diffusivity_m2ps())
    speed = np.array([[0.0, 0.5], [0.7, 0.1]])
    k = eddy_diffusivity_m2ps(
        0.002, 1e-4, include_meander=True, meander_std_rad=0.35, meander_time_s=3.0, speed_mps=speed
    )
    assert k.shape == speed.shape
    np.testing.assert_allclose(k, 0.00205 + 0.35**2 * 3.0 * speed**2)
    # capped at a mixing length L: θ²·|u|·min(|u|T, L); 0.5 m/s·3 s = 1.5 m is capped at L = 1 m
    capped = eddy_diffusivity_m2ps(
        0.002,
        1e-4,
        include_meander=True,
        meander_std_rad=0.35,
        meander_time_s=3.0,
        speed_mps=speed,
        mixing_length_m=1.0,
    )
    np.testing.assert_allclose(capped, 0.00205 + 0.35**2 * speed * np.minimum(3.0 * speed, 1.0))
    assert capped[0, 1] < k[0, 1] and capped[1, 1] == pytest.approx(k[1, 1])
    with pytest.raises(ValueError, match="mixing_length_m"):
        eddy_diffusivity_m2ps(include_meander=True, speed_mps=speed, mixing_length_m=0.0)
    with pytest.raises(ValueError):
        eddy_diffusivity_m2ps(include_meander=True)
    with pytest.raises(ValueError):
        PlumeParams(diffusivity_m2ps=0.0)
    with pytest.raises(ValueError):
        PlumeParams(scheme="central")


def test_a_table_build_logs_its_start_and_duration_and_a_cache_hit_is_quiet(tmp_path, box_wind, caplog):
    cands = np.array([[3.5, 1.0], [3.3, 1.5]])
    params = PlumeParams(diffusivity_m2ps=0.01)
    with caplog.at_level(logging.INFO, logger="knowledge.plume"):
        load_plume_table(box_wind, cands, params, key_parts=("box",), label="box", cache_dir=tmp_path)
    lines = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert lines[0] == "building the plume table of map 'box' for 2 candidates (first run, cached afterwards) ..."
    assert re.fullmatch(r"plume table of map 'box' built \(\d+ x 2\) and cached at .+ in \d+\.\d s", lines[-1])
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="knowledge.plume"):
        load_plume_table(box_wind, cands, params, key_parts=("box",), label="box", cache_dir=tmp_path)
    assert not [r for r in caplog.records if r.levelno >= logging.INFO]
