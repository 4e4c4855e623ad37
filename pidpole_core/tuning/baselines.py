"""Classical PID tunings for the same plant, to set the robust design beside them.

In this package's plant form the steady-state gain is ``k = K T^2`` and the second-order lag
is ``tau0^2 s^2 + 2 zeta tau0 s + 1`` with ``tau0 = T``; ``theta = L``.

* **SIMC** (Skogestad, J. Process Control 13, 2003), tight setting ``tau_c = theta``:
  ``zeta >= 1``: lags ``tau1 >= tau2``, series PID ``Kc = tau1/(k (tau_c + theta))``,
  ``tauI = min(tau1, 4 (tau_c + theta))``, ``tauD = tau2``;
  ``zeta < 1``: ``Kc = 2 zeta tau0/(k (tau_c + theta))``, ``tauI = min(2 zeta tau0,
  4 (tau_c + theta))``, ``tauD = tau0/(2 zeta)`` in ideal form.
* **AMIGO** PID (Åström & Hägglund, J. Process Control 14, 2004) on a first-order model
  ``k e^{-Lf s}/(1 + Tf s)``: ``k Kc = 0.2 + 0.45 Tf/Lf``, ``Ti = Lf (0.4 Lf + 0.8 Tf)/(Lf +
  0.1 Tf)``, ``Td = 0.5 Lf Tf/(0.3 Lf + Tf)``. The first-order model is Skogestad's half rule
  (``Tf = tau1 + tau2/2``, ``Lf = theta + tau2/2``) for ``zeta >= 1``; for ``zeta < 1``, where the
  half rule does not apply, the two-point step-response fit at 28.3 % and 63.2 % (Smith).
* **IMC** PID (Rivera, Morari & Skogestad, Ind. Eng. Chem. Process Des. Dev. 25, 1986, PID
  for the first-order model with a first-order Padé delay): ``Kc = (2 Tf + Lf)/(2 k (lam +
  Lf))``, ``tauI = Tf + Lf/2``, ``tauD = Tf Lf/(2 Tf + Lf)``, ideal form, with their
  recommended ``lam = max(0.8 Lf, 0.2 Tf)``. (IMC on the second-order model with
  ``tau_c = theta`` coincides with SIMC but for SIMC's cap on ``tauI``, so it adds nothing.)

All are returned as parallel gains ``(Kp, Ki, Kd)``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ..plants.plant import SOPTD

__all__ = ["BASELINES", "amigo", "baseline_gains", "foptd_model", "imc", "simc"]


TWO_POINT_LEVELS = (1.0 - math.exp(-1.0 / 3.0), 1.0 - math.exp(-1.0))


def _lags(plant: SOPTD) -> tuple[float, float]:
    """Real time constants ``tau1 >= tau2`` for ``zeta >= 1``."""
    root = math.sqrt(max(plant.zeta**2 - 1.0, 0.0))
    return plant.T * (plant.zeta + root), plant.T / (plant.zeta + root)


def _ideal(Kc: float, Ti: float, Td: float) -> tuple[float, float, float]:
    return Kc, Kc / Ti, Kc * Td


def simc(plant: SOPTD, tau_c: float | None = None) -> tuple[float, float, float]:
    """SIMC PID gains (Skogestad 2003).

    Examples
    --------
    >>> Kp, Ki, Kd = simc(SOPTD.from_lags(1.0, 10.0, 4.0, L=2.0))
    >>> round(Kp, 6), round(Ki, 6), round(Kd, 6)   # Kc = 10/4, tauI = 10, tauD = 4
    (3.5, 0.25, 10.0)
    """
    k, theta = plant.dc_gain, plant.L
    tc = theta if tau_c is None else float(tau_c)
    if plant.zeta >= 1.0:
        tau1, tau2 = _lags(plant)
        Kc = tau1 / (k * (tc + theta))
        ti = min(tau1, 4.0 * (tc + theta))
        # series PID Kc (1 + 1/(ti s)) (1 + td s) in parallel form
        return Kc * (1.0 + tau2 / ti), Kc / ti, Kc * tau2
    tau0, z = plant.T, plant.zeta
    Kc = 2.0 * z * tau0 / (k * (tc + theta))
    return _ideal(Kc, min(2.0 * z * tau0, 4.0 * (tc + theta)), tau0 / (2.0 * z))


def _step(plant: SOPTD, t: float) -> float:
    """Normalised step response of the delay-free second-order lag at time ``t``."""
    z, T = plant.zeta, plant.T
    if t <= 0:
        return 0.0
    if abs(z - 1.0) < 1e-9:
        x = t / T
        return 1.0 - (1.0 + x) * math.exp(-x)
    if z > 1.0:
        t1, t2 = _lags(plant)
        return 1.0 - (t1 * math.exp(-t / t1) - t2 * math.exp(-t / t2)) / (t1 - t2)
    wd = math.sqrt(1.0 - z * z) / T
    phi = math.acos(z)
    return 1.0 - math.exp(-z * t / T) * math.sin(wd * t + phi) / math.sqrt(1.0 - z * z)


def foptd_model(plant: SOPTD) -> tuple[float, float, float]:
    """First-order-plus-dead-time model ``(k, Tf, Lf)`` of the plant (see module docstring)."""
    k = plant.dc_gain
    if plant.zeta >= 1.0:
        tau1, tau2 = _lags(plant)
        return k, tau1 + tau2 / 2.0, plant.L + tau2 / 2.0
    # two-point fit: a first-order lag reaches 1 - e^{-1/3} (28.3 %) at Lf + Tf/3 and
    # 1 - e^{-1} (63.2 %) at Lf + Tf; match the plant's first crossings of those levels
    span = 20.0 * plant.T
    t28 = brentq(lambda t: _step(plant, t) - TWO_POINT_LEVELS[0], 1e-12, span)
    t63 = brentq(lambda t: _step(plant, t) - TWO_POINT_LEVELS[1], 1e-12, span)
    Tf = 1.5 * (t63 - t28)
    return k, Tf, plant.L + t63 - Tf


def amigo(plant: SOPTD) -> tuple[float, float, float]:
    """AMIGO PID gains (Åström & Hägglund 2004) on the first-order model."""
    k, Tf, Lf = foptd_model(plant)
    Kc = (0.2 + 0.45 * Tf / Lf) / k
    ti = Lf * (0.4 * Lf + 0.8 * Tf) / (Lf + 0.1 * Tf)
    td = 0.5 * Lf * Tf / (0.3 * Lf + Tf)
    return _ideal(Kc, ti, td)


def imc(plant: SOPTD, lam: float | None = None) -> tuple[float, float, float]:
    """IMC PID gains (Rivera, Morari & Skogestad 1986) on the first-order model."""
    k, Tf, Lf = foptd_model(plant)
    lam = max(0.8 * Lf, 0.2 * Tf) if lam is None else float(lam)
    Kc = (2.0 * Tf + Lf) / (2.0 * k * (lam + Lf))
    return _ideal(Kc, Tf + Lf / 2.0, Tf * Lf / (2.0 * Tf + Lf))


BASELINES = {"SIMC": simc, "AMIGO": amigo, "IMC": imc}


def baseline_gains(plant: SOPTD) -> dict[str, tuple[float, float, float]]:
    """Gains of every classical baseline for ``plant``."""
    out: dict[str, tuple[float, float, float]] = {}
    for name, rule in BASELINES.items():
        gains = rule(plant)
        if not all(np.isfinite(gains)):
            raise ValueError(f"{name} rule gave non-finite gains for {plant}")
        kp, ki, kd = (float(g) for g in gains)
        out[name] = (kp, ki, kd)
    return out
