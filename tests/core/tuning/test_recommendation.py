"""The recommendation rule (:mod:`pidpole_core.tuning.recommendation`) on controllers whose
measures are written down by hand, and on real designs checked against the rule as stated in
docs/method.md §20 (implementable, meets the target, smallest load IAE)."""

from __future__ import annotations

import math

import pytest

from pidpole_core import SOPTD, design, test_bench
from pidpole_core.tuning.recommendation import (
    DEFAULT_MAX_MS,
    classical_controllers,
    design_notes,
    implementable,
    recommend,
)


def _robust(kp, ki, kd, ms, iae, stable=True, pm=60.0):
    ti, td = kp / ki, kd / kp
    return {
        "Kp": kp, "Ki": ki, "Kd": kd,
        "standard": {"Kc": kp, "Ti": ti, "Td": td},
        "measures": {"IAE_ld": iae, "exact": {"stable": stable, "Ms": ms, "Pm": pm, "Gm": 3.0}},
    }  # fmt: skip


def _rule(kp, ki, kd, ms, iae, stable=True, pm=60.0):
    r = _robust(kp, ki, kd, ms, iae, stable, pm)
    return {"gains": {k: r.pop(k) for k in ("Kp", "Ki", "Kd")}, **r}


def test_the_robust_design_when_it_meets_the_target_and_is_faster():
    rec = recommend({"real": _robust(1, 0.5, 1, 1.5, 3.0)}, {"SIMC": _rule(1, 0.4, 1, 1.4, 4.0)})
    assert rec["controller"] == "robust-real" and rec["source"] == "robust"
    assert rec["meets_target"] and rec["target"]["Ms"] == DEFAULT_MAX_MS == 2.0
    assert "best classical rule: SIMC" in rec["reason"]


def test_a_classical_rule_when_the_robust_designs_miss_the_target_said_plainly():
    rec = recommend({"real": _robust(1, 0.5, 1, 2.5, 1.0)}, {"IMC": _rule(1, 0.4, 1, 1.6, 4.0)})
    assert rec["controller"] == "IMC" and rec["source"] == "classical"
    assert "classical rule is better here" in rec["reason"]
    assert "none of them meets Ms <= 2" in rec["reason"]


def test_negative_standard_form_and_true_delay_instability_are_flagged_never_chosen():
    robust = {
        "complex": _robust(-0.6, -0.07, -0.36, 1.1, 0.5),  # best numbers, negative Kc
        "mixed": _robust(1, 0.5, 1, 1.2, 0.6, stable=False),  # unstable with the true delay
        "real": _robust(1, 0.5, 1, 1.8, 5.0),
    }
    rec = recommend(robust, {})
    assert rec["controller"] == "robust-real"
    why = {f["controller"]: f["why"] for f in rec["flagged"]}
    assert "negative" in why["robust-complex"] and "true delay" in why["robust-mixed"]


def test_nothing_meets_the_target_gives_the_most_robust_and_says_so():
    rec = recommend(
        {"real": _robust(1, 0.5, 1, 2.6, 1.0)},
        {"SIMC": _rule(1, 0.5, 1, 2.2, 9.0)},
        max_ms=1.3,
    )
    assert rec["controller"] == "SIMC" and rec["meets_target"] is False
    assert rec["reason"].startswith("no controller meets Ms <= 1.3")


def test_the_phase_margin_target_counts_too():
    rec = recommend(
        {"real": _robust(1, 0.5, 1, 1.5, 1.0, pm=35.0)},
        {"AMIGO": _rule(1, 0.4, 1, 1.5, 3.0, pm=55.0)},
        min_pm=45.0,
    )
    assert rec["controller"] == "AMIGO" and rec["target"] == {"Ms": 2.0, "Pm": 45.0}


def test_no_candidate_at_all():
    rec = recommend({"real": None}, {"SIMC": _rule(1, 0.5, 1, 1.5, 1.0, stable=False)})
    assert rec["controller"] is None and "no controller" in rec["reason"]


def test_implementable_needs_positive_parameters_and_allows_a_pi():
    assert implementable({"Kc": 1, "Ti": 2, "Td": 0.5})
    assert not implementable({"Kc": 1, "Ti": -2, "Td": 0.5})
    assert not implementable({"Kc": 1, "Ti": 2, "Td": 0.0})
    assert implementable({"Kc": 1, "Ti": 2, "Td": 0.0}, pi=True)
    assert not implementable(None)


@pytest.mark.parametrize("name", ["G1", "G3", "G5", "G8"])
def test_the_design_documents_recommendation_follows_the_rule(name):
    g = test_bench()[name]
    doc = design(g, 20_000, 1, preset="published").to_dict()
    rec = doc["recommended"]
    rows = {f"robust-{pt}": r for pt, r in doc["robust"].items() if r is not None}
    rows |= doc["classical"]
    ok = {}
    for n, r in rows.items():
        ex, st = r["measures"]["exact"], r["standard"]
        kd = (r.get("gains") or r)["Kd"]
        if ex["stable"] and implementable(st, pi=kd == 0) and ex["Ms"] <= 2.0:
            ok[n] = r["measures"]["IAE_ld"]
    assert ok, name  # a classical rule meets Ms <= 2 on every bench plant
    assert rec["controller"] == min(ok, key=lambda n: ok[n]) and rec["meets_target"]
    # SIMC on G5 cancels the lag: L = e^{-s}/(2s), whose Ms is a closed form
    if rec["controller"] == "SIMC" and name == "G5":
        x = [10 ** (k / 20000) for k in range(-80000, 60001)]
        ms = max(1 / abs(1 + complex(math.cos(-v), math.sin(-v)) / (2j * v)) for v in x)
        assert rec["Ms"] == pytest.approx(ms, rel=1e-6)


def test_classical_controllers_measure_what_the_robust_designs_measure():
    g = test_bench()["G3"]
    got = classical_controllers(g)
    assert list(got) == ["SIMC", "SIMC-PI", "AMIGO", "IMC"]
    assert got["SIMC"]["gains"] == pytest.approx({"Kp": 3.5, "Ki": 0.25, "Kd": 10.0})
    assert {"stable", "Ms", "IAE_ld", "exact"} <= set(got["SIMC"]["measures"])


def test_a_lag_dominant_plant_is_noted_and_the_bench_is_not():
    heater = SOPTD.from_lags(0.6, 180.0, 15.0, L=8.0)  # a TCLab-like heater, L/T ~ 0.04
    assert any("lag-dominant" in n for n in design_notes(heater))

    # of the bench only G6 (zeta 4, T 3, L 3): lags 3 (4 +- sqrt 15), by the half rule Tf =
    # 23.62 + 0.19, Lf = 3 + 0.19, Lf/(Lf + Tf) = 0.118
    def ranged(g):
        return [n for n in design_notes(g) if "dominant plant" in n]

    noted = [n for n, g in test_bench().items() if any("lag-dominant" in r for r in ranged(g))]
    assert noted == ["G6"]
    assert "0.12 < 0.2" in ranged(test_bench()["G6"])[0]
    assert "pidpole certify" in ranged(test_bench()["G6"])[0]
    # said once, for the method and for AMIGO's rule alike (the rules' own note is not repeated)
    notes = design_notes(test_bench()["G6"])
    assert sum("normalised dead time" in n for n in notes) == 1 and "AMIGO" in ranged(
        test_bench()["G6"])[0]  # fmt: skip


def test_a_delay_dominant_plant_is_noted():
    # lags 1 and 0.1, L = 8: by the half rule Tf = 1.05, Lf = 8.05, Lf/(Lf + Tf) = 0.885
    notes = design_notes(SOPTD.from_lags(1.0, 1.0, 0.1, L=8.0))
    assert any("0.88 > 0.6" in n and "delay-dominant" in n for n in notes), notes
    assert not any("dominant plant" in n for n in design_notes(SOPTD.from_lags(1.0, 1.0, 0.1, 1.0)))
    # of the bench G7, G8, G9 (the half rule's or, for zeta < 1, the two-point fit's Lf/(Lf + Tf)
    # 0.65, 0.88, 0.67), where every robust design has a negative standard-form parameter
    delayed = [n for n, g in test_bench().items() if any("delay-dominant" in r for r in
               design_notes(g))]  # fmt: skip
    assert delayed == ["G7", "G8", "G9"]
