"""The DDPM (knowledge/ddpm.py, knowledge/plume_models.py): input encoding, checkpoints, deterministic
training, and the committed checkpoint's tables against the exact solver."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from knowledge.build import belief_grid  # noqa: E402
from knowledge.ddpm import (  # noqa: E402
    DEFAULT_CHECKPOINT,
    FLUID,
    INLET_CELL,
    OUTLET_CELL,
    SOLID,
    WALL_CELL,  # noqa: E402
    Checkpoint,
    DDPMCheckpointError,
    DDPMConfig,
    encode_layout,
    load_checkpoint,
    log_target,
    save_checkpoint,
    source_channel,
    table_from_log,
)
from knowledge.plume import PlumeParams  # noqa: E402
from knowledge.plume_models import PLUME_MODELS, plume_model  # noqa: E402
from tools.mission import assumed_mixing  # noqa: E402
from tools.plume_dataset import TRAIN, VAL, Dataset, Layout, random_layout_dict  # noqa: E402
from tools.train_plume import TrainParams, cell_weights, train, widen_state  # noqa: E402
from world.geometry import rasterize  # noqa: E402
from world.maps import builtin_map_names, parse_map, resolve_map  # noqa: E402
from world.physics import world_params  # noqa: E402

TINY = DDPMConfig(filters=(4, 8), layers=1, kernel_size=3)
MIXING = assumed_mixing(world_params().gas)  # the exact model matched to the world's filament defaults

# Spearman rank correlation of the committed checkpoint's table with the exact table (log values,
# pooled over the fluid cells of every 23rd candidate of each built-in map); measured for the
# committed ensemble 0.950 office, 0.955 warehouse, 0.920 wind_tunnel; the threshold leaves a margin.
MIN_SPEARMAN = 0.85


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


# ------------------------------------------------------------------------------ encoding


def test_network_is_the_seed_authors_unetex():
    from knowledge.ddpm_net import UNetEx

    assert sum(p.numel() for p in UNetEx(3).parameters()) == 380_497  # the seed's DDPM.pt
    net = UNetEx(DDPMConfig().in_channels)
    assert sum(p.numel() for p in net.parameters()) == 380_697
    x = torch.zeros((2, 4, 48, 112))
    assert net(x).shape == (2, 1, 48, 112)


@pytest.mark.parametrize("name", builtin_map_names())
def test_labels_match_the_map(name):
    spec = resolve_map(name)
    enc = encode_layout(spec)
    ny, nx = enc.shape
    assert (ny, nx) == (round(spec.height_m / 0.1), round(spec.width_m / 0.1))
    fine = rasterize(spec).solid.reshape(ny, 2, nx, 2).all(axis=(1, 3))
    assert np.array_equal(enc.solid, fine)
    assert np.array_equal(enc.labels == SOLID, fine)
    xs = (np.arange(nx) + 0.5) * 0.1
    ys = (np.arange(ny) + 0.5) * 0.1
    # each wall as (labels along it, solid along it, coordinates along it, static speed along it)
    edge = {
        "east": (np.s_[:, -1], ys),
        "west": (np.s_[:, 0], ys),
        "north": (np.s_[-1, :], xs),
        "south": (np.s_[0, :], xs),
    }
    openings = {wall: np.zeros(len(along), dtype=bool) for wall, (_, along) in edge.items()}
    for op, label in [(op, INLET_CELL) for op in spec.inlets] + [(op, OUTLET_CELL) for op in spec.outlets]:
        where, along = edge[op.wall]
        on = (along > op.start_m) & (along < op.end_m) & ~enc.solid[where]
        openings[op.wall] |= (along > op.start_m - 0.1) & (along < op.end_m + 0.1)
        assert np.all(enc.labels[where][on] == label), (op.wall, label)
        if label == INLET_CELL:
            assert np.allclose(enc.crop(enc.static[2])[where][on], op.speed_mps)
    interior = enc.labels[1:-1, 1:-1]
    assert set(np.unique(interior)) <= {SOLID, FLUID}
    north, _ = edge["north"]
    plain_wall = ~enc.solid[north] & ~openings["north"]
    plain_wall[[0, -1]] = False  # the corners belong to the side walls too
    assert np.all(enc.labels[north][plain_wall] == WALL_CELL)  # the north wall, off its openings
    sdf = enc.crop(enc.static[1])
    assert np.all(sdf[enc.solid] < 0) and np.all(sdf[~enc.solid] > 0)
    assert np.all(enc.crop(enc.static[2])[enc.labels != INLET_CELL] == 0)
    assert xs.shape == (nx,)


def test_source_channel_peaks_at_the_source():
    enc = encode_layout(resolve_map("office"))
    xs, ys = enc.grid_xy_m()
    # on a cell centre, on a cell corner (the 0.2 m candidates' case), near the south-west corner
    sources = np.array([[9.05, 2.05], [3.0, 2.0], [0.55, 0.35]])
    peaks = [1.0, 0.05 / np.hypot(0.05, 0.05), 1.0]
    ch = source_channel(enc, sources)
    for k, (sx, sy) in enumerate(sources):
        j, i = np.unravel_index(np.argmax(ch[k]), ch[k].shape)
        assert abs(xs[i] - sx) <= 0.05 + 1e-9 and abs(ys[j] - sy) <= 0.05 + 1e-9
        assert ch[k].max() == pytest.approx(peaks[k], rel=1e-5)  # 0.5 h / max(d, 0.5 h)
        assert np.all(ch[k] > 0) and np.all(ch[k] <= 1.0)
    d = np.hypot(xs[20] - sources[1, 0], ys[10] - sources[1, 1])  # inverse distance off the floor
    assert ch[1, 10, 20] == pytest.approx(0.05 / d, rel=1e-5)


def test_log_target_floor_and_peak():
    f = np.zeros((2, 4, 5))
    f[0, 1, 2], f[0, 0, 0] = 8.0, 8e-3
    f[1, 3, 4], f[1, 2, 4] = 1.0, 1e-9
    t = log_target(f)
    assert t.dtype == np.float32 and t.max(axis=(1, 2)).tolist() == [0.0, 0.0]
    assert t[0, 0, 0] == pytest.approx(-3.0) and t.min() == pytest.approx(-6.0)
    assert t[1, 2, 4] == pytest.approx(-6.0)  # below the 1e-6 relative floor


def test_table_from_log_has_the_exact_tables_conventions():
    enc = encode_layout(resolve_map("warehouse"))
    rng = np.random.default_rng(0)
    t = rng.uniform(-6.0, 0.0, size=(3,) + enc.shape).astype(np.float32)
    table = table_from_log(t, enc, DDPMConfig())
    assert table.shape == (enc.shape[0] * enc.shape[1], 3) and table.dtype == np.float32
    assert np.all(table[enc.solid.ravel()] == 0)
    assert np.allclose(table.max(axis=0), 1.0)
    rel = t.reshape(3, -1) - t.reshape(3, -1)[:, ~enc.solid.ravel()].max(axis=1, keepdims=True)
    assert np.all(table.T[(rel < DDPMConfig().zero_below_log10)] == 0)


# ---------------------------------------------------------------------------- checkpoint


def _tiny_dataset(winds, cache_dir) -> Dataset:
    """Two layouts, a few exact fields each."""
    layouts = []
    for name in ("office", "warehouse"):
        spec = resolve_map(name)
        cands = belief_grid(spec, 0.2).centers_m()[::150][:6]
        table = plume_model("exact").table(spec, winds[name], cands, MIXING, cache_dir=cache_dir)
        targets = log_target(table.T.reshape(len(cands), 40, 100))
        split = np.array([TRAIN] * 5 + [VAL], dtype=np.int8)
        layouts.append(Layout(spec, {"builtin": name}, "builtin", cands, targets, split))
    return Dataset(layouts, data_hash="tiny", params={})


@pytest.fixture(scope="module")
def tiny_dataset(builtin_winds, wind_cache_dir):
    return _tiny_dataset(builtin_winds, wind_cache_dir)


def test_training_is_deterministic_under_a_seed(tiny_dataset):
    params = TrainParams(max_epochs=2, batch=4, patience=2)
    a = train(tiny_dataset, TINY, params, progress=False)
    b = train(tiny_dataset, TINY, params, progress=False)
    c = train(tiny_dataset, TINY, TrainParams(max_epochs=2, batch=4, patience=2, seed=1), progress=False)
    assert a.state.keys() == b.state.keys()
    assert all(torch.equal(a.state[k], b.state[k]) for k in a.state)
    assert not all(torch.equal(a.state[k], c.state[k]) for k in a.state)
    strip = lambda h: [{k: v for k, v in e.items() if k != "wall_s"} for e in h]  # noqa: E731
    assert strip(a.training["history"]) == strip(b.training["history"])


def test_checkpoint_round_trip_and_errors(tiny_dataset, tmp_path):
    ckpt = train(tiny_dataset, TINY, TrainParams(max_epochs=1, batch=4), progress=False)
    path = save_checkpoint(tmp_path / "tiny.pt", ckpt)
    back = load_checkpoint(path, expect_data_hash="tiny")
    assert back.config == TINY and back.data_hash == "tiny"
    assert all(torch.equal(back.state[k], ckpt.state[k]) for k in ckpt.state)
    x = torch.zeros((1, TINY.in_channels, 48, 112))
    assert torch.equal(back.network()(x), ckpt.network()(x))

    with pytest.raises(DDPMCheckpointError, match="tiny.pt: trained on data"):
        load_checkpoint(path, expect_data_hash="other")
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(DDPMCheckpointError, match="truncated.pt: unreadable"):
        load_checkpoint(bad)
    # weights edited after saving: the digest no longer matches
    state = {k: v.clone() for k, v in ckpt.state.items()}
    blob = torch.load(path, weights_only=True)
    first = sorted(state)[0]
    blob["state"][first] = blob["state"][first] + 1.0
    edited = tmp_path / "edited.pt"
    torch.save(blob, edited)
    with pytest.raises(DDPMCheckpointError, match="edited.pt: weights fail their sha256"):
        load_checkpoint(edited)
    # a config that does not fit the weights
    wrong = save_checkpoint(tmp_path / "wrong.pt", Checkpoint(config=DDPMConfig(), state=ckpt.state, data_hash="x"))
    with pytest.raises(DDPMCheckpointError, match="wrong.pt: weights do not fit"):
        load_checkpoint(wrong)
    with pytest.raises(DDPMCheckpointError, match="missing.pt: no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


# -------------------------------------------------------------------------- wind channels

TINY_WIND = DDPMConfig(filters=(4, 8), layers=1, kernel_size=3, wind_channels=True)


def test_wind_channels_hold_the_maps_wind(builtin_winds):
    spec = resolve_map("office")
    wind = builtin_winds["office"]
    plain = encode_layout(spec)
    enc = encode_layout(spec, TINY_WIND, wind)
    assert plain.static.shape[0] == 3 and enc.static.shape[0] == 5 == TINY_WIND.n_static
    assert np.array_equal(enc.static[:3], plain.static)
    vel = wind.coarsen(2).cell_velocity_mps()
    for c in range(2):
        assert np.allclose(enc.crop(enc.static[3 + c]), vel[..., c], atol=1e-6)
        inside = np.zeros(enc.padded_shape, dtype=bool)
        inside[enc.offset[0] : enc.offset[0] + 40, enc.offset[1] : enc.offset[1] + 100] = True
        assert np.all(enc.static[3 + c][~inside] == 0)  # padding carries no wind
        assert np.all(enc.crop(enc.static[3 + c])[enc.solid] == 0)
    assert np.abs(enc.static[3]).max() > 0.1  # the inlet jet is there
    with pytest.raises(ValueError, match="'office': this DDPM takes the wind"):
        encode_layout(spec, TINY_WIND)


def test_cell_weights_favour_the_plume():
    t = torch.tensor([0.0, -1.5, -3.0, -6.0, 0.0])
    m = torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0])
    assert torch.allclose(cell_weights(t, m, 4.0), torch.tensor([5.0, 3.0, 1.0, 1.0, 0.0]))
    assert torch.equal(cell_weights(t, m, 0.0), m)
    src = torch.tensor([1.0, 0.5, 0.1, 0.01, 1.0])
    assert torch.allclose(cell_weights(t, m, 0.0, src, 20.0), torch.tensor([21.0, 11.0, 3.0, 1.2, 0.0]))
    assert torch.allclose(cell_weights(t, m, 4.0, src, 20.0), torch.tensor([25.0, 13.0, 3.0, 1.2, 0.0]))


def test_source_skip_adds_a_cusp_at_the_source():
    from knowledge.ddpm_net import UNetEx

    plain = UNetEx(TINY.in_channels, 1, 3, (4, 8), 1)
    skip = UNetEx(TINY.in_channels, 1, 3, (4, 8), 1, source_skip=True)
    assert sum(p.numel() for p in skip.parameters()) == sum(p.numel() for p in plain.parameters()) + 1
    skip.load_state_dict(widen_state(plain.state_dict(), TINY, dataclasses.replace(TINY, source_skip=True)))
    spec = resolve_map("office")
    enc = encode_layout(spec, TINY)
    src = np.array([[5.05, 2.05]])  # a plume cell's centre
    from knowledge.ddpm import network_input

    x = network_input(enc, src, TINY)
    with torch.no_grad():
        assert torch.equal(plain(x), skip(x))  # scale 0: the same function
        skip.skip_scale.fill_(0.5)
        d = (skip(x) - plain(x))[0, 0]
    s_ch = x[0, -1]
    assert torch.allclose(d, 0.5 * torch.log10(s_ch.clamp(min=0.1)))
    assert float(d.max()) == 0.0 and float(d.min()) == pytest.approx(-0.5)  # 0 at the source, −0.5 far away


def test_widening_keeps_the_function_and_training_then_uses_the_wind(
    tiny_dataset, builtin_winds, wind_cache_dir, tmp_path
):
    base = train(tiny_dataset, TINY, TrainParams(max_epochs=1, batch=4), progress=False)
    wide = widen_state(base.state, TINY, TINY_WIND)
    net_a, net_b = base.network(), Checkpoint(config=TINY_WIND, state=wide, data_hash="tiny").network()
    x = torch.rand((2, TINY.in_channels, 48, 112), generator=torch.Generator().manual_seed(0))
    wind_in = torch.rand((2, 2, 48, 112), generator=torch.Generator().manual_seed(1))
    xw = torch.cat([x[:, :3], wind_in, x[:, 3:]], dim=1)  # u, v go before the source channel
    assert torch.equal(net_a(x), net_b(xw))
    with pytest.raises(ValueError, match="can only be widened"):
        widen_state(wide, TINY_WIND, TINY_WIND)
    with pytest.raises(ValueError, match="can only be widened"):
        widen_state(base.state, TINY, DDPMConfig(wind_channels=True))  # other filters: not the same network
    with pytest.raises(ValueError, match="can only be widened"):
        widen_state(wide, TINY_WIND, TINY)  # channels are never removed
    # a training stage from the plain checkpoint with wind and the plume weighting (seeded: twice the same)
    params = TrainParams(max_epochs=1, batch=4, peak_weight=4.0)
    a = train(tiny_dataset, TINY_WIND, params, progress=False, init=base, cache_dir=wind_cache_dir)
    b = train(tiny_dataset, TINY_WIND, params, progress=False, init=base, cache_dir=wind_cache_dir)
    assert a.config.wind_channels and all(torch.equal(a.state[k], b.state[k]) for k in a.state)
    assert a.state["encoders.0.0.weight"][:, 3:5].abs().sum() > 0  # it learned to read the wind
    assert "val_mse_unweighted" in a.training["history"][-1]
    # the model's table depends on the wind it is given (and is cached under it)
    path = save_checkpoint(tmp_path / "wind.pt", a)
    spec = resolve_map("office")
    wind = builtin_winds["office"]
    cands = belief_grid(spec, 0.2).centers_m()[::200]
    model = PLUME_MODELS["ddpm"](checkpoint=path)
    t1 = model.table(spec, wind, cands, cache_dir=tmp_path)
    calm = dataclasses.replace(wind, u_face_mps=wind.u_face_mps * 0.2, v_face_mps=wind.v_face_mps * 0.2)
    t2 = model.table(spec, calm, cands, cache_dir=tmp_path)
    assert t1.shape == t2.shape and not np.array_equal(t1, t2)


def test_an_ensemble_is_the_mean_of_its_clipped_members(tiny_dataset, tmp_path):
    from knowledge.ddpm import ensemble, predict_log
    from tools.train_plume import main

    a = train(tiny_dataset, TINY, TrainParams(max_epochs=1, batch=4), progress=False)
    b = train(tiny_dataset, TINY, TrainParams(max_epochs=1, batch=4, seed=1), progress=False)
    pa, pb = save_checkpoint(tmp_path / "a.pt", a), save_checkpoint(tmp_path / "b.pt", b)
    assert main(["--ensemble", str(pa), str(pb), "--out", str(tmp_path / "e.pt")]) == 0
    e = load_checkpoint(tmp_path / "e.pt", expect_data_hash="tiny")
    assert len(e.states) == 2 and [m["best_epoch"] for m in e.training["members"]] == [1, 1]
    spec = resolve_map("office")
    enc = encode_layout(spec, TINY)
    src = belief_grid(spec, 0.2).centers_m()[::300]
    mean = (predict_log(a.network(), enc, src, TINY) + predict_log(b.network(), enc, src, TINY)) / 2
    assert np.allclose(predict_log(e.network(), enc, src, TINY), mean, atol=1e-6)
    # a member edited after saving fails the digest; mismatched members are refused, naming the file
    blob = torch.load(tmp_path / "e.pt", weights_only=True)
    first = sorted(blob["members"][0])[0]
    blob["members"][0][first] = blob["members"][0][first] + 1.0
    torch.save(blob, tmp_path / "edited.pt")
    with pytest.raises(DDPMCheckpointError, match="edited.pt: weights fail their sha256"):
        load_checkpoint(tmp_path / "edited.pt")
    other = save_checkpoint(tmp_path / "other.pt", dataclasses.replace(b, data_hash="else"))
    with pytest.raises(ValueError, match="other.pt: trained on data else"):
        ensemble([load_checkpoint(pa), load_checkpoint(other)])
    assert main(["--ensemble", str(pa), str(tmp_path / "missing.pt"), "--out", str(tmp_path / "f.pt")]) == 2
    assert not (tmp_path / "f.pt").exists()


# ----------------------------------------------------------------------------- registry


def test_registry_models_give_the_same_table_layout(tmp_path, builtin_winds, wind_cache_dir):
    assert set(PLUME_MODELS) == {"exact", "ddpm"}
    spec = resolve_map("wind_tunnel")
    wind = builtin_winds["wind_tunnel"]
    cands = belief_grid(spec, 0.2).centers_m()[::97]
    exact = plume_model("exact").table(spec, wind, cands, MIXING, cache_dir=wind_cache_dir)
    ddpm = plume_model("ddpm").table(spec, wind, cands, MIXING, cache_dir=tmp_path)
    assert exact.shape == ddpm.shape == (4000, len(cands))
    assert exact.dtype == ddpm.dtype == np.float32
    solid = encode_layout(spec).solid.ravel()
    assert np.all(exact[solid] == 0) and np.all(ddpm[solid] == 0)
    assert np.all(ddpm >= 0) and np.any(ddpm == 0)
    # a second call comes from the cache (same array)
    assert np.array_equal(plume_model("ddpm").table(spec, wind, cands, cache_dir=tmp_path), ddpm)
    # a plume grid the checkpoint does not predict on is refused, cached table or not
    with pytest.raises(DDPMCheckpointError, match="plume grid of wind_tunnel has 1000"):
        plume_model("ddpm", params=PlumeParams(cell_size_m=0.2)).table(spec, wind, cands, cache_dir=tmp_path)
    with pytest.raises(KeyError, match="unknown plume model 'cnn'"):
        plume_model("cnn")


# the committed model was trained on 10 × 4 m east-to-west layouts (knowledge.ddpm random layouts);
# the lab (7 × 5.6 m, north inlet) is outside its training distribution (docs/plume-model.md)
TRAINED_LIKE = [name for name in builtin_map_names() if name != "lab"]


@pytest.mark.parametrize("name", TRAINED_LIKE)
def test_committed_checkpoint_ranks_like_the_exact_solver(name, tmp_path, builtin_winds, wind_cache_dir):
    ckpt = load_checkpoint(DEFAULT_CHECKPOINT)
    assert all(m["best_epoch"] >= 1 for m in ckpt.training.get("members", [ckpt.training]))
    spec = resolve_map(name)
    wind = builtin_winds[name]
    cands = belief_grid(spec, 0.2).centers_m()[::23]
    exact = plume_model("exact").table(spec, wind, cands, MIXING, cache_dir=wind_cache_dir)
    ddpm = plume_model("ddpm").table(spec, wind, cands, MIXING, cache_dir=tmp_path)
    fluid = ~encode_layout(spec).solid.ravel()
    rho = spearman(np.log10(np.maximum(exact[fluid], 1e-7)).ravel(), np.log10(np.maximum(ddpm[fluid], 1e-7)).ravel())
    assert rho > MIN_SPEARMAN


def test_random_layouts_are_valid_maps_and_seeded():
    a = [random_layout_dict(np.random.default_rng(3), f"r{k}") for k in range(1)]
    b = [random_layout_dict(np.random.default_rng(3), f"r{k}") for k in range(1)]
    assert a == b
    rng = np.random.default_rng(7)
    for k in range(20):
        spec = parse_map(random_layout_dict(rng, f"r{k}"))
        assert 1 <= len(spec.obstacles) <= 5
        assert spec.inlets[0].wall == "east" and spec.outlets[0].wall == "west"
        assert 0.4 <= spec.inlets[0].speed_mps <= 1.0


@pytest.mark.parametrize(
    "flag, key", [("--near-weight", "near_weight"), ("--peak-weight", "peak_weight"), ("--lr", "lr")]
)
def test_train_command_rejects_a_negative_weight_naming_it(flag, key, capsys, tmp_path):
    from tools.train_plume import main

    assert main([flag, "-1", "--out", str(tmp_path / "x.pt"), "--cache-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert key in err and not (tmp_path / "x.pt").exists()
