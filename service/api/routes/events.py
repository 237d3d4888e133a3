"""Live job events as Server-Sent Events (see `service.events`)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Header, Request
from sse_starlette.sse import EventSourceResponse
from starlette.concurrency import run_in_threadpool

from ...events import job_events
from ...users import User
from ..deps import Farm, current_user, error_responses, get_farm, require_client
from .jobs import JobPath, _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["events"], dependencies=[Depends(require_client)])


@router.get(
    "/{job_id}/events",
    response_class=EventSourceResponse,
    responses={
        200: {
            "content": {"text/event-stream": {}},
            "description": "snapshot, state, stage, tile, photon, progress, takeover, error, blocklisted, retry",
        },
        **error_responses(401, 404, 422, 503),
    },
)
async def job_event_stream(
    request: Request,
    job_id: str = JobPath,
    last_event_id: str | None = Header(default=None, pattern=r"^\d+-\d+$", description="resume after this event"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
):
    await run_in_threadpool(_job_or_404, farm, job_id, False, user)

    async def snapshot():
        job = await run_in_threadpool(farm.queue.get_job, job_id, tiles=False)
        return None if job is None else job.model_dump(mode="json")

    return EventSourceResponse(job_events(farm.events, job_id, last_event_id, snapshot), ping=10)
