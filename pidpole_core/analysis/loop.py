"""Closed-loop characteristic polynomial with a Padé delay model (docs/method.md §4).

    Delta(s) = s P(s) D_r(Ls) + K (Kd s^2 + Kp s + Ki) N_r(Ls)
             = A(s) + Kp Bp(s) + Ki Bi(s) + Kd Bd(s)

All polynomials are ascending coefficient arrays (index = power of ``s``), built by
polynomial multiplication, never typed out expanded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..plants.plant import SOPTD
from .pade import pade_polynomials

if TYPE_CHECKING:
    import control

__all__ = [
    "LoopPolynomial",
    "controller_transfer_function",
    "loop_polynomial",
    "loop_transfer_function",
]


def _pad(poly: np.ndarray, length: int) -> np.ndarray:
    out = np.zeros(length)
    out[: poly.size] = poly
    return out


@dataclass(frozen=True)
class LoopPolynomial:
    """``Delta = A + Kp Bp + Ki Bi + Kd Bd`` for one plant and Padé order.

    Every term is an ascending array of length ``order + 4`` (degree ``order + 3``).
    """

    order: int
    A: np.ndarray
    Bp: np.ndarray
    Bi: np.ndarray
    Bd: np.ndarray

    @property
    def degree(self) -> int:
        return self.A.size - 1

    @property
    def leading(self) -> float:
        """Leading coefficient of Delta: it comes from ``A`` alone, whatever the gains."""
        return float(self.A[-1])

    def coefficients(self, Kp: ArrayLike, Ki: ArrayLike, Kd: ArrayLike) -> np.ndarray:
        """Delta's ascending coefficients, broadcast over the gains: ``(..., degree+1)``."""
        P, Q, D = (np.asarray(g, dtype=float)[..., None] for g in (Kp, Ki, Kd))
        out: np.ndarray = self.A + P * self.Bp + Q * self.Bi + D * self.Bd
        return out


def loop_polynomial(plant: SOPTD, order: int = 3) -> LoopPolynomial:
    """Characteristic polynomial of the PID loop around ``plant`` with an order-``order`` Padé.

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> lp = loop_polynomial(test_bench()["G5"], 3)
    >>> lp.degree
    6
    >>> c = lp.coefficients(1.0, 0.5, 0.2) / lp.leading   # monic
    >>> round(float(c[-1]), 12)
    1.0
    """
    if plant.L <= 0.0:
        raise ValueError("the Padé loop polynomial needs a dead time L > 0")
    num, den = pade_polynomials(plant.L, order)
    P = plant.denominator
    s = np.array([0.0, 1.0])
    n = order + 4
    A = np.convolve(np.convolve(s, P), den)
    Bi = plant.K * num
    Bp = np.convolve(s, Bi)
    Bd = np.convolve(s, Bp)
    return LoopPolynomial(
        order=int(order), A=_pad(A, n), Bp=_pad(Bp, n), Bi=_pad(Bi, n), Bd=_pad(Bd, n)
    )


def controller_transfer_function(gains: Sequence[float]) -> control.TransferFunction:
    """The parallel PID ``Kp + Ki/s + Kd s = (Kd s^2 + Kp s + Ki) / s`` as a python-control
    ``TransferFunction`` (improper, as the paper's controller has no derivative filter).

    Examples
    --------
    >>> c = controller_transfer_function((1.0, 0.5, 2.0))
    >>> c.num[0][0].tolist(), c.den[0][0].tolist()
    ([2.0, 1.0, 0.5], [1.0, 0.0])
    """
    import control

    Kp, Ki, Kd = (float(g) for g in gains)
    return control.tf([Kd, Kp, Ki], [1.0, 0.0])


def loop_transfer_function(
    plant: SOPTD, gains: Sequence[float], pade_order: int = 3
) -> control.TransferFunction:
    """The loop ``C(s) G(s)`` as a python-control ``TransferFunction``, the delay replaced by
    its order-``pade_order`` Padé approximant (the paper's measures use order 3).

    ``control.feedback(loop, 1)`` is the closed loop ``T``; its poles are the roots of the
    characteristic polynomial :func:`loop_polynomial` gives.

    Examples
    --------
    >>> import control
    >>> from pidpole_core import test_bench
    >>> loop = loop_transfer_function(test_bench()["G5"], (0.5, 0.2, 0.3))
    >>> bool(all(control.poles(control.feedback(loop, 1)).real < 0))
    True
    """
    return controller_transfer_function(gains) * plant.to_transfer_function(pade_order)
