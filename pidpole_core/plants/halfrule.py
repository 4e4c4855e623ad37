"""Model reduction to an SOPTD model by Skogestad's half rule (docs/method.md §17).

For a stable ``G(s) = k prod(-T_j^inv s + 1) prod(T_j^0 s + 1) / prod(tau_i s + 1) e^{-theta s}``
with real lags ``tau_1 >= tau_2 >= ...`` (Skogestad, "Simple analytic rules for model reduction
and PID controller tuning", J. Process Control 13 (2003) 291-309):

* a right-half-plane zero ``(-T s + 1)`` adds ``T`` to the delay (``e^{-T s}``);
* a left-half-plane zero ``(T0 s + 1)`` cancels against the smallest lag ``tau0 >= T0``,
  leaving the lag ``tau0 - T0``; a zero slower than every lag is outside the rule (error);
* the second-order model keeps ``tau_1``, takes ``tau_2 + tau_3/2`` as its second lag and adds
  ``tau_3/2`` and every smaller lag to the delay.

A dominant complex pair (slower than every real lag) is kept as it is and the real lags go to
the delay whole; complex poles that are not dominant, unstable poles, an integrator or more
zeros than poles are outside the rule and raise ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import OptionError
from .plant import SOPTD

__all__ = ["HalfRule", "half_rule"]


@dataclass(frozen=True)
class HalfRule:
    """The reduction: the ``plant``, the two ``lags`` kept (empty for a kept complex pair), the
    effective ``delay`` and the ``steps`` taken, in words; ``to_dict()`` is its JSON form."""

    plant: SOPTD
    lags: list[float]
    delay: float
    steps: list[str]

    def to_dict(self) -> dict[str, Any]:
        g = self.plant
        return {
            "plant": {"K": g.K, "L": g.L, "T": g.T, "zeta": g.zeta},
            "dc_gain": g.dc_gain,
            "lags": list(self.lags),
            "delay": self.delay,
            "steps": list(self.steps),
        }


def _coefficients(sys: Any) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(sys, "num") and hasattr(sys, "den"):  # a python-control TransferFunction
        num, den = sys.num, sys.den
        if len(num) != 1 or len(num[0]) != 1:
            raise ValueError("the transfer function must be single-input single-output")
        return np.atleast_1d(np.asarray(num[0][0], float)), np.atleast_1d(
            np.asarray(den[0][0], float)
        )
    num, den = sys
    return np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))


def half_rule(sys: Any, delay: float = 0.0) -> HalfRule:
    """The SOPTD model of ``sys`` (a python-control ``TransferFunction`` or descending
    ``(num, den)``) with dead time ``delay``, by the half rule.

    Examples
    --------
    >>> r = half_rule(([1.0], np.poly([-1.0, -5.0, -25.0, -125.0])), 0.0)  # 1/((s+1)..)
    >>> [round(v, 6) for v in r.lags], round(r.delay, 6)
    ([1.0, 0.22], 0.028)
    """
    num, den = _coefficients(sys)
    num = np.trim_zeros(num, "f")
    den = np.trim_zeros(den, "f")
    delay = float(delay)
    if not (math.isfinite(delay) and delay >= 0):
        raise OptionError("delay", "must be a finite number >= 0")
    if num.size == 0 or den.size == 0:
        raise ValueError("the numerator and denominator must be non-zero")
    if num.size > den.size:
        raise ValueError("the transfer function is improper (more zeros than poles)")
    if den[-1] == 0:
        raise ValueError("the half rule needs a plant without an integrator (a pole at s = 0)")
    k = float(num[-1] / den[-1])
    if k == 0:
        raise ValueError("the plant has a zero at s = 0 (no steady-state gain)")
    poles, zeros = np.roots(den), np.roots(num) if num.size > 1 else np.array([])
    if np.any(poles.real >= 0):
        raise ValueError("the half rule needs a stable plant (every pole in the left half-plane)")
    # repeated roots come back from np.roots split by ~eps^(1/m): treat as real what is
    # real to 1e-3 (a pair that close to critical damping is two equal lags anyway)
    tol = 1e-3
    real = [float(-1.0 / p.real) for p in poles if abs(p.imag) <= tol * abs(p)]
    pairs = [p for p in poles if p.imag > tol * abs(p)]
    steps = []
    theta = delay
    lags = sorted(real, reverse=True)
    for z in zeros:
        if abs(z.imag) > tol * abs(z):
            raise ValueError("complex zeros are outside the half rule")
        T0 = float(-1.0 / z.real)  # zero (T0 s + 1); T0 < 0 is a right-half-plane zero
        if T0 < 0:
            theta += -T0
            steps.append(f"RHP zero (-{-T0:.6g}s+1): +{-T0:.6g} to the delay")
            continue
        bigger = [tau for tau in lags if tau >= T0]
        if not bigger:
            raise ValueError(
                f"the zero ({T0:.6g}s+1) is slower than every lag: outside the half rule"
            )
        tau0 = min(bigger)
        lags.remove(tau0)
        rest = tau0 - T0
        steps.append(f"LHP zero ({T0:.6g}s+1) against the lag {tau0:.6g}: lag {rest:.6g}")
        if rest > 0:
            lags.append(rest)
        lags.sort(reverse=True)
    if len(pairs) > 1:
        raise ValueError("more than one complex pair: outside the half rule")
    if pairs:
        p = pairs[0]
        pair_tau = -1.0 / p.real
        if lags and max(lags) > pair_tau:
            raise ValueError("the complex poles are not dominant: outside the half rule")
        theta += sum(lags)
        steps.append(f"dominant complex pair kept; real lags {lags} to the delay")
        w2, two_zw = float(abs(p) ** 2), float(-2.0 * p.real)
        plant = SOPTD.from_polynomial(k * w2, 1.0, two_zw, w2, theta)
        return HalfRule(plant=plant, lags=[], delay=theta, steps=steps)
    if len(lags) < 2:
        raise ValueError("a second-order model needs at least two lags")
    tau1, tau2 = lags[0], lags[1]
    if len(lags) > 2:
        half = lags[2] / 2.0
        tau2 += half
        theta += half + sum(lags[3:])
        steps.append(f"half rule: lag {lags[2]:.6g} split, lags {lags[3:]} to the delay")
    plant = SOPTD.from_lags(k, tau1, tau2, theta)
    return HalfRule(plant=plant, lags=[tau1, tau2], delay=theta, steps=steps)
