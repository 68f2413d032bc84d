"""The model-mismatch suite (tools/mission/mismatch.py) and truth and model apart: the committed
model maps are their derivations, every kind resolves and is split, ``model_map`` and ``truth.*``
reach the build and the record, and the plume-model ensemble (knowledge.build.WindPrior,
swarm.estimator.EnsembleEstimator) is a Bayesian average over its models."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from knowledge.build import WindPrior
from swarm.errors import ConfigError
from swarm.estimator import EnsembleEstimator, EstimatorParams, RankEstimator
from tools.mission import MissionConfig, apply_overrides, model_description, truth_params
from tools.mission.mismatch import (
    DERIVED_MAPS,
    KINDS,
    MISMATCH_DIR,
    SPLITS,
    derived_map,
    kind,
    map_toml,
    select,
)
from world.maps import builtin_map_dir, parse_map, resolve_map

ROOT = Path(__file__).resolve().parents[2]


def test_every_committed_model_map_is_its_derivation():
    """A committed file under configs/maps/mismatch/ is what its derivation writes (regenerate
    with tools.mission.mismatch.write_derived_maps), or the one hand-written file a kind names."""
    folder = builtin_map_dir() / MISMATCH_DIR
    named = {k.model_map for k in KINDS} | {k.map for k in KINDS}
    for path in sorted(folder.glob("*.toml")):
        name = f"{MISMATCH_DIR}/{path.stem}"
        assert name in named, f"{path} is named by no mismatch kind"
        if name in DERIVED_MAPS:
            assert resolve_map(name) == derived_map(name), f"{path} is not its derivation; rewrite it"
    for name in DERIVED_MAPS:
        assert (folder / f"{name.split('/')[-1]}.toml").exists(), f"{name} is not committed"


def test_map_toml_reads_back_as_the_same_map():
    import tomllib

    for name in ("lab", "office", "warehouse", "wind_tunnel"):
        spec = resolve_map(name)
        assert parse_map(tomllib.loads(map_toml(spec, "x")), "<t>") == spec


def test_the_kinds_resolve_are_split_and_differ_from_their_truth():
    names = [k.name for k in KINDS]
    assert len(names) == len(set(names))
    for split in SPLITS:
        assert [k for k in KINDS if k.split == split], f"no {split} kind"
    for k in KINDS:
        truth = resolve_map(k.map)
        cfg = apply_overrides(MissionConfig(map=k.map), k.overrides())
        believed = resolve_map(cfg.believed_map)
        # each kind changes something: the model's map, or the truth's settings
        assert believed.content_hash() != truth.content_hash() or not cfg.truth.as_written, k.name


def test_select_names_splits_and_refuses_an_unknown_kind():
    assert [k.split for k in select("dev")] == ["dev"] * len(select("dev"))
    assert select("none") == [] and len(select("all")) == len(KINDS)
    assert [k.name for k in select("inlet-fast,inlet-slow")] == ["inlet-fast", "inlet-slow"]
    with pytest.raises(ValueError, match="no-such-kind"):
        select("inlet-fast,no-such-kind")


def test_model_map_is_what_the_robots_believe_and_map_stays_the_truth():
    k = kind("table-missing")
    cfg = apply_overrides(MissionConfig(map=k.map), k.overrides())
    description = model_description(cfg)
    assert description.spec == resolve_map(k.model_map)
    assert len(description.spec.obstacles) == len(resolve_map("office").obstacles) - 1
    assert model_description(MissionConfig(map="office")).spec == resolve_map("office")  # the default


def test_a_bad_model_map_names_the_key():
    with pytest.raises(ConfigError, match="model_map"):
        model_description(MissionConfig(map="office", model_map="no_such_model_map"))


def test_truth_settings_reach_the_world_params_and_are_off_by_default():
    assert not truth_params(MissionConfig(map="office"), resolve_map("office")).inflow.active
    cfg = apply_overrides(
        MissionConfig(map="office"), {"truth.inflow_speed_amplitude": 0.3, "truth.inflow_swing_deg": 10.0}
    )
    inflow = truth_params(cfg, resolve_map("office")).inflow
    assert inflow.active and inflow.speed_amplitude == 0.3 and inflow.swing_deg == 10.0
    with pytest.raises(ConfigError, match="truth.inflow_speed_amplitude"):
        apply_overrides(MissionConfig(), {"truth.inflow_speed_amplitude": 1.5})


def test_gsl_bench_refuses_an_unknown_mismatch_kind(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "tools.bench", "--mismatch", "inlet-nowhere", "--out", str(tmp_path / "x.csv")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "--mismatch" in proc.stderr and "inlet-nowhere" in proc.stderr


# ------------------------------------------------------------------------------------ ensemble
def test_wind_prior_variants_stay_on_their_wall_and_off_the_openings():
    lab = resolve_map("lab")  # north inlet 5.4–6.4 on a 7 m wall
    labels = [label for label, *_ in WindPrior(inlet_shifts_m=(-1.0, 0.5, 1.0)).variants(lab)]
    # +1.0 would end at 7.4 m, past the wall's end: left out
    assert labels == ["nominal", "inlet0-1m", "inlet0+0.5m"]
    for _, spec, *_ in WindPrior(inlet_shifts_m=(-1.0, 0.5), inlet_speed_factors=(0.6,)).variants(lab)[1:]:
        (op,) = spec.inlets
        assert 0 <= op.start_m < op.end_m <= lab.width_m and spec.obstacles == lab.obstacles
    # a speed variant is the nominal map's wind scaled, no solve of its own
    assert WindPrior(inlet_speed_factors=(1.5,)).variants(lab)[1] == ("speed×1.5", lab, 1.5, 1.0)
    w = np.exp(WindPrior(inlet_shifts_m=(1.0, -1.0), nominal_weight=0.5).log_weights(3))
    assert w == pytest.approx([0.5, 0.25, 0.25])
    with pytest.raises(ValueError, match="inlet_speed_factors"):
        WindPrior(inlet_speed_factors=(1.0,))


def test_wind_prior_wall_variants_put_each_inlet_on_every_other_wall_where_it_fits():
    office = resolve_map("office")  # east inlet 2.6–3.6 on a 10 × 4 m room
    (nominal,) = office.inlets
    variants = WindPrior(inlet_wall_fractions=(0.2, 0.5, 0.8)).variants(office)[1:]
    assert variants, "no wall variant fits the office"
    walls = set()
    for label, spec, scale, mixing in variants:
        (op,) = spec.inlets
        walls.add(op.wall)
        assert op.wall != nominal.wall and (scale, mixing) == (1.0, 1.0) and label.startswith(f"inlet0@{op.wall}")
        assert op.length_m == pytest.approx(nominal.length_m) and op.speed_mps == nominal.speed_mps
        length = office.height_m if op.wall in ("east", "west") else office.width_m
        assert 0 <= op.start_m < op.end_m <= length + 1e-9
        frac = float(label.removeprefix(f"inlet0@{op.wall}"))
        assert (op.start_m + op.end_m) / 2 == pytest.approx(frac * length, abs=office.cell_size_m)
        # on the cell grid, clear of the outlets and of solids one cell inside the wall
        assert op.start_m / office.cell_size_m == pytest.approx(round(op.start_m / office.cell_size_m))
        assert not any(o.wall == op.wall and o.start_m < op.end_m and op.start_m < o.end_m for o in spec.outlets)
        assert spec.obstacles == office.obstacles and spec.outlets == office.outlets
    assert len(walls) >= 2
    with pytest.raises(ValueError, match="inlet_wall_fractions"):
        WindPrior(inlet_wall_fractions=(1.0,))


def _readings(rng, n_cells, n):
    return rng.gamma(2.0, 1.0, n), rng.gamma(2.0, 1.0, (n, n_cells))


@pytest.mark.parametrize("temper", ["none", "autocorr"])
def test_an_ensemble_of_identical_models_is_the_single_model(temper):
    """K copies of one model: every model explains the readings alike, so the belief over cells is
    the single model's (the marginal of a product prior)."""
    rng = np.random.default_rng(3)
    params = EstimatorParams(temper=temper)
    z, preds = _readings(rng, 40, 60)
    single, ens = RankEstimator(40, params), EnsembleEstimator(40, np.log([0.5, 0.3, 0.2]), params)
    single.add_many(z, preds)
    ens.add_many(z, np.concatenate([preds] * 3, axis=1))
    assert np.allclose(ens.log_belief(), single.log_belief(), atol=1e-9)
    assert ens.model_posterior() == pytest.approx([0.5, 0.3, 0.2])


def test_the_ensemble_weighs_the_model_that_explains_the_readings():
    """Readings made by model 1 (the first 20 candidates' predictions of model 1 at source 7): the
    posterior moves to model 1 and the cell belief is the models' weighted average."""
    rng = np.random.default_rng(5)
    n, n_cells = 80, 20
    model0 = rng.gamma(2.0, 1.0, (n, n_cells))
    model1 = rng.gamma(2.0, 1.0, (n, n_cells))
    z = model1[:, 7] * rng.lognormal(0.0, 0.05, n)
    ens = EnsembleEstimator(n_cells, np.log([0.5, 0.5]), EstimatorParams(temper="none"))
    ens.add_many(z, np.concatenate([model0, model1], axis=1))
    post = ens.model_posterior()
    assert post[1] > 0.99
    assert int(np.argmax(ens.log_belief())) == 7
    # the marginal is the sum over models of the joint
    joint = np.exp(RankEstimator.log_belief(ens)).reshape(2, n_cells)
    assert np.allclose(np.exp(ens.log_belief()), joint.sum(axis=0))


def test_the_ensemble_table_holds_every_model_and_the_baselines_take_the_nominal(wind_cache_dir):
    from knowledge.build import build_knowledge

    base = model_description(MissionConfig(map="office"))
    single = build_knowledge(base, wind_cache_dir)
    ens = build_knowledge(
        replace(base, wind_prior=WindPrior(inlet_shifts_m=(-0.5,), inlet_speed_factors=(1.5,))), wind_cache_dir
    )
    n = single.grid.n_candidates
    assert ens.table.n_models == 3 and ens.table.values.shape == (single.table.values.shape[0], 3 * n)
    assert np.array_equal(ens.table.nominal().values, single.table.values)
    assert not np.array_equal(ens.table.values[:, n : 2 * n], single.table.values)


# ------------------------------------------------------------------------------------ model fit
def test_the_model_fit_is_the_rank_correlation_of_the_best_candidate():
    rng = np.random.default_rng(11)
    n, n_cells = 120, 30
    preds = rng.gamma(2.0, 1.0, (n, n_cells))
    est = RankEstimator(n_cells, EstimatorParams(rank_tolerance=0.0))
    assert est.model_fit() is None  # no readings yet
    est.add_many(preds[:, 4] * 3.0 + 1.0, preds)  # a monotone transform of candidate 4's predictions
    assert est.model_fit() == pytest.approx(1.0)
    noise = RankEstimator(n_cells, EstimatorParams(rank_tolerance=0.0))
    noise.add_many(rng.gamma(2.0, 1.0, n), preds)  # readings no candidate made
    assert 0.0 < noise.model_fit() < 0.5  # the best of 30 chance correlations, far from 1
    # the fit is a function of ranks: a monotone transform of the readings leaves it unchanged
    z = rng.gamma(2.0, 1.0, n)
    a, b = RankEstimator(n_cells), RankEstimator(n_cells)
    a.add_many(z, preds)
    b.add_many(np.exp(z), preds)
    assert a.model_fit() == b.model_fit()


def test_the_record_carries_the_mean_model_fit_and_baselines_have_none():
    from swarm.wire import ReportMessage
    from tools.mission.record import team_fit

    def report(fit):
        return ReportMessage(0, 0, 0.0, 0, False, np.zeros(2), 0.0, 0, 0, 0, 0, model_fit=fit)

    assert team_fit([report(0.8), report(0.6), report(None)]) == pytest.approx(0.7)
    assert team_fit([report(None)]) is None


def test_a_low_model_fit_warns_and_a_good_or_absent_one_does_not():
    from tools.mission.record import MODEL_FIT_WARN, model_fit_warning

    assert "disagree with every plume model" in model_fit_warning({"model_fit": MODEL_FIT_WARN - 0.01})
    assert model_fit_warning({"model_fit": 0.9}) is None and model_fit_warning({"model_fit": None}) is None
    from tools.mission.record import WIND_FIT_WARN

    assert "none of the robots' plume models" in model_fit_warning({"model_fit": 0.9, "wind_fit": WIND_FIT_WARN - 0.01})
    assert model_fit_warning({"model_fit": 0.9, "wind_fit": 0.97}) is None


def test_a_mixing_variant_scales_the_plumes_eddy_diffusivity_and_keeps_the_nominal_wind():
    from knowledge.build import WindPrior, scaled_mixing
    from knowledge.mixing import matched_diffusivity_m2ps
    from tools.mission.build import model_description
    from tools.mission.config import MissionConfig
    from world.wind import load_wind

    description = model_description(MissionConfig(map="office"))
    variants = WindPrior(mixing_factors=(2.0,)).variants(description.spec)
    assert [(label, scale, factor) for label, _, scale, factor in variants] == [
        ("nominal", 1.0, 1.0),
        ("mixing×2", 1.0, 2.0),
    ]
    assert variants[1][1] is description.spec  # the nominal map: no wind of its own
    wind = load_wind(description.spec)
    k1 = matched_diffusivity_m2ps(wind, description.mixing)
    np.testing.assert_allclose(matched_diffusivity_m2ps(wind, scaled_mixing(description.mixing, 2.0)), 2.0 * k1)
    with pytest.raises(ValueError, match="mixing_factors"):
        WindPrior(mixing_factors=(1.0,))


# ------------------------------------------------------------------ the region's spread (§8)
def test_the_regions_spread_changes_the_reported_region_only(wind_cache_dir):
    """``robot.wind.region_m`` spreads the belief the credible region is drawn from by the robot's
    wind error; the robots plan, stop and declare as without it (docs/mismatch.md §8)."""
    from tools.batch import run_mission

    keys = {"model.inlet_speed_factors": [0.6, 1.5], "robot.wind.on": True, "truth.inflow_swing_deg": 15.0}
    base = MissionConfig(map="wind_tunnel", seed=3)
    plain, _ = run_mission(apply_overrides(base, keys), wind_cache_dir)
    spread, mission = run_mission(apply_overrides(base, {**keys, "robot.wind.region_m": 2.0}), wind_cache_dir)
    assert 0.0 < spread["wind_fit"] < 1.0
    region = ("credible_area_m2", "credible_contains_source", "config", "wall_s", "loop_wall_s")
    assert {k: v for k, v in spread.items() if k not in region} == {k: v for k, v in plain.items() if k not in region}
    assert spread["credible_area_m2"] > plain["credible_area_m2"]
    lead = next(r for r in sorted(mission.robots, key=lambda r: r.id) if r.estimate()[1])
    assert lead.method.region_belief().shape == lead.method.final_belief().shape


def test_bumps_into_obstacles_the_map_lacks_give_a_notice_and_none_give_none():
    from tools.mission.record import map_notice

    assert "bumped once into obstacles their map lacks" in map_notice({"bumps": 1})
    assert "bumped 4 times" in map_notice({"bumps": 4})
    assert map_notice({"bumps": 0}) is None and map_notice({}) is None and map_notice({"bumps": None}) is None


def test_gsl_run_says_when_the_robots_met_an_obstacle_their_map_lacks(wind_cache_dir):
    """The office's free-standing table missing from the model (the dev kind table-missing): the
    robots bump into it, and gsl-run says the map is out of date; the same mission on the map as
    it is says nothing of the kind."""
    base = [sys.executable, "-m", "tools.gsl_run", "--map", "office", "--seed", "0", "--json", "--quiet"]
    base += ["--cache-dir", str(wind_cache_dir)]
    for model_map, bumped in (("mismatch/office-table-missing", True), ("", False)):
        argv = base + (["--model-map", model_map] if model_map else [])
        proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        record = json.loads(proc.stdout)
        assert (record["bumps"] > 0) == bumped
        assert ("their map lacks" in proc.stderr) == bumped
