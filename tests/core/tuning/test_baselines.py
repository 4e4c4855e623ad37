"""Classical tunings: hand-computed values from the published formulas and the closed-form
margins of the SIMC loop."""

import math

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
