"""Padé models against python-control, and the loop polynomial against python-control's
closed loop."""

import math

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pidpole_core import SOPTD
from pidpole_core.analysis.loop import loop_polynomial
from pidpole_core.analysis.pade import pade_coefficients, pade_polynomials


@pytest.mark.parametrize("order", range(1, 11))
@pytest.mark.parametrize("L", [0.3, 1.0, 10.0])
def test_pade_matches_python_control(order, L):
    num, den = pade_polynomials(L, order)
    cnum, cden = control.pade(L, order)  # descending, monic denominator
    np.testing.assert_allclose(num[::-1] / den[-1], cnum, rtol=1e-9, atol=0)
    np.testing.assert_allclose(den[::-1] / den[-1], cden, rtol=1e-9, atol=0)


def test_pade_coefficients_closed_form():
    # N_3 = 120 - 60x + 12x^2 - x^3 (docs/method.md §3), N_1 = 2 - x
    assert pade_coefficients(3) == (120, -60, 12, -1)
    assert pade_coefficients(1) == (2, -1)
    with pytest.raises(ValueError):
        pade_coefficients(0)


@pytest.mark.parametrize("order", [1, 2, 3, 5])
def test_pade_error_follows_the_leading_error_term(order):
    # [r/r] Padé of e^{-x}: error ~ (r!)^2 / ((2r)! (2r+1)!) |x|^(2r+1) for small |x|
    L = 2.0
    num, den = pade_polynomials(L, order)
    w = np.linspace(0.01, 0.5, 20)
    s = 1j * w
    ratio = np.polyval(num[::-1], s) / np.polyval(den[::-1], s)
    r = order
    bound = math.factorial(r) ** 2 / (math.factorial(2 * r) * math.factorial(2 * r + 1))
    err = np.abs(ratio - np.exp(-L * s))
    assert np.all(err <= 1.05 * bound * (w * L) ** (2 * r + 1) + 1e-14)
    assert err[-1] >= 0.5 * bound * (w[-1] * L) ** (2 * r + 1)  # and it is that term
    np.testing.assert_allclose(np.abs(ratio), 1.0, rtol=1e-12)  # all-pass


@given(
    K=st.floats(0.05, 20),
    L=st.floats(0.05, 10),
    T=st.floats(0.1, 10),
    zeta=st.floats(0.1, 5),
    Kp=st.floats(-5, 5),
    Ki=st.floats(-2, 2),
    Kd=st.floats(-5, 5),
    order=st.integers(1, 6),
)
def test_loop_polynomial_is_the_closed_loop_denominator(K, L, T, zeta, Kp, Ki, Kd, order):
    g = SOPTD(K, L, T, zeta)
    lp = loop_polynomial(g, order)
    # independent: numerator + denominator of C G with python-control's Padé, numpy products
    # (descending), no cancellation of common factors
    num, den = control.pade(L, order)
    char = np.polyadd(
        np.polymul(np.polymul([1, 0], [1, 2 * zeta / T, 1 / T**2]), den),
        np.polymul(K * np.array([Kd, Kp, Ki]), num),
    )
    ours = lp.coefficients(Kp, Ki, Kd)[::-1]
    np.testing.assert_allclose(ours / ours[0], char / char[0], rtol=1e-8, atol=1e-10)


def test_loop_polynomial_needs_a_delay():
    with pytest.raises(ValueError, match="L > 0"):
        loop_polynomial(SOPTD(1, 0, 1, 1), 3)
