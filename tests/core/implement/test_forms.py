"""PID forms, the derivative filter and discrete time, against closed forms and scipy.

References: the forms' definitions written out (standard and series controllers evaluated at
the same frequencies), ``scipy.signal.cont2discrete`` for the discrete coefficients of proper
(filtered) controllers, the textbook backward-Euler and Tustin PID for the unfiltered ones,
and ``scipy.signal.lfilter`` for the difference equations.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import signal

from pidpole_core.exceptions import OptionError
from pidpole_core.implement.forms import (
    convert,
    discretize,
    from_series,
    from_standard,
    standard_form,
    to_series,
    to_standard,
)

W = np.geomspace(1e-3, 1e3, 50)
gains = st.tuples(
    st.floats(0.05, 20.0), st.floats(0.01, 10.0), st.floats(0.0, 20.0)
)  # Kp > 0, Ki > 0, Kd >= 0


def parallel_response(Kp, Ki, Kd, Tf=0.0):
    s = 1j * W
    return Kp + Ki / s + Kd * s / (Tf * s + 1.0)


@given(gains)
def test_standard_form_round_trip_and_response(g):
    Kp, Ki, Kd = g
    Kc, Ti, Td = to_standard(Kp, Ki, Kd)
    assert from_standard(Kc, Ti, Td) == pytest.approx((Kp, Ki, Kd), rel=1e-12, abs=1e-15)
    s = 1j * W
    np.testing.assert_allclose(Kc * (1 + 1 / (Ti * s) + Td * s), parallel_response(*g), rtol=1e-12)


@given(gains)
def test_series_form_exists_exactly_when_the_zeros_are_real(g):
    Kc, Ti, Td = to_standard(*g)
    if Ti < 4 * Td:
        with pytest.raises(ValueError, match="complex"):
            to_series(Kc, Ti, Td)
        return
    kc, ti, td = to_series(Kc, Ti, Td)
    s = 1j * W
    series = kc * (1 + 1 / (ti * s)) * (1 + td * s)
    np.testing.assert_allclose(series, parallel_response(*g), rtol=1e-9)
    assert from_series(kc, ti, td) == pytest.approx((Kc, Ti, Td), rel=1e-9)


def test_no_integral_action_and_no_kp():
    assert to_standard(2.0, 0.0, 1.0) == (2.0, math.inf, 0.5)
    assert from_standard(2.0, math.inf, 0.5) == (2.0, 0.0, 1.0)
    assert standard_form(0.0, 1.0, 1.0) is None
    with pytest.raises(ValueError, match="Kp"):
        to_standard(0.0, 1.0, 1.0)


scipy_methods = {"tustin": "bilinear", "backward": "backward_diff", "forward": "euler"}


@given(g=gains, N=st.floats(2.0, 20.0), Ts=st.floats(0.01, 1.0))
def test_filtered_discretization_matches_cont2discrete(g, N, Ts):
    Kp, Ki, Kd = g
    Tf = max(Kd / Kp / N, 1e-3)
    num = [Kp * Tf + Kd, Kp + Ki * Tf, Ki]
    den = [Tf, 1.0, 0.0]
    for method, name in scipy_methods.items():
        b, a = discretize(Kp, Ki, Kd, Tf, Ts, method)
        bd, ad, _ = signal.cont2discrete((num, den), Ts, method=name)
        bd, ad = np.ravel(bd), np.ravel(ad)
        np.testing.assert_allclose(b, bd / ad[0], rtol=1e-8, atol=1e-9 * max(1.0, abs(bd).max()))
        np.testing.assert_allclose(a, ad / ad[0], rtol=1e-8, atol=1e-12)


@given(g=gains, Ts=st.floats(0.01, 1.0))
def test_unfiltered_discretization_matches_the_textbook_pid(g, Ts):
    Kp, Ki, Kd = g
    # backward Euler: Kp + Ki Ts z/(z-1) + Kd (z-1)/(Ts z), over (1 - z^-1)
    b, a = discretize(Kp, Ki, Kd, 0.0, Ts, "backward")
    want = [Kp + Ki * Ts + Kd / Ts, -Kp - 2 * Kd / Ts, Kd / Ts]
    assert b == pytest.approx(want, rel=1e-12) and a == [1.0, -1.0, 0.0]
    # Tustin: Kp + Ki Ts/2 (z+1)/(z-1) + Kd 2/Ts (z-1)/(z+1), over (1 - z^-2)
    b, a = discretize(Kp, Ki, Kd, 0.0, Ts, "tustin")
    want = [Kp + Ki * Ts / 2 + 2 * Kd / Ts, Ki * Ts - 4 * Kd / Ts, -Kp + Ki * Ts / 2 + 2 * Kd / Ts]
    assert b == pytest.approx(want, rel=1e-12) and a == pytest.approx([1.0, 0.0, -1.0])


def test_forward_euler_needs_a_filter_for_the_derivative():
    with pytest.raises(ValueError, match="not causal"):
        discretize(1.0, 1.0, 1.0, 0.0, 0.1, "forward")
    b, a = discretize(1.0, 1.0, 0.0, 0.0, 0.1, "forward")  # PI is fine
    assert b == pytest.approx([1.0, -0.9, 0.0]) and a == pytest.approx([1.0, -1.0, 0.0])


def _run_position(b, a, e):
    u = np.zeros_like(e)
    for k in range(e.size):
        u[k] = sum(b[i] * e[k - i] for i in range(3) if k - i >= 0) - sum(
            a[i] * u[k - i] for i in (1, 2) if k - i >= 0
        )
    return u


@pytest.mark.parametrize("method", ["tustin", "backward", "forward"])
def test_difference_equations_produce_the_filter_output(method):
    doc = convert(0.9, 0.45, 1.1, N=10, Ts=0.05, method=method)
    b, a = doc["discrete"]["b"], doc["discrete"]["a"]
    e = np.random.default_rng(0).normal(size=200)
    want = signal.lfilter(b, a, e)
    np.testing.assert_allclose(_run_position(b, a, e), want, rtol=1e-9, atol=1e-9)
    # the velocity form: du[k] = -c1 du[k-1] + sum b_i e[k-i], with c1 = a1 + 1
    c1 = a[1] + 1.0
    assert doc["discrete"]["velocity"] is not None
    du = signal.lfilter(b, [1.0, c1], e)
    np.testing.assert_allclose(np.cumsum(du), want, rtol=1e-8, atol=1e-8)
    assert doc["discrete"]["position"].startswith("u[k] = ")


def test_convert_document_filter_units_and_band():
    doc = convert(2.0, 0.5, 1.0, N=10, units="min", proportional_band=True)
    assert doc["standard"] == pytest.approx({"Kc": 2.0, "Ti": 4.0 / 60, "Td": 0.5 / 60, "PB": 50})
    assert doc["Tf"] == pytest.approx(0.05 / 60) and doc["units"] == "min"
    assert doc["series"]["Ti"] * 60 == pytest.approx(to_series(2.0, 4.0, 0.5)[1])
    assert doc["discrete"] is None
    with pytest.raises(ValueError, match="not both"):
        convert(1.0, 1.0, 1.0, N=10, Tf=0.1)
    with pytest.raises(ValueError, match="Td = Kd/Kp > 0"):
        convert(1.0, 1.0, 0.0, N=10)


def test_the_discrete_controller_says_where_its_poles_are():
    # closed forms: forward Euler maps the filter's pole s = -1/Tf to z = 1 - Ts/Tf, backward
    # Euler to 1/(1 + Ts/Tf), Tustin to (1 - Ts/(2 Tf))/(1 + Ts/(2 Tf)); the integrator to 1
    Tf, Ts = 0.1, 0.5
    expected = {
        "forward": 1.0 - Ts / Tf,
        "backward": 1.0 / (1.0 + Ts / Tf),
        "tustin": (1.0 - Ts / (2 * Tf)) / (1.0 + Ts / (2 * Tf)),
    }
    for method, pole in expected.items():
        doc = convert(1.0, 1.0, 1.0, Tf=Tf, Ts=Ts, method=method)
        got = sorted(z[0] for z in doc["discrete"]["poles"])
        assert got == pytest.approx(sorted([1.0, pole]), abs=1e-12), method
        assert all(z[1] == 0.0 for z in doc["discrete"]["poles"])
    # forward Euler with Ts > 2 Tf: z = -4, outside the unit circle, and said
    unstable = convert(1.0, 1.0, 1.0, Tf=Tf, Ts=Ts, method="forward")["warnings"]
    assert any(
        w.startswith("unstable: the discrete controller has a pole at z = -4") for w in unstable
    )
    assert not any(
        w.startswith("unstable")
        for w in convert(1.0, 1.0, 1.0, Tf=0.5, Ts=0.1, method="forward")["warnings"]
    )
    # Tustin without a filter: a pole at z = -1, ringing at the Nyquist frequency
    ringing = convert(1.0, 1.0, 1.0, Ts=0.1)["warnings"]
    assert any("rings at the Nyquist frequency: a pole at z = -1" in w for w in ringing)
    assert convert(1.0, 1.0, 1.0, N=10, Ts=0.01)["warnings"] == []
    # a PI by Tustin: its pole at z = -1 is cancelled by a zero (b = (z + 1)(...)), no warning
    assert convert(1.0, 0.5, 0.0, Ts=0.1)["warnings"] == []
    # forward Euler at Ts = 2 Tf puts the filter's pole at z = 1 - Ts/Tf = -1: says which
    edge = convert(1.0, 0.5, 0.2, Tf=0.1, Ts=0.2, method="forward")["warnings"]
    assert any("z = -1" in w and "forward Euler at Ts = 2 Tf" in w for w in edge), edge
    # a filter faster than half the sample period
    fast = convert(1.0, 1.0, 1.0, Tf=0.01, Ts=0.1)["warnings"]
    assert any("faster than half the sample period" in w for w in fast)


def test_non_finite_coefficients_are_refused():
    with pytest.raises(OptionError) as caught:
        convert(1.0, 1.0, 1.0, N=10, Ts=1e300)
    assert caught.value.option == "Ts"
