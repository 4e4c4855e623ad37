"""Identification from logged data, and model reduction by the half rule.

References: an independent simulator (``scipy.signal.lsim`` of the delay-free plant on a fine
uniform grid, the delay applied as an exact time shift of the held input; never the
identification's own simulation), the plants' known parameters, and the half-rule examples of
Skogestad, J. Process Control 13 (2003) 291-309 (Examples E1 and E4).
"""

import math

import numpy as np
import pytest
from scipy import signal

from pidpole_core import SOPTD, design, evaluate, test_bench
from pidpole_core.plants.halfrule import half_rule
from pidpole_core.plants.identification import (
    StepNotLogged,
    identify,
    read_csv,
    simulate,
    step_response,
)

BENCH = test_bench()


def lsim_reference(g: SOPTD, t, u, y0=0.0, fine=400_000):
    """The plant's output at ``t`` by scipy's lsim on a fine grid (true delay as a shift)."""
    t, u = np.asarray(t, float), np.asarray(u, float)
    tf = np.linspace(t[0], t[-1], fine)
    k = np.searchsorted(t, tf - g.L, side="right") - 1
    uf = np.where(tf - g.L < t[0], u[0], u[np.clip(k, 0, None)])
    sys = signal.lti([g.K], [1.0, 2.0 * g.zeta / g.T, 1.0 / g.T**2])
    _, yf, _ = signal.lsim(sys, uf - u[0], tf, interp=False)
    return y0 + np.interp(t, tf, yf)


def experiment(g: SOPTD, rng, n=600, irregular=True, kind="steps"):
    span = 30.0 * (g.L + g.T * max(g.zeta, 1.0 / g.zeta))
    if irregular:
        t = np.sort(np.concatenate([[0.0], rng.uniform(0.0, span, n - 1)]))
    else:
        t = np.linspace(0.0, span, n)
    if kind == "steps":  # offset, a positive then a negative step
        u = 3.0 + np.where(t >= 0.05 * span, 2.0, 0.0) - np.where(t >= 0.55 * span, 3.0, 0.0)
    else:  # a PRBS-like input: random levels held for random times
        switches = np.sort(rng.uniform(0.02 * span, span, 12))
        levels = rng.choice([-1.0, 1.0], switches.size + 1)
        u = 1.0 + levels[np.searchsorted(switches, t, side="right")]
    return t, u


@pytest.mark.parametrize("name", sorted(BENCH))
def test_the_simulation_matches_an_independent_simulator(name):
    g, rng = BENCH[name], np.random.default_rng(1)
    for kind in ("steps", "prbs"):
        t, u = experiment(g, rng, kind=kind)
        fine = 400_000
        ours, ref = simulate(g, t, u, y0=-4.0), lsim_reference(g, t, u, y0=-4.0, fine=fine)
        # the reference's own error: its grid rounds each switch of the held input by up to
        # one step h, an output error of at most h |du| max|dy/dt| per switch
        h = (t[-1] - t[0]) / (fine - 1)
        slope = np.max(np.abs(np.diff(ref) / np.diff(t)))
        switches = np.abs(np.diff(u))
        bound = 2.0 * h * slope * switches.sum() / switches.max() + 1e-9
        assert np.max(np.abs(ours - ref)) <= bound, (name, kind)


def test_step_response_reaches_the_dc_gain_after_the_delay():
    g = SOPTD.from_lags(2.5, 4.0, 1.0, L=3.0)
    t = np.linspace(0.0, 200.0, 2001)
    s = step_response(g, t)
    assert np.all(s[t < g.L] == 0.0) and np.all(np.abs(s[t <= g.L]) < 1e-12)
    assert s[-1] == pytest.approx(g.dc_gain, rel=1e-12)


def truth(g: SOPTD) -> tuple[str, dict[str, float]]:
    """The structure and the parameters of ``g`` as identify() reports them."""
    if g.zeta >= 1.0:
        root = math.sqrt(g.zeta**2 - 1.0)
        lags = {"tau1": g.T * (g.zeta + root), "tau2": g.T / (g.zeta + root)}
        return "overdamped", {"dc_gain": g.dc_gain, "L": g.L, **lags}
    return "underdamped", {"dc_gain": g.dc_gain, "L": g.L, "T": g.T, "zeta": g.zeta}


@pytest.mark.parametrize("name", sorted(BENCH))
def test_noise_free_data_give_the_plant_back(name):
    g, rng = BENCH[name], np.random.default_rng(2)
    t, u = experiment(g, rng)
    y = lsim_reference(g, t, u, y0=7.0)
    res = identify(t, u, y)
    p = res.plant
    # the reference simulator's error (<= 2e-4 of the range) bounds what can be recovered
    assert p.dc_gain == pytest.approx(g.dc_gain, rel=2e-3)
    assert p.L == pytest.approx(g.L, rel=2e-3, abs=2e-3 * g.T)
    assert p.T == pytest.approx(g.T, rel=5e-3)
    assert p.zeta == pytest.approx(g.zeta, rel=5e-3)
    assert res.offsets["y0"] == pytest.approx(7.0, abs=1e-3 * abs(g.dc_gain) * 5)
    assert res.structure == truth(g)[0] or (
        abs(g.zeta - 1.0) < 1e-9  # critically damped: either structure reaches it
    )
    assert res.fit["r2"] > 0.99999
    # a double pole or a fast lag beside the delay leaves two parameters correlated: that is
    # said, and nothing else
    assert all("trade off" in w for w in res.warnings), res.warnings


@pytest.mark.parametrize("name", ["G1", "G5", "G9"])
@pytest.mark.parametrize("noise", [0.005, 0.02])
def test_noisy_data_recover_the_plant_within_the_reported_uncertainty(name, noise):
    g, rng = BENCH[name], np.random.default_rng(3)
    t, u = experiment(g, rng, n=800)
    y = lsim_reference(g, t, u) + rng.normal(0.0, noise * 2.0 * abs(g.dc_gain), t.size)
    structure, true = truth(g)
    if abs(g.zeta - 1.0) < 1e-9:  # a double pole: the pair is the underdamped family's limit
        structure, true = "underdamped", {"dc_gain": g.dc_gain, "L": g.L, "T": g.T, "zeta": 1.0}
    res = identify(t, u, y, structure=structure)
    for key, value in true.items():
        est, se = res.parameters[key], res.stderr[key]
        # white noise of this size leaves every parameter determined (G9's fast lag, 0.099,
        # is the least: ~32 % at 2 % noise, as it trades off against the delay), and the
        # estimate lies within 5 standard errors
        assert se < 0.4 * abs(value), (key, se)
        assert abs(est - value) < 5.0 * se + 2e-3 * abs(value), (key, est, value, se)
    assert res.fit["residual_std"] == pytest.approx(noise * 2.0 * abs(g.dc_gain), rel=0.15)


def test_the_95_percent_intervals_cover_the_true_values_in_most_repeats():
    g = BENCH["G4"]
    structure, true = truth(g)
    hits = dict.fromkeys(true, 0)
    repeats = 40
    for seed in range(repeats):
        rng = np.random.default_rng(100 + seed)
        t, u = experiment(g, rng, n=400)
        y = lsim_reference(g, t, u, fine=100_000) + rng.normal(0.0, 0.02, t.size)
        res = identify(t, u, y, structure=structure)
        for key, value in true.items():
            lo, hi = res.ci95[key]
            hits[key] += lo <= value <= hi
    # nominal 95 %: 40 repeats put 80 % more than four binomial standard deviations below it
    assert all(h >= 0.8 * repeats for h in hits.values()), hits


def test_log_intervals_keep_their_sign_and_the_covariance_is_the_errors():
    # a poorly excited record: wide intervals, never through zero or negative
    g = SOPTD.from_lags(-3.0, 5.0, 0.5, L=1.5)
    t = np.linspace(0.0, 12.0, 120)
    u = np.where(t >= 1.0, 1.0, 0.0)
    rng = np.random.default_rng(11)
    res = identify(t, u, simulate(g, t, u) + rng.normal(0.0, 0.1, t.size), structure="overdamped")
    lo, hi = res.ci95["dc_gain"]
    assert lo < hi < 0  # a negative gain stays negative
    for key in ("L", "tau1", "tau2"):
        lo, hi = res.ci95[key]
        assert 0 < lo < res.parameters[key] < hi, key
    cov = res.covariance
    assert cov["parameters"] == ["dc_gain", "L", "tau1", "tau2", "y0"][: len(cov["matrix"])]
    m = np.array(cov["matrix"])
    assert np.allclose(m, m.T) and np.all(np.linalg.eigvalsh(m) > -1e-12 * np.abs(m).max())
    for i, key in enumerate(cov["parameters"]):
        if key in res.stderr:
            assert math.sqrt(m[i, i]) == pytest.approx(res.stderr[key], rel=1e-9)


def test_a_prbs_input_and_irregular_sampling():
    g, rng = BENCH["G7"], np.random.default_rng(4)
    t, u = experiment(g, rng, n=700, kind="prbs")
    y = lsim_reference(g, t, u, y0=1.5) + rng.normal(0.0, 0.01 * abs(g.dc_gain), t.size)
    res = identify(t, u, y)
    assert res.structure == "underdamped"
    assert res.parameters["L"] == pytest.approx(g.L, abs=5 * res.stderr["L"] + 1e-3)
    assert res.parameters["zeta"] == pytest.approx(g.zeta, abs=5 * res.stderr["zeta"] + 1e-3)


def foptd_reference(K, tau, L, t, u, fine=400_000):
    """An FOPTD plant's output by scipy's lsim (the delay as an exact shift)."""
    tf = np.linspace(t[0], t[-1], fine)
    k = np.searchsorted(t, tf - L, side="right") - 1
    uf = np.where(tf - L < t[0], u[0], u[np.clip(k, 0, None)])
    _, yf, _ = signal.lsim(signal.lti([K], [tau, 1.0]), uf - u[0], tf, interp=False)
    return np.interp(t, tf, yf)


def test_the_criterion_picks_one_lag_for_a_first_order_plant():
    rng = np.random.default_rng(8)
    t = np.linspace(0.0, 60.0, 600)
    u = np.where(t >= 5.0, 2.0, 0.0)
    y = foptd_reference(1.5, 8.0, 2.0, t, u) + rng.normal(0.0, 0.01, t.size)
    res = identify(t, u, y)
    assert res.structure == "foptd" and res.delay_estimated
    for key, value in (("dc_gain", 1.5), ("L", 2.0), ("tau1", 8.0)):
        assert abs(res.parameters[key] - value) < 5 * res.stderr[key] + 1e-3, key
    chosen = [c for c in res.candidates if c["chosen"]]
    assert len(res.candidates) == 6 and len(chosen) == 1
    assert chosen[0]["bic"] == min(c["bic"] for c in res.candidates)
    # the plant the designs take is an SOPTD whose second lag is negligible
    assert res.plant.dc_gain == pytest.approx(res.dc_gain) and res.plant.L == res.parameters["L"]


def test_a_delay_the_data_cannot_tell_from_zero_is_exactly_zero():
    g = SOPTD.from_lags(1.0, 2.0, 1.0, L=0.0)  # no dead time at all
    t = np.linspace(0.0, 40.0, 400)
    u = np.where(t >= 5.0, 1.0, 0.0)
    rng = np.random.default_rng(6)
    res = identify(t, u, simulate(g, t, u) + rng.normal(0, 0.002, t.size))
    assert res.parameters["L"] == 0.0 and res.plant.L == 0.0 and not res.delay_estimated
    assert res.stderr["L"] is None and res.ci95["L"][0] == 0.0 and res.ci95["L"][1] > 0.0
    assert next(w for w in res.warnings if "delay" in w).startswith("no delay")
    assert not any("%" in w and "L" in w for w in res.warnings)  # no percentages of zero
    assert "L" not in res.covariance["parameters"]


def test_a_step_that_was_not_logged_is_said_and_fitted_from_the_input_before():
    g = SOPTD.from_lags(0.8, 30.0, 5.0, L=2.0)
    t = np.arange(0.0, 300.0, 1.0)
    u = np.full(t.size, 50.0)  # the heater at 50 % from the first row on
    y_full = simulate(g, np.r_[-1.0, t], np.r_[0.0, u], y0=21.0)[1:]  # the step at t = 0
    with pytest.raises(StepNotLogged, match="the input is 50 from the first row on"):
        identify(t, u, y_full)
    res = identify(t, u, y_full, initial_input=0.0, structure="overdamped")
    assert res.dc_gain == pytest.approx(0.8, rel=1e-3)
    assert res.parameters["L"] == pytest.approx(2.0, abs=0.05)
    assert res.offsets["u0"] == 0.0 and res.offsets["y0"] == pytest.approx(21.0, abs=1e-3)


def test_a_higher_order_plant_is_fitted_at_least_as_well_as_by_the_half_rule():
    lags = (1.0, 0.2, 0.04, 0.008)
    den = np.poly([-1.0 / tau for tau in lags]) * np.prod(lags)  # prod (tau s + 1)
    t = np.linspace(0.0, 10.0, 2001)
    u = np.where(t >= 0.5, 1.0, 0.0)
    _, y, _ = signal.lsim(signal.lti([1.0], den), u, t)
    fitted = identify(t, u, y).plant
    reduced = half_rule(([1.0], den)).plant
    rms_fit = np.sqrt(np.mean((simulate(fitted, t, u) - y) ** 2))
    rms_half = np.sqrt(np.mean((simulate(reduced, t, u) - y) ** 2))
    assert rms_fit <= rms_half


def test_identify_then_design_then_evaluate():
    g, rng = BENCH["G2"], np.random.default_rng(5)
    t, u = experiment(g, rng)
    y = lsim_reference(g, t, u) + rng.normal(0.0, 0.005, t.size)
    model = identify(t, u, y).plant
    robust = design(model, 50_000, 1, preset="published").robust["real"]
    assert robust is not None
    ev = evaluate(g, (robust["Kp"], robust["Ki"], robust["Kd"]))  # on the true plant
    assert ev.stable and ev.exact["stable"]


def test_warnings():
    g = BENCH["G8"]  # L = 10: a record that ends early has not settled
    t = np.linspace(0.0, 14.0, 300)
    u = np.where(t >= 1.0, 1.0, 0.0)
    rng = np.random.default_rng(6)
    res = identify(t, u, simulate(g, t, u) + rng.normal(0, 0.01, t.size))
    assert any(w.startswith("response not settled") for w in res.warnings)


def test_parameters_that_trade_off_are_named_with_their_correlation():
    # a lag of a tenth of the delay beside it: the data tell L + tau2 better than either
    g = SOPTD.from_lags(1.0, 10.0, 0.2, L=2.0)
    t = np.linspace(0.0, 80.0, 400)
    u = np.where(t >= 5.0, 1.0, 0.0)
    rng = np.random.default_rng(12)
    res = identify(t, u, simulate(g, t, u) + rng.normal(0, 0.01, t.size), structure="overdamped")
    trade = [w for w in res.warnings if "trade off" in w]
    assert trade and trade[0].startswith("L and tau2 trade off (correlation -0.9")


@pytest.mark.parametrize(
    ("t", "u", "y", "message"),
    [
        ([0, 1, 2], [0, 1, 1], [0, 0, 1], "at least 10 samples"),
        (list(range(12)), [0.0] * 12, [0.0] * 12, "u: the input is 0 from the first row on"),
        (list(range(12)), [0, 1] * 6, [0.0] * 11 + [math.nan], "y: row 12"),
        ([0, 1, 2, 2, *range(4, 12)], [0, 1] * 6, [0.0] * 12, "t: time must increase, row 4"),
        (list(range(12)), [0, 1] * 6, [0.0] * 11, "one length"),
    ],
)
def test_bad_data_gets_a_clear_error(t, u, y, message):
    with pytest.raises(ValueError, match=message):
        identify(t, u, y)


def test_csv_columns_are_named_in_errors(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("time,CV,PV\n0,1,2\n1,x,3\n", encoding="utf-8")
    with pytest.raises(ValueError, match="CV, line 3: 'x' is not a finite number"):
        read_csv(str(path), time="time", input="CV", output="PV")
    with pytest.raises(ValueError, match="'t' is not a column; the header has 'time', 'CV'"):
        read_csv(str(path))


def test_half_rule_reproduces_skogestads_examples():
    # Example E1: 1/((s+1)(0.2s+1)(0.04s+1)(0.008s+1)) -> tau1 = 1, tau2 = 0.22, theta = 0.028
    lags = (1.0, 0.2, 0.04, 0.008)
    den = np.poly([-1.0 / tau for tau in lags]) * np.prod(lags)
    e1 = half_rule(([1.0], den))
    assert e1.lags == pytest.approx([1.0, 0.22]) and e1.delay == pytest.approx(0.028)
    # Example E4: (-0.3s+1)(0.08s+1)/((2s+1)(s+1)(0.4s+1)(0.2s+1)(0.05s+1)^3)
    # -> tau1 = 2, tau2 = 1.2, theta = 0.77 (the zero 0.08 cancels against 0.2)
    num = np.polymul([-0.3, 1.0], [0.08, 1.0])
    den = np.array([1.0])
    for tau in (2.0, 1.0, 0.4, 0.2, 0.05, 0.05, 0.05):
        den = np.polymul(den, [tau, 1.0])
    e4 = half_rule((num, den))
    assert e4.lags == pytest.approx([2.0, 1.2], rel=1e-6) and e4.delay == pytest.approx(0.77)
    assert e4.plant.dc_gain == pytest.approx(1.0)


def test_half_rule_takes_python_control_and_keeps_a_dominant_complex_pair():
    import control

    pair = control.tf([2.0], [1.0, 0.6, 1.0])  # zeta 0.3, w 1
    g = SOPTD.from_transfer_function(pair * control.tf([1.0], [0.1, 1.0]), delay=0.5)
    assert g.zeta == pytest.approx(0.3) and g.T == pytest.approx(1.0)
    assert g.dc_gain == pytest.approx(2.0) and g.L == pytest.approx(0.6)


@pytest.mark.parametrize(
    ("num", "den", "message"),
    [
        ([1.0], [1.0, 1.0, 0.0], "integrator"),
        ([1.0], [1.0, -1.0, 2.0], "stable"),
        ([1.0, 1.0, 1.0, 1.0], [1.0, 2.0, 1.0], "improper"),
        ([1.0], [1.0, 1.0], "two lags"),
        # (5s+1)/(s+1)^2: rule T1 takes one lag with the slow zero, one lag is left
        ([5.0, 1.0], [1.0, 2.0, 1.0], "two lags"),
        ([1.0, 0.0], [1.0, 2.0, 1.0], "zero at s = 0"),
        ([1.0], np.polymul([1.0, 0.2, 1.0], [10.0, 1.0]), "not dominant"),
    ],
)
def test_half_rule_refuses_what_it_does_not_cover(num, den, message):
    with pytest.raises(ValueError, match=message):
        half_rule((num, den))
