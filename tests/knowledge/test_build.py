"""The robots' knowledge from its own description (knowledge/build.py): by default the description
holds the truth's values, and the knowledge follows the description, not the world."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from knowledge.build import ModelDescription, WindPrior, build_knowledge
from knowledge.mixing import TurbulentMixing
from knowledge.plume import PlumeParams
from tools.mission import MissionConfig, mission_knowledge, model_description
from world.filaments import FilamentParams
from world.maps import resolve_map
from world.physics import world_params

COARSE_CELL_M = 0.5  # few candidates: the tables below solve in seconds


@pytest.mark.parametrize(
    "config",
    [MissionConfig(), MissionConfig(map="office", plume="ddpm", belief_cell_m=0.4), MissionConfig(map="wind_tunnel")],
)
def test_the_default_description_is_the_truths_values_field_for_field(config):
    description = model_description(config)
    spec = resolve_map(config.map)
    truth = world_params(spec)
    expected = {
        "spec": spec,
        "mixing": {f.name: getattr(truth.gas, f.name) for f in fields(TurbulentMixing)},
        "plume": PlumeParams(),
        "plume_model": config.plume,
        "belief_cell_m": config.belief_cell_m,
        "robot_radius_m": truth.robot.radius_m,
        "wind_prior": WindPrior(),  # a single plume model unless the mission asks for an ensemble
    }
    assert {f.name for f in fields(ModelDescription)} == set(expected)  # a new field needs its default here
    got = {f.name: getattr(description, f.name) for f in fields(ModelDescription)}
    got["mixing"] = {f.name: getattr(description.mixing, f.name) for f in fields(TurbulentMixing)}
    assert got == expected
    assert description.spec.content_hash() == spec.content_hash()
    assert description.mixing.meander_on == truth.gas.meander_on
    assert not isinstance(description.mixing, FilamentParams)  # the model's own parameters, a copy


def test_the_mixing_is_the_filament_terms_the_match_reads():
    """Each parameter of the assumed mixing is the filament parameter of the same name."""
    assert {f.name for f in fields(TurbulentMixing)} == {
        "diffusivity_m2ps",
        "width_growth_m2ps",
        "meander",
        "meander_std_rad",
        "meander_time_s",
    }
    assert {f.name for f in fields(TurbulentMixing)} <= {f.name for f in fields(FilamentParams)}


@pytest.mark.slow
def test_the_knowledge_follows_its_description_not_the_truth(wind_cache_dir):
    """The hook of a model that differs from the truth: another map spec (or another mixing) in
    the description gives another table, with the mission's truth unchanged."""
    config = MissionConfig(map="lab", belief_cell_m=COARSE_CELL_M)
    description = model_description(config)
    base = build_knowledge(description, wind_cache_dir)
    assert np.array_equal(base.table.values, mission_knowledge(config, wind_cache_dir).table.values)
    assert base.robot_radius_m == description.robot_radius_m and base.spec is description.spec

    office = build_knowledge(replace(description, spec=resolve_map("office")), wind_cache_dir)
    assert office.spec.name == "office" and office.table.shape == (40, 100) != base.table.shape
    assert office.grid.free.shape != base.grid.free.shape

    calm = replace(description, mixing=replace(description.mixing, diffusivity_m2ps=0.01, meander=False))
    other = build_knowledge(calm, wind_cache_dir)
    assert other.table.shape == base.table.shape and not np.allclose(other.table.values, base.table.values)
    assert np.array_equal(other.grid.free, base.grid.free)

    wider = build_knowledge(replace(description, robot_radius_m=0.2), wind_cache_dir)
    assert wider.robot_radius_m == 0.2 and np.array_equal(wider.table.values, base.table.values)
