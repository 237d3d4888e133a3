"""The log of a failed tile: ``GET /v1/jobs/{id}/tiles/{n}/log``.

What the worker logged while it worked on each failed attempt of the tile
(its own records only: a worker captures them per task, see
`worker.task_log`), with the error and the traceback, first attempt first
(`service.protocol.tile_logs`). A tile that never failed has no attempts.
``clfarm logs JOB --tile N`` prints it.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path
from pydantic import BaseModel, Field

from ...users import User
from ..deps import ApiError, Farm, current_user, error_responses, get_farm, require_client
from .jobs import JobPath, _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["results"], dependencies=[Depends(require_client)])


class FailedAttempt(BaseModel):
    attempt: int = Field(description="which start of the tile failed (1 = the first)")
    worker: str = Field(description="the worker that ran it")
    error: str = Field(description="the error it reported")
    at: float = Field(description="when the failure was recorded (epoch seconds)")
    lines: list[str] = Field(description="what the worker logged while it worked on this attempt, then the traceback")


class TileLog(BaseModel):
    job: str = Field(description="the job's id")
    tile: int = Field(description="the tile's index (row-major over the film window)")
    attempts: list[FailedAttempt] = Field(description="the failed attempts, first first; empty if the tile never failed")


@router.get("/{job_id}/tiles/{tile}/log", response_model=TileLog, responses=error_responses(401, 404, 422, 503))
def get_tile_log(
    job_id: str = JobPath,
    tile: int = Path(..., ge=0, description="tile index (row-major over the film window)"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> TileLog:
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    if tile >= job.counts.total:
        raise ApiError(404, f"tile: job {job_id} has {job.counts.total} tiles (0..{job.counts.total - 1})")
    attempts = [FailedAttempt(**a) for a in farm.queue.task_log(job_id, "tile", tile)]
    return TileLog(job=job_id, tile=tile, attempts=attempts)
