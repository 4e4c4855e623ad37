"""Classical tunings: hand-computed values from the published formulas and the closed-form
margins of the SIMC loop."""

import math
from dataclasses import replace

import numpy as np
import pytest

from pidpole_core import exact_margins, test_bench
from pidpole_core.tuning.baselines import _step, amigo, baseline_gains, foptd_model, imc, simc

BENCH = test_bench()


def test_simc_amigo_imc_by_hand_on_G3():
    # G3 = e^{-2s}/((1+10s)(1+4s)): k = 1, tau1 = 10, tau2 = 4, theta = 2
    g = BENCH["G3"]
    # SIMC, tau_c = theta: Kc = 10/(1*4), tauI = min(10, 16), tauD = 4, series -> parallel
    np.testing.assert_allclose(simc(g), (2.5 * 1.4, 2.5 / 10, 2.5 * 4), rtol=1e-12)
    # half rule: Tf = 10 + 2, Lf = 2 + 2
    assert foptd_model(g) == pytest.approx((1.0, 12.0, 4.0))
    # AMIGO: Kc = 0.2 + 0.45*12/4, Ti = 4 (1.6 + 9.6)/(4 + 1.2), Td = 0.5*4*12/(1.2 + 12)
    kc, ti, td = 0.2 + 0.45 * 3, 4 * 11.2 / 5.2, 24 / 13.2
    np.testing.assert_allclose(amigo(g), (kc, kc / ti, kc * td), rtol=1e-12)
    # IMC (Rivera et al.): lam = max(0.8*4, 0.2*12), Kc = (24 + 4)/(2 (lam + 4))
    kc = 28 / (2 * (3.2 + 4))
    np.testing.assert_allclose(imc(g), (kc, kc / 14, kc * 48 / 28), rtol=1e-12)


@pytest.mark.parametrize("name", ["G1", "G2", "G4", "G5"])
def test_simc_loop_margins_have_closed_forms(name):
    # with tauI uncapped SIMC cancels the lag: L(s) = e^{-theta s}/(2 theta s), so
    # Gm = pi, Pm = 90 deg - 0.5 rad, wgc = 1/(2 theta) (Skogestad 2003: Gm 3.14, Pm 61.4)
    g = BENCH[name]
    tau_i = simc(g)[0] / simc(g)[1]
    assert tau_i < 8 * g.L  # the cap 4 (tau_c + theta) is inactive
    ex = exact_margins(g, simc(g))
    assert ex["stable"]
    assert ex["Gm"] == pytest.approx(math.pi, rel=1e-9)
    assert ex["Pm"] == pytest.approx(90 - math.degrees(0.5), abs=1e-7)
    assert ex["wgc"] == pytest.approx(1 / (2 * g.L), rel=1e-9)
    x = np.geomspace(1e-4, 1e3, 2_000_001)  # x = w theta
    ms = np.max(np.abs(1 / (1 + np.exp(-1j * x) / (2j * x))))
    assert ex["Ms"] == pytest.approx(ms, rel=1e-6)


@pytest.mark.parametrize("name", ["G1", "G4", "G7"])
def test_two_point_fit_for_underdamped_plants(name):
    g = BENCH[name]
    assert g.zeta < 1
    k, Tf, Lf = foptd_model(g)
    assert k == pytest.approx(g.dc_gain)

    def first_order(t):
        return 1 - math.exp(-(t - (Lf - g.L)) / Tf) if t > Lf - g.L else 0.0

    # the fit passes through the plant's step response at 28.3 % and 63.2 %
    from scipy.optimize import brentq

    for level in (1 - math.exp(-1 / 3), 1 - math.exp(-1)):
        t = brentq(lambda s, lv=level: _step(g, s) - lv, 1e-12, 20 * g.T)
        assert first_order(t) == pytest.approx(level, abs=1e-9)


def test_every_baseline_stabilises_every_bench_plant():
    for name, g in BENCH.items():
        for rule, gains in baseline_gains(g).items():
            assert exact_margins(g, gains)["stable"], (name, rule)


# --- the rules as their authors publish them (issue 24, part 2) -------------------------------
#: Skogestad's Example E4, (-0.3s+1)(0.08s+1)/((2s+1)(s+1)(0.4s+1)(0.2s+1)(0.05s+1)^3), factored
E4_LAGS, E4_ZEROS = [2.0, 1.0, 0.4, 0.2, 0.05, 0.05, 0.05], [-0.3, 0.08]


def test_simc_in_skogestads_series_form_on_his_example_e4():
    from pidpole_core.plants.halfrule import half_rule_of_lags
    from pidpole_core.tuning.baselines import simc_settings

    r = half_rule_of_lags(1.0, E4_LAGS, E4_ZEROS)
    s = simc_settings(r.plant)
    # Skogestad (2003), E4 PID: Kc = tau1/(k 2 theta) = 2/1.54 = 1.30, tauI = 2, tauD = 1.2
    assert s["form"] == "series"
    assert s["Kc"] == pytest.approx(2 / 1.54) and round(s["Kc"], 2) == 1.30
    assert s["tauI"] == pytest.approx(2.0) and s["tauD"] == pytest.approx(1.2)
    # the parallel gains are the series controller multiplied out
    kc, ti, td = 2 / 1.54, 2.0, 1.2
    np.testing.assert_allclose(simc(r.plant), (kc * (1 + td / ti), kc / ti, kc * td), rtol=1e-9)
    # tau_c is the tuning knob: tau_c = 2 theta halves Kc... (Kc = tau1/(k (tau_c + theta)))
    slow = simc_settings(r.plant, tau_c=2 * 0.77)
    assert slow["Kc"] == pytest.approx(2 / (3 * 0.77)) and slow["tau_c"] == pytest.approx(1.54)


def test_the_underdamped_simc_has_no_series_form_and_says_ideal():
    from pidpole_core.implement.forms import series_form
    from pidpole_core.tuning.baselines import simc_settings

    g = BENCH["G4"]
    assert g.zeta < 1
    s = simc_settings(g)
    assert s["form"] == "ideal"
    # 4 tauD = 2 tau0/zeta > tauI = 2 zeta tau0: complex zeros
    assert series_form(*simc(g)) is None


def test_half_rule_gives_skogestads_first_order_model_of_e4_and_simc_pi_uses_it():
    from pidpole_core.plants.halfrule import half_rule_of_lags
    from pidpole_core.tuning.baselines import simc_pi

    r = half_rule_of_lags(1.0, E4_LAGS, E4_ZEROS)
    # first order by the half rule: tau1 = 2 + 1/2, theta = 0.3 + 1/2 + 0.4 + 0.12 + 3 (0.05)
    assert r.foptd == pytest.approx((1.0, 2.5, 1.47))
    assert r.to_dict()["foptd"] == pytest.approx({"dc_gain": 1.0, "T": 2.5, "L": 1.47})
    # SIMC PI (Skogestad 2003, tau_c = theta): Kc = 2.5/(2 1.47) = 0.85, tauI = min(2.5, 11.76)
    kp, ki, kd = simc_pi(r.plant, foptd=r.foptd)
    assert kp == pytest.approx(2.5 / 2.94) and ki == pytest.approx(2.5 / 2.94 / 2.5) and kd == 0
    # the reduced SOPTD carries the first-order model, so the rule takes it by itself
    assert r.plant.foptd == r.foptd and simc_pi(r.plant) == (kp, ki, kd)
    # the same rule on the bare SOPTD applies the half rule twice (Tf 2.6, Lf 1.37)
    twice = simc_pi(replace(r.plant, foptd=None))
    assert twice[0] == pytest.approx(2.6 / 2.74)


def test_amigo_and_imc_use_the_original_plants_first_order_model():
    from pidpole_core.plants.halfrule import half_rule_of_lags

    r = half_rule_of_lags(1.0, E4_LAGS, E4_ZEROS)
    k, Tf, Lf = 1.0, 2.5, 1.47
    kc = 0.2 + 0.45 * Tf / Lf
    ti, td = Lf * (0.4 * Lf + 0.8 * Tf) / (Lf + 0.1 * Tf), 0.5 * Lf * Tf / (0.3 * Lf + Tf)
    np.testing.assert_allclose(amigo(r.plant, foptd=r.foptd), (kc, kc / ti, kc * td), rtol=1e-12)
    lam = max(0.8 * Lf, 0.2 * Tf)
    kc = (2 * Tf + Lf) / (2 * k * (lam + Lf))
    expect = (kc, kc / (Tf + Lf / 2), kc * Tf * Lf / (2 * Tf + Lf))
    np.testing.assert_allclose(imc(r.plant, foptd=r.foptd), expect, rtol=1e-12)
    # reducing the bare SOPTD again moves AMIGO's Kc by several per cent
    assert abs(amigo(replace(r.plant, foptd=None))[0] / amigo(r.plant, foptd=r.foptd)[0] - 1) > 0.03
    assert amigo(r.plant) == amigo(r.plant, foptd=r.foptd)  # the plant carries it
    gains = baseline_gains(r.plant, foptd=r.foptd)
    assert gains["AMIGO"] == pytest.approx(amigo(r.plant, foptd=r.foptd))


def test_the_notes_say_which_model_and_where_a_rule_is_outside_its_range():
    from pidpole_core import SOPTD
    from pidpole_core.tuning.baselines import baseline_notes, normalised_dead_time

    lag_dominant = SOPTD.from_lags(1.0, 100.0, 1.0, L=1.0)
    # Tf = 100.5, Lf = 1.5: tau = 1.5/102
    assert normalised_dead_time(lag_dominant) == pytest.approx(1.5 / 102)
    assert any("lag-dominant" in n for n in baseline_notes(lag_dominant))
    assert baseline_notes(BENCH["G3"]) == []  # G3: tau = 4/16, monotone
    assert any("28.3 %" in n for n in baseline_notes(BENCH["G4"]))
    with_model = baseline_notes(BENCH["G3"], foptd=(1.0, 12.0, 4.0))
    assert any("original plant" in n for n in with_model)


def test_simc_pi_by_hand_on_g3_and_every_rule_on_the_bench_is_stabilising():
    from pidpole_core.tuning.baselines import simc_pi

    # G3: half rule Tf = 12, Lf = 4: Kc = 12/(1 (4 + 4)), tauI = min(12, 32)
    np.testing.assert_allclose(simc_pi(BENCH["G3"]), (1.5, 1.5 / 12, 0.0), rtol=1e-12)
    for name, g in BENCH.items():
        assert exact_margins(g, simc_pi(g))["stable"], name


def test_bad_tau_c_and_bad_first_order_models_are_refused():
    from pidpole_core.tuning.baselines import simc_pi

    with pytest.raises(ValueError, match="tau_c"):
        simc(BENCH["G3"], tau_c=-1.0)
    with pytest.raises(ValueError, match="Tf > 0"):
        simc_pi(BENCH["G3"], foptd=(1.0, 0.0, 1.0))
