"""Two degrees of freedom and actuator limits with anti-windup in the exact-delay responses.

Reference: an independent fixed-step simulation of the same loop (explicit RK4 of the plant's
ODE on a fine grid, the delay as a buffer of past actuator outputs, the PID with derivative on
the measurement, the actuator clipped, the integrator's back-calculation or conditional
integration), written here from the loop's definition.
"""

import math

import numpy as np
import pytest

from pidpole_core import test_bench
from pidpole_core.analysis.timeresp import responses

BENCH = test_bench()


def reference(g, gains, t_end, h, b=1.0, limits=(-math.inf, math.inf), aw="back-calculation",
              Tt=1.0, load=False):  # fmt: skip
    Kp, Ki, Kd = gains
    lo, hi = limits
    n = round(t_end / h)
    lag = round(g.L / h)
    w, z, K = g.omega, g.zeta, g.K
    r, d = (0.0, 1.0) if load else (1.0, 0.0)
    y, dy, integ = 0.0, 0.0, 0.0
    past = [0.0] * (lag + 1)  # actuator outputs, oldest first
    ys = [0.0]

    def f(y, dy, v):
        return dy, K * v - 2 * z * w * dy - w * w * y

    for _ in range(n):
        e = r - y
        raw = Kp * (b * r - y) + Ki * integ - Kd * dy
        held = min(max(raw, lo), hi)
        past.append(held)
        v = past.pop(0) + d  # what reaches the plant: the actuator output L ago
        k1 = f(y, dy, v)
        k2 = f(y + h / 2 * k1[0], dy + h / 2 * k1[1], v)
        k3 = f(y + h / 2 * k2[0], dy + h / 2 * k2[1], v)
        k4 = f(y + h * k3[0], dy + h * k3[1], v)
        y += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        dy += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        step = e
        if aw == "back-calculation" and held != raw:
            step += (held - raw) / (Ki * Tt)
        elif aw == "conditional" and held != raw and e * (raw - held) * Ki > 0:
            step = 0.0
        integ += h * step
        ys.append(y)
    return np.arange(n + 1) * h, np.array(ys)


@pytest.mark.parametrize("aw", ["back-calculation", "conditional", "none"])
def test_saturated_set_point_response_matches_a_fixed_step_simulation(aw):
    g, gains = BENCH["G5"], (1.0, 0.6, 0.0)  # a PI: no derivative kick to pass the limits
    t_end, limits = 40.0, (-0.5, 1.3)
    r = responses(g, gains, t_end=t_end, u_limits=limits, anti_windup=aw, tracking_time=1.5,
                  steps_per_delay=400)  # fmt: skip
    t, y = reference(g, gains, t_end, 1e-3, limits=limits, aw=aw, Tt=1.5)
    got = np.interp(t, r.t, r.setpoint_y)
    assert np.max(np.abs(got - y)) < 5e-3
    assert r.setpoint_u.max() <= 1.3 and r.setpoint_u.min() >= -0.5


def test_anti_windup_cuts_the_overshoot_a_saturated_integrator_gives():
    g, gains = BENCH["G5"], (1.0, 0.6, 0.0)
    limits = (-0.5, 1.3)
    wound = responses(g, gains, t_end=40.0, u_limits=limits, anti_windup="none")
    kept = responses(g, gains, t_end=40.0, u_limits=limits, anti_windup="back-calculation")
    assert kept.setpoint_y.max() < wound.setpoint_y.max()


def test_setpoint_weights_match_the_fixed_step_simulation_and_the_pade_model():
    g, gains = BENCH["G2"], (0.8, 0.5, 0.0)
    r = responses(g, gains, t_end=30.0, setpoint_weights=(0.4, 0.0), steps_per_delay=400)
    t, y = reference(g, gains, 30.0, 1e-3, b=0.4)
    assert np.max(np.abs(np.interp(t, r.t, r.setpoint_y) - y)) < 5e-3
    p = responses(g, gains, t_end=30.0, setpoint_weights=(0.4, 0.0), pade_order=12)
    assert np.max(np.abs(np.interp(r.t, p.t, p.setpoint_y) - r.setpoint_y)) < 5e-3


def test_default_weights_are_the_one_degree_of_freedom_pid():
    g, gains = BENCH["G4"], (0.5, 0.3, 0.4)
    one = responses(g, gains, t_end=20.0)
    two = responses(g, gains, t_end=20.0, setpoint_weights=(1.0, 1.0), u_limits=None)
    assert np.array_equal(one.setpoint_y, two.setpoint_y)
    no_kick = responses(g, gains, t_end=20.0, setpoint_weights=(1.0, 0.0))
    assert not np.array_equal(one.setpoint_y, no_kick.setpoint_y)
    assert np.array_equal(one.disturbance_y, no_kick.disturbance_y)  # weights act on r only


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"u_limits": (0.5, 2.0)}, "lo <= 0 <= hi"),
        ({"u_limits": (-1.0, 1.0), "pade_order": 3}, "exact delay only"),
        ({"anti_windup": "magic"}, "anti_windup"),
        ({"tracking_time": -1.0}, "tracking_time"),
    ],
)
def test_bad_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        responses(BENCH["G5"], (1.0, 0.5, 0.1), t_end=10.0, **kwargs)
