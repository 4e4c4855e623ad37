"""Model reduction to an SOPTD model by Skogestad's half rule (docs/method.md §17).

For a stable ``G(s) = k prod(-T_j^inv s + 1) prod(T_j^0 s + 1) / prod(tau_i s + 1) e^{-theta s}``
with real lags ``tau_1 >= tau_2 >= ...`` (Skogestad, "Simple analytic rules for model reduction
and PID controller tuning", J. Process Control 13 (2003) 291-309):

* a right-half-plane zero ``(-T s + 1)`` adds ``T`` to the delay (``e^{-T s}``);
* a left-half-plane zero ``(T0 s + 1)`` is taken with its neighbouring lag ``tau0`` (the
  smallest lag ``>= T0``, else the largest) by his rules T1-T3, which depend on the model's
  effective delay without the pair (docs/method.md §17): ``tau0 - T0`` is left as a lag when
  ``tau0 <= 5 theta``, the gain scaled by ``T0/tau0`` when ``tau0 >= T0 >= 5 theta``, and so on;
* the second-order model keeps ``tau_1``, takes ``tau_2 + tau_3/2`` as its second lag and adds
  ``tau_3/2`` and every smaller lag to the delay;
* the first-order model (``foptd``, as Skogestad tabulates it beside the second-order one) takes
  ``tau_1 + tau_2/2`` as its lag and adds ``tau_2/2`` and every smaller lag to the delay. The
  rules that need a first-order model (AMIGO, IMC, SIMC PI) should use it: reducing the
  second-order model again applies the rule twice.

A dominant complex pair (slower than every real lag) is kept as it is and the real lags go to
the delay whole; complex poles that are not dominant, unstable poles, an integrator or more
zeros than poles are outside the rule and raise ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..exceptions import OptionError
from .plant import SOPTD

__all__ = ["HalfRule", "clustered_roots", "half_rule", "half_rule_of_lags"]


@dataclass(frozen=True)
class HalfRule:
    """The reduction: the ``plant``, the two ``lags`` kept (empty for a kept complex pair), the
    effective ``delay``, the ``steps`` taken, in words, and the first-order model ``foptd``
    ``(k, Tf, Lf)`` (``None`` for a kept complex pair); ``to_dict()`` is its JSON form."""

    plant: SOPTD
    lags: list[float]
    delay: float
    steps: list[str]
    foptd: tuple[float, float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        g = self.plant
        return {
            "plant": {"K": g.K, "L": g.L, "T": g.T, "zeta": g.zeta},
            "dc_gain": g.dc_gain,
            "lags": list(self.lags),
            "delay": self.delay,
            "steps": list(self.steps),
            "foptd": None
            if self.foptd is None
            else dict(zip(("dc_gain", "T", "L"), self.foptd, strict=True)),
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


def clustered_roots(coefficients: Any) -> np.ndarray:
    """The roots of a polynomial (descending coefficients), a repeated root given at its
    cluster's mean as often as it repeats.

    A root of multiplicity ``m`` comes back from a root finder split into ``m`` roots about
    ``eps^(1/m)`` of its size apart (1/(s+1)^6: pairs ~2e-3 off the real axis); roots that lie
    that close to each other, for the size of the cluster they form, agree to the root
    finder's accuracy and are one root.

    Examples
    --------
    >>> r = clustered_roots(np.poly([-1.0] * 6))
    >>> bool(np.allclose(r, -1.0, atol=1e-12)), bool(np.all(r.imag == 0))
    (True, True)
    """
    remaining = [complex(r) for r in np.roots(np.asarray(coefficients, float))]
    eps = float(np.finfo(float).eps)
    out: list[complex] = []
    while remaining:
        p = remaining[0]
        size = max(abs(p), 1e-300)
        by_distance = sorted(remaining, key=lambda q: abs(q - p))
        cluster = [p]
        for k in range(len(remaining), 1, -1):
            # the k roots nearest p, if all lie within the spread of a k-fold root
            near = by_distance[:k]
            if max(abs(q - p) for q in near) <= 20.0 * eps ** (1.0 / k) * size:
                cluster = near
                break
        for q in cluster:
            remaining.remove(q)
        centre = complex(np.mean(cluster))
        if len(cluster) > 1 and abs(centre.imag) <= 20.0 * eps ** (1.0 / len(cluster)) * size:
            centre = complex(centre.real, 0.0)  # a repeated real root
        out += [centre] * len(cluster)
    return np.array(out)


def half_rule_of_lags(
    gain: float,
    lags: Any,
    lead_zeros: Any = (),
    delay: float = 0.0,
) -> HalfRule:
    """The half rule of a factored plant ``gain prod(T0 s + 1) / prod(tau s + 1) e^{-delay s}``:
    ``lags`` the time constants ``tau`` (any order, repeats allowed), ``lead_zeros`` the zeros'
    ``T0`` (negative for a right-half-plane zero); no root finding.

    Examples
    --------
    >>> r = half_rule_of_lags(1.0, [1.0] * 6)   # 1/(s+1)^6
    >>> r.lags, r.delay
    ([1.0, 1.5], 3.5)
    """
    gain, delay = float(gain), float(delay)
    if not (math.isfinite(gain) and gain != 0):
        raise OptionError("gain", "must be a finite non-zero number")
    if not (math.isfinite(delay) and delay >= 0):
        raise OptionError("delay", "must be a finite number >= 0")
    taus = [float(v) for v in np.atleast_1d(np.asarray(lags, float))]
    if not taus or not all(math.isfinite(v) and v > 0 for v in taus):
        raise OptionError("lags", "must be time constants > 0")
    zeros_t0 = [float(v) for v in np.atleast_1d(np.asarray(lead_zeros, float))]
    if not all(math.isfinite(v) and v != 0 for v in zeros_t0):
        raise OptionError("lead_zeros", "must be finite non-zero time constants")
    return _reduce(gain, sorted(taus, reverse=True), [], zeros_t0, delay)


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
    # repeated roots come back split by ~eps^(1/m): clustered, they are one root again
    poles = clustered_roots(den)
    zeros = clustered_roots(num) if num.size > 1 else np.array([])
    if np.any(poles.real >= 0):
        raise ValueError("the half rule needs a stable plant (every pole in the left half-plane)")
    # a pair this close to critical damping is two equal lags anyway
    tol = 1e-3
    real = [float(-1.0 / p.real) for p in poles if abs(p.imag) <= tol * abs(p)]
    pairs = [complex(p) for p in poles if p.imag > tol * abs(p)]
    t0s = []
    for z in zeros:
        if abs(z.imag) > tol * abs(z):
            raise ValueError("complex zeros are outside the half rule")
        t0s.append(float(-1.0 / z.real))  # zero (T0 s + 1); T0 < 0 is a right-half-plane zero
    return _reduce(k, sorted(real, reverse=True), pairs, t0s, delay)


def _model_delay(order: int, lags: list[float], theta: float) -> float:
    """The effective delay of the model of ``order`` (2, 1, or 0 for a kept complex pair,
    whose real lags all go to the delay) made of the descending ``lags``."""
    if order == 0:
        return theta + sum(lags)
    if len(lags) <= order:
        return theta
    return theta + lags[order] / 2.0 + sum(lags[order + 1 :])


def _zero_rule(
    T0: float, lags: list[float], theta: float, order: int
) -> tuple[float, list[float], str]:
    """Skogestad's rules T1-T3 for one zero ``(T0 s + 1)`` against a neighbouring lag
    ``tau0`` (the closest larger one, else the largest): ``(gain factor, the lags after, the
    rule in words)``. ``theta`` is the delay before the lags' share.

    The rules need the model's effective delay; it is taken as the model's without the zero
    and its lag (the delay the other lags leave), not iterated through the lag rule T3 leaves:
    that lag raises the delay, which raises ``5 theta``, which lengthens the lag, so an
    iteration jumps at the boundary between T2 and T3. So taken, the rules meet at every
    boundary (T1 = T2 at ``T0 = tau0``, T2 = T3 at ``T0 = 5 theta``, T1 = T1a at ``tau0 =
    theta``, T1a = T1b at ``T0 = theta``). When the pair would leave the model fewer lags
    than its order (two lags and a lead zero, for the second-order model), it leaves the lag
    ``tau0 - T0`` whatever the delay (T3 with ``tau0`` itself, continuous in ``T0``); a zero
    slower than both lags of such a plant is refused.
    """
    larger = [tau for tau in lags if tau >= T0]
    tau0 = min(larger) if larger else max(lags)
    rest = list(lags)
    rest.remove(tau0)
    th = _model_delay(order, rest, theta)
    if T0 >= tau0:  # the zero is slower than every lag: rules T1, T1a, T1b
        if tau0 >= th:
            factor, left, rule = T0 / tau0, rest, "T1: gain T0/tau0"
        elif T0 >= th:
            factor, left, rule = T0 / th, rest, "T1a: gain T0/theta"
        else:
            factor, left, rule = 1.0, rest, "T1b: gain 1"
    elif len(rest) < order:
        # the pair must leave a lag, whatever the delay (continuous in T0): T3 with tau0
        factor, left = 1.0, sorted([*rest, tau0 - T0], reverse=True)
        rule = f"T3 with tau0: lag {tau0 - T0:.6g} (the model keeps its {order} lags)"
    elif T0 >= 5.0 * th:
        factor, left, rule = T0 / tau0, rest, "T2: gain T0/tau0"
    else:
        tt = min(tau0, 5.0 * th)
        factor = tt / tau0
        left = sorted([*rest, tt - T0], reverse=True) if tt > T0 else rest
        rule = f"T3: gain {factor:.6g}, lag {tt - T0:.6g}"
    return factor, left, f"LHP zero ({T0:.6g}s+1) against the lag {tau0:.6g}: rule {rule}"


def _reduce(
    k: float, lags: list[float], pairs: list[complex], zeros_t0: list[float], delay: float
) -> HalfRule:
    """The rule on a factored plant: real ``lags`` (descending), complex pole ``pairs``, the
    zeros' time constants and the delay. A left-half-plane zero is approximated by Skogestad's
    rules T1-T3 against the model of each order (its effective delay decides), so the
    second- and first-order models may take it differently."""
    if len(pairs) > 1:
        raise ValueError("more than one complex pair: outside the half rule")
    steps = []
    theta = delay
    for T0 in zeros_t0:
        if T0 < 0:
            theta += -T0
            steps.append(f"RHP zero (-{-T0:.6g}s+1): +{-T0:.6g} to the delay")

    def with_zeros(order: int) -> tuple[float, list[float], list[str]]:
        gain, kept, said = k, sorted(lags, reverse=True), []
        for T0 in sorted((z for z in zeros_t0 if z > 0), reverse=True):
            if not kept:
                raise ValueError(f"the zero ({T0:.6g}s+1) has no lag to cancel against")
            factor, kept, words = _zero_rule(T0, kept, theta, order)
            gain *= factor
            said.append(words)
        return gain, kept, said

    if pairs:
        p = pairs[0]
        pair_tau = -1.0 / p.real
        gain, real, said = with_zeros(0)
        if real and max(real) > pair_tau:
            raise ValueError("the complex poles are not dominant: outside the half rule")
        steps += said
        theta_pair = theta + sum(real)
        steps.append(f"dominant complex pair kept; real lags {real} to the delay")
        w2, two_zw = float(abs(p) ** 2), float(-2.0 * p.real)
        plant = SOPTD.from_polynomial(gain * w2, 1.0, two_zw, w2, theta_pair)
        return HalfRule(plant=plant, lags=[], delay=theta_pair, steps=steps)
    gain, second, said = with_zeros(2)
    steps += said
    if len(second) < 2:
        raise ValueError("a second-order model needs at least two lags")
    k1, first, said1 = with_zeros(1)
    if said1 != said:
        steps += [f"first-order model: {w}" for w in said1]
    foptd = (
        k1,
        first[0] + (first[1] / 2.0 if len(first) > 1 else 0.0),
        _model_delay(1, first, theta),
    )
    tau1, tau2 = second[0], second[1]
    if len(second) > 2:
        tau2 += second[2] / 2.0
        steps.append(f"half rule: lag {second[2]:.6g} split, lags {second[3:]} to the delay")
    theta2 = _model_delay(2, second, theta)
    plant = SOPTD.from_lags(gain, tau1, tau2, theta2)
    plant = replace(plant, foptd=foptd)  # the rules that need a first-order model take it
    return HalfRule(plant=plant, lags=[tau1, tau2], delay=theta2, steps=steps, foptd=foptd)
