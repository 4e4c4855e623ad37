"""The robust controllers of a design beside the classical rules (SIMC, AMIGO, IMC), each
with the same measures and perturbation scan."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from .._types import Document
from ..analysis.measures import evaluate
from ..analysis.robustness import max_allowable_perturbation
from ..implement.forms import series_form, standard_form
from ..plants.plant import SOPTD
from ..tuning.baselines import baseline_gains
from ..tuning.pipeline import DesignResult
from ..tuning.recommendation import classical_controllers, design_notes, recommend, rule_series

__all__ = ["compare"]


def compare(
    plant: SOPTD,
    result: DesignResult,
    *,
    n_plants: int = 1000,
    seed: int = 0,
    foptd: Sequence[float] | None = None,
    simc_tau_c: float | None = None,
) -> Document:
    """Evaluate the robust controllers of ``result`` and the baselines on ``plant``.

    Returns ``{"plant", "design", "controllers", "recommended", "notes"}``;
    ``controllers[name]`` holds ``gains``, ``standard``, ``series`` (the series form, null
    where the zeros are complex; SIMC's as Skogestad tabulates it), ``measures`` (Padé-3
    loop, with the ``exact`` block) and
    ``max_allowable_perturbation`` (``pade``, ``exact``; ``n_plants`` perturbed plants per
    level, seeded by ``seed``). Names are ``robust-<pole type>`` and ``SIMC``, ``SIMC-PI``,
    ``AMIGO``, ``IMC``; ``foptd`` and ``simc_tau_c`` go to
    :func:`~pidpole_core.tuning.baselines.baseline_gains`, ``notes`` are its
    :func:`~pidpole_core.tuning.baselines.baseline_notes`; ``recommended`` is
    :func:`~pidpole_core.tuning.recommendation.recommend` with the baselines of these options.

    Examples
    --------
    >>> from pidpole_core import design, test_bench
    >>> g = test_bench()["G5"]
    >>> doc = compare(g, design(g, 5000, 1, preset="published"), n_plants=50)
    >>> sorted(doc["controllers"])[:3]
    ['AMIGO', 'IMC', 'SIMC']
    """
    if foptd is not None:  # the rules and the notes take the first-order model given
        k, Tf, Lf = (float(v) for v in foptd)
        plant = replace(plant, foptd=(k, Tf, Lf))
    controllers: dict[str, tuple[float, float, float]] = {}
    for pt in result.config.pole_types:
        r = result.robust[pt]
        if r is not None:
            controllers[f"robust-{pt}"] = (r["Kp"], r["Ki"], r["Kd"])
    absent: dict[str, str] = {}
    controllers.update(baseline_gains(plant, simc_tau_c=simc_tau_c, absent=absent))
    rows: dict[str, Any] = {}
    for name, gains in controllers.items():
        ev = evaluate(plant, gains, pade_order=3)
        robust = max_allowable_perturbation(plant, gains, n_plants=n_plants, seed=seed)
        series = series_form(*gains) if name.startswith("robust-") else rule_series(
            plant, name, gains, simc_tau_c)  # fmt: skip
        rows[name] = {
            "gains": dict(zip(("Kp", "Ki", "Kd"), gains, strict=True)),
            "standard": standard_form(*gains),
            "series": series,
            "measures": {"stable": ev.stable, **ev.measures, "exact": ev.exact},
            "max_allowable_perturbation": {
                "pade": robust["pade"]["max_allowable"],
                "exact": robust["exact"]["max_allowable"],
            },
        }
    classical = classical_controllers(plant, simc_tau_c=simc_tau_c)
    cfg = result.config
    scale = [cfg.scale_note] if cfg.scale_note else []
    return {
        "plant": plant.to_dict(),
        "design": result.to_dict(),
        "controllers": rows,
        "recommended": recommend(result.robust, classical, max_ms=cfg.max_ms, min_pm=cfg.min_pm),
        "notes": [*scale, *design_notes(plant), *absent.values()],
    }
