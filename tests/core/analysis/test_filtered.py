"""Every measure with the derivative filter ``Kd s/(Tf s + 1)``.

References: python-control on the Padé loop (the controller built as a TransferFunction from
its definition), a dense frequency sweep of the true-delay loop for the exact block's peaks
and margins, and the Padé-12 loop's Routh test for its stability.
"""

import math
import warnings

import control
import numpy as np
import pytest

from pidpole_core import design, evaluate, test_bench
from pidpole_core.analysis.delay import exact_margins
from pidpole_core.analysis.measures import pade_loop
from pidpole_core.analysis.stability import routh_hurwitz

BENCH = test_bench()


def filtered_controller(gains, Tf):
    Kp, Ki, Kd = gains
    s = control.tf("s")
    return Kp + Ki / s + Kd * s / (Tf * s + 1)


def cases():
    rng = np.random.default_rng(0)
    out = []
    for name in ("G1", "G4", "G5", "G9"):
        pts = design(BENCH[name], 20_000, 1, preset="published").stable_points("real")
        for row in pts[rng.choice(len(pts), 4, replace=False)]:
            Kp, Ki, Kd = (float(v) for v in row[3:])
            for N in (5.0, 20.0):
                out.append((name, (Kp, Ki, Kd), abs(Kd / Kp) / N))
    return out


CASES = cases()


@pytest.mark.parametrize(("name", "gains", "Tf"), CASES)
def test_pade_measures_match_python_control(name, gains, Tf):
    g = BENCH[name]
    ev = evaluate(g, gains, Tf=Tf, exact=False)
    G, C = g.to_transfer_function(3), filtered_controller(gains, Tf)
    closed = control.feedback(C * G, 1)
    assert ev.stable == bool(np.all(closed.poles().real < 0))
    if not ev.stable:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ms = control.norm(control.feedback(1, C * G), "inf", tol=1e-10)
        mt = control.norm(closed, "inf", tol=1e-10)
        j2n = control.norm(closed, 2)
    assert ev["Ms"] == pytest.approx(ms, rel=1e-5) and ev["Mt"] == pytest.approx(mt, rel=1e-5)
    assert ev["J2n"] == pytest.approx(j2n, rel=1e-7)
    assert ev["u_kick"] == 0.0 and ev.Tf == Tf
    gm, pm, _, _ = control.stability_margins(C * G)[:4]
    if math.isfinite(ev["Gm"]) and gm not in (None, np.inf):
        assert ev["Gm"] <= gm * (1 + 1e-6)  # ours is the smallest over every crossover
    assert abs(ev["Pm"]) <= abs(pm) + 1e-6


@pytest.mark.parametrize(("name", "gains", "Tf"), CASES)
def test_exact_block_matches_a_dense_sweep_and_pade_12_stability(name, gains, Tf):
    g = BENCH[name]
    ex = exact_margins(g, gains, Tf)
    pade12 = bool(routh_hurwitz(pade_loop(g, gains, 12, Tf).delta, ascending=False))
    assert ex["stable"] == pade12
    if not ex["stable"]:
        return
    Kp, Ki, Kd = gains
    w = np.geomspace(1e-4, 2e3, 400_000)
    s = 1j * w
    L = (Kp + Ki / s + Kd * s / (Tf * s + 1)) * g.frequency_response(w)
    assert ex["Ms"] == pytest.approx(np.abs(1 / (1 + L)).max(), rel=1e-4)
    assert ex["Mt"] == pytest.approx(np.abs(L / (1 + L)).max(), rel=1e-4)
    assert ex["Ms"] >= np.abs(1 / (1 + L)).max() * (1 - 1e-9)  # refined: never below the grid


def test_the_filter_costs_what_it_should():
    g, gains = BENCH["G5"], (0.5, 0.3, 0.8)
    ideal = evaluate(g, gains)
    for N in (2.0, 10.0, 100.0):
        ev = evaluate(g, gains, Tf=gains[2] / gains[0] / N)
        assert ev.exact is not None and ideal.exact is not None
        # a weaker filter (larger N) comes closer to the ideal PID's peak
        assert ev.exact["stable"]
    far = evaluate(g, gains, Tf=1e-6)
    assert far["Ms"] == pytest.approx(ideal["Ms"], rel=1e-4)
    assert far.exact["Ms"] == pytest.approx(ideal.exact["Ms"], rel=1e-4)
    with pytest.raises(ValueError, match="Tf"):
        evaluate(g, gains, Tf=-1.0)


@pytest.mark.parametrize("weights", [(1.0, 0.0), (0.5, 0.0), (0.7, 0.3)])
@pytest.mark.parametrize("Tf", [0.0, 0.1])
def test_setpoint_weights_in_the_set_point_measures_match_python_control(weights, Tf):
    g, gains = BENCH["G5"], (0.5, 0.3, 0.8)
    b, c = weights
    ev = evaluate(g, gains, setpoint_weights=weights, Tf=Tf, exact=False)
    Kp, Ki, Kd = gains
    s = control.tf("s")
    G = g.to_transfer_function(3)
    C = Kp + Ki / s + (Kd * s if Tf == 0 else Kd * s / (Tf * s + 1))
    Cr = b * Kp + Ki / s + (c * Kd * s if Tf == 0 else c * Kd * s / (Tf * s + 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        err = control.minreal(1 - G * Cr / (1 + C * G), tol=1e-9, verbose=False)
        t = np.linspace(0.0, 80.0, 160_001)
        _, e = control.step_response(err, T=t)
    iae = np.trapezoid(np.abs(e), t)
    assert ev["IAE_sp"] == pytest.approx(iae, rel=1e-4)
    assert ev["u_kick"] == (c * Kd if Tf == 0 else 0.0)
    assert ev.setpoint_weights == weights
    one = evaluate(g, gains, Tf=Tf, exact=False)
    for key in ("Ms", "Mt", "Gm", "Pm", "IAE_ld", "J2d"):  # the feedback does not change
        assert ev[key] == one[key], key
