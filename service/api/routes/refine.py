"""Refine a finished render: ``POST /v1/jobs/{id}/refine`` with ``{"add_spp": N}`` (see `service.refine`).

202: the job is ``running`` again when the reply comes (the reply is the job),
its tiles rendering samples [spp, spp + N). 409 with the reason: the job is
not done, or its integrator cannot refine (photon mapping, adaptive sampling).
422 naming ``add_spp``: not a whole number >= 1, or past the ``max_spp`` limit.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field, StrictInt

from ... import refine
from ...jobs import Job
from ...users import User
from ..deps import ApiError, Farm, check_job_owner, current_user, error_responses, get_farm, require_client
from ..uploads import json_body, read_body
from .jobs import JobPath, _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_client)])


class RefineRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # strict: "4" and true were taken as 4 and 1 (JobPatch's priority is strict too)
    add_spp: StrictInt = Field(ge=1, description="samples per pixel to add: the job renders samples [spp, spp + add_spp) of every pixel")


# {"add_spp": N} is a few bytes; a body past this is a 413 before it is parsed
REFINE_BODY_BYTES = 65536

_REFINE_BODY = {
    "requestBody": {
        "required": True,
        "description": "the samples per pixel to add",
        "content": {"application/json": {"schema": RefineRequest.model_json_schema()}},
    }
}


@router.post(
    "/{job_id}/refine",
    status_code=202,
    response_model=Job,
    openapi_extra=_REFINE_BODY,
    responses=error_responses(400, 401, 404, 409, 413, 422, 503),
)
async def refine_job(request: Request, job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    """Render a done job on to more samples per pixel, adding them to its stored sums (only the new samples are rendered).

    The body is read as JSON whatever its Content-Type, as PATCH /v1/jobs/{id}'s."""
    # (read by hand: FastAPI's model parameter refused `curl -d '{"add_spp": 4}'`, a form type, with a 422
    # `body: Input should be a valid dictionary`)
    from starlette.concurrency import run_in_threadpool

    job = await run_in_threadpool(_owned_job, farm, user, job_id)  # (looked up first: another user's job is a 404 whatever the body)
    req = json_body(await read_body(request, REFINE_BODY_BYTES, "body", ""), RefineRequest)
    return await run_in_threadpool(_refine, farm, job, req.add_spp)


def _owned_job(farm: Farm, user: User, job_id: str) -> Job:
    check_job_owner(farm, user, job_id)
    return _job_or_404(farm, job_id, tiles=False)


def _refine(farm: Farm, job: Job, add_spp: int) -> Job:
    job_id = job.id
    try:
        refine.refine(farm.queue, farm.storage, farm.settings.limits, job, add_spp)
    except refine.RefineRefused as e:
        raise ApiError(e.status, e.detail, e.errors or None) from None
    farm.assembler.forget(job_id)  # this instance's parsed scene has the old spp
    farm.queue.own(job_id)  # queued again: it counts against its client's limit
    return _job_or_404(farm, job_id, tiles=False)
