"""/v1/plants: the test bench."""

from __future__ import annotations

from fastapi import APIRouter

from pidpole_core import test_bench

from ..deps import AUTH_RESPONSES, OwnerDep
from ..schemas import PlantOut

router = APIRouter(prefix="/v1", tags=["plants"], responses=AUTH_RESPONSES)


@router.get("/plants", response_model=list[PlantOut])
def list_plants(_owner: OwnerDep) -> list[PlantOut]:
    """The test-bench plants G1..G9 (docs/method.md §1)."""
    return [
        PlantOut(name=g.name, label=g.label, K=g.K, L=g.L, T=g.T, zeta=g.zeta)
        for g in test_bench().values()
    ]
