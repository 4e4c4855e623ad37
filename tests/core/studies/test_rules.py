"""Tuning-rule fits: recovery of known polynomials, standard errors that cover the truth at
the stated rate, agreement with an independent least-squares computation."""

from typing import cast

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from pidpole_core import SOPTD, test_bench
from pidpole_core.studies.rules import (
    STATED,
    TERMS,
    fit_rule,
    fit_tuning_rules,
    read_designs,
    term_sets,
)

TRUE = {"p00": 0.8, "p10": -0.5, "p01": 0.3, "p20": 0.12, "p11": -0.07, "p02": 0.04}
QUAD = tuple(TRUE)


def synthetic(rng, n=30, sigma=0.02):
    x = rng.uniform(0.1, 3.0, n)
    z = rng.uniform(0.3, 4.0, n)
    y = sum(TRUE[t] * TERMS[t](x, z) for t in QUAD) + rng.normal(0, sigma, n)
    return x, z, y


def test_fit_equals_an_independent_least_squares_with_classical_standard_errors():
    rng = np.random.default_rng(0)
    x, z, y = synthetic(rng)
    rule = fit_rule("Kp", x, z, y, QUAD)
    X = np.column_stack([TERMS[t](x, z) for t in QUAD])
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ beta
    dof = len(y) - X.shape[1]
    s2 = resid @ resid / dof
    se = np.sqrt(np.diag(s2 * np.linalg.inv(X.T @ X)))
    np.testing.assert_allclose(rule.coefficients, beta, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rule.stderr, se, rtol=1e-9)
    assert rule.rmse == pytest.approx(np.sqrt(s2))
    r2 = 1 - resid @ resid / np.sum((y - y.mean()) ** 2)
    assert rule.r2 == pytest.approx(r2)
    assert rule.adj_r2 == pytest.approx(1 - (1 - r2) * (len(y) - 1) / dof)


def test_known_coefficients_are_recovered_and_95_percent_intervals_cover_them():
    rng = np.random.default_rng(1)
    covered, total = 0, 0
    for _ in range(200):
        x, z, y = synthetic(rng)
        rule = fit_rule("Kp", x, z, y, QUAD)
        t = stats.t.ppf(0.975, rule.n - len(QUAD))
        for name, c, s in zip(rule.terms, rule.coefficients, rule.stderr, strict=True):
            covered += abs(c - TRUE[name]) <= t * s
            total += 1
    rate = covered / total
    # 1200 intervals: the binomial sd of the rate is ~0.6 %; allow 4 sd
    assert abs(rate - 0.95) < 0.025, rate


def test_candidate_selection_by_adjusted_r2():
    rng = np.random.default_rng(2)
    x = rng.uniform(0.1, 3.0, 25)
    z = rng.uniform(0.3, 4.0, 25)
    plants = [SOPTD(2.0, xi * 1.5, 1.5, zi) for xi, zi in zip(x, z, strict=True)]
    curved = cast(np.ndarray, sum(TRUE[t] * TERMS[t](x, z) for t in QUAD))
    straight = 0.8 - 0.5 * x + 0.3 * z
    gains = [
        {"Kp": c / 2.0, "Ki": s / 2.0, "Kd": s / 2.0} for c, s in zip(curved, straight, strict=True)
    ]
    rules = fit_tuning_rules(list(zip(plants, gains, strict=True)), scaling="K")
    assert rules["Kp"].terms == QUAD  # curvature is real: the quadratic wins
    np.testing.assert_allclose(rules["Kp"].coefficients, [TRUE[t] for t in QUAD], atol=1e-9)
    # an exactly linear gain fits both candidates perfectly; either is exact
    np.testing.assert_allclose(rules["Ki"].scaled(x, z), straight, atol=1e-9)
    # the rule is callable for a new plant: gain = polynomial / K
    new = SOPTD(4.0, 2.0, 1.0, 1.5)
    expected = sum(TRUE[t] * TERMS[t](np.array(2.0), np.array(1.5)) for t in QUAD) / 4.0
    assert rules["Kp"](new) == pytest.approx(float(expected))


def test_rules_on_the_test_bench_shape():
    bench = list(test_bench().values())
    gains = [{"Kp": 1.0 + p.L / p.T, "Ki": 0.3 * p.zeta, "Kd": 0.5} for p in bench]
    rules = fit_tuning_rules(list(zip(bench, gains, strict=True)))
    assert set(rules) == {"Kp", "Ki", "Kd"}
    doc = rules["Kp"].to_dict()
    assert {"terms", "coefficients", "stderr", "rmse", "r2", "adj_r2"} <= set(doc)
    assert doc["n"] == 9


def test_bad_input():
    with pytest.raises(ValueError, match="more than"):
        fit_rule("Kp", [1, 2], [1, 2], [1, 2], QUAD)
    with pytest.raises(ValueError, match="unknown terms"):
        fit_rule("Kp", [1, 2, 3, 4], [1, 2, 3, 4], [1, 2, 3, 4], ("p00", "p33"))
    with pytest.raises(ValueError, match="finite"):
        fit_rule("Kp", [1, 2, np.nan, 4], [1, 2, 3, 4], [1, 2, 3, 4], ("p00",))


def bench_designs(rng):
    bench = list(test_bench().values())
    return [
        (p, {"Kp": rng.uniform(0.2, 2.0), "Ki": rng.uniform(0.05, 0.5), "Kd": rng.uniform(0.1, 3)})
        for p in bench
    ]


def test_ols_equals_statsmodels_run_here_for_every_scaling():
    import statsmodels.api as sm

    designs = bench_designs(np.random.default_rng(5))
    x = np.array([p.L / p.T for p, _ in designs])
    z = np.array([p.zeta for p, _ in designs])
    for scaling, factor in (
        ("none", lambda p, g: 1.0),
        ("K", lambda p, g: p.K),
        ("dc_gain", lambda p, g: p.K * p.T**2 * {"Kp": 1.0, "Ki": p.T, "Kd": 1.0 / p.T}[g]),
    ):
        rules = fit_tuning_rules(designs, scaling=scaling, terms="linear")
        for gain, rule in rules.items():
            y = np.array([factor(p, gain) * g[gain] for p, g in designs])
            X = np.column_stack([np.ones_like(x), x, z])
            fit = sm.OLS(y, X).fit()
            np.testing.assert_allclose(rule.coefficients, fit.params, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(rule.stderr, fit.bse, rtol=1e-10)
            assert rule.adj_r2 == pytest.approx(fit.rsquared_adj) and rule.scaling == scaling


def test_none_and_k_rules_are_related_by_the_plants_k():
    designs = bench_designs(np.random.default_rng(6))
    none = fit_tuning_rules(designs, scaling="none", terms="stated")
    k = fit_tuning_rules(designs, scaling="K", terms="stated")
    for p, _ in designs:
        for gain in ("Kp", "Ki", "Kd"):
            assert none[gain](p) == pytest.approx(float(none[gain].scaled(p.L / p.T, p.zeta)))
            assert k[gain](p) * p.K == pytest.approx(float(k[gain].scaled(p.L / p.T, p.zeta)))


@given(
    c=st.floats(0.1, 10.0),
    K=st.floats(0.1, 5.0),
    L=st.floats(0.2, 3.0),
    T=st.floats(0.3, 3.0),
    zeta=st.floats(0.3, 3.0),
)
def test_dc_gain_rules_scale_with_the_plants_time(c, K, L, T, zeta):
    designs = bench_designs(np.random.default_rng(7))
    rules = fit_tuning_rules(designs, scaling="dc_gain", terms="linear")
    g = SOPTD(K, L, T, zeta)
    stretched = SOPTD(K / c**2, c * L, c * T, zeta)  # same L/T, zeta and DC gain K T^2
    assert stretched.dc_gain == pytest.approx(g.dc_gain)
    assert rules["Kp"](stretched) == pytest.approx(rules["Kp"](g), rel=1e-9)
    assert rules["Ki"](stretched) == pytest.approx(rules["Ki"](g) / c, rel=1e-9)
    assert rules["Kd"](stretched) == pytest.approx(rules["Kd"](g) * c, rel=1e-9)


def test_term_choices():
    assert term_sets("Kp", "stated") == (STATED["Kp"],)
    assert term_sets("Ki", "linear") == (("p00", "p10", "p01"),)
    best = term_sets("Kp", "best")
    assert len(best) == 2**5 and all(ts[0] == "p00" for ts in best) and ("p00",) in best
    designs = bench_designs(np.random.default_rng(8))
    rules = fit_tuning_rules(designs, terms="best")
    for gain, rule in rules.items():
        # no subset with residual degrees of freedom has a larger adjusted R^2
        others = fit_tuning_rules(designs, {gain: term_sets(gain, "best")})[gain]
        assert rule.adj_r2 == pytest.approx(others.adj_r2)
    with pytest.raises(ValueError, match="terms must be"):
        term_sets("Kp", "cubic")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("plant,Kp,Ki\nG1,1,2\n", "missing column Kd"),
        ("plant,Kp,Ki,Kd\nG10,1,2,3\n", "row 2: unknown plant 'G10'"),
        ("K,L,T,zeta,Kp,Ki,Kd\n1,1,1,1,1,x,1\n", "column 'Ki', row 2"),
        ("K,L,T,zeta,Kp,Ki,Kd\n1,1,-1,1,1,1,1\n", "row 2: T must be > 0"),
        ("", "empty"),
    ],
)
def test_bad_design_files(text, message):
    with pytest.raises(ValueError, match=message):
        read_designs(text)


def test_too_few_designs_for_any_rule():
    designs = bench_designs(np.random.default_rng(9))[:3]
    with pytest.raises(ValueError, match="too few plants"):
        fit_tuning_rules(designs, terms="stated")
