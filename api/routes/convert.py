"""/v1/convert: a PID in standard and series form, filtered, in discrete time."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from pidpole_core.implement.forms import convert
from pidpole_core.serialize import jsonable

from ..answers import invalid
from ..deps import AUTH_RESPONSES, BODY_RESPONSES, BUSY_RESPONSES, ComputeSlot, OwnerDep
from ..schemas import ConvertIn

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
