"""What determines a design's result: :class:`DesignConfig`, validated once at the boundary."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..._types import DesignKey, Document
from ...choices import BOX_SCALES, DEFAULT_KP_FROM, FORMULAS, POLE_TYPES, STABILITY_MODES
from ...exceptions import OptionError
from ...plants.plant import SOPTD
from ..matching import kp_expressions
from ..sampling import PRESETS, DesignSpace

__all__ = [
    "DEFAULT_KP_FROM",
    "METHOD_OPTIONS",
    "POINT_COLUMNS",
    "STABILITY_MODES",
    "DesignConfig",
    "plant_time_scale",
]

#: Columns of a stable point.
POINT_COLUMNS = ("m", "zeta_cl", "omega_cl", "Kp", "Ki", "Kd")


@dataclass(frozen=True)
class DesignConfig:
    """Everything that determines a design's result, validated at construction: the
    declaration of the design's options (:data:`METHOD_OPTIONS`), which the library's
    :func:`~pidpole_core.tuning.pipeline.run.design`, the command line and the service's
    request offer under the same names (a test holds them equal).

    ``stability_pade_order`` is the Padé order of the stability test; ``None`` means the
    design order and is replaced by it. The fields after ``space`` are in the order the design
    document states them (:meth:`to_dict`).
    """

    plant: SOPTD
    samples: int
    seed: int
    space: DesignSpace = field(default_factory=lambda: PRESETS["stated"])
    pade_order: int = 3
    stability_pade_order: int | None = None
    formulas: str = "derived"
    stability: str = "pade"
    pole_types: tuple[str, ...] = POLE_TYPES
    kp_from: tuple[str, ...] = DEFAULT_KP_FROM
    #: keep only samples whose loop with the true delay has Ms <= max_ms (and Pm >= min_pm)
    max_ms: float | None = None
    min_pm: float | None = None
    #: "plant": omega_cl is in units of 1/tau, tau the plant's time scale (:attr:`time_scale`)
    box_scale: str = "absolute"
    #: seed of the clustering (not in the document: it does not change the design's counts)
    random_state: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.plant, SOPTD):
            raise TypeError("plant must be an SOPTD")
        if self.plant.L <= 0:
            raise ValueError("dominant pole placement needs a dead time L > 0")
        for name in ("samples", "seed", "pade_order", "random_state"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise OptionError(name, f"must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.samples < 1:
            raise OptionError("samples", f"must be >= 1, got {self.samples}")
        if not 0 <= self.random_state < 2**32:  # numpy's RandomState takes 32 bits
            raise OptionError("random_state", f"must lie in [0, 2**32), got {self.random_state}")
        if self.seed < 0:
            raise OptionError("seed", f"must be >= 0, got {self.seed}")
        if self.pade_order < 1:
            raise OptionError("pade_order", f"must be >= 1, got {self.pade_order}")
        order = self.stability_pade_order
        if order is None:
            order = self.pade_order
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
            raise OptionError("stability_pade_order", f"must be an integer >= 1, got {order!r}")
        object.__setattr__(self, "stability_pade_order", int(order))
        if not isinstance(self.space, DesignSpace):
            raise TypeError("space must be a DesignSpace")
        pole_types = _unique_choices("pole_types", self.pole_types, POLE_TYPES)
        kp_from = _unique_choices("kp_from", self.kp_from, kp_expressions(self.pade_order))
        object.__setattr__(self, "pole_types", pole_types)
        object.__setattr__(self, "kp_from", kp_from)
        if self.formulas not in FORMULAS:
            raise OptionError(
                "formulas", f"must be one of {', '.join(FORMULAS)}; got {self.formulas!r}"
            )
        if self.formulas == "printed" and self.pade_order != 3:
            raise ValueError("formulas='printed' exists only for the paper's design order 3")
        if self.stability not in STABILITY_MODES:
            raise OptionError(
                "stability", f"must be one of {', '.join(STABILITY_MODES)}; got {self.stability!r}"
            )
        if self.box_scale not in BOX_SCALES:
            raise OptionError(
                "box_scale", f"must be one of {', '.join(BOX_SCALES)}; got {self.box_scale!r}"
            )
        if self.max_ms is not None:
            ms = float(self.max_ms)
            if not (math.isfinite(ms) and ms > 1.0):
                raise OptionError("max_ms", f"must be a number > 1, got {self.max_ms!r}")
            object.__setattr__(self, "max_ms", ms)
        if self.min_pm is not None:
            pm = float(self.min_pm)
            if not (0.0 < pm < 180.0):
                raise OptionError("min_pm", f"must lie in (0, 180) degrees, got {self.min_pm!r}")
            object.__setattr__(self, "min_pm", pm)

    @property
    def time_scale(self) -> float:
        """The plant's time scale (:func:`plant_time_scale`)."""
        return plant_time_scale(self.plant)

    @property
    def box(self) -> DesignSpace:
        """The sampled box in absolute units: ``space``, or at plant scale ``space`` with
        ``omega_cl`` divided by :attr:`time_scale` (m and zeta_cl have no unit)."""
        if self.box_scale == "absolute":
            return self.space
        tau = self.time_scale
        lo, hi = self.space.omega_cl
        return DesignSpace(
            m=self.space.m, zeta_cl=self.space.zeta_cl, omega_cl=(lo / tau, hi / tau)
        )

    @property
    def scale_note(self) -> str | None:
        """What to know when an absolute box meets a plant whose time scale is more than 10x
        from 1 s (its ``omega_cl`` is in rad/s, so it may keep few samples), else ``None``."""
        if self.box_scale != "absolute":
            return None
        tau = self.time_scale
        if 0.1 <= tau <= 10.0:
            return None
        return (
            f"the plant's time scale is {tau:.4g} s, far from 1 s: the box's omega_cl is in "
            "rad/s and may keep few samples; box_scale 'plant' (--box-scale plant) samples it "
            "in units of 1/time scale"
        )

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
            **{name: _plain(getattr(self, name)) for name in _DOCUMENT_FIELDS},
            # the box as sampled, in rad/s (the same as design_space at absolute scale)
            "absolute_design_space": self.box.to_dict(),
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
        options = {name: d[name] for name in (*_DOCUMENT_FIELDS, "random_state") if name in d}
        return cls(plant=SOPTD.from_dict(d["plant"]), space=DesignSpace(**space), **options)


def plant_time_scale(plant: SOPTD) -> float:
    """The time scale ``tau_s = tau^(2/3) L^(1/3)`` of ``plant``, a weighted geometric mean of
    the average residence time ``tau = L + 2 zeta T`` and the dead time ``L``
    (docs/method.md §8: the residence time alone leaves lag-dominant plants without a stable
    sample, the dead time alone slow lag-dominant ones)."""
    tau = plant.L + 2.0 * plant.zeta * plant.T
    return float(tau ** (2.0 / 3.0) * plant.L ** (1.0 / 3.0))


#: the fields the design document states after the plant and the box, in their order
_DOCUMENT_FIELDS = tuple(
    f.name for f in fields(DesignConfig) if f.name not in ("plant", "space", "random_state")
)
#: the design method's options: everything but the plant, the sample budget and the box
METHOD_OPTIONS = tuple(
    f.name for f in fields(DesignConfig) if f.name not in ("plant", "samples", "seed", "space")
)


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _unique_choices(name: str, values: Iterable[str], allowed: Sequence[str]) -> tuple[str, ...]:
    if isinstance(values, str):
        values = [v.strip() for v in values.split(",") if v.strip()]
    values = tuple(values)
    if not values:
        raise OptionError(name, f"must name at least one of {', '.join(allowed)}")
    for v in values:
        if v not in allowed:
            raise OptionError(name, f"has an unknown value {v!r}; allowed: {', '.join(allowed)}")
    return tuple(dict.fromkeys(values))
