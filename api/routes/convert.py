"""/v1/convert: a PID in standard and series form, filtered, in discrete time; /v1/export: the
same controller as code (C, Structured Text, Python)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from pidpole_core.implement.forms import convert
from pidpole_core.serialize import jsonable

from ..answers import invalid
from ..deps import AUTH_RESPONSES, BODY_RESPONSES, BUSY_RESPONSES, ComputeSlot, OwnerDep
from ..schemas import ConvertIn, ExportIn

#: the request's fields of convert()'s parameters (the library spells them as the literature)
FIELDS: dict[str, tuple[str | int, ...]] = {
    "N": ("filter_n",),
    "Tf": ("filter_tf",),
    "Ts": ("ts",),
    "method": ("discretization",),
    **{g: ("gains", g) for g in ("Kp", "Ki", "Kd")},
}

router = APIRouter(
    prefix="/v1", tags=["convert"], responses=AUTH_RESPONSES | BUSY_RESPONSES | BODY_RESPONSES
)


@router.post(
    "/convert",
    dependencies=[ComputeSlot],
    response_model=dict[str, Any],
    responses={422: {"description": "invalid gains or options (e.g. Kp = 0, no causal form)"}},
)
def convert_gains(body: ConvertIn, _owner: OwnerDep) -> dict[str, Any]:
    """The document of ``pidpole convert --json``: parallel, standard, series (or null with the
    reason), ``Tf``, and the discrete coefficients and difference equations when ``ts`` is
    given. Infinite values (``Ti`` without integral action) are ``null``."""
    g = body.gains
    try:
        doc = convert(
            g.Kp,
            g.Ki,
            g.Kd,
            N=body.filter_n,
            Tf=body.filter_tf,
            Ts=body.ts,
            method=body.discretization,
            units=body.units,
            proportional_band=body.proportional_band,
        )
    except ValueError as exc:
        raise invalid(exc, FIELDS) from None
    out: dict[str, Any] = jsonable(doc)
    return out


#: the code's media type, by format
MEDIA = {"c": "text/x-c", "st": "text/plain", "python": "text/x-python"}


@router.post(
    "/export",
    dependencies=[ComputeSlot],
    response_class=PlainTextResponse,
    responses={
        200: {"content": {m: {} for m in MEDIA.values()}, "description": "the source code"},
        422: {"description": "invalid gains or options (e.g. no causal form)"},
    },
)
def export_controller(body: ExportIn, _owner: OwnerDep) -> PlainTextResponse:
    """The controller as ``pidpole export`` writes it: a C99 header (``text/x-c``), an IEC
    61131-3 function block (``text/plain``) or a Python module (``text/x-python``), opened by
    a comment with the plant, the gains in both forms, the sample time, the discretisation,
    the limits, the anti-windup and pidpole's version."""
    from pidpole_core.implement.export import DiscretePid, export_code

    g = body.gains
    try:
        pid = DiscretePid.design(
            (g.Kp, g.Ki, g.Kd),
            Ts=body.ts,
            N=body.filter_n,
            Tf=body.filter_tf,
            method=body.discretization,
            setpoint_weights=body.setpoint_weights,
            u_limits=body.u_limits,
            anti_windup=body.anti_windup,
            tracking_time=body.tracking_time,
        )
    except ValueError as exc:
        raise invalid(
            exc, FIELDS | {"u_limits": ("u_limits",), "tracking_time": ("tracking_time",)}
        ) from None
    code = export_code(
        pid, body.format, plant=body.plant, command="POST /v1/export", name=body.name,
        units=body.units, proportional_band=body.proportional_band,
    )  # fmt: skip
    return PlainTextResponse(code, media_type=MEDIA[body.format])
