"""Measures of one controller against python-control, dense grids and numerical integration."""

import math
import warnings

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.integrate import trapezoid
from scipy.optimize import brentq

from pidpole_core import (
    MEASURE_KEYS,
    SOPTD,
    controller_transfer_function,
    evaluate,
    test_bench,
)

BENCH = test_bench()


def control_loop(plant, gains, order):
    """Plant (Padé delay) and controller as python-control objects (tests/core/test_interop.py
    checks them against control.pade and the hand-written transfer functions)."""
    return plant.to_transfer_function(order), controller_transfer_function(gains)


def stable_case(plant, gains, order=3):
    G, C = control_loop(plant, gains, order)
    return bool(np.all(control.feedback(C * G, 1).poles().real < -1e-6))


loops = st.tuples(
    st.sampled_from(sorted(BENCH)),
    st.floats(0.2, 1.5),  # fraction of a reference PI(D) tuning, see below
    st.floats(0.2, 1.5),
    # python-control fails on subnormal gains; tiny Kd is tested on its own below
    st.just(0.0) | st.floats(1e-6, 1.5),
    st.sampled_from([3, 5]),
)


def gains_for(plant, a, b, c):
    # scale a SIMC-like tuning so that most draws are stable but not all
    k = plant.dc_gain
    tau = 2 * plant.zeta * plant.T
    Kc = tau / (k * 2 * plant.L)
    return (a * Kc, b * Kc / min(tau, 8 * plant.L), c * Kc * plant.T / (2 * plant.zeta))


@settings(max_examples=40)
@given(loops)
def test_norms_and_margins_match_python_control(case):
    name, a, b, c, order = case
    plant = BENCH[name]
    gains = gains_for(plant, a, b, c)
    ev = evaluate(plant, gains, pade_order=order, exact=False)
    if not stable_case(plant, gains, order):
        assert not ev.stable
        return
    assert ev.stable
    G, C = control_loop(plant, gains, order)
    s = control.tf("s")
    S = control.feedback(1, C * G)
    T = control.feedback(C * G, 1)
    Sd = control.feedback(G, C)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = {
            "J2e": control.norm(control.minreal(S / s, tol=1e-12, verbose=False), 2),
            "J2d": control.norm(control.minreal(Sd / s, tol=1e-12, verbose=False), 2),
            "J2n": control.norm(T, 2),
            "Jinfe": control.norm(
                control.minreal(S / s, tol=1e-12, verbose=False), "inf", tol=1e-10
            ),
            "Jinfd": control.norm(
                control.minreal(Sd / s, tol=1e-12, verbose=False), "inf", tol=1e-10
            ),
            "Jinfn": control.norm(T, "inf", tol=1e-10),
            "Ms": control.norm(S, "inf", tol=1e-10),
        }
    for key, value in ref.items():
        if key.startswith("J2"):
            assert ev[key] == pytest.approx(value, rel=1e-7), key
        else:
            # python-control's scipy Hinf bisection can stop ~1e-6 below an attained value (seen
            # on G2, Padé 5: dense grid 2.33467111, python-control 2.33466868); ours is an
            # attained value, so it is never below theirs. The 1e-6 check is the grid test.
            assert ev[key] >= value * (1 - 1e-9), key
            assert ev[key] == pytest.approx(value, rel=1e-5), key

    # crossovers of python-control's model, found independently of both codes' polynomial
    # roots (python-control's own root step finds none when Kd ~ 1e-157): sign changes on a
    # dense grid, polished by brentq on the frequency response
    def loop(w):
        return complex(C(1j * w) * G(1j * w))

    w = np.geomspace(1e-4, 1e3, 100_001)
    Lw = C(1j * w) * G(1j * w)

    def roots(values, f):
        idx = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)
        return [brentq(f, w[i], w[i + 1], xtol=1e-15) for i in idx]

    wpc = roots(Lw.imag, lambda x: loop(x).imag)
    gms = [1 / abs(loop(x)) for x in wpc if loop(x).real < 0]
    # Gm: smallest ratio over all phase crossovers (python-control picks the one nearest 1)
    assert ev["Gm"] == pytest.approx(min(gms, default=math.inf), rel=1e-9)
    wgc = roots(np.abs(Lw) - 1, lambda x: abs(loop(x)) - 1)
    pms = [(math.degrees(np.angle(loop(x))) + 360) % 360 - 180 for x in wgc]
    k = int(np.argmin(np.abs(pms)))
    assert ev["Pm"] == pytest.approx(pms[k], abs=1e-7)
    assert ev["wgc"] == pytest.approx(wgc[k], rel=1e-9)
    # and python-control's stability_margins agrees on the phase margin
    _, pm_ctrl, *_ = control.stability_margins(C * G)
    assert ev["Pm"] == pytest.approx(pm_ctrl, abs=1e-5)


@pytest.mark.parametrize("tiny", [1e-40, 5e-308])
def test_negligible_derivative_gain_equals_none(tiny):
    plant = BENCH["G1"]
    a = evaluate(plant, (1.2, 0.25, tiny)).to_dict()
    b = evaluate(plant, (1.2, 0.25, 0.0)).to_dict()
    for key in ("Gm", "Pm", "wgc", "Ms", "Mt", "J2e", "Jinfd", "IAE_sp"):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key
    assert a["exact"]["Gm"] == pytest.approx(b["exact"]["Gm"], rel=1e-9)


@pytest.mark.parametrize("name", ["G1", "G5", "G9"])
def test_hinf_is_the_true_peak_of_a_dense_grid(name):
    plant = BENCH[name]
    gains = gains_for(plant, 0.8, 0.8, 0.8)
    ev = evaluate(plant, gains, exact=False)
    G, C = control_loop(plant, gains, 3)
    w = np.geomspace(1e-4, 1e3, 400_001)
    L = C(1j * w) * G(1j * w)
    grid = {"Ms": np.abs(1 / (1 + L)).max(), "Mt": np.abs(L / (1 + L)).max()}
    for key, peak in grid.items():
        assert ev[key] >= peak * (1 - 1e-12), key  # never below an attained value
        assert ev[key] <= peak * (1 + 1e-6), key  # and the grid comes within 1e-6 of it


@pytest.mark.parametrize("name", ["G2", "G4", "G7"])
def test_h2_norms_equal_the_integral_of_the_squared_impulse_response(name):
    plant = BENCH[name]
    gains = gains_for(plant, 0.7, 0.6, 0.5)
    ev = evaluate(plant, gains, exact=False)
    G, C = control_loop(plant, gains, 3)
    s = control.tf("s")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        systems = {
            "J2e": control.minreal(control.feedback(1, C * G) / s, tol=1e-12, verbose=False),
            "J2d": control.minreal(control.feedback(G, C) / s, tol=1e-12, verbose=False),
            "J2n": control.feedback(C * G, 1),
        }
    for key, sys in systems.items():
        num, den = sys.num[0][0], sys.den[0][0]
        t = np.linspace(0, 400, 400_001)
        _, y = signal.impulse((num, den), T=t)
        assert math.sqrt(trapezoid(y * y, t)) == pytest.approx(ev[key], rel=1e-5), key
    # ISE of the set-point error is J2e squared, computed independently by simulation
    assert ev["ISE_sp"] == pytest.approx(ev["J2e"] ** 2, rel=1e-6)
    assert ev["ISE_ld"] == pytest.approx(ev["J2d"] ** 2, rel=1e-6)


def test_control_signal_measures_follow_their_definitions():
    plant = BENCH["G5"]
    gains = (0.9, 0.45, 1.1)
    ev = evaluate(plant, gains, exact=False)
    G, C = control_loop(plant, gains, 3)
    Su = control.feedback(C, G)  # improper: C/(1+CG) = Kd s + ...
    num, den = np.polymul(Su.num[0][0], 1), np.polymul(Su.den[0][0], [1, 0])  # Su/s
    q, r = np.polydiv(num, den)  # Su/s = q + r/den: q is the Dirac weight
    assert q[-1] == pytest.approx(gains[2]) and ev["u_kick"] == gains[2]
    t = np.linspace(0, 200, 2_000_001)
    _, u = signal.impulse((r, den), T=t)  # u(t) without the Dirac part
    assert u[-1] == pytest.approx(1 / plant.dc_gain, rel=1e-4)  # u -> 1/G(0)
    assert ev["Jinfu"] == pytest.approx(np.abs(u).max(), rel=1e-5)
    j2u = math.sqrt(trapezoid((u - 1 / plant.dc_gain) ** 2, t))
    assert ev["J2u"] == pytest.approx(j2u, rel=1e-4)


def test_time_integrals_against_simulation():
    plant = BENCH["G4"]
    gains = gains_for(plant, 0.9, 0.7, 0.6)
    ev = evaluate(plant, gains, exact=False)
    G, C = control_loop(plant, gains, 3)
    t = np.linspace(0, 300, 600_001)
    _, e = control.step_response(control.feedback(1, C * G), T=t)  # e = 1 - y
    _, d = control.step_response(control.feedback(G, C), T=t)
    assert ev["IAE_sp"] == pytest.approx(trapezoid(np.abs(e), t), rel=1e-5)
    assert ev["ITAE_sp"] == pytest.approx(trapezoid(t * np.abs(e), t), rel=1e-5)
    assert ev["IAE_ld"] == pytest.approx(trapezoid(np.abs(d), t), rel=1e-5)
    assert ev["ITAE_ld"] == pytest.approx(trapezoid(t * np.abs(d), t), rel=1e-5)


def test_unstable_loop_reports_unstable_with_infinite_norms():
    ev = evaluate(BENCH["G8"], (5.0, 1.0, 2.0))
    assert ev.stable is False
    for key in (
        "J2d",
        "Jinfd",
        "J2e",
        "Jinfe",
        "J2n",
        "Jinfn",
        "Ms",
        "Mt",
        "J2u",
        "Jinfu",
        "IAE_sp",
        "ITAE_ld",
    ):
        assert ev[key] == math.inf
    assert ev["Gm"] < 1  # margins are still computed
    assert ev.exact["stable"] is False and ev.exact["Ms"] == math.inf
    doc = ev.to_dict()
    assert set(MEASURE_KEYS) <= set(doc) and doc["stable"] is False


def test_document_keys():
    doc = evaluate(BENCH["G1"], gains_for(BENCH["G1"], 0.6, 0.5, 0.5)).to_dict()
    for key in (
        "J2d",
        "Jinfd",
        "J2u",
        "Jinfu",
        "J2n",
        "Jinfn",
        "J2e",
        "Jinfe",
        "Gm",
        "Pm",
        "wgc",
        "Ms",
        "Mt",
        "u_kick",
        "IAE_sp",
        "ISE_sp",
        "ITAE_sp",
        "IAE_ld",
        "ISE_ld",
        "ITAE_ld",
        "stable",
        "exact",
    ):
        assert key in doc
    assert set(doc["exact"]) == {"stable", "Gm", "Pm", "wgc", "Ms", "Mt"}


@pytest.mark.parametrize(
    "gains, order, message",
    [((1, 2), 3, "three numbers"), ((1, float("nan"), 1), 3, "finite"), ((1, 1, 1), 0, "pade")],
)
def test_evaluate_rejects_bad_input(gains, order, message):
    with pytest.raises(ValueError, match=message):
        evaluate(BENCH["G1"], gains, pade_order=order)
    with pytest.raises(ValueError, match="dead time"):
        evaluate(SOPTD(1, 0, 1, 1), (1, 1, 1))
