"""/v1/rules/fit: tuning rules fitted on the caller's designs, synchronously."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from pidpole_core.serialize import jsonable
from pidpole_core.studies.rules import rules_document

from ..answers import unprocessable
from ..deps import AUTH_RESPONSES, BODY_RESPONSES, BUSY_RESPONSES, ComputeSlot, OwnerDep
from ..schemas import RulesFitIn

router = APIRouter(
    prefix="/v1/rules", tags=["rules"], responses=AUTH_RESPONSES | BUSY_RESPONSES | BODY_RESPONSES
)


@router.post(
    "/fit",
    dependencies=[ComputeSlot],
    response_model=dict[str, Any],
    responses={422: {"description": "invalid designs, or too few for the term sets"}},
)
def fit_rules(body: RulesFitIn, _owner: OwnerDep) -> dict[str, Any]:
    """The document of ``pidpole fit-rules --json``: per gain the fitted polynomial in
    ``L/T`` and ``zeta`` with standard errors, RMSE, R² and adjusted R², and the scaling."""
    designs = []
    for i, d in enumerate(body.designs):
        try:
            designs.append((d.plant.to_plant(), {"Kp": d.Kp, "Ki": d.Ki, "Kd": d.Kd}))
        except ValueError as exc:
            raise unprocessable(("body", "designs", i, "plant"), str(exc)) from None
    try:
        doc = rules_document(designs, body.scaling, body.terms)
    except ValueError as exc:
        raise unprocessable(("body", "designs"), str(exc)) from None
    out: dict[str, Any] = jsonable(doc)
    return out
