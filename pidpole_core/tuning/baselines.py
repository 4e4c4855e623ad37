"""Classical PID tunings for the same plant, to set the robust design beside them.

In this package's plant form the steady-state gain is ``k = K T^2`` and the second-order lag
is ``tau0^2 s^2 + 2 zeta tau0 s + 1`` with ``tau0 = T``; ``theta = L``.

* **SIMC** (Skogestad, J. Process Control 13, 2003), tight setting ``tau_c = theta`` unless
  given: ``zeta >= 1``: lags ``tau1 >= tau2``, series (cascade) PID ``Kc = tau1/(k (tau_c +
  theta))``, ``tauI = min(tau1, 4 (tau_c + theta))``, ``tauD = tau2`` -- the form of his
  tables (:func:`simc_settings`); ``zeta < 1``: ``Kc = 2 zeta tau0/(k (tau_c + theta))``,
  ``tauI = min(2 zeta tau0, 4 (tau_c + theta))``, ``tauD = tau0/(2 zeta)`` in ideal form (no
  series form exists: the zeros are complex).
* **SIMC PI** (same paper): the first-order model ``k e^{-Lf s}/(1 + Tf s)`` (below) with
  ``Kc = Tf/(k (tau_c + Lf))``, ``tauI = min(Tf, 4 (tau_c + Lf))``, ``tau_c = Lf`` unless given.
* **AMIGO** PID (Åström & Hägglund, J. Process Control 14, 2004) on the first-order model:
  ``k Kc = 0.2 + 0.45 Tf/Lf``, ``Ti = Lf (0.4 Lf + 0.8 Tf)/(Lf + 0.1 Tf)``, ``Td = 0.5 Lf
  Tf/(0.3 Lf + Tf)``.
* **IMC** PID (Rivera, Morari & Skogestad, Ind. Eng. Chem. Process Des. Dev. 25, 1986, PID
  for the first-order model with a first-order Padé delay): ``Kc = (2 Tf + Lf)/(2 k (lam +
  Lf))``, ``tauI = Tf + Lf/2``, ``tauD = Tf Lf/(2 Tf + Lf)``, ideal form, with their
  recommended ``lam = max(0.8 Lf, 0.2 Tf)``. (IMC on the second-order model with
  ``tau_c = theta`` coincides with SIMC but for SIMC's cap on ``tauI``, so it adds nothing.)

The first-order model is the one given (``foptd=(k, Tf, Lf)``: the half rule applied to the
*original* plant, as ``pidpole reduce`` records it -- reducing the SOPTD model again would apply
the rule twice), else Skogestad's half rule on the SOPTD (``Tf = tau1 + tau2/2``, ``Lf = theta +
tau2/2``) for ``zeta >= 1``, and for ``zeta < 1``, where the half rule does not apply, the
two-point step-response fit at 28.3 % and 63.2 % (Smith). :func:`baseline_notes` says which
model each rule used and where a rule is used outside the plants its authors designed it for.

All functions return parallel gains ``(Kp, Ki, Kd)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..plants.plant import SOPTD

__all__ = [
    "BASELINES",
    "amigo",
    "baseline_gains",
    "baseline_notes",
    "foptd_model",
    "imc",
    "normalised_dead_time",
    "simc",
    "simc_pi",
    "simc_settings",
]

#: a first-order-plus-dead-time model ``(k, Tf, Lf)``
FOPTD = tuple[float, float, float]

TWO_POINT_LEVELS = (1.0 - math.exp(-1.0 / 3.0), 1.0 - math.exp(-1.0))
#: below this normalised dead time ``Lf/(Lf + Tf)`` a plant is lag-dominant, where AMIGO's
#: PID rule is conservative (Åström & Hägglund 2004) and the first-order model decides
LAG_DOMINANT = 0.2


def _lags(plant: SOPTD) -> tuple[float, float]:
    """Real time constants ``tau1 >= tau2`` for ``zeta >= 1``."""
    root = math.sqrt(max(plant.zeta**2 - 1.0, 0.0))
    return plant.T * (plant.zeta + root), plant.T / (plant.zeta + root)


def _ideal(Kc: float, Ti: float, Td: float) -> tuple[float, float, float]:
    return Kc, Kc / Ti, Kc * Td


def _tau_c(theta: float, tau_c: float | None) -> float:
    if tau_c is None:
        return theta
    tc = float(tau_c)
    if not (math.isfinite(tc) and tc > 0):
        raise ValueError(f"tau_c must be a finite number > 0, got {tau_c!r}")
    return tc


def simc_settings(plant: SOPTD, tau_c: float | None = None) -> dict[str, Any]:
    """SIMC PID settings as Skogestad tabulates them (2003): ``{"form", "Kc", "tauI",
    "tauD", "tau_c"}``, ``form`` ``"series"`` (cascade, ``Kc (1 + 1/(tauI s)) (1 + tauD s)``)
    for ``zeta >= 1`` and ``"ideal"`` (``Kc (1 + 1/(tauI s) + tauD s)``) for ``zeta < 1``.

    Examples
    --------
    Skogestad's Example E4 after the half rule (``tau1 = 2``, ``tau2 = 1.2``, ``theta = 0.77``):

    >>> s = simc_settings(SOPTD.from_lags(1.0, 2.0, 1.2, L=0.77))
    >>> s["form"], round(s["Kc"], 4), round(s["tauI"], 6), round(s["tauD"], 6)
    ('series', 1.2987, 2.0, 1.2)
    """
    k, theta = plant.dc_gain, plant.L
    tc = _tau_c(theta, tau_c)
    if plant.zeta >= 1.0:
        tau1, tau2 = _lags(plant)
        Kc = tau1 / (k * (tc + theta))
        return {
            "form": "series",
            "Kc": Kc,
            "tauI": min(tau1, 4.0 * (tc + theta)),
            "tauD": tau2,
            "tau_c": tc,
        }
    tau0, z = plant.T, plant.zeta
    return {
        "form": "ideal",
        "Kc": 2.0 * z * tau0 / (k * (tc + theta)),
        "tauI": min(2.0 * z * tau0, 4.0 * (tc + theta)),
        "tauD": tau0 / (2.0 * z),
        "tau_c": tc,
    }


def simc(plant: SOPTD, tau_c: float | None = None) -> tuple[float, float, float]:
    """SIMC PID gains (Skogestad 2003), parallel form of :func:`simc_settings`.

    Examples
    --------
    >>> Kp, Ki, Kd = simc(SOPTD.from_lags(1.0, 10.0, 4.0, L=2.0))
    >>> round(Kp, 6), round(Ki, 6), round(Kd, 6)   # Kc = 10/4, tauI = 10, tauD = 4
    (3.5, 0.25, 10.0)
    """
    s = simc_settings(plant, tau_c)
    Kc, ti, td = s["Kc"], s["tauI"], s["tauD"]
    if s["form"] == "series":
        # Kc (1 + 1/(ti s)) (1 + td s) in parallel form
        return Kc * (1.0 + td / ti), Kc / ti, Kc * td
    return _ideal(Kc, ti, td)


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


def foptd_model(plant: SOPTD, foptd: Sequence[float] | None = None) -> FOPTD:
    """First-order-plus-dead-time model ``(k, Tf, Lf)`` of the plant (see module docstring);
    ``foptd`` when given (checked: finite, ``Tf > 0``, ``Lf >= 0``), else the one the plant
    carries (:attr:`SOPTD.foptd`)."""
    if foptd is None:
        foptd = plant.foptd
    if foptd is not None:
        k, Tf, Lf = (float(v) for v in foptd)
        if not (math.isfinite(k) and k != 0 and math.isfinite(Tf) and Tf > 0):
            raise ValueError(f"the first-order model needs k != 0 and Tf > 0, got {foptd}")
        if not (math.isfinite(Lf) and Lf >= 0):
            raise ValueError(f"the first-order model needs Lf >= 0, got {foptd}")
        return k, Tf, Lf
    k = plant.dc_gain
    if plant.zeta >= 1.0:
        tau1, tau2 = _lags(plant)
        return k, tau1 + tau2 / 2.0, plant.L + tau2 / 2.0
    # two-point fit: a first-order lag reaches 1 - e^{-1/3} (28.3 %) at Lf + Tf/3 and
    # 1 - e^{-1} (63.2 %) at Lf + Tf; match the plant's first crossings of those levels
    # both levels are first crossed before the first peak, pi T/sqrt(1 - zeta^2), where the
    # response is 1 + overshoot: a bracket whatever the damping
    peak = math.pi * plant.T / math.sqrt(1.0 - plant.zeta**2)
    t28 = brentq(lambda t: _step(plant, t) - TWO_POINT_LEVELS[0], 1e-12 * plant.T, peak)
    t63 = brentq(lambda t: _step(plant, t) - TWO_POINT_LEVELS[1], 1e-12 * plant.T, peak)
    Tf = 1.5 * (t63 - t28)
    return k, Tf, plant.L + t63 - Tf


def normalised_dead_time(plant: SOPTD, foptd: Sequence[float] | None = None) -> float:
    """``Lf/(Lf + Tf)`` of the first-order model: 0 lag-dominant, 1 delay-dominant."""
    _, Tf, Lf = foptd_model(plant, foptd)
    return Lf / (Lf + Tf)


def simc_pi(
    plant: SOPTD, tau_c: float | None = None, foptd: Sequence[float] | None = None
) -> tuple[float, float, float]:
    """SIMC PI gains (Skogestad 2003) on the first-order model (``Kd = 0``).

    Examples
    --------
    >>> Kp, Ki, Kd = simc_pi(SOPTD.from_lags(1.0, 10.0, 4.0, L=2.0))
    >>> round(Kp, 6), round(Ki, 6), Kd   # Tf = 12, Lf = 4: Kc = 12/8, tauI = min(12, 32)
    (1.5, 0.125, 0.0)
    """
    k, Tf, Lf = foptd_model(plant, foptd)
    tc = _tau_c(Lf, tau_c)
    Kc = Tf / (k * (tc + Lf))
    return Kc, Kc / min(Tf, 4.0 * (tc + Lf)), 0.0


def amigo(plant: SOPTD, foptd: Sequence[float] | None = None) -> tuple[float, float, float]:
    """AMIGO PID gains (Åström & Hägglund 2004) on the first-order model."""
    k, Tf, Lf = foptd_model(plant, foptd)
    Kc = (0.2 + 0.45 * Tf / Lf) / k
    ti = Lf * (0.4 * Lf + 0.8 * Tf) / (Lf + 0.1 * Tf)
    td = 0.5 * Lf * Tf / (0.3 * Lf + Tf)
    return _ideal(Kc, ti, td)


def imc(
    plant: SOPTD, lam: float | None = None, foptd: Sequence[float] | None = None
) -> tuple[float, float, float]:
    """IMC PID gains (Rivera, Morari & Skogestad 1986) on the first-order model."""
    k, Tf, Lf = foptd_model(plant, foptd)
    lam = max(0.8 * Lf, 0.2 * Tf) if lam is None else float(lam)
    Kc = (2.0 * Tf + Lf) / (2.0 * k * (lam + Lf))
    return _ideal(Kc, Tf + Lf / 2.0, Tf * Lf / (2.0 * Tf + Lf))


#: the rules :func:`baseline_gains` applies, by the name documents use
BASELINES = ("SIMC", "SIMC-PI", "AMIGO", "IMC")


def baseline_gains(
    plant: SOPTD,
    *,
    foptd: Sequence[float] | None = None,
    simc_tau_c: float | None = None,
    absent: dict[str, str] | None = None,
) -> dict[str, tuple[float, float, float]]:
    """Gains of every classical baseline for ``plant``: ``foptd`` the first-order model of the
    original plant when one is known (AMIGO, IMC and SIMC-PI use it), ``simc_tau_c`` SIMC's
    closed-loop time constant (default ``theta``). A rule that cannot be applied to the plant
    (its arithmetic overflows, say) is left out and, when ``absent`` is given, the reason put
    there by name: the baselines never raise on a valid plant.

    Examples
    --------
    >>> sorted(baseline_gains(SOPTD.from_lags(1.0, 10.0, 4.0, L=2.0)))
    ['AMIGO', 'IMC', 'SIMC', 'SIMC-PI']
    """
    if simc_tau_c is not None:
        _tau_c(plant.L, simc_tau_c)  # a bad tau_c is the caller's error, not the plant's
    if foptd is not None:
        foptd_model(plant, foptd)
    rules = {
        "SIMC": lambda: simc(plant, simc_tau_c),
        "SIMC-PI": lambda: simc_pi(plant, simc_tau_c, foptd),
        "AMIGO": lambda: amigo(plant, foptd),
        "IMC": lambda: imc(plant, foptd=foptd),
    }
    out: dict[str, tuple[float, float, float]] = {}
    for name in BASELINES:
        try:
            with np.errstate(all="ignore"):
                gains = rules[name]()
        except (ValueError, ArithmeticError) as exc:
            if absent is not None:
                absent[name] = f"{name} cannot be applied to this plant: {exc}"
            continue
        if not all(math.isfinite(g) for g in gains):
            if absent is not None:
                absent[name] = f"{name} gives non-finite gains for this plant"
            continue
        kp, ki, kd = (float(g) for g in gains)
        out[name] = (kp, ki, kd)
    return out


def baseline_notes(
    plant: SOPTD, foptd: Sequence[float] | None = None, *, range_note: bool = True
) -> list[str]:
    """What a reader of the baselines should know: which first-order model AMIGO, IMC and
    SIMC-PI used, and where a rule is applied outside the plants its authors designed it for.

    Examples
    --------
    >>> baseline_notes(SOPTD.from_lags(1.0, 100.0, 1.0, L=1.0))[-1][:41]
    'normalised dead time Lf/(Lf + Tf) = 0.015'
    """
    notes = []
    if foptd is None:
        foptd = plant.foptd
    if foptd is not None:
        notes.append(
            "AMIGO, IMC and SIMC-PI use the first-order model of the original plant "
            "(k {:.4g}, Tf {:.4g}, Lf {:.4g}) the model carries".format(*foptd)
        )
    elif plant.zeta < 1.0:
        notes.append(
            f"zeta = {plant.zeta:.3g} < 1: AMIGO, IMC and SIMC-PI use a first-order model "
            "fitted to the step response at 28.3 % and 63.2 % (the half rule needs real lags); "
            "AMIGO's rules are stated for essentially monotone step responses"
        )
    tau = normalised_dead_time(plant, foptd)
    if range_note and tau < LAG_DOMINANT:  # (a design's notes say it once, for both)
        notes.append(
            f"normalised dead time Lf/(Lf + Tf) = {tau:.2g} < {LAG_DOMINANT}: a lag-dominant "
            "plant, where AMIGO's PID rule is conservative and every rule's result rests on "
            "the first-order model's small delay"
        )
    return notes
