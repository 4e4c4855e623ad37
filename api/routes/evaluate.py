"""/v1/evaluate: every measure of given gains, synchronously."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from pidpole_core import evaluate
from pidpole_core.implement.forms import filter_time
from pidpole_core.serialize import jsonable

from ..answers import invalid
from ..deps import AUTH_RESPONSES, BODY_RESPONSES, BUSY_RESPONSES, ComputeSlot, OwnerDep
from ..schemas import EvaluateIn

#: the request's fields of the library's parameters (the filter and the plant's)
FIELDS: dict[str, tuple[str | int, ...]] = {
    "N": ("filter_n",),
    "Tf": ("filter_tf",),
    **{p: ("plant", p) for p in ("K", "L", "T", "zeta")},
}

router = APIRouter(
    prefix="/v1", tags=["evaluate"], responses=AUTH_RESPONSES | BUSY_RESPONSES | BODY_RESPONSES
)


@router.post(
    "/evaluate",
    dependencies=[ComputeSlot],
    response_model=dict[str, Any],
    responses={422: {"description": "invalid plant or gains"}},
)
def evaluate_gains(body: EvaluateIn, _owner: OwnerDep) -> dict[str, Any]:
    """Every measure of given PID gains (synchronous). Infinite values are ``null``."""
    try:
        plant = body.plant.to_plant()
        g = body.gains
        Tf = filter_time(g.Kp, g.Kd, body.filter_n, body.filter_tf)
        weights = tuple(body.setpoint_weights or (1.0, 1.0))
        ev = evaluate(
            plant,
            (g.Kp, g.Ki, g.Kd),
            pade_order=body.pade_order,
            Tf=Tf,
            setpoint_weights=(weights[0], weights[1]),
        )
    except ValueError as exc:
        raise invalid(exc, FIELDS) from None
    return jsonable(ev.to_dict())
