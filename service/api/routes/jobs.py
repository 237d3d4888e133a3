"""Jobs: submit a Scene, list, inspect, change (priority, suspension), cancel, retry, delete.

``POST /v1/jobs`` reads the raw JSON body itself (not through FastAPI's body
parsing) and hands it to the submit use case (`service.submission`), so that a
bad scene gets 422 with the contract's own messages, each naming the field
(``shapes[3].material.ior: must be > 1``); the OpenAPI document still
describes the body as a `Scene`. The use case validates the scene and every
asset it names completely; nothing invalid is stored or enqueued, so nothing
invalid reaches a worker.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, model_validator

from ...jobs import DEFAULT_PRIORITY, MAX_PRIORITY, MIN_PRIORITY, Job, JobList, JobState, SubmitResult
from ...submission import Refused, Submission
from ...users import User
from ...worker_tags import parse_tags
from ..deps import (
    ApiError,
    Farm,
    check_job_owner,
    client_identity,
    current_user,
    error_responses,
    get_farm,
    may_read_job,
    may_use_asset,
    owner_filter,
    require_client,
    require_reader,
)
from ..job_retention import remove_job
from ..tile_page_replies import TILES_PAGE_MAX, add_tile_page
from ..uploads import json_body, read_body

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_client)])
# What a worker reads to render (the scene) takes either token.
reader_router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_reader)])

JOB_PATTERN = "^[0-9a-z]{6,32}$"
JobPath = Path(..., pattern=JOB_PATTERN, description="job id")

_SCENE_BODY = {
    "requestBody": {
        "required": True,
        "description": "the scene to render (see the Scene schema; meshes are named by asset sha256), "
        "or an import request naming an uploaded glTF or Mitsuba XML scene (see ImportRequest)",
        "content": {
            "application/json": {
                "schema": {"oneOf": [{"$ref": "#/components/schemas/Scene"}, {"$ref": "#/components/schemas/ImportRequest"}]}
            }
        },
    }
}


def get_submission(request: Request, farm: Farm = Depends(get_farm)) -> Submission:
    """The farm's submit use case: one per app, so its asset cache and submit lock are the farm's."""
    state = request.app.state
    if getattr(state, "submission", None) is None:
        state.submission = Submission(farm.settings, farm.queue, farm.storage, on_enqueue=farm.enqueuer.kick)
    return state.submission


def _job_or_404(farm: Farm, job_id: str, tiles: bool = True, user: User | None = None) -> Job:
    """The job; 404 if there is none, or if ``user`` (when given) may not see it."""
    job = farm.queue.get_job(job_id, tiles=tiles)
    if job is None or (user is not None and not may_read_job(user, job.owner)):
        raise ApiError(404, f"job {job_id} not found")
    return farm.queue.explain_waits([job])[0]


@router.post(
    "",
    status_code=201,
    response_model=SubmitResult,
    openapi_extra=_SCENE_BODY,
    responses={
        200: {"model": SubmitResult, "description": "the client token, or the render cache (`cached: true`), named a job submitted before"},
        **error_responses(401, 409, 413, 422, 429, 503, 507),
    },
)
async def submit_job(
    request: Request,
    response: Response,
    priority: int = Query(default=DEFAULT_PRIORITY, ge=MIN_PRIORITY, le=MAX_PRIORITY, description="higher renders first"),
    client_token: str | None = Query(
        default=None,
        min_length=1,
        max_length=128,
        pattern="^[A-Za-z0-9._:-]+$",
        description="idempotency key: a retried submit with the same token returns the first job",
    ),
    no_cache: bool = Query(
        default=False, description="render even when the render cache has this user's done job of the same scene (see SubmitResult.cached)"
    ),
    require_tags: str | None = Query(
        default=None,
        max_length=2000,
        description="comma-separated worker tags (big-mem,avx512): only workers with every one of them render this job",
    ),
    farm: Farm = Depends(get_farm),
    submission: Submission = Depends(get_submission),
    user: User = Depends(current_user),
) -> SubmitResult:
    body = await read_body(request, farm.settings.max_scene_bytes, "scene", " (max_scene_bytes)")
    try:  # after the body: a reply before it is read would leave the client's upload cut off
        tags = parse_tags(require_tags, "require_tags")
    except ValueError as e:
        raise ApiError(422, "the request is invalid", [str(e)]) from None
    from starlette.concurrency import run_in_threadpool

    try:
        # A user names only assets they uploaded (another user's reads as unknown: see deps).
        may_use = lambda sha: may_use_asset(farm, user, sha)  # noqa: E731
        done = await run_in_threadpool(
            submission.submit, body, priority, client_token, client_identity(request), may_use, no_cache, require_tags=tags
        )
    except Refused as e:
        raise ApiError(e.status, e.detail, e.errors, e.headers) from None
    if done.location is None:
        response.status_code = 200
    else:
        response.headers["Location"] = done.location
    return done.result


@router.get("", response_model=JobList, responses=error_responses(401, 422, 503))
def list_jobs(
    status: JobState | None = Query(default=None, description="only jobs in this state"),
    limit: int = Query(default=50, ge=1, le=500),
    cursor: int | None = Query(default=None, ge=0, description="next_cursor of the previous page"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> JobList:
    """The user's own jobs (an admin's: everyone's), newest first."""
    page = farm.queue.list_jobs(state=status, limit=limit, cursor=cursor, owner=owner_filter(user))
    farm.queue.explain_waits(page.jobs)
    return page


@router.get("/{job_id}", response_model=Job, responses=error_responses(401, 404, 422, 503))
def get_job(
    job_id: str = JobPath,
    tiles: bool = Query(default=True, description="include a page of its tiles (false: the job alone, what a poll needs)"),
    tiles_from: int = Query(default=0, ge=0, description="the first tile of the page (tiles_next of the previous page)"),
    tiles_limit: int = Query(default=TILES_PAGE_MAX, ge=1, le=TILES_PAGE_MAX, description="tiles in the page, at most"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> Job:
    """The job, with a page of its tiles (every tile of a job of up to 10000; a frame's: GET .../frames/{n}).
    No request reads more than ``tiles_limit`` tiles, whatever the job's size (docs/big-jobs.md)."""
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    if tiles:
        add_tile_page(farm.queue, job, tiles_from, tiles_limit)
    return job


@reader_router.get(
    "/{job_id}/scene",
    responses={
        200: {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/Scene"}}}},
        **error_responses(401, 404, 422),
    },
)
def get_scene(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Response:
    check_job_owner(farm, user, job_id, as_worker=True)  # a worker reads any job's scene, a client its own
    text = farm.storage.scene_text(job_id)
    if text is None:
        raise ApiError(404, f"job {job_id} not found")
    return Response(text, media_type="application/json")


@router.post("/{job_id}/cancel", response_model=Job, responses=error_responses(401, 404, 409, 422, 503))
def cancel_job(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    check_job_owner(farm, user, job_id)
    status = farm.queue.cancel(job_id)
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; only queued or running jobs can be cancelled")
    farm.enqueuer.kick_cleanup(job_id)  # a big job's tasks after the first chunk
    return _job_or_404(farm, job_id, tiles=False)


@router.post("/{job_id}/retry", response_model=Job, responses=error_responses(401, 404, 409, 422, 503))
def retry_job(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    check_job_owner(farm, user, job_id)
    status, _ = farm.queue.retry(job_id)
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status == "finalize":  # every tile done (its assembly had failed): it assembles again, here
        farm.assembler.finalize_soon(job_id)
        return _job_or_404(farm, job_id, tiles=False)
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; only failed or cancelled jobs can be retried")
    farm.queue.own(job_id)  # queued again: it counts against its client's limit
    farm.enqueuer.kick(job_id)  # its tiles after the first chunk
    return _job_or_404(farm, job_id, tiles=False)


@router.delete("/{job_id}", status_code=204, responses=error_responses(401, 404, 409, 422, 503))
def delete_job(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Response:
    check_job_owner(farm, user, job_id)
    status = remove_job(farm, job_id)
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; delete it once it has been assembled")
    return Response(status_code=204)


class JobPatch(BaseModel):
    """What may change about a queued or running job (at least one field)."""

    model_config = ConfigDict(extra="forbid")

    priority: StrictInt | None = Field(
        default=None, ge=MIN_PRIORITY, le=MAX_PRIORITY, description="the new priority: its queued tasks are reordered at once"
    )
    suspended: StrictBool | None = Field(default=None, description="true: its tasks in hand finish, no new ones start; false: it goes on")

    @model_validator(mode="after")
    def _something(self) -> JobPatch:
        if self.priority is None and self.suspended is None:
            raise ValueError("give priority and/or suspended")
        return self


_PATCH_BODY = {
    "requestBody": {
        "required": True,
        "description": "what to change: priority and/or suspended (at least one)",
        "content": {"application/json": {"schema": JobPatch.model_json_schema()}},
    }
}


@router.patch("/{job_id}", response_model=Job, openapi_extra=_PATCH_BODY, responses=error_responses(401, 404, 409, 413, 422, 503))
async def patch_job(request: Request, job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    """Change a queued or running job's priority and/or suspend or resume it (one atomic step).

    The job is looked up before the body is read, so another user's job is the same
    404 as one that does not exist, whatever the body says.
    """
    from starlette.concurrency import run_in_threadpool

    await run_in_threadpool(check_job_owner, farm, user, job_id)
    if await run_in_threadpool(farm.queue.job_owner, job_id) is None:
        raise ApiError(404, f"job {job_id} not found")
    patch = _job_patch(await read_body(request, 4096, "body", ""))
    status, _, _ = await run_in_threadpool(lambda: farm.queue.control_job(job_id, priority=patch.priority, suspended=patch.suspended))
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; only queued or running jobs can change priority or be suspended")
    farm.enqueuer.kick_cleanup(job_id)  # a big job's queued tiles after the first chunk follow the change
    return await run_in_threadpool(_job_or_404, farm, job_id, False)


def _job_patch(body: bytes) -> JobPatch:
    """The PATCH body as a `JobPatch`, or 422 naming each wrong field (``body.priority: ...``)."""
    return json_body(body, JobPatch)
