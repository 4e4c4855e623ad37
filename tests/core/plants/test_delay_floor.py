"""Never design on a delay that is not there (:mod:`pidpole_core.plants.delay_floor`): a model
whose delay is below half its data's sample interval is designed for with that half, and no
document holds NaN, Infinity or gains of a vanishing delay."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pidpole_core import SOPTD, baseline_gains, design
from pidpole_core.exceptions import OptionError
from pidpole_core.plants.delay_floor import floor_delay, plant_from_document
from pidpole_core.serialize import jsonable


def test_a_short_delay_is_raised_to_half_the_sample_interval_and_said():
    g = SOPTD.from_lags(0.7, 140.0, 20.0, L=0.0)
    floored, notes = floor_delay(g, sample_interval=1.0)
    assert floored.L == 0.5 and (floored.K, floored.T, floored.zeta) == (g.K, g.T, g.zeta)
    assert len(notes) == 1 and "half the data's sample interval" in notes[0]
    same, none = floor_delay(SOPTD.from_lags(0.7, 140.0, 20.0, L=3.0), sample_interval=1.0)
    assert same.L == 3.0 and none == []


def test_a_minimum_delay_replaces_the_half_interval():
    g = SOPTD.from_lags(0.7, 140.0, 20.0, L=0.2)
    floored, notes = floor_delay(g, sample_interval=1.0, min_delay=2.0)
    assert floored.L == 2.0 and "minimum delay" in notes[0]
    assert floor_delay(g, min_delay=0.1) == (g, [])


def test_no_delay_and_nothing_to_floor_it_is_refused_naming_the_option():
    with pytest.raises(OptionError) as caught:
        floor_delay(SOPTD(1.0, 0.0, 1.0, 1.0))
    assert caught.value.option == "min_delay"
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(OptionError):
            floor_delay(SOPTD(1.0, 1.0, 1.0, 1.0), sample_interval=bad)


def test_a_model_document_carries_its_interval():
    doc = {"plant": {"K": 1.0, "L": 0.0, "T": 2.0, "zeta": 1.5}, "sample_interval": 0.2}
    plant, notes = plant_from_document(doc)
    assert plant.L == pytest.approx(0.1) and notes


@settings(max_examples=25, deadline=None)
@given(
    L=st.one_of(st.just(0.0), st.floats(1e-300, 1e-6)),
    interval=st.floats(1e-3, 10.0),
    tau1=st.floats(0.5, 500.0),
    ratio=st.floats(0.01, 1.0),
    gain=st.floats(-100.0, 100.0).filter(lambda k: abs(k) > 1e-3),
)
def test_no_document_from_a_vanishing_delay_holds_a_non_finite_number(
    L, interval, tau1, ratio, gain
):
    plant, _ = floor_delay(SOPTD.from_lags(gain, tau1, tau1 * ratio, L), sample_interval=interval)
    assert plant.L >= interval / 2
    result = design(plant, 2000, 1, preset="published", pole_types=["real"], kp_from=["s1"])
    robust = result.robust["real"]
    controllers = dict(baseline_gains(plant))
    if robust is not None:
        controllers["robust"] = (robust["Kp"], robust["Ki"], robust["Kd"])
    # the gains, checked before any conversion (the documents write non-finite numbers as
    # null): finite, and of a size a loop with that delay can have
    for name, gains in controllers.items():
        assert all(math.isfinite(g) and abs(g) < 1e12 for g in gains), (name, gains)
    json.dumps(jsonable(result.to_dict()), allow_nan=False)
