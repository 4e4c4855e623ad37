"""Hypothesis tests of docs/method.md §14 against hand computations and statsmodels."""

from typing import cast

import numpy as np
import pandas as pd
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps
from statsmodels.multivariate.manova import MANOVA
from statsmodels.multivariate.multivariate_ols import _MultivariateOLS

from pidpole_core.studies.stats import (
    _helmert,
    hypothesis_tests,
    kruskal_bonferroni,
    ks_normality,
    manova_oneway,
    manova_repeated,
    multivariate_statistics,
)

# Two groups of four subjects, three repeated measures each: small enough to check by hand.
HAND_Y = [
    [3, 5, 4],
    [2, 6, 5],
    [4, 6, 7],
    [3, 8, 6],
    [6, 5, 9],
    [5, 7, 8],
    [7, 6, 10],
    [6, 9, 8],
]
HAND_G = [0, 0, 0, 0, 1, 1, 1, 1]


def _hand_repeated():
    """The repeated-measures statistics from the two-sample formulas, in exact arithmetic.

    With contrasts d = (y2 - y1, y3 - y2) (any basis of the contrasts gives the same
    statistics): the group hypothesis is the two-sample Hotelling problem,
    Qh = n1 n2 / (n1 + n2) (dbar1 - dbar2)(dbar1 - dbar2)', Qe = the pooled within-group SSCP
    of d; the intercept hypothesis has Qh = m m' / Z with m = (dbar1 + dbar2) / 2 and
    Z = (1/n1 + 1/n2) / 4.
    """
    Y = sp.Matrix(HAND_Y)
    d = sp.Matrix([[Y[i, 1] - Y[i, 0], Y[i, 2] - Y[i, 1]] for i in range(Y.rows)])
    rows = {g: [d.row(i) for i in range(d.rows) if HAND_G[i] == g] for g in (0, 1)}
    means = {g: sum(r, sp.zeros(1, 2)) / len(r) for g, r in rows.items()}
    Qe = sp.zeros(2, 2)
    for g, r in rows.items():
        for row in r:
            dev = (row - means[g]).T
            Qe += dev * dev.T
    n1, n2 = len(rows[0]), len(rows[1])
    diff = (means[0] - means[1]).T
    Qh_group = sp.Rational(n1 * n2, n1 + n2) * diff * diff.T
    mid = ((means[0] + means[1]) / 2).T
    Qh_int = mid * mid.T / (sp.Rational(1, 4) * (sp.Rational(1, n1) + sp.Rational(1, n2)))
    out = {}
    for name, Qh in (("group", Qh_group), ("intercept", Qh_int)):
        # rank-one Qh: the single non-zero eigenvalue of Qe^-1 Qh is its trace
        lam = (Qe.inv() * Qh).trace()
        dfe, p = len(HAND_Y) - 2, 2
        F = lam * sp.Rational(dfe - p + 1, p)  # exact F for s = 1
        out[name] = {
            "pillai": lam / (1 + lam),
            "wilks": 1 / (1 + lam),
            "hotelling": lam,
            "roy": lam,
            "F": F,
            "df1": p,
            "df2": dfe - p + 1,
        }
    return out


def test_repeated_measures_equals_the_hand_computation():
    expected = _hand_repeated()
    got = manova_repeated(np.array(HAND_Y, float), HAND_G)
    for hyp in ("group", "intercept"):
        e = expected[hyp]
        for stat in ("pillai", "wilks", "hotelling", "roy"):
            assert got[hyp][stat]["value"] == pytest.approx(float(e[stat]), rel=1e-12)
            # one-dimensional hypothesis: all four F approximations are the exact F
            assert got[hyp][stat]["F"] == pytest.approx(float(e["F"]), rel=1e-10)
            assert got[hyp][stat]["df1"] == e["df1"]
            assert got[hyp][stat]["df2"] == pytest.approx(e["df2"])
            p = sps.f.sf(float(e["F"]), e["df1"], e["df2"])
            assert got[hyp][stat]["p"] == pytest.approx(p, rel=1e-9)


def test_repeated_measures_equals_statsmodels_with_the_same_contrasts():
    rng = np.random.default_rng(3)
    sizes = [10, 12, 9, 15, 11]
    g = np.repeat(np.arange(5), sizes)
    Y = rng.normal(size=(len(g), 4)) + g[:, None] * np.array([0.0, 0.3, 0.1, 0.5])
    ours = manova_repeated(Y, g)
    fit = _MultivariateOLS(Y, np.eye(5)[g]).fit()
    C = _helmert(4)
    A_group = np.hstack([np.eye(4), -np.ones((4, 1))])
    ref = fit.mv_test([("intercept", np.full((1, 5), 0.2), C), ("group", A_group, C)]).results
    names = {
        "pillai": "Pillai's trace",
        "wilks": "Wilks' lambda",
        "hotelling": "Hotelling-Lawley trace",
        "roy": "Roy's greatest root",
    }
    for hyp in ("intercept", "group"):
        table = ref[hyp]["stat"]
        for stat, row in names.items():
            for ours_key, col in (("value", "Value"), ("F", "F Value"), ("p", "Pr > F")):
                assert ours[hyp][stat][ours_key] == pytest.approx(
                    float(table.loc[row, col]), rel=1e-8
                )
            assert ours[hyp][stat]["df1"] == pytest.approx(float(table.loc[row, "Num DF"]))
            assert ours[hyp][stat]["df2"] == pytest.approx(float(table.loc[row, "Den DF"]))


def test_contrast_basis_does_not_change_the_statistics():
    rng = np.random.default_rng(4)
    g = np.repeat(np.arange(4), 20)
    Y = rng.normal(size=(80, 5)) + g[:, None] * 0.2
    helmert = manova_repeated(Y, g)
    successive = np.zeros((5, 4))
    for j in range(4):
        successive[j, j], successive[j + 1, j] = -1.0, 1.0
    other = manova_repeated(Y, g, contrast=successive)
    for hyp in ("intercept", "group"):
        for stat in ("pillai", "wilks", "hotelling", "roy"):
            assert other[hyp][stat]["value"] == pytest.approx(helmert[hyp][stat]["value"])


def test_degrees_of_freedom_on_27_groups_of_6_variables_are_5_and_130():
    rng = np.random.default_rng(5)
    g = np.repeat(np.arange(27), 30)
    res = manova_repeated(rng.normal(size=(len(g), 6)), g)
    assert res["intercept"]["pillai"]["df1"] == 5
    assert res["group"]["pillai"]["df1"] == 130


def test_one_way_manova_equals_statsmodels_formula_interface():
    rng = np.random.default_rng(6)
    g = np.repeat(["a", "b", "c", "d"], [15, 20, 18, 25])
    Y = rng.normal(size=(len(g), 3))
    Y[g == "c"] += [0.5, 0.0, 0.2]
    ours = manova_oneway(Y, g, ["u", "v", "w"])
    df = pd.DataFrame(Y, columns=["u", "v", "w"]).assign(grp=g)
    table = MANOVA.from_formula("u + v + w ~ grp", data=df).mv_test().results["grp"]["stat"]
    assert ours["pillai"]["value"] == pytest.approx(table.loc["Pillai's trace", "Value"])
    assert ours["wilks"]["F"] == pytest.approx(table.loc["Wilks' lambda", "F Value"])
    assert ours["roy"]["p"] == pytest.approx(table.loc["Roy's greatest root", "Pr > F"])
    # and with the formulas of multivariate_statistics on the raw SSCP matrices (C = I)
    means = {k: Y[g == k].mean(axis=0) for k in np.unique(g)}
    grand = Y.mean(axis=0)
    # (sum()'s type includes its start, 0; the groups are not empty)
    H = cast(
        np.ndarray,
        sum((g == k).sum() * np.outer(means[k] - grand, means[k] - grand) for k in means),
    )
    E = cast(np.ndarray, sum((Y[g == k] - means[k]).T @ (Y[g == k] - means[k]) for k in means))
    direct = multivariate_statistics(H, E, q=3, dfe=len(g) - 4)
    for stat in ("pillai", "wilks", "hotelling", "roy"):
        for key in ("value", "F", "df1", "df2", "p"):
            assert ours[stat][key] == pytest.approx(direct[stat][key], rel=1e-8)


def test_kruskal_wallis_equals_the_rank_formula_and_bonferroni_multiplies():
    y = np.array([[1.0], [4.0], [2.0], [8.0], [9.0], [7.0], [3.0], [6.0], [5.0]])
    g = [0, 0, 0, 1, 1, 1, 2, 2, 2]
    # no ties: H = 12 / (N (N + 1)) sum R_i^2 / n_i - 3 (N + 1)
    ranks = {0: 1 + 4 + 2, 1: 8 + 9 + 7, 2: 3 + 6 + 5}
    H = 12 / (9 * 10) * sum(r * r / 3 for r in ranks.values()) - 3 * 10
    res = kruskal_bonferroni(np.hstack([y, y]), g, ["a", "b"])
    assert res["a"]["chi2"] == pytest.approx(H)
    assert res["a"]["p"] == pytest.approx(sps.chi2.sf(H, 2))
    assert res["a"]["p_bonferroni"] == pytest.approx(min(1.0, 2 * sps.chi2.sf(H, 2)))


def test_ks_statistic_is_the_largest_gap_to_the_normal_cdf():
    rng = np.random.default_rng(7)
    x = rng.exponential(size=400)
    res = ks_normality(x[:, None], ["x"])["x"]
    z = np.sort((x - x.mean()) / x.std(ddof=1))
    cdf = sps.norm.cdf(z)
    n = len(z)
    gap = max(np.max(np.arange(1, n + 1) / n - cdf), np.max(cdf - np.arange(n) / n))
    assert res["statistic"] == pytest.approx(gap)
    assert res["p"] < 1e-6  # exponential data are not normal
    normal = ks_normality(rng.normal(size=(400, 1)), ["y"])["y"]
    assert normal["p"] > 0.01


def test_hypothesis_tests_document_and_bad_input():
    rng = np.random.default_rng(8)
    g = np.repeat(np.arange(3), 30)
    doc = hypothesis_tests(rng.normal(size=(90, 6)), g)
    assert set(doc) >= {"manova", "manova_repeated", "kruskal", "ks"}
    assert set(doc["manova"]) == {"pillai", "wilks", "hotelling", "roy"}
    assert set(doc["manova_repeated"]) == {"intercept", "group"}
    with pytest.raises(ValueError, match="two groups"):
        manova_repeated(rng.normal(size=(10, 3)), np.zeros(10))
    with pytest.raises(ValueError, match="finite"):
        manova_repeated(np.full((10, 3), np.nan), np.arange(10) % 2)
    with pytest.raises(ValueError, match="one label per row"):
        manova_repeated(rng.normal(size=(10, 3)), [0, 1])


@settings(max_examples=25)  # each example fits two models; a few dozen cover the shapes
@given(
    sizes=st.lists(st.integers(min_value=4, max_value=12), min_size=2, max_size=6),
    p=st.integers(min_value=3, max_value=6),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
)
def test_repeated_measures_invariants(sizes, p, seed):
    # equal to statsmodels with the same contrasts; invariant under permuting the rows and
    # renaming the groups (the statistics describe the data, not their order)
    rng = np.random.default_rng(seed)
    g = np.repeat(np.arange(len(sizes)), sizes)
    Y = rng.normal(size=(len(g), p)) + rng.normal(size=(len(sizes), p))[g]
    if len(g) - len(sizes) < p:
        return
    ours = manova_repeated(Y, g)
    k = len(sizes)
    ref = (
        _MultivariateOLS(Y, np.eye(k)[g])
        .fit()
        .mv_test([("group", np.hstack([np.eye(k - 1), -np.ones((k - 1, 1))]), _helmert(p))])
        .results["group"]["stat"]
    )
    assert ours["group"]["pillai"]["value"] == pytest.approx(
        float(ref.loc["Pillai's trace", "Value"]), rel=1e-7, abs=1e-12
    )
    perm = rng.permutation(len(g))
    renamed = (k - 1 - g)[perm]
    other = manova_repeated(Y[perm], renamed)
    for hyp in ("intercept", "group"):
        for stat in ("pillai", "wilks", "hotelling", "roy"):
            assert other[hyp][stat]["value"] == pytest.approx(
                ours[hyp][stat]["value"], rel=1e-7, abs=1e-12
            )
