"""The farm's workers, as their heartbeats describe them.

A client sees every worker, but the job (and tile) a worker renders only when the job is
theirs: another user's job id is not revealed (an admin sees all).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends

from ...jobs import WorkerInfo
from ...users import User
from ..deps import Farm, current_user, error_responses, get_farm, may_read_job, require_client

router = APIRouter(prefix="/v1/workers", tags=["workers"], dependencies=[Depends(require_client)])


@router.get("", response_model=list[WorkerInfo], responses=error_responses(401, 503))
def list_workers(farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> list[WorkerInfo]:
    workers = farm.queue.workers()
    if user.sees_everything:
        return workers
    busy = [w for w in workers if w.job]
    for w, owner in zip(busy, farm.queue.job_owners([w.job or "" for w in busy]), strict=True):
        if not may_read_job(user, owner):
            w.job = w.tile = w.photon_task = None
    return workers
