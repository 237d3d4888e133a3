"""The farm's workers, as their heartbeats describe them (live ones first), and operating them:
drain, disable, enable, remove (admins only; see `service.protocol.worker_control`).

A client sees every worker, but the job (and tile) a worker renders only when the job is
theirs: another user's job id is not revealed (an admin sees all).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Response

from ...jobs import WorkerInfo
from ...users import User
from ..deps import ApiError, Farm, current_user, error_responses, get_farm, may_read_job, require_client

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


# -- operating workers (see service.protocol.worker_control) ---------------------------------
WorkerPath = Path(..., pattern="^[A-Za-z0-9._:@-]{1,128}$", description="worker id")


def _admin_only(user: User) -> None:
    # A worker serves every user's jobs: only an admin (or anyone on a farm without tokens) operates it.
    if not user.sees_everything:
        raise ApiError(403, "this token may not do that: operating workers needs an admin token")


def _worker_or_404(farm: Farm, worker_id: str) -> WorkerInfo:
    for w in farm.queue.workers():
        if w.id == worker_id:
            return w
    raise ApiError(404, f"worker {worker_id} not found")


def _control(farm: Farm, user: User, worker_id: str, action: str) -> WorkerInfo:
    _admin_only(user)
    if farm.queue.control_worker(worker_id, action) == "missing":
        raise ApiError(404, f"worker {worker_id} not found")
    return _worker_or_404(farm, worker_id)


@router.post("/{worker_id}/drain", response_model=WorkerInfo, responses=error_responses(401, 404, 422, 503))
def drain_worker(worker_id: str = WorkerPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> WorkerInfo:
    """Finish the task in hand, then claim nothing more: the worker exits once its hands are empty."""
    return _control(farm, user, worker_id, "drain")


@router.post("/{worker_id}/disable", response_model=WorkerInfo, responses=error_responses(401, 404, 422, 503))
def disable_worker(worker_id: str = WorkerPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> WorkerInfo:
    """Claim nothing until enabled: the worker gives back the task in hand (no attempt charged) and idles."""
    return _control(farm, user, worker_id, "disable")


@router.post("/{worker_id}/enable", response_model=WorkerInfo, responses=error_responses(401, 404, 422, 503))
def enable_worker(worker_id: str = WorkerPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> WorkerInfo:
    """Undo drain or disable: the worker claims again (a drained worker that exited is gone: start it again)."""
    return _control(farm, user, worker_id, "enable")


@router.delete("/{worker_id}", status_code=204, responses=error_responses(401, 404, 409, 422, 503))
def remove_worker(worker_id: str = WorkerPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Response:
    """Forget an offline worker (offline ones are also forgotten after worker_forget_seconds); 409 while it is alive."""
    _admin_only(user)
    status = farm.queue.control_worker(worker_id, "remove")
    if status == "missing":
        raise ApiError(404, f"worker {worker_id} not found")
    if status == "alive":
        raise ApiError(409, f"worker {worker_id} is alive; drain or stop it first, then remove it once it is offline")
    return Response(status_code=204)
