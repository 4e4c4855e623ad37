"""Which controller to use: the robust designs and the classical rules, judged by one rule.

A design gives up to three robust controllers (one per pole type) and the classical rules give
four more (:mod:`.baselines`); a user needs one answer. The rule (docs/method.md §20):

1. a candidate must be implementable: closed-loop stable with the true delay and every
   standard-form parameter positive (``Kc, Ti, Td > 0``; a negative one is flagged, never
   recommended);
2. of the candidates that meet the robustness target (``Ms <= max_ms`` with the true delay,
   :data:`DEFAULT_MAX_MS` unless the design set one, and ``Pm >= min_pm`` when set), the one
   with the smallest load-disturbance IAE (a unit load step at the plant input);
3. when none meets the target, the one with the smallest ``Ms``, said plainly.

The robust designs and the rules are ranked together, so when SIMC, AMIGO or IMC is the better
controller for the plant, the recommendation is that rule, and the ``reason`` says so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ..analysis.measures import evaluate
from ..implement.forms import implementable, series_form, standard_form
from ..plants.plant import SOPTD
from .baselines import (
    LAG_DOMINANT,
    baseline_gains,
    baseline_notes,
    normalised_dead_time,
    simc_settings,
)

__all__ = [
    "DEFAULT_MAX_MS",
    "DELAY_DOMINANT",
    "classical_controllers",
    "design_notes",
    "implementable",  # re-exported from implement.forms
    "recommend",
    "rule_series",
]

#: the robustness target when the design sets none: Ms <= 2 bounds the gain margin below by
#: Ms/(Ms - 1) = 2 and the phase margin by 2 asin(1/(2 Ms)) = 29 degrees, the upper end of the
#: range 1.2..2 of reasonable Ms (Åström & Hägglund, PID Controllers, 1995)
DEFAULT_MAX_MS = 2.0
#: above this normalised dead time a plant is delay-dominant: measured, on the bench's G7, G8,
#: G9 (0.65..0.88) every robust design has a negative Kc, Ti or Td, and on plants with lags 1
#: and 0.1 and delays 2..20 (0.66..0.95) every one has Ms > 2: the recommendation is a rule
DELAY_DOMINANT = 0.6


def classical_controllers(
    plant: SOPTD,
    *,
    pade_order: int = 3,
    foptd: Sequence[float] | None = None,
    simc_tau_c: float | None = None,
) -> dict[str, dict[str, Any]]:
    """SIMC, SIMC-PI, AMIGO and IMC for ``plant`` with the measures of the robust designs
    (``{"gains", "standard", "measures"}`` each; ``pade_order`` of the measures' loop).
    A rule that cannot be applied to the plant is ``{"gains": None, "reason": ...}``."""
    absent: dict[str, str] = {}
    rules = baseline_gains(plant, foptd=foptd, simc_tau_c=simc_tau_c, absent=absent)
    out: dict[str, dict[str, Any]] = {}
    for name, gains in rules.items():
        ev = evaluate(plant, gains, pade_order=pade_order)
        out[name] = {
            "gains": dict(zip(("Kp", "Ki", "Kd"), gains, strict=True)),
            "standard": standard_form(*gains),
            "series": rule_series(plant, name, gains, simc_tau_c),
            "measures": {"stable": ev.stable, **ev.measures, "exact": ev.exact},
        }
    out.update({name: {"gains": None, "reason": why} for name, why in absent.items()})
    return out


def rule_series(
    plant: SOPTD, name: str, gains: Sequence[float], simc_tau_c: float | None = None
) -> dict[str, float] | None:
    """The series (cascade) form of a rule's gains, ``None`` where the zeros are complex;
    SIMC's as Skogestad tabulates it (his ``Kc, tauI, tauD`` on the lags)."""
    if name == "SIMC":
        simc = simc_settings(plant, simc_tau_c)
        if simc["form"] == "series":
            return {"Kc": simc["Kc"], "Ti": simc["tauI"], "Td": simc["tauD"]}
    return series_form(*gains)


def _finite(v: Any) -> float:
    return float(v) if v is not None and math.isfinite(float(v)) else math.inf


def recommend(
    robust: Mapping[str, Mapping[str, Any] | None],
    classical: Mapping[str, Mapping[str, Any]],
    *,
    max_ms: float | None = None,
    min_pm: float | None = None,
) -> dict[str, Any]:
    """The controller to use among the robust designs (``robust[pole_type]``, as in a design
    document) and the classical rules (:func:`classical_controllers`), by the rule of the
    module docstring.

    Returns ``{"controller", "source" ("robust" or "classical"), "gains", "standard", "Ms",
    "Pm", "Gm", "IAE_ld", "meets_target", "target": {"Ms", "Pm"}, "reason", "flagged"}``;
    ``flagged`` lists the controllers left out and why. ``controller`` is ``None`` when no
    candidate is stable with the true delay.

    Examples
    --------
    >>> from pidpole_core import design, test_bench
    >>> g = test_bench()["G5"]
    >>> res = design(g, 20000, 1, preset="published")
    >>> rec = recommend(res.robust, classical_controllers(g))
    >>> rec["meets_target"], rec["target"]["Ms"]
    (True, 2.0)
    """
    target = DEFAULT_MAX_MS if max_ms is None else float(max_ms)
    rows: list[tuple[str, str, Mapping[str, Any]]] = []
    for pt, r in robust.items():
        if r is not None:
            rows.append((f"robust-{pt}", "robust", r))
    for name, c in classical.items():
        if c.get("gains") is not None:
            rows.append((name, "classical", c))
    flagged: list[dict[str, str]] = []
    candidates = []
    for name, source, r in rows:
        m = r["measures"]
        exact = m.get("exact") or {}
        gains = r["gains"] if source == "classical" else {k: r[k] for k in ("Kp", "Ki", "Kd")}
        if not exact.get("stable"):
            flagged.append({"controller": name, "why": "unstable with the true delay"})
            continue
        if not implementable(r.get("standard"), pi=gains["Kd"] == 0):
            flagged.append(
                {"controller": name, "why": "a negative standard-form parameter (Kc, Ti or Td)"}
            )
            continue
        ms, pm = _finite(exact.get("Ms")), exact.get("Pm")
        meets = ms <= target and (min_pm is None or (pm is not None and pm >= min_pm))
        candidates.append(
            {
                "controller": name,
                "source": source,
                "gains": dict(gains),
                "standard": r.get("standard"),
                "Ms": exact.get("Ms"),
                "Pm": pm,
                "Gm": exact.get("Gm"),
                "IAE_ld": m.get("IAE_ld"),
                "meets_target": meets,
            }
        )
    out: dict[str, Any] = {"target": {"Ms": target, "Pm": min_pm}, "flagged": flagged}
    if not candidates:
        return out | {
            "controller": None,
            "source": None,
            "meets_target": False,
            "reason": "no controller is stable with the true delay and implementable",
        }
    meeting = [c for c in candidates if c["meets_target"]]
    what = f"Ms <= {target:g}" + (f" and Pm >= {min_pm:g} deg" if min_pm is not None else "")
    if meeting:
        best = min(meeting, key=lambda c: (_finite(c["IAE_ld"]), _finite(c["Ms"])))
        rivals = [c for c in meeting if c["source"] != best["source"]]
        rival = min(rivals, key=lambda c: _finite(c["IAE_ld"])) if rivals else None
        reason = (
            f"{best['controller']} meets {what} (Ms {best['Ms']:.3g}) with the smallest load "
            f"IAE, {best['IAE_ld']:.4g}"
        )
        if best["source"] == "classical":
            reason += "; the classical rule is better here than the robust designs (" + (
                f"best of them: {rival['controller']}, load IAE {rival['IAE_ld']:.4g})"
                if rival is not None
                else f"none of them meets {what})"
            )
        elif rival is not None:
            reason += f" (best classical rule: {rival['controller']}, {rival['IAE_ld']:.4g})"
        else:
            reason += f" (no classical rule meets {what})"
    else:
        best = min(candidates, key=lambda c: _finite(c["Ms"]))
        reason = (
            f"no controller meets {what}; {best['controller']} is the most robust (Ms "
            f"{best['Ms']:.3g}): design with --max-ms or widen the box"
        )
    return out | best | {"reason": reason}


def design_notes(plant: SOPTD) -> list[str]:
    """Notes on where the method is outside its useful range for ``plant`` (its normalised
    dead time, on the first-order model the plant carries or the half rule's), and the
    classical rules' own (:func:`~.baselines.baseline_notes`).

    Examples
    --------
    >>> design_notes(SOPTD.from_lags(1.0, 1.0, 0.1, 8.0))[0][:46]
    'normalised dead time Lf/(Lf + Tf) = 0.88 > 0.6'
    """
    try:
        tau = normalised_dead_time(plant)
    except (ValueError, ArithmeticError):
        return []
    notes = []
    if tau < LAG_DOMINANT:
        notes.append(
            f"normalised dead time Lf/(Lf + Tf) = {tau:.2g} < {LAG_DOMINANT}: a lag-dominant "
            "plant, where the dominant-pole designs tend to large Kd and high Ms and AMIGO's "
            "PID rule is conservative; check Ms and the recommendation, design with --max-ms, "
            "certify over the model's uncertainty (pidpole certify), or use the classical "
            "rules (pidpole compare)"
        )
    elif tau > DELAY_DOMINANT:
        notes.append(
            f"normalised dead time Lf/(Lf + Tf) = {tau:.2g} > {DELAY_DOMINANT}: a "
            "delay-dominant plant, where the dominant-pole designs often have a negative Kc, "
            "Ti or Td or a high Ms; check the recommendation, certify over the model's "
            "uncertainty (pidpole certify), or use the classical rules (pidpole compare)"
        )
    return notes + baseline_notes(plant, range_note=False)
