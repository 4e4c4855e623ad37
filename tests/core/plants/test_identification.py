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
from pidpole_core.plants.identification import identify, read_csv, simulate, step_response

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
    assert res.structure == ("underdamped" if g.zeta < 0.999 else "overdamped") or (
        abs(g.zeta - 1.0) < 1e-9  # critically damped: either structure reaches it
    )
    assert res.fit["r2"] > 0.99999 and res.warnings == []


@pytest.mark.parametrize("name", ["G1", "G5", "G9"])
@pytest.mark.parametrize("noise", [0.005, 0.02])
def test_noisy_data_recover_the_plant_within_the_reported_uncertainty(name, noise):
    g, rng = BENCH[name], np.random.default_rng(3)
    t, u = experiment(g, rng, n=800)
    y = lsim_reference(g, t, u) + rng.normal(0.0, noise * 2.0 * abs(g.dc_gain), t.size)
    res = identify(t, u, y)
    for key, true in (("L", g.L), ("T", g.T), ("zeta", g.zeta), ("K", g.K)):
        est, se = getattr(res.plant, key), res.stderr[key]
        # white noise of this size leaves every parameter determined (G9's fast lag, 0.097,
        # is the least: ~13 % at 2 % noise), and the estimate lies within 5 standard errors
        assert se < 0.2 * abs(true), (key, se)
        assert abs(est - true) < 5.0 * se + 2e-3 * abs(true), (key, est, true, se)
    assert res.fit["residual_std"] == pytest.approx(noise * 2.0 * abs(g.dc_gain), rel=0.15)


def test_the_95_percent_intervals_cover_the_true_values_in_most_repeats():
    g = BENCH["G4"]
    hits = {"K": 0, "L": 0, "T": 0, "zeta": 0}
    repeats = 40
    for seed in range(repeats):
        rng = np.random.default_rng(100 + seed)
        t, u = experiment(g, rng, n=400)
        y = lsim_reference(g, t, u, fine=100_000) + rng.normal(0.0, 0.02, t.size)
        res = identify(t, u, y)
        for key in hits:
            lo, hi = res.ci95[key]
            hits[key] += lo <= getattr(g, key) <= hi
    # nominal 95 %: 40 repeats put 80 % more than four binomial standard deviations below it
    assert all(h >= 0.8 * repeats for h in hits.values()), hits


def test_a_prbs_input_and_irregular_sampling():
    g, rng = BENCH["G7"], np.random.default_rng(4)
    t, u = experiment(g, rng, n=700, kind="prbs")
    y = lsim_reference(g, t, u, y0=1.5) + rng.normal(0.0, 0.01 * abs(g.dc_gain), t.size)
    res = identify(t, u, y)
    assert res.plant.L == pytest.approx(g.L, abs=5 * res.stderr["L"] + 1e-3)
    assert res.plant.zeta == pytest.approx(g.zeta, abs=5 * res.stderr["zeta"] + 1e-3)
    assert res.structure == "underdamped"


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
    g = SOPTD.from_lags(1.0, 2.0, 1.0, L=0.0)  # no dead time at all
    t = np.linspace(0.0, 40.0, 400)
    u = np.where(t >= 5.0, 1.0, 0.0)
    res = identify(t, u, simulate(g, t, u) + rng.normal(0, 0.002, t.size))
    assert any(w.startswith("delay at its bound") for w in res.warnings)


@pytest.mark.parametrize(
    ("t", "u", "y", "message"),
    [
        ([0, 1, 2], [0, 1, 1], [0, 0, 1], "at least 10 samples"),
        (list(range(12)), [0.0] * 12, [0.0] * 12, "u: the input is constant"),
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
    with pytest.raises(ValueError, match="column 'CV', row 3"):
        read_csv(str(path), time="time", input="CV", output="PV")
    with pytest.raises(ValueError, match="no column 't'; the header has time, CV, PV"):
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
        ([5.0, 1.0], [1.0, 2.0, 1.0], "slower than every lag"),
        ([1.0], np.polymul([1.0, 0.2, 1.0], [10.0, 1.0]), "not dominant"),
    ],
)
def test_half_rule_refuses_what_it_does_not_cover(num, den, message):
    with pytest.raises(ValueError, match=message):
        half_rule((num, den))
