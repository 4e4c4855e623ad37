"""Small single-input single-output LTI toolkit: realisations, norms, responses.

Polynomials here are **descending** (numpy/scipy convention), unlike the rest of the package,
because they feed ``scipy.signal`` directly; the public names say so.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg
from scipy.optimize import minimize_scalar

__all__ = [
    "SS",
    "h2_norm",
    "hinf_norm",
    "impulse_on_grid",
    "impulses_on_grid",
    "newton_stationary",
    "realise",
]


@dataclass(frozen=True)
class SS:
    """State-space realisation ``(A, B, C, D)`` of a SISO transfer function."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    @functools.cached_property
    def _modal(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(poles, residues)`` of a diagonalisable ``A``, else None: decomposed once, so
        every later frequency or time costs O(n)."""
        lam, V = np.linalg.eig(self.A)
        if np.linalg.cond(V) >= 1e8:
            return None
        left = self.C @ V
        right = np.linalg.solve(V, self.B)[:, 0]
        return lam, left[0] * right

    def freqresp(self, omega: ArrayLike) -> np.ndarray:
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if self.order == 0:
            return np.full(omega.shape, self.D, dtype=complex)
        modal = self._modal
        if modal is not None:
            lam, w = modal
            poles = 1j * omega[:, None] - lam[None, :]
            out: np.ndarray = self.D + (w[None, :] / poles).sum(axis=1)
            return out
        eye = np.eye(self.order)
        return np.array(
            [
                self.D + (self.C @ np.linalg.solve(1j * w * eye - self.A, self.B))[0, 0]
                for w in omega
            ]
        )

    def impulse_at(self, t: float, derivative: int = 0) -> float:
        """``C A^j e^{At} B`` (the ``j = derivative``-th time derivative of the impulse
        response) at one time: a modal sum when ``A`` is diagonalisable, else expm."""
        if self.order == 0:
            return 0.0
        modal = self._modal
        if modal is not None:
            lam, w = modal
            return float(np.sum(w * lam**derivative * np.exp(lam * t)).real)
        Aj = np.linalg.matrix_power(self.A, derivative)
        return float((self.C @ Aj @ linalg.expm(self.A * t) @ self.B)[0, 0])


def _trim(p: ArrayLike) -> np.ndarray:
    a = np.atleast_1d(np.asarray(p, dtype=float))
    nz = np.flatnonzero(a)
    return a[nz[0] :] if nz.size else np.zeros(1)


def realise(num: ArrayLike, den: ArrayLike) -> SS:
    """Balanced controllable-form realisation of ``num/den`` (descending, proper)."""
    b, a = _trim(num), _trim(den)
    if b.size > a.size:
        raise ValueError("transfer function is improper")
    lead = a[0]
    b, a = b / lead, a / lead
    n = a.size - 1
    b = np.concatenate([np.zeros(a.size - b.size), b])
    D = float(b[0])
    if n == 0:
        return SS(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D)
    rem = b[1:] - D * a[1:]  # strictly proper remainder
    A = np.zeros((n, n))
    A[0, :] = -a[1:]
    A[np.arange(1, n), np.arange(n - 1)] = 1.0
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = rem[None, :].copy()
    # diagonal similarity balancing: companion matrices of scaled polynomials are badly scaled
    _, (scale, _) = linalg.matrix_balance(A, permute=False, separate=True)
    A = A * scale[None, :] / scale[:, None]
    B = B / scale[:, None]
    C = C * scale[None, :]
    return SS(A, B, C, D)


def h2_norm(sys: SS) -> float:
    """H2 norm by the controllability Gramian; inf if unstable or with feedthrough."""
    if sys.D != 0.0:
        return math.inf
    if sys.order == 0:
        return 0.0
    if np.max(np.linalg.eigvals(sys.A).real) >= 0:
        return math.inf
    P = linalg.solve_continuous_lyapunov(sys.A, -sys.B @ sys.B.T)
    val = float((sys.C @ P @ sys.C.T)[0, 0])
    return math.sqrt(max(val, 0.0))


def _imag_axis_frequencies(sys: SS, gamma: float) -> np.ndarray:
    """Frequencies where |H(jw)| = gamma: imaginary-axis eigenvalues of the Hamiltonian."""
    A, B, C, D = sys.A, sys.B, sys.C, sys.D
    R = D * D - gamma * gamma
    n = sys.order
    H = np.empty((2 * n, 2 * n))
    H[:n, :n] = A - B @ C * (D / R)
    H[:n, n:] = -gamma * (B @ B.T) / R
    H[n:, :n] = gamma * (C.T @ C) / R
    H[n:, n:] = -A.T + C.T @ B.T * (D / R)
    ev = np.linalg.eigvals(H)
    scale = max(1.0, float(np.max(np.abs(ev))))
    on_axis = ev[(np.abs(ev.real) <= 1e-7 * scale) & (ev.imag >= 0)]
    return np.sort(on_axis.imag)


def hinf_norm(sys: SS, rtol: float = 1e-9) -> tuple[float, float]:
    """H-infinity norm and peak frequency (Boyd–Balakrishnan, quadratically convergent).

    The returned value is an attained ``|H(jw)|`` (a lower bound) certified to be within
    ``rtol`` of the supremum by the Hamiltonian test at ``(1 + 2 rtol)`` times it; local
    refinement of the peak frequency then polishes it. Unstable systems give ``inf``.
    """
    if sys.order == 0:
        return abs(sys.D), math.inf
    modal = sys._modal
    lam = modal[0] if modal is not None else np.linalg.eigvals(sys.A)
    if np.max(lam.real) >= 0:
        return math.inf, math.nan
    cands = np.concatenate([[0.0], np.abs(lam.imag), np.abs(lam)])
    mags = np.abs(sys.freqresp(cands))
    best = int(np.argmax(mags))
    glb, w_peak = float(mags[best]), float(cands[best])
    if abs(sys.D) > glb:
        glb, w_peak = abs(sys.D), math.inf
    for _ in range(60):
        gamma = (1.0 + 2.0 * rtol) * glb
        w = _imag_axis_frequencies(sys, gamma)
        if w.size < 2:
            break
        mids = 0.5 * (w[:-1] + w[1:])
        m = np.abs(sys.freqresp(mids))
        k = int(np.argmax(m))
        if m[k] <= glb:
            break
        glb, w_peak = float(m[k]), float(mids[k])
    if math.isfinite(w_peak) and w_peak > 0 and sys._modal is not None:
        glb, w_peak = _polish_peak(sys, glb, w_peak)
    elif math.isfinite(w_peak) and w_peak > 0:
        res = minimize_scalar(
            lambda lw: -abs(sys.freqresp(np.exp(lw))[0]),
            bracket=(math.log(w_peak) - 1e-3, math.log(w_peak) + 1e-3),
            tol=1e-12,
        )
        if -res.fun > glb:
            glb, w_peak = float(-res.fun), float(np.exp(res.x))
    return glb, w_peak


def newton_stationary(
    slopes: Callable[[float], tuple[float, float]],
    x: float,
    lo: float,
    hi: float,
    *,
    maximum: bool = False,
) -> float:
    """Newton steps towards a zero of ``f'`` from ``x``, kept inside ``[lo, hi]``;
    ``slopes(x)`` gives ``(f'(x), f''(x))``. Stops where the curvature vanishes (or, with
    ``maximum``, is not negative: not beside a maximum) or the step reaches rounding level."""
    for _ in range(8):
        d1, d2 = slopes(x)
        usable = d2 < 0 if maximum else d2 != 0
        if not (usable and math.isfinite(d1 / d2)):
            break
        x_new = min(max(x - d1 / d2, lo), hi)
        if abs(x_new - x) <= 1e-15 * max(abs(x), 1e-300):
            break
        x = x_new
    return x


def _polish_peak(sys: SS, peak: float, w: float) -> tuple[float, float]:
    """Newton steps on ``d|H(jw)|^2/dw = 0`` from the peak ``(peak, w)`` the Hamiltonian
    test certified, inside ``w e^{+-1e-3}``; the attained value is kept only if larger."""
    assert sys._modal is not None
    lam, res = sys._modal

    def slopes(x: float) -> tuple[float, float]:
        p = 1.0 / (1j * x - lam)
        H = sys.D + np.sum(res * p)
        H1 = -1j * np.sum(res * p * p)
        H2 = -2.0 * np.sum(res * p * p * p)
        d1 = 2.0 * (np.conj(H) * H1).real
        d2 = 2.0 * (abs(H1) ** 2 + (np.conj(H) * H2).real)
        return float(d1), float(d2)

    x = newton_stationary(slopes, w, w * math.exp(-1e-3), w * math.exp(1e-3), maximum=True)
    value = float(abs(sys.freqresp(np.array([x]))[0]))
    return (value, x) if value > peak else (peak, w)


def impulse_on_grid(sys: SS, t_end: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Impulse response ``C e^{At} B`` (feedthrough excluded) on ``steps + 1`` uniform times.

    Exact at the grid points: the states are propagated by powers of ``expm(A dt)``.
    """
    t, out = impulses_on_grid([sys], t_end, steps)
    return t, out[0]


def impulses_on_grid(
    systems: Sequence[SS], t_end: float, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`impulse_on_grid` of several systems, rows of the result in their order.

    Systems with the same ``A`` and ``B`` (realisations over one denominator) share the
    propagation. ``y_k = C phi^k B`` with ``phi = expm(A dt)`` is computed as
    ``(C phi^(64 j)) (phi^i B)`` for ``k = 64 j + i``: both factors by repeated doubling, the
    products in one matrix multiplication.
    """
    t = np.linspace(0.0, t_end, steps + 1)
    out = np.zeros((len(systems), steps + 1))
    done: list[int] = []
    for i, sys in enumerate(systems):
        if i in done or sys.order == 0:
            continue
        group = [
            j
            for j in range(i, len(systems))
            if j not in done
            and systems[j].order == sys.order
            and np.array_equal(systems[j].A, sys.A)
            and np.array_equal(systems[j].B, sys.B)
        ]
        done += group
        C = np.vstack([systems[j].C for j in group])
        out[group] = _propagated(sys.A, sys.B, C, t_end / steps, steps + 1)
    return t, out


_BLOCK = 64


def _propagated(A: np.ndarray, B: np.ndarray, C: np.ndarray, dt: float, count: int) -> np.ndarray:
    phi = linalg.expm(A * dt)
    X, power = B, phi  # columns phi^i B, i < _BLOCK
    while X.shape[1] < _BLOCK:
        X = np.hstack([X, power @ X])
        power = power @ power
    rows = -(-count // _BLOCK)
    R, jump = C[:, None, :], power  # R[:, j] = C phi^(_BLOCK j)
    while R.shape[1] < rows:
        R = np.concatenate([R, R @ jump], axis=1)
        jump = jump @ jump
    y: np.ndarray = (R[:, :rows] @ X).reshape(C.shape[0], -1)  # (outputs, rows * _BLOCK)
    return y[:, :count]
