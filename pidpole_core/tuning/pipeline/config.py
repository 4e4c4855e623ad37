"""What determines a design's result: :class:`DesignConfig`, validated once at the boundary."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..._types import DesignKey, Document
from ...plants.plant import SOPTD
from ..matching import FORMULAS, POLE_TYPES, kp_expressions
from ..sampling import PRESETS, DesignSpace

__all__ = ["DEFAULT_KP_FROM", "POINT_COLUMNS", "STABILITY_MODES", "DesignConfig"]

#: Kp expressions the paper compares (``lsq`` is opt-in).
DEFAULT_KP_FROM = ("s1", "s2", "s3", "s4")
#: Columns of a stable point.
POINT_COLUMNS = ("m", "zeta_cl", "omega_cl", "Kp", "Ki", "Kd")
#: "pade": Routh on the Padé loop polynomial; "exact": the loop with e^{-Ls}
#: (pidpole_core.analysis.delay)
STABILITY_MODES = ("pade", "exact")


@dataclass(frozen=True)
class DesignConfig:
    """Everything that determines a design's result, validated at construction.

    ``stability_pade_order`` is the Padé order of the stability test; ``None`` means the
    design order and is replaced by it.
    """

    plant: SOPTD
    samples: int
    seed: int
    space: DesignSpace = field(default_factory=lambda: PRESETS["stated"])
    pole_types: tuple[str, ...] = POLE_TYPES
    kp_from: tuple[str, ...] = DEFAULT_KP_FROM
    formulas: str = "derived"
    pade_order: int = 3
    stability_pade_order: int | None = None
    random_state: int = 0
    stability: str = "pade"
    #: keep only samples whose loop with the true delay has Ms <= max_ms (and Pm >= min_pm)
    max_ms: float | None = None
    min_pm: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.plant, SOPTD):
            raise TypeError("plant must be an SOPTD")
        if self.plant.L <= 0:
            raise ValueError("dominant pole placement needs a dead time L > 0")
        for name in ("samples", "seed", "pade_order", "random_state"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.pade_order < 1:
            raise ValueError(f"pade_order must be >= 1, got {self.pade_order}")
        order = self.stability_pade_order
        if order is None:
            order = self.pade_order
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
            raise ValueError(f"stability_pade_order must be an integer >= 1, got {order!r}")
        object.__setattr__(self, "stability_pade_order", int(order))
        if not isinstance(self.space, DesignSpace):
            raise TypeError("space must be a DesignSpace")
        pole_types = _unique_choices("pole_types", self.pole_types, POLE_TYPES)
        kp_from = _unique_choices("kp_from", self.kp_from, kp_expressions(self.pade_order))
        object.__setattr__(self, "pole_types", pole_types)
        object.__setattr__(self, "kp_from", kp_from)
        if self.formulas not in FORMULAS:
            raise ValueError(
                f"formulas must be one of {', '.join(FORMULAS)}; got {self.formulas!r}"
            )
        if self.formulas == "printed" and self.pade_order != 3:
            raise ValueError("formulas='printed' exists only for the paper's design order 3")
        if self.stability not in STABILITY_MODES:
            raise ValueError(
                f"stability must be one of {', '.join(STABILITY_MODES)}; got {self.stability!r}"
            )
        if self.max_ms is not None:
            ms = float(self.max_ms)
            if not (math.isfinite(ms) and ms > 1.0):
                raise ValueError(f"max_ms must be a number > 1, got {self.max_ms!r}")
            object.__setattr__(self, "max_ms", ms)
        if self.min_pm is not None:
            pm = float(self.min_pm)
            if not (0.0 < pm < 180.0):
                raise ValueError(f"min_pm must lie in (0, 180) degrees, got {self.min_pm!r}")
            object.__setattr__(self, "min_pm", pm)

    @property
    def targets(self) -> bool:
        """Whether the design keeps only samples that meet a robustness target."""
        return self.max_ms is not None or self.min_pm is not None

    @property
    def designs(self) -> list[DesignKey]:
        return [(pt, kf) for pt in self.pole_types for kf in self.kp_from]

    def to_dict(self) -> Document:
        """The configuration as the design document states it (see :meth:`from_dict`)."""
        return {
            "plant": self.plant.to_dict(),
            "design_space": self.space.to_dict(),
            "samples": self.samples,
            "seed": self.seed,
            "pade_order": self.pade_order,
            "stability_pade_order": self.stability_pade_order,
            "formulas": self.formulas,
            "stability": self.stability,
            "pole_types": list(self.pole_types),
            "kp_from": list(self.kp_from),
            "max_ms": self.max_ms,
            "min_pm": self.min_pm,
        }

    def to_record(self) -> Document:
        """Everything needed to rebuild the configuration exactly: :meth:`to_dict` with the
        plant's class label and the clustering seed (what the service stores)."""
        return self.to_dict() | {
            "plant": self.plant.to_dict() | {"label": self.plant.label},
            "random_state": self.random_state,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DesignConfig:
        """Inverse of :meth:`to_record` (and of :meth:`to_dict`, with ``random_state`` 0).

        Records written before the names were unified say ``space`` for ``design_space``
        and have no ``stability_pade_order``; they are read as well.
        """
        space = d["design_space"] if "design_space" in d else d["space"]
        return cls(
            plant=SOPTD.from_dict(d["plant"]),
            samples=d["samples"],
            seed=d["seed"],
            space=DesignSpace(**space),
            pole_types=tuple(d["pole_types"]),
            kp_from=tuple(d["kp_from"]),
            formulas=d["formulas"],
            pade_order=d["pade_order"],
            stability_pade_order=d.get("stability_pade_order"),
            random_state=d.get("random_state", 0),
            stability=d["stability"],
            max_ms=d.get("max_ms"),
            min_pm=d.get("min_pm"),
        )


def _unique_choices(name: str, values: Iterable[str], allowed: Sequence[str]) -> tuple[str, ...]:
    if isinstance(values, str):
        values = [v.strip() for v in values.split(",") if v.strip()]
    values = tuple(values)
    if not values:
        raise ValueError(f"{name} must name at least one of {', '.join(allowed)}")
    for v in values:
        if v not in allowed:
            raise ValueError(f"{name}: unknown value {v!r}; allowed: {', '.join(allowed)}")
    return tuple(dict.fromkeys(values))
