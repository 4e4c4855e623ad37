"""Time responses: final values, the open-loop window before feedback acts, convergence,
agreement with high-order Padé models, pole-zero maps."""

import control
import numpy as np
import pytest

from pidpole_core import loop_transfer_function, test_bench
from pidpole_core.analysis.timeresp import pade_invariance, pole_zero_map, responses

BENCH = test_bench()
CASES = {"G1": (1.2, 0.5, 4.5), "G5": (0.9, 0.45, 1.1), "G9": (0.5, 0.34, 0.34)}


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("model", [None, 3, 9])
def test_responses_reach_their_final_values(name, model):
    g, gains = BENCH[name], CASES[name]
    r = responses(g, gains, pade_order=model, t_end=400.0)
    assert r.setpoint_y[-1] == pytest.approx(1.0, abs=1e-6)
    assert r.setpoint_u[-1] == pytest.approx(1.0 / g.dc_gain, rel=1e-6)
    assert r.disturbance_y[-1] == pytest.approx(0.0, abs=1e-6)
    assert r.disturbance_u[-1] == pytest.approx(-1.0, abs=1e-6)


@pytest.mark.parametrize("name", sorted(CASES))
def test_exact_responses_before_the_loop_closes(name):
    # for t < 2L the controller output has not reached the plant output twice: y is the
    # delay-free plant's response, delayed by L, to the open-loop controller signal
    g, (Kp, Ki, Kd) = BENCH[name], CASES[name]
    r = responses(g, (Kp, Ki, Kd), t_end=1.9 * g.L, steps_per_delay=400)
    G0 = g.to_transfer_function()  # the delay-free part
    t = r.t
    inside = (t >= g.L) & (t < 1.9 * g.L)
    tau = t[inside] - g.L
    # load step: y = G0 step
    _, step = control.step_response(G0, T=tau)
    np.testing.assert_allclose(r.disturbance_y[inside], step, atol=1e-9)
    assert np.all(r.disturbance_y[t < g.L] == 0)
    # set-point step: before t = L the error is 1, so u = Kd delta + Kp + Ki t
    _, ramp = control.forced_response(G0, T=tau, U=Kp + Ki * tau)
    _, kick = control.impulse_response(G0, T=tau)
    np.testing.assert_allclose(r.setpoint_y[inside], ramp + Kd * kick, atol=1e-7)
    np.testing.assert_allclose(r.setpoint_u[t < g.L], Kp + Ki * t[t < g.L], rtol=1e-9)


def test_exact_simulation_converges_at_second_order():
    g, gains = BENCH["G1"], CASES["G1"]
    ref = responses(g, gains, t_end=40, steps_per_delay=1600)
    errors = []
    for m in (100, 200, 400):
        r = responses(g, gains, t_end=40, steps_per_delay=m)
        errors.append(np.abs(r.setpoint_y - ref.setpoint_y[:: 1600 // m]).max())
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5
    assert errors[1] < 1e-6


@pytest.mark.parametrize("name", sorted(CASES))
def test_high_order_pade_responses_approach_the_exact_delay(name):
    g, gains = BENCH[name], CASES[name]
    t_end = 60.0
    exact = responses(g, gains, t_end=t_end)
    errs = []
    peak = np.abs(exact.disturbance_y).max()
    for order in (3, 6, 12, 24):
        p = responses(g, gains, pade_order=order, t_end=t_end)
        errs.append(np.abs(p.disturbance_y - exact.disturbance_y).max() / peak)
    # Padé models of a delayed step ring at the switch, so the sup error falls only like
    # ~r^-1.7 (G9: 9.3 %, 3.4 %, 1.0 %, 0.27 % at r = 3, 6, 12, 24)
    assert errs[0] > errs[1] > errs[2] > errs[3]
    assert errs[2] < 1.5e-2 and errs[3] < 5e-3
    # without the derivative kick the set-point response converges the same way; with it the
    # Padé model passes the delayed Dirac through its feedthrough, which no order removes
    pi = (gains[0], gains[1], 0.0)
    ex_pi = responses(g, pi, t_end=t_end)
    p_pi = responses(g, pi, pade_order=12, t_end=t_end)
    assert np.abs(p_pi.setpoint_y - ex_pi.setpoint_y).max() < 5e-3


@pytest.mark.parametrize("order", range(1, 11))
def test_pole_zero_map_matches_python_control(order):
    g, (Kp, Ki, Kd) = BENCH["G4"], (0.3, 0.3, 0.9)
    closed = control.feedback(loop_transfer_function(g, (Kp, Ki, Kd), order), 1)
    maps = pole_zero_map(g, (Kp, Ki, Kd), [order])[order]
    np.testing.assert_allclose(
        np.sort_complex(maps["poles"]), np.sort_complex(closed.poles()), rtol=1e-6, atol=1e-9
    )
    np.testing.assert_allclose(
        np.sort_complex(maps["zeros"]), np.sort_complex(closed.zeros()), rtol=1e-6, atol=1e-9
    )


def test_pade_invariance_study():
    g, gains = BENCH["G5"], CASES["G5"]
    study = pade_invariance(g, gains, t_end=50.0)
    assert study["orders"] == [3, 5, 7, 9]
    assert set(study["responses"]) == {3, 5, 7, 9, "exact"}
    for order, m in study["measures"].items():
        assert m["stable"] and {"J2d", "Jinfd", "Gm", "Pm", "wgc"} <= set(m), order
    # gain crossovers do not depend on the Padé order (all-pass)
    assert len({round(m["wgc"], 9) for m in study["measures"].values()}) == 1


def test_a_pure_integral_controller_with_limits_has_finite_responses():
    # its default tracking time (Ti = Kp / Ki = 0) is a step of the grid, as the exported
    # controller's is its sample time: finite responses, the limits held
    r = responses(BENCH["G5"], (0.0, 0.4, 0.0), t_end=20.0, u_limits=(-1.0, 1.0))
    for y, u in ((r.setpoint_y, r.setpoint_u), (r.disturbance_y, r.disturbance_u)):
        assert np.all(np.isfinite(y)) and np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= 1.0)


def test_responses_reject_bad_input():
    with pytest.raises(ValueError, match="steps_per_delay"):
        responses(BENCH["G5"], (0.5, 0.3, 0.2), t_end=1.5 * BENCH["G5"].L, steps_per_delay=-1)
    with pytest.raises(ValueError):
        responses(BENCH["G1"], (1, np.nan, 1))
    with pytest.raises(ValueError):
        responses(BENCH["G1"], (1, 1, 1), t_end=-1)
