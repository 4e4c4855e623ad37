import math

import numpy as np
import pytest

from pidpole_core import SOPTD, test_bench


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"K": 0, "L": 1, "T": 1, "zeta": 1}, "K must be non-zero"),
        ({"K": 1, "L": -0.1, "T": 1, "zeta": 1}, "L must be >= 0"),
        ({"K": 1, "L": 1, "T": 0, "zeta": 1}, "T must be > 0"),
        ({"K": 1, "L": 1, "T": 1, "zeta": -1}, "zeta must be > 0"),
        ({"K": math.nan, "L": 1, "T": 1, "zeta": 1}, "K must be finite"),
        ({"K": 1, "L": math.inf, "T": 1, "zeta": 1}, "L must be finite"),
        ({"K": "a", "L": 1, "T": 1, "zeta": 1}, "K must be a real number"),
    ],
)
def test_invalid_plants_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SOPTD(**kwargs)


# The test bench of docs/method.md §1, written out by hand from the printed transfer functions.
# name: (numerator gain b, denominator a2 s^2 + a1 s + a0, L, lags if given as two lags)
BENCH_TABLE = {
    "G1": (1, (9, 2.4, 1), 1, None),
    "G2": (1, (1, 2, 1), 0.8, (1, 1)),
    "G3": (1, (40, 14, 1), 2, (10, 4)),
    "G4": (0.5, (1, 1.2, 1), 1, None),
    "G5": (1, (1, 2, 1), 1, (1, 1)),
    "G6": (1, (9, 24, 1), 3, None),
    "G7": (1, (3.2158, 3.1614, 3.0568), 1.2755, None),
    "G8": (1, (1, 2, 1), 10, (1, 1)),
    "G9": (1, (0.12, 1.33, 1.24), 2, None),
}


@pytest.mark.parametrize("name", sorted(BENCH_TABLE))
def test_three_plant_forms_agree_on_the_bench(name):
    b, (a2, a1, a0), L, lags = BENCH_TABLE[name]
    bench = test_bench()[name]
    poly = SOPTD.from_polynomial(b, a2, a1, a0, L)
    forms = [bench, poly]
    if lags is not None:
        forms.append(SOPTD.from_lags(b, *lags, L=L))
    for g in forms:
        assert g.L == L
        assert g.K == pytest.approx(b / a2, rel=1e-15)
        # same transfer function: compare denominators normalised to a monic polynomial
        np.testing.assert_allclose(g.denominator, np.array([a0, a1, a2]) / a2, rtol=1e-14)
        w = np.array([0.01, 0.3, 1.0, 7.0])
        expected = b * np.exp(-1j * w * L) / (a2 * (1j * w) ** 2 + a1 * 1j * w + a0)
        np.testing.assert_allclose(g.frequency_response(w), expected, rtol=1e-13)


def test_bench_table_values_from_the_spec():
    bench = test_bench()
    assert (
        bench["G1"].K == 1 / 9
        and bench["G1"].T == pytest.approx(3)
        and bench["G1"].zeta == pytest.approx(0.4)
    )
    assert bench["G3"].K == 1 / 40
    assert bench["G3"].T == pytest.approx(math.sqrt(40))
    assert bench["G3"].zeta == pytest.approx(14 / (2 * math.sqrt(40)))
    assert bench["G6"].zeta == pytest.approx(4)
    assert bench["G7"].K == 1 / 3.2158
    assert round(bench["G7"].T, 4) == 1.0257 and round(bench["G7"].zeta, 4) == 0.5042
    assert bench["G9"].K == pytest.approx(1 / 0.12, rel=1e-15)
    assert round(bench["G9"].T, 4) == 0.3111 and round(bench["G9"].zeta, 4) == 1.7239
    labels = {g.label.split(",")[0] for g in bench.values()}
    assert labels == {"lag-dominant", "balanced", "delay-dominant"}


def test_dc_gain_is_K_T_squared():
    g = SOPTD(K=2.0, L=1.0, T=3.0, zeta=0.5)
    assert g.dc_gain == pytest.approx(18.0)
    assert g.frequency_response(np.array([0.0]))[0] == pytest.approx(18.0)


def test_from_lags_rejects_non_positive_lags():
    with pytest.raises(ValueError, match="T1 and T2"):
        SOPTD.from_lags(1, -1, 2, L=1)
    with pytest.raises(ValueError, match="same sign"):
        SOPTD.from_polynomial(1, 1, -2, 1, L=1)
