"""Robust fusion options and sensor faults (the reliability issue)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm import fusion
from swarm.fusion import FusionParams, floored, fuse_with, overlap
from swarm.sensor import SensorParams, sensor_init, sensor_update


def gaussian(n: int, centre: float, width: float) -> np.ndarray:
    x = np.arange(n)
    return fusion.normalize_log(-0.5 * ((x - centre) / width) ** 2)


def test_poe_mode_is_the_plain_product():
    bs = [gaussian(100, 40, 8), gaussian(100, 45, 8), gaussian(100, 50, 8)]
    fused, kept = fuse_with(bs, FusionParams("poe"))
    assert np.array_equal(fused, fusion.fuse(bs)) and kept == (0, 1, 2)


def test_floor_stops_a_veto():
    honest = [gaussian(100, 40, 8), gaussian(100, 42, 8)]
    poisoned = honest[0].copy()
    poisoned[35:46] = -np.inf  # zero at the source
    plain = fusion.fuse([*honest, poisoned])
    assert not np.isfinite(plain[40])  # plain PoE: the source can never be declared
    fused, _ = fuse_with([*honest, poisoned], FusionParams("floored", floor_nats=5.0))
    assert np.isfinite(fused).all()
    f = floored(poisoned, 5.0)
    assert f.min() == pytest.approx(np.nanmax(poisoned[np.isfinite(poisoned)]) - 5.0)


def test_robust_leaves_out_the_expert_that_disagrees_and_only_a_minority():
    good = [gaussian(200, 100, 10), gaussian(200, 104, 10), gaussian(200, 98, 10), gaussian(200, 102, 10)]
    liar = gaussian(200, 20, 5)
    fused, kept = fuse_with([good[0], liar, *good[1:]], FusionParams("robust", reject_overlap=0.1))
    assert kept == (0, 2, 3, 4)
    assert abs(fusion.map_index(fused) - 101) <= 3
    # when everybody disagrees, at most (M − 1) // 2 experts are left out
    far = [gaussian(200, c, 3) for c in (20, 80, 140)]
    _, kept = fuse_with(far, FusionParams("robust", reject_overlap=0.5))
    assert len(kept) >= 2
    assert overlap(good[0], good[0]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "bad",
    [dict(mode="vote"), dict(floor_nats=0.0), dict(reject_overlap=1.0), dict(reject_mass=0.0), dict(reject_mass=1.5)],
)
def test_fusion_params_are_checked(bad):
    with pytest.raises(ValueError):
        FusionParams(**bad)


def _readings(params: SensorParams, conc: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(0)
    state = sensor_init(params, rng)
    t = 0.1 * np.arange(1, conc.size + 1)
    _, readings = sensor_update(state, t, conc, params, rng)
    return readings.values


def test_stuck_and_reversed_sensors():
    conc = np.concatenate([np.zeros(200), np.full(300, 20.0), np.zeros(200)])
    ok = _readings(SensorParams(), conc)
    stuck = _readings(SensorParams(fault="stuck"), conc)
    reversed_ = _readings(SensorParams(fault="reversed"), conc)
    assert np.ptp(ok) > 0.1 and np.ptp(stuck) == 0.0
    assert np.allclose(reversed_, 5.0 - ok)
    assert np.corrcoef(ok, reversed_)[0, 1] < -0.99
    with pytest.raises(ValueError, match="fault"):
        SensorParams(fault="melted")


def test_a_stuck_sensor_is_detected_and_its_robot_shares_the_prior(wind_cache_dir, builtin_winds):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    record, mission = run_mission(
        MissionConfig(map="office", seed=0, faults="1:stuck", max_time_s=60.0), cache_dir=wind_cache_dir
    )
    stuck, healthy = mission.robots[1], mission.robots[0]
    assert stuck.sensor_failed and not healthy.sensor_failed and not mission.robots[2].sensor_failed
    assert np.allclose(stuck.method._own_share.log_belief, stuck.method._own_share.log_belief[0])  # uniform


def test_robust_leaves_out_an_expert_that_vetoes_the_consensus():
    honest = [gaussian(200, 100, 10), gaussian(200, 103, 12), gaussian(200, 97, 11)]
    poisoned = gaussian(200, 100, 10)
    poisoned[95:106] = -np.inf  # its own belief, zeroed at the source
    fused, kept = fuse_with([*honest, poisoned], FusionParams("robust"))
    assert kept == (0, 1, 2)
    assert abs(fusion.map_index(fused) - 100) <= 2
    plain = fusion.fuse([*honest, poisoned])
    assert abs(fusion.map_index(plain) - 100) > 5  # the plain product is pushed off the source


def test_robust_leaves_out_an_expert_on_its_floor_under_the_others_mass():
    """A hole beside the consensus' peak: the others' MAP is outside it, so the MAP rule misses
    it, but a third of their mass is on the hole's floor; reject_mass catches it."""
    honest = [gaussian(200, 104, 10), gaussian(200, 106, 12), gaussian(200, 103, 11)]
    poisoned = gaussian(200, 104, 10)
    poisoned[92:102] = -np.inf  # zero just below the consensus' peak
    _, kept = fuse_with([*honest, poisoned], FusionParams("robust", reject_mass=1.0))
    assert kept == (0, 1, 2, 3)  # the MAP rule alone keeps it
    _, kept = fuse_with([*honest, poisoned], FusionParams("robust", reject_mass=0.2))
    assert kept == (0, 1, 2)
    _, kept = fuse_with(honest, FusionParams("robust", reject_mass=0.2))
    assert kept == (0, 1, 2)  # agreeing experts are never on each other's floor


def test_pairwise_blame_leaves_out_the_liar_where_the_product_rule_blames_an_honest_robot():
    """Half the liar's mass sits on one honest robot's peak: the product of the two is that peak,
    which the other honest robot (a little off it) overlaps least, so the product rule leaves out
    an honest robot. Pairwise only the liar and that robot conflict, and of the two the liar
    overlaps the third robot less, so it goes."""
    honest_a, honest_b = gaussian(300, 150, 15), gaussian(300, 190, 15)
    liar = fusion.normalize_log(np.logaddexp(np.log(0.5) + gaussian(300, 130, 6), np.log(0.5) + gaussian(300, 40, 10)))
    beliefs = [honest_a, liar, honest_b]
    _, kept = fuse_with(beliefs, FusionParams("robust", reject_overlap=0.2, blame="product"))
    assert kept == (0, 1)
    _, kept = fuse_with(beliefs, FusionParams("robust", reject_overlap=0.2, blame="pairwise"))
    assert kept == (0, 2)
    # agreeing experts raise no disagreement, so nobody is blamed
    _, kept = fuse_with(
        [honest_a, gaussian(300, 152, 15), gaussian(300, 147, 15)], FusionParams("robust", blame="pairwise")
    )
    assert kept == (0, 1, 2)
    with pytest.raises(ValueError, match="blame"):
        FusionParams("robust", blame="vote")


def test_pairwise_blame_leaves_out_the_vetoer_not_the_robot_it_vetoes():
    """A poisoned belief (a broad belief with a hole where the source is) vetoes the one honest
    robot that has found the source, while the third, still broad, overlaps the poisoned belief
    more than the sharp honest one: of the conflicting pair the vetoer goes."""
    sharp, broad = gaussian(300, 100, 10), gaussian(300, 115, 30)
    poisoned = broad.copy()
    poisoned[88:113] = -np.inf
    _, kept = fuse_with([sharp, poisoned, broad], FusionParams("robust", blame="pairwise"))
    assert kept == (0, 2)
    # alone, the overlaps would blame the sharp robot
    assert overlap(sharp, broad) < overlap(floored(poisoned, 20.0), broad)


def test_reputation_distrusts_only_after_distrust_after_iterations_most_often_left_out_first():
    good = [gaussian(200, 100, 10), gaussian(200, 104, 10), gaussian(200, 98, 10)]
    liar = gaussian(200, 20, 5)  # far from the consensus: left out every time it is fused
    ids = (4, 7, 9)
    rep = fusion.Reputation(FusionParams("robust", distrust_after=3))
    for look in range(1, 4):
        _, out = rep.fuse(ids, [good[0], liar, good[2]])
        assert out == (7,) and rep.left_out == {7: look}
        # until the third look an agreeing belief from robot 7 is fused again
        assert rep.distrusted(ids) == ([1] if look >= 3 else [])
    _, out = rep.fuse(ids, good)
    assert out == (7,)  # now it stays out although it agrees
    rep.left_out[4] = 9  # most often left out goes first, and only a minority ever goes
    assert rep.distrusted(ids) == [0, 1]
    _, out = rep.fuse(ids, good)
    assert out == (4,)
    plain = fusion.Reputation(FusionParams("robust", sticky=False))
    plain.left_out[7] = 50
    assert plain.distrusted(ids) == []  # without sticky nothing is remembered against a robot
    with pytest.raises(ValueError, match="distrust_after"):
        FusionParams("robust", distrust_after=0)


def test_sticky_robust_keeps_a_distrusted_expert_out_but_only_a_minority():
    good = [gaussian(200, 100, 10), gaussian(200, 104, 10), gaussian(200, 98, 10)]
    _, kept = fuse_with(good, FusionParams("robust", sticky=True), distrusted=[1])
    assert kept == (0, 2)  # left out although it agrees now
    _, kept = fuse_with(good, FusionParams("robust", sticky=True), distrusted=[0, 1, 2])
    assert len(kept) == 2  # never more than (M − 1) // 2
    _, kept = fuse_with(good, FusionParams("poe"), distrusted=[1])
    assert kept == (0, 1, 2)  # plain PoE ignores reputations
