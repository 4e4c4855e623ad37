"""The requests that become jobs and studies (pydantic), validated here for the API and the
workers alike. Their options are the library's, under the same names: the design's method
options (:data:`pidpole_core.tuning.pipeline.config.METHOD_OPTIONS`) and their vocabularies
(:mod:`pidpole_core.choices`), which ``tests/test_options.py`` holds equal to these fields.
The HTTP answers and the synchronous routes' bodies are the API's (:mod:`pidpole.api.schemas`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from pidpole_core import SOPTD, test_bench
from pidpole_core._text import short
from pidpole_core.choices import DEFAULT_KP_FROM, POLE_TYPES
from pidpole_core.plants.delay_floor import floor_delay
from pidpole_core.tuning.matching import kp_expressions
from pidpole_core.tuning.pipeline.config import METHOD_OPTIONS
from pidpole_core.tuning.sampling import DesignSpace


class StrictModel(BaseModel):
    """A request body: unknown fields, type coercion and non-finite numbers are refused."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


PoleType = Literal["complex", "real", "mixed"]

_BENCH = test_bench()


class FoptdIn(StrictModel):
    """A first-order model ``dc_gain e^{-L s}/(T s + 1)`` (identify's or reduce's ``foptd``)."""

    dc_gain: float = Field(ge=-1e9, le=1e9, description="steady-state gain, non-zero")
    T: float = Field(ge=1e-6, le=1e6, description="lag")
    L: float = Field(ge=0, le=1e6, description="dead time")

    @field_validator("dc_gain")
    @classmethod
    def _nonzero(cls, v: float) -> float:
        if not 1e-9 <= abs(v) <= 1e9:
            raise ValueError("dc_gain must be non-zero, |dc_gain| within [1e-9, 1e9]")
        return v


class PlantIn(StrictModel):
    """A test-bench plant by name, or the four SOPTD parameters."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"name": "G5"}, {"K": 1, "L": 1, "T": 1, "zeta": 1}]},
    )

    K: float | None = Field(
        None,
        ge=-1e12,
        le=1e12,
        description="gain factor (G(0) = K T^2), non-zero; |K T^2| within [1e-9, 1e9]",
    )
    L: float | None = Field(
        None,
        ge=0,
        le=1e6,
        description="dead time, within [1e-6, 1e6]; 0 (an identified model without one) with "
        "sample_interval or min_delay",
    )
    T: float | None = Field(None, ge=1e-6, le=1e6, description="lag, within [1e-6, 1e6]")
    zeta: float | None = Field(
        None, ge=1e-3, le=1e3, description="open-loop damping, within [1e-3, 1e3]"
    )
    sample_interval: float | None = Field(
        None,
        ge=2e-6,
        le=1e6,
        description="the sample interval of the data the model was fitted to (identify's "
        "document): a delay below half of it is designed for as half of it",
    )
    min_delay: float | None = Field(
        None, ge=1e-6, le=1e6, description="design for at least this delay"
    )
    foptd: FoptdIn | None = Field(
        None,
        description="the first-order model of the original plant (identify's document for an "
        "FOPTD fit, reduce's for a higher-order plant): AMIGO, IMC and SIMC-PI use it rather "
        "than reducing the SOPTD model a second time",
    )
    # after the parameters: whether it names a bench plant or labels the user's depends on them
    name: str | None = Field(
        None,
        max_length=64,
        description="alone: a test-bench plant G1..G9; with K, L, T, zeta: your name for the "
        "plant (the titles and lists show it)",
    )

    @field_validator("name")
    @classmethod
    def _known(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None:
            return v
        if any(info.data.get(k) is not None for k in ("K", "L", "T", "zeta")):
            label = " ".join(v.split())  # the user's name for it, on one line
            if not label or not label.isprintable():
                raise ValueError("a plant's name must be printable text")
            if label.lower() in {k.lower() for k in _BENCH}:
                raise ValueError(f"{label} names a bench plant: give yours another name")
            return label
        name = {k.lower(): k for k in _BENCH}.get(v.strip().lower())  # "g5" is G5
        if name is None:
            raise ValueError(f"unknown plant {short(v)}; choose one of {', '.join(_BENCH)}")
        return name

    @field_validator("K")
    @classmethod
    def _nonzero(cls, v: float | None) -> float | None:
        if v is not None and v == 0:
            raise ValueError("K must be non-zero")
        return v

    @field_validator("L")
    @classmethod
    def _delay(cls, v: float | None) -> float | None:
        # 0 is an identified model without a delay (floored by sample_interval or min_delay);
        # a delay between 0 and 1e-6 is neither a model's nor one the numerics are tested on
        if v is not None and 0 < v < 1e-6:
            raise ValueError("L must be 0 (no delay) or within [1e-6, 1e6]")
        return v

    @model_validator(mode="after")
    def _one_form(self) -> PlantIn:
        params = [self.K, self.L, self.T, self.zeta]
        if self.name is not None and self.name in _BENCH and all(p is None for p in params):
            pass  # a bench plant
        elif any(p is None for p in params):
            raise ValueError("a plant needs a bench name or all of K, L, T, zeta")
        elif self.foptd is not None and (self.foptd.dc_gain > 0) != ((self.K or 0.0) > 0):
            raise ValueError("foptd's dc_gain must have the plant's sign (K's)")
        elif not 1e-9 <= abs(self.K or 0.0) * (self.T or 0.0) ** 2 <= 1e9:
            # beyond it the loop's coefficients leave the range the numerics are tested on
            raise ValueError("the steady-state gain |K T^2| must be within [1e-9, 1e9]")
        elif (self.L or 0.0) < 1e-6 and self.sample_interval is None and self.min_delay is None:
            raise ValueError(
                "L must be >= 1e-6: dominant pole placement needs a dead time; for a model "
                "without one give min_delay (or the data's sample_interval)"
            )
        return self

    def to_plant(self) -> SOPTD:
        """The plant a design takes (the delay floor applied; :meth:`with_notes` says how)."""
        return self.with_notes()[0]

    def with_notes(self) -> tuple[SOPTD, list[str]]:
        """The plant a design takes and what the delay floor changed
        (:func:`pidpole_core.plants.delay_floor.floor_delay`)."""
        K, L, T, zeta = self.K, self.L, self.T, self.zeta
        if K is None or L is None or T is None or zeta is None:
            if self.name is None:  # _one_form rules it out
                raise ValueError("a plant needs a bench name or all of K, L, T, zeta")
            plant = _BENCH[self.name]
        else:
            plant = SOPTD(K, L, T, zeta, name=self.name)
        if self.foptd is not None:
            f = self.foptd
            plant = replace(plant, foptd=(f.dc_gain, f.T, f.L))
        return floor_delay(plant, self.sample_interval, self.min_delay)


Range = Annotated[list[float], Field(min_length=2, max_length=2)]
#: s1..s13 exist at pade_order 12; which exist at a given order is checked with it
KpName = Annotated[str, Field(pattern=r"^(s([1-9]|1[0-3])|lsq)$")]


# method options shared by jobs and studies
def _distinct(values: list[str]) -> list[str]:
    """A list naming each item once (a repeated one is an error, not silently stored)."""
    seen: set[str] = set()
    for v in values:
        if v in seen:
            raise ValueError(f"{short(v)} is listed twice")
        seen.add(v)
    return values


PoleTypes = Annotated[
    list[PoleType],
    Field(default_factory=lambda: list(POLE_TYPES), min_length=1, max_length=3),
    AfterValidator(_distinct),
]
KpFrom = Annotated[
    list[KpName],
    Field(
        default_factory=lambda: list(DEFAULT_KP_FROM),
        min_length=1,
        max_length=14,  # s1..s13 and lsq
        description="Kp expressions: s1..s(r+1) at Padé order r, or lsq",
    ),
    AfterValidator(_distinct),
]
Formulas = Literal["derived", "printed"]
PadeOrder = Annotated[int, Field(ge=1, le=12, description="design Padé order")]
#: the design's method options a study takes (a subset of the job's, the same fields)
STUDY_METHOD_OPTIONS = ("pole_types", "kp_from", "formulas", "pade_order", "box_scale")


def _check_method(kp_from: list[str], pade_order: int, formulas: str) -> None:
    """Cross-field rules JSON Schema cannot state: Kp expressions exist per Padé order."""
    allowed = kp_expressions(pade_order)
    bad = [k for k in kp_from if k not in allowed]
    if bad:
        raise ValueError(f"kp_from: unknown {bad}; allowed at this pade_order: {allowed}")
    if formulas == "printed" and pade_order != 3:
        raise ValueError("formulas='printed' exists only for pade_order 3")


class DesignSpaceIn(StrictModel):
    m: Range | None = Field(None, description="[lo, hi] of the non-dominance factor")
    zeta_cl: Range | None = Field(None, description="[lo, hi] of the closed-loop damping")
    omega_cl: Range | None = Field(None, description="[lo, hi] of the closed-loop frequency")

    @field_validator("m", "zeta_cl", "omega_cl")
    @classmethod
    def _range(cls, v: Range | None) -> Range | None:
        if v is None:
            return v
        lo, hi = v
        if lo < 0:
            raise ValueError("lower bound must be >= 0")
        if hi < lo:
            raise ValueError(f"range is inverted: [{lo}, {hi}]")
        return v

    def override(self, base: DesignSpace) -> DesignSpace:
        """``base`` with the ranges given here replaced."""
        ranges = {}
        for name in ("m", "zeta_cl", "omega_cl"):
            value = getattr(self, name)
            ranges[name] = tuple(value) if value is not None else getattr(base, name)
        return DesignSpace(**ranges)


class JobIn(StrictModel):
    """A design job: plant, sample budget, design space and method options."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"plant": {"name": "G5"}, "samples": 100000, "seed": 1, "preset": "published"}
            ]
        },
    )

    plant: PlantIn
    samples: int = Field(100_000, ge=1, description="Monte Carlo samples")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="random seed")
    design_space: DesignSpaceIn | None = Field(None, description="overrides of the preset box")
    preset: Literal["stated", "published"] = "stated"
    pole_types: PoleTypes
    kp_from: KpFrom
    formulas: Formulas = "derived"
    pade_order: PadeOrder = 3
    stability_pade_order: int | None = Field(
        None, ge=1, le=12, description="Padé order of the stability test (null: pade_order)"
    )
    stability: Literal["pade", "exact"] = "pade"
    box_scale: Literal["absolute", "plant"] = Field(
        "absolute",
        description="omega_cl in rad/s, or in units of 1/tau_s with tau_s = (L + 2 zeta "
        "T)^(2/3) L^(1/3) the plant's time scale (plant: the design is time-stretch invariant)",
    )
    max_ms: float | None = Field(
        None, gt=1, le=1e6, description="keep samples with Ms <= max_ms (true delay)"
    )
    min_pm: float | None = Field(
        None, gt=0, lt=180, description="keep samples with Pm >= min_pm degrees (true delay)"
    )
    random_state: int = Field(
        0, ge=0, le=2**32 - 1, description="seed of the clustering (k-means restarts)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> JobIn:
        _check_method(self.kp_from, self.pade_order, self.formulas)
        return self

    def method_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`pidpole_core.design` this request sets."""
        return {name: getattr(self, name) for name in METHOD_OPTIONS}


class StudyIn(StrictModel):
    """A study: robust designs of several plants, then tuning rules, tests and cost."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"samples": 100000, "seed": 0},
                {
                    "plants": [
                        {"name": "G2"},
                        {"name": "G5"},
                        {"K": 2, "L": 0.5, "T": 1, "zeta": 0.8},
                    ],
                    "samples": 20000,
                },
            ]
        },
    )

    plants: list[PlantIn] = Field(
        default_factory=lambda: [PlantIn(name=n) for n in _BENCH],
        min_length=1,
        max_length=100,
        description="test-bench names or K, L, T, zeta (default: the nine bench plants); "
        "unnamed plants are called P1, P2, ... in their order",
    )
    samples: int = Field(100_000, ge=1, description="Monte Carlo samples per plant")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="random seed (every plant)")
    preset: Literal["stated", "published"] = Field(
        "published", description="design box; published is the box the paper's numbers follow"
    )
    pole_types: PoleTypes
    kp_from: KpFrom
    formulas: Formulas = "derived"
    pade_order: PadeOrder = 3
    robustness_plants: int = Field(
        1000, ge=1, le=10_000, description="perturbed plants per level of the robustness scan"
    )
    cost: bool = Field(True, description="run the cost study (timings differ between runs)")
    rule_scaling: Literal["dc_gain", "K", "none"] = Field(
        "dc_gain", description="what the tuning rules fit (none: the paper's eq 37)"
    )
    box_scale: Literal["absolute", "plant"] = Field(
        "absolute",
        description="omega_cl of every design in rad/s (the paper's convention) or in units "
        "of 1/tau_s, each plant's time scale",
    )
    report: bool = Field(True, description="render the HTML report (GET .../report)")

    @model_validator(mode="after")
    def _consistent(self) -> StudyIn:
        _check_method(self.kp_from, self.pade_order, self.formulas)
        names = [p.name for p in self.plants if p.name is not None]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"plants: {', '.join(repeated)} given more than once")
        return self

    def method_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`pidpole_core.design` this request sets."""
        return {name: getattr(self, name) for name in STUDY_METHOD_OPTIONS}

    def named_plants(self) -> list[tuple[str, PlantIn]]:
        out, k = [], 0
        for p in self.plants:
            if p.name is None:
                k += 1
            out.append((p.name or f"P{k}", p))
        return out


#: ``[lo, hi]`` of each parameter, each end within the range the numerics are tested on (the
#: plants' own, :class:`PlantIn`)
_PAIR = Field(min_length=2, max_length=2)
RangeK = Annotated[list[Annotated[float, Field(ge=-1e12, le=1e12)]], _PAIR]
RangeL = Annotated[list[Annotated[float, Field(ge=0.0, le=1e6)]], _PAIR]
RangeT = Annotated[list[Annotated[float, Field(ge=1e-6, le=1e6)]], _PAIR]
RangeZeta = Annotated[list[Annotated[float, Field(ge=1e-3, le=1e3)]], _PAIR]


class RegionIn(StrictModel):
    """A box of plants: ``[lo, hi]`` of each parameter (a missing one is the nominal value),
    within the plants' ranges."""

    K: RangeK | None = Field(None, description="gain factor range (one sign, excluding 0)")
    L: RangeL | None = Field(None, description="dead time range, within [0, 1e6]")
    T: RangeT | None = Field(None, description="lag range, within [1e-6, 1e6]")
    zeta: RangeZeta | None = Field(None, description="open-loop damping range, within [1e-3, 1e3]")

    @model_validator(mode="after")
    def _some(self) -> RegionIn:
        if all(getattr(self, n) is None for n in ("K", "L", "T", "zeta")):
            raise ValueError("give the range of at least one of K, L, T, zeta")
        return self


Interval = Annotated[list[float | None], Field(min_length=2, max_length=2)]


class IntervalsIn(StrictModel):
    """An identified model's 95 % intervals, as ``/v1/identify`` reports them."""

    structure: Literal["overdamped", "underdamped", "foptd"] = Field(
        description="the model's structure (identify's ``structure``)"
    )
    ci95: dict[Annotated[str, Field(max_length=16)], Interval] = Field(
        max_length=8, description="identify's ``ci95``: dc_gain, L and the lags (or T, zeta)"
    )


class CertificationIn(StrictModel):
    """A certified design: a controller for every plant of a region, with its proof. The
    options are ``pidpole certify``'s, under the same names."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "plant": {"name": "G5"},
                    "region": {"K": [0.9, 1.1], "L": [0.8, 1.2], "T": [0.9, 1.1]},
                    "max_ms": 1.6,
                }
            ]
        },
    )

    plant: PlantIn = Field(description="the nominal plant (inside the region)")
    region: Annotated[
        Annotated[RegionIn, Tag("ranges")] | Annotated[Literal["ci95"], Tag("ci95")],
        Discriminator(lambda v: "ci95" if isinstance(v, str) else "ranges"),
    ] = Field(description="the ranges, or ci95: the box enclosing ``intervals``")
    intervals: IntervalsIn | None = Field(None, description="with region ci95: the intervals")
    max_ms: float | None = Field(None, gt=1, le=1e6, description="bound on |S| to certify")
    max_mks: float | None = Field(
        None, gt=0, le=1e12, description="bound on |C S| (needs filter_n or filter_tf)"
    )
    filter_n: float | None = Field(None, gt=0, le=1e6, description="derivative filter Td/N")
    filter_tf: float | None = Field(None, ge=0, le=1e6, description="derivative filter Tf")
    objective: Literal["robust", "target"] | None = Field(
        None, description="robust (default without max_ms) or target (default with it)"
    )
    min_ki: float | None = Field(None, gt=0, le=1e12, description="robust: keep Ki at least")
    gap: float = Field(0.01, gt=0, le=1, description="relative gap of the proven bound")
    samples: int = Field(20_000, ge=1, description="samples of the nominal design")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="random seed")
    preset: Literal["stated", "published"] = "published"
    box_scale: Literal["absolute", "plant"] = "plant"
    candidates: int = Field(400, ge=1, le=5000, description="kept samples ranked per pole type")
    shards: int = Field(
        4, ge=1, le=64, description="pieces the ranking is split into (never changes a number)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> CertificationIn:
        if (self.region == "ci95") != (self.intervals is not None):
            raise ValueError("intervals go with region ci95, and region ci95 needs intervals")
        if self.max_mks is not None and self.filter_n is None and self.filter_tf is None:
            raise ValueError("max_mks needs a derivative filter: filter_n or filter_tf")
        if self.filter_n is not None and self.filter_tf is not None:
            raise ValueError("give the filter as filter_n or filter_tf, not both")
        if self.objective == "target" and self.max_ms is None:
            raise ValueError("objective target needs max_ms")
        return self

    def options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`pidpole_core.certify.certify_steps`."""
        names = ["max_ms", "max_mks", "filter_n", "filter_tf", "objective", "min_ki", "gap"]
        names += ["samples", "seed", "preset", "box_scale", "candidates"]
        return {n: getattr(self, n) for n in names} | {"chunks": self.shards}


class FleetOptions(StrictModel):
    """The options of a fleet: ``pidpole fleet``'s, under the same names."""

    samples: int = Field(20_000, ge=1, description="Monte Carlo samples of each loop's design")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="random seed")
    preset: Literal["stated", "published"] = "published"
    box_scale: Literal["absolute", "plant"] = "plant"
    max_ms: float | None = Field(None, gt=1, le=1e6, description="robustness target (2)")
    structure: Literal["auto", "foptd", "overdamped", "underdamped"] = "auto"
    max_nrmse: float = Field(30.0, gt=0, le=1000, description="above it a loop is not tuned")
    certify: bool = Field(False, description="certify each controller over its 95 % intervals")
    batch: int = Field(20, ge=1, le=1000, description="loops per piece of work")

    def options(self) -> dict[str, Any]:
        """The keyword options of :func:`pidpole_core.fleet.fleet`."""
        return self.model_dump(exclude={"batch"})


class FleetLoopIn(StrictModel):
    """One loop's logged data: time stamps (s), input and output."""

    loop: str = Field(min_length=1, max_length=128, description="the loop's id")
    t: list[float] = Field(max_length=1_000_000)
    u: list[float] = Field(max_length=1_000_000)
    y: list[float] = Field(max_length=1_000_000)
    initial_input: float | None = Field(None, description="the input before the record")


Gain = Annotated[float, Field(ge=-1e12, le=1e12)]
Gains3 = Annotated[list[Gain], Field(min_length=3, max_length=3)]


class FleetIn(FleetOptions):
    """A fleet as JSON: the loops' data and the options."""

    loops: list[FleetLoopIn] = Field(min_length=1, max_length=100_000)
    current: dict[Annotated[str, Field(max_length=128)], Gains3] | None = Field(
        None, description="the loops' current controllers: loop -> [Kp, Ki, Kd]"
    )
