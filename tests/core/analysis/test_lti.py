"""pidpole_core.analysis.lti against scipy.signal and python-control (independent
implementations)."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from pidpole_core.analysis.lti import SS, hinf_norm, impulse_on_grid, impulses_on_grid, realise


def _stable_den(rng: np.random.Generator, order: int) -> np.ndarray:
    poles = -rng.uniform(0.05, 5.0, order) + 0j
    pairs = order // 2
    poles[:pairs] += 1j * rng.uniform(0.1, 4.0, pairs)
    poles = np.concatenate([poles[:pairs], np.conj(poles[:pairs]), poles[2 * pairs : order]])
    return np.real(np.poly(poles[:order]))


def test_impulses_share_a_denominator_and_match_scipy():
    rng = np.random.default_rng(0)
    den = _stable_den(rng, 5)
    nums = [rng.normal(size=4), rng.normal(size=5), rng.normal(size=2)]
    systems = [realise(n, den) for n in nums] + [realise([1.0, 2.0], [1.0, 3.0, 2.0])]
    t, ys = impulses_on_grid(systems, 40.0, 8000)
    pairs = [*((n, den) for n in nums), ([1.0, 2.0], [1.0, 3.0, 2.0])]
    for (num, d), y in zip(pairs, ys, strict=True):
        _, ref = signal.impulse((num, d), T=t)
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    _, single = impulse_on_grid(systems[1], 40.0, 8000)
    np.testing.assert_allclose(single, ys[1], rtol=1e-12, atol=1e-15)


def test_impulse_derivatives_and_values_between_grid_points():
    sys = realise([1.0, 0.5], [1.0, 0.8, 2.0])
    t = 1.234
    expected = signal.impulse(([1.0, 0.5], [1.0, 0.8, 2.0]), T=[0.0, t])[1][1]
    assert sys.impulse_at(t) == pytest.approx(expected, rel=1e-10)
    h = 1e-5  # central differences for the derivatives
    d1 = (sys.impulse_at(t + h) - sys.impulse_at(t - h)) / (2 * h)
    d2 = (sys.impulse_at(t + h) - 2 * sys.impulse_at(t) + sys.impulse_at(t - h)) / h**2
    assert sys.impulse_at(t, 1) == pytest.approx(d1, rel=1e-6)
    assert sys.impulse_at(t, 2) == pytest.approx(d2, rel=1e-4)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), order=st.integers(2, 7), biproper=st.booleans())
def test_hinf_norm_matches_a_dense_python_control_sweep(seed, order, biproper):
    rng = np.random.default_rng(seed)
    den = _stable_den(rng, order)
    num = rng.normal(size=order + 1 if biproper else order)
    value, w_peak = hinf_norm(realise(num, den))
    sys = control.tf(num, den)
    w = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 20001)])
    mag = np.abs(control.frequency_response(sys, w).complex.ravel())
    # the certified peak is never below any sampled magnitude, and attained (within 1e-9)
    assert value >= mag.max() * (1 - 1e-9)
    if np.isfinite(w_peak):
        attained = abs(control.frequency_response(sys, [w_peak]).complex.ravel()[0])
        assert attained == pytest.approx(value, rel=1e-9)


def test_freqresp_without_a_modal_decomposition():
    # a Jordan block: the eigenvectors are parallel and the solve path is taken
    A = np.array([[-1.0, 1.0], [0.0, -1.0]])
    sys = SS(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), 0.0)
    assert sys._modal is None
    w = np.array([0.0, 0.5, 2.0])
    np.testing.assert_allclose(sys.freqresp(w), 1.0 / (1j * w + 1.0) ** 2, rtol=1e-12)
    assert sys.impulse_at(1.5) == pytest.approx(1.5 * np.exp(-1.5), rel=1e-12)
    assert hinf_norm(sys)[0] == pytest.approx(1.0, rel=1e-9)
