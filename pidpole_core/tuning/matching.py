"""PID gains by coefficient matching against a desired closed-loop polynomial (docs/method.md §5–6).

The desired polynomial has the dominant pair ``Q(s) = s^2 + 2 zc wc s + wc^2`` and ``r + 1``
non-dominant poles, placed by the factor ``m``:

* ``"real"``:    ``(s + m zc wc)^(r+1)``
* ``"complex"``: ``(s^2 + 2 m zc wc s + m^2 wc^2)`` pairs, plus ``(s + m zc wc)`` when ``r + 1``
  is odd
* ``"mixed"``:   as close to half the poles in pairs and half real as possible (ties go to
  pairs): ``(r + 3) // 4`` pairs; for ``r = 3`` that is one pair and two real poles.

Matching the monic ``Delta`` of :mod:`pidpole_core.analysis.loop` with it: ``s^0`` gives ``Ki``,
``s^(r+2)`` gives ``Kd``, and each of ``s^1..s^(r+1)`` gives one candidate ``Kp`` ("s1", ...).
``"lsq"`` is the least-squares ``Kp`` over those ``r + 1`` equations (our extension).

Internally polynomials are coefficient-major, shape ``(degree + 1, n_samples)``, ascending, so
that each coefficient is one contiguous vector.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from ..analysis.loop import LoopPolynomial, loop_polynomial
from ..choices import FORMULAS, POLE_TYPES
from ..exceptions import OptionError
from ..plants.plant import SOPTD

__all__ = ["FORMULAS", "POLE_TYPES", "desired_polynomial", "gains", "kp_expressions"]


def kp_expressions(order: int = 3) -> tuple[str, ...]:
    """Names of the Kp candidates at design order ``order``: ``s1..s(r+1)`` and ``lsq``.

    Examples
    --------
    >>> kp_expressions(3)
    ('s1', 's2', 's3', 's4', 'lsq')
    """
    return (*(f"s{k}" for k in range(1, order + 2)), "lsq")


def _polymul(a: list[np.ndarray], b: list[np.ndarray]) -> list[np.ndarray]:
    """Product of two coefficient-major polynomials given as lists of per-power vectors."""
    out: list[Any] = [0.0] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] = out[i + j] + ai * bj
    return out


def _factor_counts(pole_type: str, order: int) -> tuple[int, int]:
    """(number of complex-construction pairs, number of real poles) among the r+1 non-dominant."""
    n = order + 1
    if pole_type == "real":
        return 0, n
    if pole_type == "complex":
        return n // 2, n % 2
    if pole_type == "mixed":
        pairs = (order + 3) // 4
        return pairs, n - 2 * pairs
    raise OptionError("pole_type", f"must be one of {POLE_TYPES}, got {pole_type!r}")


def _desired_columns(
    pole_type: str, m: np.ndarray, zc: np.ndarray, wc: np.ndarray, order: int
) -> list[np.ndarray]:
    n_pairs, n_real = _factor_counts(pole_type, order)
    one = np.ones_like(wc)
    a = m * zc * wc
    poly = [wc * wc, 2.0 * zc * wc, one]
    pair = [(m * wc) ** 2, 2.0 * a, one]
    for _ in range(n_pairs):
        poly = _polymul(poly, pair)
    for _ in range(n_real):
        poly = _polymul(poly, [a, one])
    return [np.broadcast_to(c, wc.shape) for c in poly]


def desired_polynomial(
    pole_type: str, m: ArrayLike, zeta_cl: ArrayLike, omega_cl: ArrayLike, order: int = 3
) -> np.ndarray:
    """Monic desired closed-loop polynomial, ascending, shape ``broadcast(m, zc, wc) + (r+4,)``.

    Examples
    --------
    >>> desired_polynomial("real", 1.0, 1.0, 1.0, order=1).tolist()  # (s+1)^2 (s+1)^2
    [1.0, 4.0, 6.0, 4.0, 1.0]
    """
    mm, zc, wc = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (m, zeta_cl, omega_cl)))
    cols = _desired_columns(pole_type, mm, zc, wc, order)
    return np.stack(cols, axis=-1)


def _apply_printed(
    pole_type: str, d: list[np.ndarray], m: np.ndarray, zc: np.ndarray, wc: np.ndarray
) -> list[np.ndarray]:
    """Reproduce the paper's three misprints (docs/method.md §6 a–c) in the desired coefficients.

    Each printed closed form equals coefficient matching against a desired polynomial with one
    wrong coefficient, so the printed variant is the same linear solve on altered ``d``.
    """
    d = list(d)
    if pole_type == "real":
        d[5] = 2.0 * zc * wc * (1.0 - 2.0 * m)  # (a) Kd with (1 - 2m)
        d[3] = d[3] - 4.0 * m * zc * wc**3 + 4.0 * m**2 * zc**2 * wc**4  # (b)
    elif pole_type == "mixed":
        d[4] = d[4] - wc**2 + wc**4  # (c)
    return d


def _solve_columns(
    loop: LoopPolynomial, d: list[np.ndarray], kp_from: tuple[str, ...]
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Gains from desired columns ``d``: ``({kp_name: Kp}, Ki, Kd)``."""
    n = loop.degree
    lead = loop.leading
    A, Bp, Bi, Bd = loop.A, loop.Bp, loop.Bi, loop.Bd
    Ki = (lead * d[0] - A[0]) / Bi[0]
    Kd = (lead * d[n - 1] - A[n - 1]) / Bd[n - 1]
    residual = {k: lead * d[k] - A[k] - Ki * Bi[k] - Kd * Bd[k] for k in range(1, n - 1)}
    kps: dict[str, np.ndarray] = {}
    for name in kp_from:
        if name == "lsq":
            # Unweighted least squares over s^1..s^(r+1) of the monic polynomial; a common
            # scale of the equations does not change the minimiser.
            num = cast(np.ndarray, sum(Bp[k] * residual[k] for k in residual))
            kps[name] = num / float(np.sum(Bp[1 : n - 1] ** 2))
        else:
            k = int(name[1:])
            kps[name] = residual[k] / Bp[k]
    return kps, Ki, Kd


def _check_choice(name: str, value: object, choices: Sequence[object]) -> None:
    if value not in choices:
        raise OptionError(name, f"must be one of {', '.join(map(str, choices))}; got {value!r}")


def gains(
    plant: SOPTD,
    m: ArrayLike,
    zeta_cl: ArrayLike,
    omega_cl: ArrayLike,
    pole_type: str = "real",
    kp_from: str = "s1",
    formulas: str = "derived",
    pade_order: int = 3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PID gains ``(Kp, Ki, Kd)`` placing the dominant poles at ``zeta_cl``, ``omega_cl``.

    Parameters
    ----------
    plant : SOPTD
        The process, with ``L > 0``.
    m, zeta_cl, omega_cl : array_like
        Non-dominance factor, closed-loop damping and natural frequency; broadcast together.
    pole_type : {"complex", "real", "mixed"}
        Construction of the non-dominant poles.
    kp_from : str
        Which coefficient equation gives ``Kp``: ``"s1"`` .. ``"s(r+1)"`` or ``"lsq"``.
    formulas : {"derived", "printed"}
        ``"printed"`` reproduces the paper's misprinted closed forms (order 3 only).
    pade_order : int
        Design order ``r`` of the Padé delay model.

    Returns
    -------
    Kp, Ki, Kd : ndarray
        Arrays of the broadcast shape of the specifications.

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> g = test_bench()["G5"]
    >>> Kp, Ki, Kd = gains(g, 2.0, 1.0, 0.5, pole_type="real")
    >>> float(Ki) == 2.0**4 * 0.5**6 * g.L**3 / (120 * g.K)   # closed form, docs/method.md §6
    True
    """
    if not isinstance(plant, SOPTD):
        raise TypeError("plant must be an SOPTD")
    _check_choice("pole_type", pole_type, POLE_TYPES)
    _check_choice("formulas", formulas, FORMULAS)
    _check_choice("kp_from", kp_from, kp_expressions(pade_order))
    if formulas == "printed" and pade_order != 3:
        raise ValueError("formulas='printed' exists only for the paper's design order 3")
    specs = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (m, zeta_cl, omega_cl)))
    shape = specs[0].shape
    mm, zc, wc = (v.ravel() for v in specs)
    loop = loop_polynomial(plant, pade_order)
    d = _desired_columns(pole_type, mm, zc, wc, pade_order)
    if formulas == "printed":
        d = _apply_printed(pole_type, d, mm, zc, wc)
    kps, Ki, Kd = _solve_columns(loop, d, (kp_from,))
    return kps[kp_from].reshape(shape), Ki.reshape(shape), Kd.reshape(shape)
