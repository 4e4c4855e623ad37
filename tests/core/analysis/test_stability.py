"""Routh–Hurwitz against batched eigenvalues and against the known roots."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pidpole_core.analysis.stability import eigen_stable, routh_hurwitz


def poly_from_roots(real_parts, imag_parts, n_real):
    """Ascending real polynomial with n_real real roots and conjugate pairs for the rest."""
    roots = list(real_parts[:n_real])
    for re, im in zip(real_parts[n_real:], imag_parts[n_real:], strict=False):
        roots += [complex(re, im), complex(re, -im)]
    return np.real(np.poly(roots))[::-1], max(np.real(roots))


root_parts = st.floats(-5, 5).filter(lambda v: abs(v) > 1e-3)
# near-marginal: real parts of size 1e-6..1e-3 of either sign
near_axis = st.floats(1e-6, 1e-3).flatmap(lambda v: st.sampled_from([v, -v]))


@given(
    real=st.lists(root_parts, min_size=1, max_size=10),
    imag=st.lists(st.floats(0.1, 5), min_size=10, max_size=10),
    n_real=st.integers(0, 10),
    scale=st.floats(0.1, 10),
)
def test_routh_agrees_with_known_roots(real, imag, n_real, scale):
    n_real = min(n_real, len(real))
    c, max_re = poly_from_roots([r * scale for r in real], imag, n_real)
    assert routh_hurwitz(c) == (max_re < 0)
    assert eigen_stable(c) == (max_re < 0)


@given(
    stable=st.lists(st.floats(-5, -0.1), min_size=0, max_size=6),
    critical=near_axis,
    omega=st.floats(0.2, 3),
    pair=st.booleans(),
)
def test_routh_on_near_marginal_polynomials(stable, critical, omega, pair):
    roots = list(stable) + (
        [complex(critical, omega), complex(critical, -omega)] if pair else [critical]
    )
    c = np.real(np.poly(roots))[::-1]
    expected = critical < 0
    assert routh_hurwitz(c) == expected
    assert eigen_stable(c) == expected


def test_routh_matches_eigenvalues_on_random_coefficients():
    rng = np.random.default_rng(12345)
    for degree in range(1, 11):
        # shifted normal coefficients give a useful mix of stable and unstable cases
        c = rng.normal(size=(20000, degree + 1)) + rng.uniform(0, 4, size=(1, degree + 1))
        eig = np.linalg.eigvals(_companion(c))
        margin = np.abs(eig.real).min(axis=1)
        clear = margin > 1e-9 * np.abs(eig).max(axis=1)  # exclude round-off ties
        r = routh_hurwitz(c)
        e = eigen_stable(c)
        assert np.array_equal(r[clear], e[clear])
        assert r.any() or degree > 6  # the test has stable cases to agree on


def _companion(c):
    n = c.shape[1] - 1
    comp = np.zeros((c.shape[0], n, n))
    comp[:, 0, :] = -c[:, -2::-1] / c[:, -1:]
    comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return comp


@pytest.mark.parametrize(
    "coeffs, expected",
    [
        ([6.0, 11.0, 6.0, 1.0], True),  # (s+1)(s+2)(s+3)
        ([-6.0, -11.0, -6.0, -1.0], True),  # same roots, negative leading coefficient
        ([1.0, 0.0, 1.0], False),  # s^2 + 1: on the axis
        ([0.0, 1.0, 1.0], False),  # root at 0
        ([1.0, 1.0, 0.0], False),  # zero leading coefficient
        ([np.nan, 1.0, 1.0], False),
        ([1.0, np.inf, 1.0], False),
        ([2.0, 1.0], True),
        ([-2.0, 1.0], False),
    ],
)
def test_routh_edge_cases(coeffs, expected):
    assert routh_hurwitz(coeffs) == expected
    assert routh_hurwitz(coeffs[::-1], ascending=False) == expected


def test_routh_keeps_batch_shape():
    c = np.zeros((2, 3, 4))
    c[..., :] = [6.0, 11.0, 6.0, 1.0]
    c[1, 2] = [1.0, 0.0, 1.0, 0.0]
    out = routh_hurwitz(c)
    assert out.shape == (2, 3)
    assert out.sum() == 5
