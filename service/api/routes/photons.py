"""Photon maps of photon-mapping jobs: photon task uploads and the per-pass download.

A photon job runs ``passes × photon_tasks`` photon tasks first (task
``pass * photon_tasks + chunk``); its gather tiles wait in the queue until
every one is done (a sequence's frame: until its own frame's are). A worker uploads a task's photons with
``PUT /v1/jobs/{id}/photons/{pass}/{chunk}.npy?fence=F&worker=W&seconds=S``:
exactly as a tile upload, the fence and the claimant are checked (409 once the
task was taken over, or for a worker that did not claim it), the body is validated (a 1-D ``.npy`` of the photon dtype, finite, no
more photons than the task can store; 413 past the size such a task can
produce), written atomically under the name of the task (job, pass, chunk),
and then the task is marked done in one script; a second upload of a done
task is a harmless ``duplicate``.

``GET /v1/jobs/{id}/photons/{pass}.npy`` is that pass's photon map, the
chunks concatenated in chunk order (what the in-process render traces). It
is built on the first request after the pass's tasks are all done and
stored once per job (atomically; two first requests write the same bytes);
409 before then. Gather workers fetch it once per job and keep it with the
job's scene.

A sequence (an animation of several frames) traces every frame's passes: both
routes take ``frame_index`` (0-based index of the frame in the job, default 0, a
still's only frame), the photon task of (frame, pass, chunk) being
`photon_task_index`'s, and each frame's pass is a map of its own. A frame's
gather tiles fetch their frame's maps (worker/frame_renderers.py).
"""

from __future__ import annotations

import threading

from fastapi import APIRouter, Depends, Path, Query, Request
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from ...jobs import TileState
from ...protocol.photons import PhotonUploadError, check_photon_upload, concat_photon_lists, max_upload_bytes, photon_task_index
from ...users import User
from ..deps import ApiError, Farm, check_job_owner, current_user, error_responses, get_farm, require_reader, require_worker
from ..http_caching import IMMUTABLE
from ..uploads import fence_is_current, fence_query, read_body
from .jobs import JobPath, _job_or_404
from .results import UploadOutcome

router = APIRouter(prefix="/v1/jobs", tags=["photons"])

PassPath = Path(..., ge=0, le=1023, description="photon pass (0-based)")
ChunkPath = Path(..., ge=0, le=4095, description="photon task of the pass (0-based chunk)")
FrameQuery = Query(default=0, ge=0, le=1_000_000, description="a sequence's frame, by its index in the job (0-based; a still: 0)")
NPY = {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}

_build_lock = threading.Lock()  # one concatenation at a time per API process (a second request waits, then finds it)


def _photon_integrator(farm: Farm, job_id: str, frame_index: int = 0):
    """The job's photon integrator, its frame ``frame_index`` checked (404 naming it past the job's frames)."""
    scene = farm.assembler.scene(job_id)
    if scene is None:
        raise ApiError(404, f"job {job_id} not found")
    integ = scene.integrator
    if integ.type != "photon":
        raise ApiError(404, f"job {job_id} has no photon map (integrator {integ.type})")
    n_frames = scene.animation.frame_count() if scene.animation is not None and scene.animation.frame_count() > 1 else 1
    if frame_index >= n_frames:
        raise ApiError(404, f"frame_index: job {job_id} has {n_frames} frame{'s' if n_frames > 1 else ''} (0..{n_frames - 1})")
    return integ


def _check_pass(integ, job_id: str, pass_index: int, chunk: int | None = None) -> None:
    if pass_index >= integ.passes:
        raise ApiError(404, f"pass: job {job_id} has {integ.passes} photon passes (0..{integ.passes - 1})")
    if chunk is not None and chunk >= integ.photon_tasks:
        raise ApiError(404, f"chunk: job {job_id} has {integ.photon_tasks} photon tasks per pass (0..{integ.photon_tasks - 1})")


@router.put(
    "/{job_id}/photons/{pass_index}/{chunk}.npy",
    response_model=UploadOutcome,
    dependencies=[Depends(require_worker)],
    openapi_extra={"requestBody": {"required": True, **NPY}},
    responses=error_responses(401, 403, 404, 409, 410, 413, 422, 503, 507),
)
async def put_photons(
    request: Request,
    job_id: str = JobPath,
    pass_index: int = PassPath,
    chunk: int = ChunkPath,
    fence: str = fence_query(),
    worker: str = Query(..., min_length=1, max_length=200, description="the uploading worker's id"),
    seconds: float = Query(default=0.0, ge=0.0, le=1e7, description="trace time on the worker"),
    frame_index: int = FrameQuery,
    farm: Farm = Depends(get_farm),
) -> UploadOutcome:
    integ = await run_in_threadpool(_photon_integrator, farm, job_id, frame_index)
    _check_pass(integ, job_id, pass_index, chunk)
    count = integ.chunks()[chunk][1]
    limit = min(farm.settings.max_upload_bytes, max_upload_bytes(count, integ.max_depth))
    body = await read_body(request, limit, "photon list", f" for a task of {count} photons")
    return await run_in_threadpool(_store, farm, integ, job_id, (frame_index, pass_index, chunk), fence, worker, seconds, body)


def _store(
    farm: Farm, integ, job_id: str, where: tuple[int, int, int], fence: str, worker: str, seconds: float, data: bytes
) -> UploadOutcome:
    frame_index, pass_index, chunk = where
    task = photon_task_index(frame_index, pass_index, chunk, integ.passes, integ.photon_tasks)
    if not fence_is_current(farm, job_id, task, fence, worker, "photon", f"photon task {task}"):
        return UploadOutcome(status="duplicate", done=0, total=0)
    try:
        check_photon_upload(data, integ.chunks()[chunk][1], integ.max_depth)
    except PhotonUploadError as e:
        raise ApiError(422, f"body: {e}") from None
    # As for tiles: written before the fence is re-checked atomically; a stale writer
    # can only replace the file with identical bytes (photons are keyed by seed, pass, index).
    farm.storage.put_photon_chunk(job_id, pass_index, chunk, data, frame_index)
    status, done, total = farm.queue.complete(job_id, task, fence, worker, seconds, kind="photon")
    if status == "stale":
        raise ApiError(409, f"fence: {fence} is stale (photon task {task} was taken over)")
    if status == "gone":
        raise ApiError(410, f"job {job_id} is no longer rendering (cancelled, failed or deleted)")
    if status == "finalize":  # not reachable while tiles wait on photons; kept for a job of photon tasks only
        farm.assembler.finalize_soon(job_id)
    return UploadOutcome(status=status, done=done, total=total)


@router.get(
    "/{job_id}/photons/{pass_index}.npy",
    response_class=FileResponse,
    dependencies=[Depends(require_reader)],
    responses={200: NPY, **error_responses(401, 403, 404, 409, 422, 503)},
)
def get_photon_pass(
    job_id: str = JobPath,
    pass_index: int = PassPath,
    frame_index: int = FrameQuery,
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
):
    check_job_owner(farm, user, job_id, as_worker=True)  # workers: any job's photons; a client: its own
    _job_or_404(farm, job_id, tiles=False)
    integ = _photon_integrator(farm, job_id, frame_index)
    _check_pass(integ, job_id, pass_index)
    path = farm.storage.photon_pass_path(job_id, pass_index, frame_index)
    if not path.is_file():
        _build_pass(farm, integ, job_id, pass_index, frame_index)
    name = f"{job_id}-photons-{pass_index}.npy" if not frame_index else f"{job_id}-photons-f{frame_index}-{pass_index}.npy"
    return FileResponse(path, media_type="application/octet-stream", filename=name, headers={"Cache-Control": IMMUTABLE})


def _build_pass(farm: Farm, integ, job_id: str, pass_index: int, frame_index: int) -> None:
    n = integ.photon_tasks
    first = photon_task_index(frame_index, pass_index, 0, integ.passes, n)
    states = farm.queue.task_states(job_id, "photon", list(range(first, first + n)))
    done = sum(s == TileState.done.value for s in states)
    of = f"photon pass {pass_index} of job {job_id}" + (f" (frame index {frame_index})" if frame_index else "")
    if done < n:
        raise ApiError(409, f"{of} is not done yet ({done} of {n} photon tasks done)")
    with _build_lock:
        if farm.storage.photon_pass_path(job_id, pass_index, frame_index).is_file():
            return
        chunks = []
        for c in range(n):
            try:
                chunks.append(farm.storage.photon_chunk_path(job_id, pass_index, c, frame_index).read_bytes())
            except OSError:
                raise ApiError(409, f"{of}: the result of chunk {c} is missing from storage") from None
        farm.storage.put_photon_pass(job_id, pass_index, concat_photon_lists(chunks), frame_index)
