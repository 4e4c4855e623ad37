"""The HTTP shapes of the API (pydantic): what the routes answer, and the bodies of the
synchronous computations. The requests that become jobs and studies are the service layer's
(:mod:`pidpole.services.schemas`), which the workers validate too."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pidpole.services.schemas import PlantIn, PoleType, Range, StrictModel
from pidpole_core.choices import EXPORT_NAME

#: Job status as clients see it; the internal "reducing" step reads as "running"
Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class Progress(BaseModel):
    done: int
    total: int


class _Lifecycle(BaseModel):
    """What jobs and studies both report: identity, status, timestamps, why it failed."""

    id: str
    status: Status
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    error: str | None = None
    request: dict[str, Any]


class _Page(BaseModel):
    total: int
    limit: int
    offset: int


class JobOut(_Lifecycle):
    progress: Progress
    study_id: str | None = Field(
        None, description="the study this job designs one plant of (null: submitted on its own)"
    )


class JobPage(_Page):
    items: list[JobOut]


class ResultOut(BaseModel):
    """The design document, the same as ``pidpole design --json``."""

    model_config = ConfigDict(extra="allow")

    plant: dict[str, Any]
    design_space: dict[str, Any]
    samples: int
    seed: int
    pade_order: int
    formulas: str
    counts: dict[str, dict[str, int]]
    selected: dict[str, str | None]
    robust: dict[str, dict[str, Any] | None]
    timing: dict[str, float]


class PointsPage(_Page):
    pole_type: PoleType
    kp_from: str | None
    columns: list[str]
    items: list[list[float]]


#: PID gains the service evaluates: beyond 1e12 the loop's polynomials overflow
Gain = Annotated[float, Field(ge=-1e12, le=1e12)]


class GainsIn(StrictModel):
    Kp: Gain
    Ki: Gain
    Kd: Gain


class EvaluateIn(StrictModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"plant": {"name": "G1"}, "gains": {"Kp": 1.2, "Ki": 0.5, "Kd": 4.5}}]
        },
    )

    plant: PlantIn
    gains: GainsIn
    pade_order: int = Field(3, ge=1, le=12)
    filter_n: float | None = Field(None, gt=0, description="derivative filter Tf = Td / N")
    filter_tf: float | None = Field(None, ge=0, description="derivative filter Tf")
    setpoint_weights: Range | None = Field(
        None, description="[b, c]: 2-DOF weights of the set-point in P and D (default [1, 1])"
    )


class PlantOut(BaseModel):
    name: str | None
    label: str | None
    K: float
    L: float
    T: float
    zeta: float


class StudyOut(_Lifecycle):
    progress: Progress = Field(description="design jobs finished of all")
    jobs: dict[str, str] = Field(description="plant name -> design job id")


class StudyPage(_Page):
    items: list[StudyOut]


class StudyResultOut(BaseModel):
    """The study document, the same as ``pidpole study --json``."""

    model_config = ConfigDict(extra="allow")

    config: dict[str, Any]
    plants: dict[str, dict[str, Any]]
    designs: dict[str, dict[str, Any]]
    tuning_rules: dict[str, dict[str, Any]]
    tests: dict[str, Any]
    correlation: dict[str, Any]
    cost: dict[str, Any] | None
    timing: dict[str, float]


class CertificationOut(_Lifecycle):
    progress: Progress = Field(description="pieces finished of those stored so far")


class CertificationPage(_Page):
    items: list[CertificationOut]


class CertificationResultOut(BaseModel):
    """The certificate, the same as ``pidpole certify --json``."""

    model_config = ConfigDict(extra="allow")

    certified: bool
    gains: dict[str, float]
    standard: dict[str, Any] | None
    region: dict[str, list[float]]
    max_ms: float | None
    ms_upper_bound: float | None
    ms_worst_found: float | None
    worst_plant: dict[str, float] | None
    nominal: dict[str, Any]
    candidates: dict[str, Any]
    method: dict[str, Any]
    classical: dict[str, Any]
    timing: dict[str, float]


class FleetOut(_Lifecycle):
    progress: Progress = Field(description="loops tuned of all")


class FleetPage(_Page):
    items: list[FleetOut]


class FleetResultOut(BaseModel):
    """The fleet's document, the same as ``pidpole fleet --json``."""

    model_config = ConfigDict(extra="allow")

    loops: list[dict[str, Any]]
    summary: dict[str, Any]
    options: dict[str, Any]
    timing: dict[str, float]


class FleetLoopsPage(_Page):
    items: list[dict[str, Any]] = Field(description="loop documents, in the file's order")


class IdentifyIn(StrictModel):
    """Logged data for identification: time stamps, input and output samples."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "t": [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
                    "u": [0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
                    "y": [0, 0, 0.1, 0.35, 0.6, 0.78, 0.88, 0.94, 0.97, 0.99, 1.0, 1.0],
                }
            ]
        },
    )

    t: list[float] = Field(description="sample times, strictly increasing")
    u: list[float] = Field(description="input samples (held between samples)")
    y: list[float] = Field(description="output samples")
    structure: Literal["auto", "foptd", "overdamped", "underdamped"] = Field(
        "auto", description="one lag, two real lags, an underdamped pair, or the least BIC"
    )
    initial_input: float | None = Field(
        None, description="the input before the record, when its change was not logged"
    )


class IdentificationOut(BaseModel):
    """The identified model, the same document as ``pidpole identify --json``."""

    model_config = ConfigDict(extra="allow")

    plant: dict[str, float] = Field(description="the SOPTD model a design takes: K, L, T, zeta")
    dc_gain: float
    structure: str
    parameters: dict[str, float] = Field(
        description="the model as read: dc_gain, L and the lags tau1, tau2 (T, zeta)"
    )
    lags: dict[str, float]
    stderr: dict[str, float | None] = Field(description="standard errors (null: undetermined)")
    ci95: dict[str, list[float | None]] = Field(description="95 % intervals (log-symmetric)")
    covariance: dict[str, Any] = Field(description="{parameters: [...], matrix: [[...]]}")
    candidates: list[dict[str, Any]] = Field(description="every structure fitted, with its BIC")
    fit: dict[str, float | None]
    n: int
    offsets: dict[str, float]
    sample_interval: float = Field(description="median spacing of the samples, seconds")
    warnings: list[str]


class ConvertIn(StrictModel):
    """Parallel PID gains to convert (``Ki`` per second, ``Kd`` in seconds)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"gains": {"Kp": 0.89, "Ki": 0.45, "Kd": 1.13}, "filter_n": 10, "ts": 0.1}]
        },
    )

    gains: GainsIn
    filter_n: float | None = Field(None, gt=0, description="derivative filter Tf = Td / N")
    filter_tf: float | None = Field(None, ge=0, description="derivative filter Tf, seconds")
    ts: float | None = Field(None, gt=0, description="sample time, seconds: discrete form")
    discretization: Literal["tustin", "backward", "forward"] = "tustin"
    units: Literal["s", "min"] = "s"
    proportional_band: bool = False

    @model_validator(mode="after")
    def _one_filter(self) -> ConvertIn:
        if self.filter_n is not None and self.filter_tf is not None:
            raise ValueError("give the filter as filter_n or as filter_tf, not both")
        return self


class ExportIn(StrictModel):
    """The controller to export as code: the fields of ``/v1/convert`` (``ts`` required) and
    what the plant's controller block does besides (``pidpole export``'s options)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "gains": {"Kp": 0.89, "Ki": 0.45, "Kd": 1.13},
                    "filter_n": 10,
                    "ts": 0.1,
                    "u_limits": [0, 100],
                    "format": "st",
                }
            ]
        },
    )

    gains: GainsIn
    filter_n: float | None = Field(None, gt=0, description="derivative filter Tf = Td / N")
    filter_tf: float | None = Field(None, ge=0, description="derivative filter Tf, seconds")
    ts: float = Field(gt=0, le=1e6, description="sample time, seconds")
    discretization: Literal["tustin", "backward", "forward"] = "tustin"
    setpoint_weights: list[float] = Field(
        default_factory=lambda: [1.0, 1.0],
        min_length=2,
        max_length=2,
        description="weights b, c of the set point in P and D",
    )
    u_limits: list[float] | None = Field(
        None, min_length=2, max_length=2, description="actuator limits [lo, hi]"
    )
    anti_windup: Literal["back-calculation", "conditional", "none"] = "back-calculation"
    tracking_time: float | None = Field(None, gt=0, description="back-calculation Tt, seconds")
    format: Literal["c", "st", "python"] = "c"
    plant: str | None = Field(None, max_length=120, description="named in the code's header")
    name: str = Field(
        EXPORT_NAME,
        pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$",
        description="the code's name: the C struct and functions, the ST block (upper case), "
        "the Python class (CamelCase); two controllers in one program need two",
    )
    units: Literal["s", "min"] = Field("s", description="Ti, Td in the header: s or min")
    proportional_band: bool = Field(False, description="also PB = 100/Kc in the header")

    @field_validator("name")
    @classmethod
    def _identifier(cls, v: str) -> str:
        from pidpole_core.implement.export import check_name

        try:
            return check_name(v)
        except ValueError as exc:  # a reserved word of C, IEC 61131-3 or Python: the field's
            raise ValueError(str(exc).removeprefix("name ")) from None

    @model_validator(mode="after")
    def _one_filter(self) -> ExportIn:
        if self.filter_n is not None and self.filter_tf is not None:
            raise ValueError("give the filter as filter_n or as filter_tf, not both")
        return self


class RuleDesignIn(StrictModel):
    """One design to fit rules on: a plant (bench name or parameters) and its gains."""

    plant: PlantIn
    Kp: Gain
    Ki: Gain
    Kd: Gain


class RulesFitIn(StrictModel):
    """Designs to fit tuning rules on (``pidpole fit-rules``)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "designs": [
                        {"plant": {"name": f"G{k}"}, "Kp": 0.5 + 0.1 * k, "Ki": 0.2, "Kd": 1.0}
                        for k in range(1, 10)
                    ],
                    "scaling": "dc_gain",
                }
            ]
        },
    )

    designs: list[RuleDesignIn] = Field(min_length=1, max_length=10_000)
    scaling: Literal["dc_gain", "K", "none"] = "dc_gain"
    terms: Literal["auto", "stated", "linear", "best"] = "auto"
