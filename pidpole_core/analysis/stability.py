"""Vectorised Hurwitz stability tests (docs/method.md §7).

``routh_hurwitz`` decides strict stability (every root in the open left half plane) for a
batch of real polynomials of any degree with a Routh array computed column-wise over the
batch: no root finding. ``eigen_stable`` is the reference it is tested against (batched
eigenvalues of companion matrices).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import OptionError

__all__ = ["eigen_stable", "polynomial_roots", "routh_hurwitz"]


def _routh_columns(c: list[np.ndarray], monic: bool = False) -> np.ndarray:
    """Routh test on an ascending polynomial given as per-power vectors over the batch.

    A strictly Hurwitz polynomial has a complete Routh array whose first column has one sign;
    any zero pivot means a root on, or to the right of, the imaginary axis. With ``monic`` the
    caller promises a leading coefficient of exactly 1 and finite coefficients (the design hot
    path checks the gains instead); otherwise non-finite coefficients are unstable. Temporaries
    are reused in place: this is the inner loop of every design.
    """
    n = len(c) - 1
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if monic:
            desc = [c[n - i] for i in range(n + 1)]
            ok = np.ones(np.shape(c[0]), dtype=bool)
        else:
            lead = c[n]
            inv = 1.0 / lead
            # Normalise by the leading coefficient so the first pivot is +1.
            desc = [c[n - i] * inv for i in range(n + 1)]
            ok = np.isfinite(inv) & (lead != 0)
            for col in desc:
                ok &= np.isfinite(col)
        prev = desc[0::2]  # row 0: a0, a2, a4, ...
        row = desc[1::2]  # row 1: a1, a3, ...
        positive = np.empty(ok.shape, dtype=bool)
        for _ in range(n):
            pivot = row[0]
            np.greater(pivot, 0.0, out=positive)
            ok &= positive
            ratio = prev[0] / pivot
            nxt = []
            for j in range(len(prev) - 1):
                if j + 1 < len(row):
                    entry = ratio * row[j + 1]
                    np.subtract(prev[j + 1], entry, out=entry)
                    nxt.append(entry)
                else:
                    nxt.append(prev[j + 1])
            prev, row = row, nxt
            if not row:
                break
    return ok


def routh_hurwitz(coeffs: ArrayLike, *, ascending: bool = True) -> np.ndarray:
    """Strict Hurwitz stability of each polynomial in a batch.

    Parameters
    ----------
    coeffs : array_like, shape (..., n + 1)
        Real coefficients, ascending powers by default (index = power of ``s``).
    ascending : bool
        Set False for numpy's descending order (``numpy.roots`` convention).

    Returns
    -------
    ndarray of bool, shape (...)
        True where every root has a strictly negative real part. A zero leading coefficient
        or any non-finite coefficient gives False.

    Examples
    --------
    >>> routh_hurwitz([[6.0, 11.0, 6.0, 1.0],    # (s+1)(s+2)(s+3)
    ...                [1.0, 0.0, 1.0, 0.0]])    # s (s^2 + 1): marginal
    array([ True, False])
    """
    a = np.asarray(coeffs, dtype=float)
    if a.ndim == 0 or a.shape[-1] < 2:
        raise OptionError("coeffs", "must have at least two coefficients along the last axis")
    if not ascending:
        a = a[..., ::-1]
    shape = a.shape[:-1]
    flat = np.ascontiguousarray(np.moveaxis(a.reshape(-1, a.shape[-1]), -1, 0))
    return _routh_columns(list(flat)).reshape(shape)


def polynomial_roots(coeffs: ArrayLike, *, ascending: bool = True) -> np.ndarray:
    """Roots of each polynomial in a batch: eigenvalues of the batched companion matrices.

    Returns an array ``(..., n)`` of roots (complex, or real where numpy finds them all
    real); rows whose leading coefficient is zero or whose coefficients are not finite hold
    ``nan``.

    Examples
    --------
    >>> np.sort(polynomial_roots([[6.0, 5.0, 1.0]]).real).round(12).tolist()  # (s+2)(s+3)
    [[-3.0, -2.0]]
    >>> bool(np.isnan(polynomial_roots([[1.0, 2.0, 0.0]])).all())  # no leading coefficient
    True
    """
    a = np.asarray(coeffs, dtype=float)
    if not ascending:
        a = a[..., ::-1]
    shape = a.shape[:-1]
    a = a.reshape(-1, a.shape[-1])
    n = a.shape[-1] - 1
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        first = -a[:, -2::-1] / a[:, -1:]
    ok = np.isfinite(first).all(axis=1)
    comp = np.zeros((a.shape[0], n, n))
    comp[:, 0, :] = np.where(ok[:, None], first, 0.0)
    if n > 1:
        idx = np.arange(n - 1)
        comp[:, idx + 1, idx] = 1.0
    roots: np.ndarray = np.where(ok[:, None], np.linalg.eigvals(comp), np.nan)
    return roots.reshape(*shape, n)


def eigen_stable(coeffs: ArrayLike, *, ascending: bool = True) -> np.ndarray:
    """Reference test: max real part of the batched companion-matrix eigenvalues < 0."""
    roots = polynomial_roots(coeffs, ascending=ascending)
    with np.errstate(invalid="ignore"):
        stable: np.ndarray = np.asarray(np.all(roots.real < 0, axis=-1))  # nan rows: False
    return stable
