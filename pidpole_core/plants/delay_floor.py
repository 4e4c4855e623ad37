"""Never design on a delay that is not there (docs/method.md §16).

Dominant pole placement needs a dead time, and a model fitted to sampled data may have none
(the data cannot tell it from zero) or one far below what the loop will see: a controller
that runs at the data's sample interval ``dt`` adds, through its hold, about ``dt / 2`` of
delay. :func:`floor_delay` gives the plant the designs take: its own delay, or at least
``min_delay`` when one is given, else at least ``dt / 2``; a plant with no delay and neither
is refused, naming the option.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from ..exceptions import OptionError
from .plant import SOPTD

__all__ = ["floor_delay", "model_plant", "plant_from_document"]


def floor_delay(
    plant: SOPTD, sample_interval: float | None = None, min_delay: float | None = None
) -> tuple[SOPTD, list[str]]:
    """The plant a design takes, and what was changed (one note each).

    Parameters
    ----------
    plant : SOPTD
        The model (``L >= 0``).
    sample_interval : float, optional
        The sample interval of the data the model was fitted to (seconds).
    min_delay : float, optional
        The least delay to design for; it replaces the half sample interval.

    Examples
    --------
    >>> g, notes = floor_delay(SOPTD(1.0, 0.0, 10.0, 1.2), sample_interval=1.0)
    >>> g.L, len(notes)
    (0.5, 1)
    """
    for name, value in (("sample_interval", sample_interval), ("min_delay", min_delay)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise OptionError(name, f"must be a number > 0, got {value!r}")
    L = plant.L
    if min_delay is not None:
        if L >= min_delay:
            return plant, []
        return _with_delay(plant, min_delay), [
            f"the model's delay {L:.4g} s is below the minimum delay: designing with "
            f"L = {min_delay:.4g} s (min_delay)"
        ]
    if sample_interval is not None:
        hold = sample_interval / 2.0
        if L >= hold:
            return plant, []
        return _with_delay(plant, hold), [
            f"the model has a delay of {L:.4g} s, less than half the data's sample interval "
            f"({sample_interval:.4g} s): designing with L = {hold:.4g} s, the hold of a "
            "controller sampled at the data's rate (min_delay to choose another)"
        ]
    if L <= 0.0:
        raise OptionError(
            "min_delay",
            "is needed: the plant has no delay (L = 0) and no sample interval says what the "
            "loop will see; give the delay to design for",
        )
    return plant, []


def plant_from_document(
    doc: Mapping[str, Any], min_delay: float | None = None
) -> tuple[SOPTD, list[str]]:
    """The plant of a model document (``pidpole identify --json``, ``reduce --json``) as a
    design takes it: :func:`floor_delay` with the document's ``sample_interval``."""
    plant = model_plant(doc)
    interval = doc.get("sample_interval")
    return floor_delay(plant, None if interval is None else float(interval), min_delay)


def model_plant(doc: Mapping[str, Any]) -> SOPTD:
    """The plant of a model document carrying the document's first-order model (``"foptd":
    {"dc_gain", "T", "L"}``, written by ``reduce`` and by ``identify`` for an FOPTD fit) when
    its ``plant`` does not carry one itself."""
    plant = SOPTD.from_dict(doc["plant"])
    f = doc.get("foptd")
    if f and plant.foptd is None:
        plant = replace(plant, foptd=(f["dc_gain"], f["T"], f["L"]))
    return plant


def _with_delay(plant: SOPTD, L: float) -> SOPTD:
    return plant.with_delay(L)
