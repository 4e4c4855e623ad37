"""pidpole_core.analysis.batch.iso_measures against pidpole_core.evaluate, plant by plant.

evaluate is the scalar reference (itself tested against python-control in test_measures.py
and test_interop.py). Stated tolerance: H-infinity norms within 1e-8 relative (the batch stops
at the certified 2e-9 of Boyd–Balakrishnan, evaluate polishes on), everything else 1e-10.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pidpole_core import evaluate, test_bench
from pidpole_core.analysis.batch import ISO_MEASURES, iso_measures
from pidpole_core.plants.plant import SOPTD

HINF = {"Jinfd", "Jinfn", "Jinfe", "Ms", "Mt"}


def _check(plants: list[SOPTD], gains, pade_order=3):
    out = iso_measures(
        [p.K for p in plants],
        [p.L for p in plants],
        [p.T for p in plants],
        [p.zeta for p in plants],
        gains,
        pade_order,
    )
    for i, p in enumerate(plants):
        ev = evaluate(p, gains, pade_order=pade_order, exact=False)
        assert bool(out["stable"][i]) == ev.stable
        for key in ISO_MEASURES:
            got, ref = float(out[key][i]), ev[key]
            if math.isnan(ref) or math.isinf(ref):
                assert got == ref or (math.isnan(got) and math.isnan(ref)), (key, got, ref)
                continue
            rel = 1e-8 if key in HINF else 1e-10
            assert got == pytest.approx(ref, rel=rel, abs=1e-12), (key, p, got, ref)


def test_iso_measures_equal_evaluate_on_perturbed_bench_plants():
    rng = np.random.default_rng(4)
    for name, gains in (("G1", (1.2, 0.4, 0.5)), ("G5", (0.5, 0.3, 0.2)), ("G9", (0.8, 0.1, 1.0))):
        g = test_bench()[name]
        plants = [
            SOPTD(g.K, g.L * a, g.T * b, g.zeta * c) for a, b, c in rng.uniform(0.3, 1.7, (25, 3))
        ]
        _check(plants, gains)


def test_unstable_plants_hold_inf_norms_and_their_margins():
    g = test_bench()["G5"]
    plants = [g, SOPTD(g.K, 6 * g.L, g.T, g.zeta)]  # a long delay destabilises the loop
    out = iso_measures(
        [p.K for p in plants], [p.L for p in plants], [p.T for p in plants],
        [p.zeta for p in plants], (2.0, 1.0, 0.5),
    )  # fmt: skip
    assert not out["stable"].all()
    _check(plants, (2.0, 1.0, 0.5))


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    pade_order=st.integers(1, 5),
    kd_zero=st.booleans(),
)
def test_iso_measures_equal_evaluate_on_random_plants(seed, pade_order, kd_zero):
    rng = np.random.default_rng(seed)
    plants = [
        SOPTD(
            float(rng.choice([-1, 1]) * rng.uniform(0.2, 5)),
            float(rng.uniform(0.05, 3)),
            float(rng.uniform(0.2, 5)),
            float(rng.uniform(0.1, 3)),
        )
        for _ in range(6)
    ]
    sign = np.sign(plants[0].K)
    gains = (
        sign * rng.uniform(0.05, 1.0),
        sign * rng.uniform(0.01, 0.5),
        0.0 if kd_zero else sign * rng.uniform(0, 1),
    )
    _check(plants, tuple(float(g) for g in gains), pade_order)


def test_only_the_asked_measures_are_computed():
    g = test_bench()["G5"]
    out = iso_measures(g.K, [g.L, g.L * 1.2], g.T, g.zeta, (0.5, 0.3, 0.2), measures=("Ms",))
    assert set(out) == {"Ms", "stable"}
    with pytest.raises(ValueError, match="unknown measure"):
        iso_measures(g.K, g.L, g.T, g.zeta, (0.5, 0.3, 0.2), measures=("IAE_sp",))
    with pytest.raises(ValueError, match="gains"):
        iso_measures(g.K, g.L, g.T, g.zeta, (0.5, float("nan"), 0.2))
    with pytest.raises(ValueError):
        iso_measures(g.K, -1.0, g.T, g.zeta, (0.5, 0.3, 0.2))  # the plant's own checks
