"""The farm's workers, as their heartbeats describe them."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from ...jobs import WorkerInfo
from ..deps import Farm, error_responses, get_farm, require_client

router = APIRouter(prefix="/v1/workers", tags=["workers"], dependencies=[Depends(require_client)])


@router.get("", response_model=list[WorkerInfo], responses=error_responses(401, 503))
def list_workers(farm: Farm = Depends(get_farm)) -> list[WorkerInfo]:
    return farm.queue.workers()
