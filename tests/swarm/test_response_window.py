"""The response inversion (swarm/response.py) over a window of w > 1 readings, against a step whose
lagged response is written down analytically: the inversion must span the w readings back to the
window's oldest end, so a step inside the window comes out as the lag-weighted mean of the two
targets, and the true step only once the window has left the step behind."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.response import ResponseInverter, ResponseParams, SensorType

SENSOR = SensorType(tau_rise_s=2.96, tau_decay_s=15.71, load_ohm=1000.0, supply_v=5.0)
RS_BEFORE, RS_AFTER = 500.0, 120.0  # the target resistance before and after the step (gas arriving)
STEP_S = 10.0
TIMES_S = np.arange(0.5, 20.0, 1.0)  # one reading a second, the step halfway between two readings


def lagged_ohm(t_s: float, rs_before: float, rs_after: float, tau_s: float) -> float:
    """The first-order lag's exact answer to a step of its target at STEP_S, settled before."""
    if t_s <= STEP_S:
        return rs_before
    return rs_after + (rs_before - rs_after) * math.exp(-(t_s - STEP_S) / tau_s)


def volts(rs_ohm: float) -> float:
    return SENSOR.supply_v * SENSOR.load_ohm / (SENSOR.load_ohm + rs_ohm)


def inverted_ohm(window: int, rs_before: float, rs_after: float, tau_s: float) -> np.ndarray:
    inverter = ResponseInverter(ResponseParams(mode="invert", window_readings=window), SENSOR)
    return np.array([-inverter.feature(float(t), volts(lagged_ohm(t, rs_before, rs_after, tau_s))) for t in TIMES_S])


def mixed_target(t_s: float, t0_s: float, rs_before: float, rs_after: float, tau_s: float) -> float:
    """What the inversion gives for a window [t0, t] holding the step: (Rs(t) − a·Rs(t0)) / (1 − a)
    with a = e^{−(t−t0)/τ}, which for the lag above is the mean of the two targets weighted by the
    lag: (1 − e^{−(t−t_step)/τ}) for the new one, (e^{−(t−t_step)/τ} − a) for the old one."""
    a = math.exp(-(t_s - t0_s) / tau_s)
    since = math.exp(-(t_s - STEP_S) / tau_s)
    return (rs_after * (1.0 - since) + rs_before * (since - a)) / (1.0 - a)


@pytest.mark.parametrize("window", [2, 3, 5])
@pytest.mark.parametrize(
    "rs_before, rs_after, tau_s",
    [(RS_BEFORE, RS_AFTER, SENSOR.tau_rise_s), (RS_AFTER, RS_BEFORE, SENSOR.tau_decay_s)],
    ids=["gas-arrives", "gas-leaves"],
)
def test_a_window_of_w_readings_recovers_the_step_w_readings_after_it(window, rs_before, rs_after, tau_s):
    got = inverted_ohm(window, rs_before, rs_after, tau_s)
    first = int(np.searchsorted(TIMES_S, STEP_S))  # the first reading after the step
    for k, t in enumerate(TIMES_S):
        if k < window:  # no full window yet: the lagged resistance itself
            want = lagged_ohm(t, rs_before, rs_after, tau_s)
        elif k < first:  # the window lies before the step
            want = rs_before
        elif k - window < first:  # the window [t_{k−w}, t_k] holds the step
            want = mixed_target(t, TIMES_S[k - window], rs_before, rs_after, tau_s)
        else:  # the window lies after the step: the true target
            want = rs_after
        assert got[k] == pytest.approx(want, rel=1e-9), (k, t)
    # the true step shows w readings late, not at the first reading after it
    after = np.isclose(got, rs_after, rtol=1e-9)
    assert np.flatnonzero(after)[0] == first + window
    between = got[first : first + window]
    assert np.all((np.minimum(rs_before, rs_after) < between) & (between < np.maximum(rs_before, rs_after)))
