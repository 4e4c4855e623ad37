from __future__ import annotations

from fastapi import APIRouter, Depends

from pidpole_core import test_bench
from services.schemas import PlantOut

from ..deps import AUTH_RESPONSES, get_owner

router = APIRouter(prefix="/v1", tags=["plants"], responses=AUTH_RESPONSES)


@router.get("/plants", response_model=list[PlantOut])
def list_plants(_owner: str | None = Depends(get_owner)) -> list[PlantOut]:
    """The test-bench plants G1..G9 (method.md §1)."""
    return [
        PlantOut(name=g.name, label=g.label, K=g.K, L=g.L, T=g.T, zeta=g.zeta)
        for g in test_bench().values()
    ]
