"""Padé approximation of the dead time (docs/method.md §3).

    N_r(x) = sum_{k=0..r} (2r-k)! / (k! (r-k)!) (-x)^k,   D_r(x) = N_r(-x),   x = L s

Coefficients are computed exactly in integer arithmetic and scaled so that the constant term
is 1; in powers of ``s`` the k-th coefficient carries ``L^k``. Polynomials in this package are
stored with **ascending** powers (index = power of ``s``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pade_coefficients", "pade_polynomials"]


def _check_order(order: int) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"Padé order must be an integer >= 1, got {order!r}")
    return int(order)


def pade_coefficients(order: int) -> tuple[int, ...]:
    """Exact integer coefficients of ``N_r(x)``, ascending powers of ``x``.

    ``D_r(x) = N_r(-x)`` has the same coefficients with all signs positive.

    Examples
    --------
    >>> pade_coefficients(3)
    (120, -60, 12, -1)
    """
    r = _check_order(order)
    return tuple(
        (-1) ** k * (math.factorial(2 * r - k) // (math.factorial(k) * math.factorial(r - k)))
        for k in range(r + 1)
    )


def pade_polynomials(L: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the order-``r`` Padé model of ``exp(-L s)``.

    Both are ascending in ``s`` and scaled to a constant term of 1, so that
    ``N(s)/D(s) -> 1`` as ``s -> 0``.

    Examples
    --------
    >>> num, den = pade_polynomials(2.0, 1)
    >>> num.tolist(), den.tolist()
    ([1.0, -1.0], [1.0, 1.0])
    """
    r = _check_order(order)
    c = np.abs(np.array(pade_coefficients(r), dtype=float))
    scaled = c / c[0] * float(L) ** np.arange(r + 1)
    signs = (-1.0) ** np.arange(r + 1)
    return scaled * signs, scaled
