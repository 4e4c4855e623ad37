"""python-control interop: plants, controllers and loops as TransferFunction objects.

References: the transfer functions written out by hand from their definitions
(docs/method.md §1, §2), ``control.pade`` for the delay model, and the roots of the loop
polynomial built independently by :func:`pidpole_core.analysis.loop.loop_polynomial`.
"""

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pidpole_core import (
    SOPTD,
    controller_transfer_function,
    loop_transfer_function,
    test_bench,
)
from pidpole_core.analysis.loop import loop_polynomial

BENCH = test_bench()
W = np.geomspace(1e-3, 1e2, 60)

plants = st.builds(
    SOPTD,
    K=st.floats(0.05, 5.0),
    L=st.floats(0.1, 5.0),
    T=st.floats(0.2, 5.0),
    zeta=st.floats(0.2, 3.0),
)


def response(sys, w):
    return np.asarray(sys(1j * w), dtype=complex).ravel()


@given(plant=plants)
def test_delay_free_part_is_the_written_transfer_function(plant):
    by_hand = control.tf([plant.K], [1.0, 2.0 * plant.zeta / plant.T, 1.0 / plant.T**2])
    np.testing.assert_allclose(
        response(plant.to_transfer_function(), W), response(by_hand, W), rtol=1e-12
    )


@given(plant=plants, order=st.integers(1, 8))
def test_pade_plant_matches_control_pade(plant, order):
    num, den = control.pade(plant.L, order)
    want = control.tf([plant.K], [1.0, 2.0 * plant.zeta / plant.T, 1.0 / plant.T**2])
    want = want * control.tf(num, den)
    got = plant.to_transfer_function(order)
    np.testing.assert_allclose(response(got, W), response(want, W), rtol=1e-8, atol=1e-12)


@given(plant=plants)
def test_exact_frequency_response_is_the_delay_free_part_times_the_delay(plant):
    delay = np.exp(-1j * W * plant.L)
    np.testing.assert_allclose(
        plant.frequency_response(W),
        response(plant.to_transfer_function(), W) * delay,
        rtol=1e-12,
    )


def test_controller_is_the_parallel_pid():
    Kp, Ki, Kd = 1.3, 0.4, 2.2
    c = controller_transfer_function((Kp, Ki, Kd))
    np.testing.assert_allclose(response(c, W), Kp + Ki / (1j * W) + Kd * 1j * W, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(BENCH))
@pytest.mark.parametrize("order", [1, 3, 5])
def test_closed_loop_poles_are_the_loop_polynomial_roots(name, order):
    g, gains = BENCH[name], (0.4, 0.1, 0.6)
    closed = control.feedback(loop_transfer_function(g, gains, order), 1)
    delta = loop_polynomial(g, order).coefficients(*gains)
    want = np.sort_complex(np.roots(delta[::-1]))
    got = np.sort_complex(closed.poles())
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8)
