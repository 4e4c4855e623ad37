"""Studies across the test bench (docs/method.md §12–15)."""

import json
import math

import numpy as np
import pytest

from pidpole_core import design, test_bench
from pidpole_core.analysis.robustness import max_allowable_perturbation
from pidpole_core.studies.rules import TERMS
from pidpole_core.studies.runner import StudyConfig, rules_from_document, study


@pytest.fixture(scope="module")
def bench_study():
    return study(samples=20_000, seed=3, robustness_plants=200)


def test_document_keys_and_json(bench_study):
    doc = bench_study.document
    assert {"plants", "designs", "tuning_rules", "tests", "correlation", "cost"} <= set(doc)
    assert list(doc["designs"]) == list(test_bench())
    json.dumps(doc, allow_nan=False)  # strict JSON: no NaN or inf
    for pt, rules in doc["tuning_rules"].items():
        assert set(rules) == {"Kp", "Ki", "Kd"}, pt
        for r in rules.values():
            assert {"terms", "coefficients", "stderr", "rmse", "r2", "adj_r2"} <= set(r)
    tests = doc["tests"]
    for stat in ("pillai", "wilks", "hotelling", "roy"):
        assert set(tests["manova"][stat]) == {"value", "F", "df1", "df2", "p"}
    assert set(tests["kruskal"]["Kp"]) >= {"chi2", "p"}


def test_bench_groups_give_the_papers_degrees_of_freedom(bench_study):
    tests = bench_study.document["tests"]
    assert tests["groups"] == 27
    assert tests["manova_repeated"]["intercept"]["pillai"]["df1"] == 5
    assert tests["manova_repeated"]["group"]["pillai"]["df1"] == 130
    # one-way MANOVA on 6 variables and 27 groups: df1 = s (2m + s + 1) = 6 * 26
    assert tests["manova"]["pillai"]["df1"] == 156


def test_designs_equal_the_single_plant_design(bench_study):
    doc = bench_study.document["designs"]["G5"]
    alone = design(test_bench()["G5"], 20_000, 3, preset="published").to_dict()
    assert doc["counts"] == alone["counts"]
    assert doc["selected"] == alone["selected"]
    for pt in ("complex", "real", "mixed"):
        for k in ("Kp", "Ki", "Kd"):
            assert doc["robust"][pt][k] == alone["robust"][pt][k]


def test_robustness_is_the_scan_of_the_robust_gains(bench_study):
    doc = bench_study.document["designs"]["G2"]
    r = doc["robust"]["real"]
    scan = max_allowable_perturbation(
        test_bench()["G2"], (r["Kp"], r["Ki"], r["Kd"]), n_plants=200, seed=3
    )
    assert doc["robustness"]["real"]["pade"]["max_allowable"] == scan["pade"]["max_allowable"]
    assert doc["robustness"]["real"]["exact"]["max_allowable"] == scan["exact"]["max_allowable"]


def test_tuning_rules_reproduce_their_fit_and_round_trip(bench_study):
    doc = bench_study.document
    bench = test_bench()
    for pt, by_gain in bench_study.rules.items():
        x = np.array([p.L / p.T for p in bench.values()])
        z = np.array([p.zeta for p in bench.values()])
        for gain, rule in by_gain.items():
            # the study's default scaling: dimensionless, Kdc Kp, Kdc Ki T, Kdc Kd / T
            assert rule.scaling == "dc_gain" == doc["config"]["rule_scaling"]
            factor = {"Kp": lambda p: p.dc_gain, "Ki": lambda p: p.dc_gain * p.T,
                      "Kd": lambda p: p.dc_gain / p.T}[gain]  # fmt: skip
            y = np.array([factor(bench[n]) * doc["designs"][n]["robust"][pt][gain] for n in bench])
            fitted = rule.scaled(x, z)
            # the reported RMSE is sqrt(SSE / residual dof) of these very residuals
            dof = len(y) - len(rule.terms)
            assert rule.rmse == pytest.approx(math.sqrt(np.sum((y - fitted) ** 2) / dof))
    again = rules_from_document(json.loads(json.dumps(doc)))
    plant = bench["G4"]
    for pt in bench_study.rules:
        for gain in ("Kp", "Ki", "Kd"):
            assert again[pt][gain](plant) == pytest.approx(bench_study.rules[pt][gain](plant))
            # a rule is its polynomial divided by the scaling's factor
            r = again[pt][gain]
            poly = sum(
                c * TERMS[t](np.array(plant.L / plant.T), np.array(plant.zeta))
                for t, c in zip(r.terms, r.coefficients, strict=True)
            )
            divisor = {"Kp": plant.dc_gain, "Ki": plant.dc_gain * plant.T,
                       "Kd": plant.dc_gain / plant.T}[gain]  # fmt: skip
            assert r(plant) == pytest.approx(float(poly) / divisor)


def test_correlation_flags_the_identical_pair(bench_study):
    corr = bench_study.document["correlation"]
    R = np.array(corr["matrix"], dtype=float)
    assert np.allclose(R, R.T, equal_nan=True)
    # Jinfn is Mt by definition (docs/method.md §10): their correlation is exactly 1
    pairs = {(f["a"], f["b"]): f["r"] for f in corr["flagged"]}
    assert pairs[("Jinfn", "Mt")] == pytest.approx(1.0)
    assert all(abs(r) > 0.9 for r in pairs.values())


def test_cost_volume_fraction_converges_to_the_design_fraction(bench_study):
    doc = bench_study.document
    cost = doc["cost"]
    assert cost["volume_fraction"]["samples"][-1] == 20_000
    for name, by_type in cost["volume_fraction"]["fraction"].items():
        design_doc = doc["designs"][name]
        for pt, series in by_type.items():
            selected = design_doc["selected"][pt]
            assert series[-1] == pytest.approx(design_doc["volume_fraction"][pt][selected])
    assert [c["samples"] for c in cost["sampling"]] == cost["volume_fraction"]["samples"]
    assert all(c["seconds"] > 0 for c in cost["sampling"] + cost["kmeans"])


def test_prefix_fraction_matches_a_smaller_design():
    # the seeded stream is prefix-stable inside a block: the first 1000 samples of a
    # 5000-sample design are the samples of a 1000-sample design
    res = study(["G2", "G5", "G9"], samples=5000, seed=1, robustness_plants=20)
    small = design(test_bench()["G9"], 1000, 1, preset="published")
    series = res.document["cost"]["volume_fraction"]
    i = series["samples"].index(1000)
    for pt in ("complex", "real", "mixed"):
        sel = res.document["designs"]["G9"]["selected"][pt]
        assert series["fraction"]["G9"][pt][i] == pytest.approx(small.counts[pt, sel] / 1000)


def test_bad_study_input():
    with pytest.raises(ValueError, match="unknown plants"):
        study(["G1", "G42"], samples=100)
    with pytest.raises(ValueError, match="samples"):
        study(["G1"], samples=0)
    with pytest.raises(ValueError, match="pole_types"):
        study(["G1"], samples=100, pole_types=["round"])
    with pytest.raises(ValueError, match="at least one plant"):
        StudyConfig(plants=())
