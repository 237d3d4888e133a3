"""Results of a job: the final EXR, the live preview, and tile EXRs (read, and uploaded by workers).

A worker uploads a tile with ``PUT /v1/jobs/{id}/tiles/{n}.exr?fence=F&worker=W``.
The API checks the fence token and that W is the tile's claimant (a worker
whose task was taken over, or that never claimed it, gets 409 and nothing is
stored), checks that the EXR is the tile it claims to be and that every
pixel, weight and ``clfarm:seconds`` is finite (422 naming the channel or attribute),
writes it atomically under the task's name, and then marks the tile done and
XACKs it in one script. The upload that completes the last tile triggers the
job's single finalize.

``PUT /v1/jobs/{id}/tile-batch?worker=W&tiles=3,4&fences=F3,F4&sizes=N3,N4``
uploads several tiles in one request (the body: their EXRs one after the
other, ``sizes`` bytes each): each tile is checked and stored exactly as its
own upload would be, and answered on its own (``results``, in order: the
status its upload would have answered, or the HTTP error it would have had).
One tile refused (a stale fence, a bad EXR) refuses only that tile. An HTTP
request costs the API about 4 ms of CPU whatever it carries, more than a small
tile's checks and store (docs/farm-overhead.md).
"""

from __future__ import annotations

from functools import cache

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field

from ... import refine
from ...jobs import JobState
from ...protocol.tile_result import TileResult
from ...scene.tiles import splat_region
from ...users import User
from ..deps import ApiError, Farm, current_user, error_responses, get_farm, require_client, require_worker
from ..http_caching import RESULT, REVALIDATE, etag_of
from ..redaction import Redactor
from ..uploads import fence_is_current, fence_query, read_body
from .frames import sequence_preview
from .jobs import JobPath, _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["results"])

TilePath = Path(..., ge=0, description="tile index (row-major over the film window)")
BINARY = {"type": "string", "format": "binary"}
EXR = {"content": {"image/x-exr": {"schema": BINARY}}}


class UploadOutcome(BaseModel):
    status: str = Field(
        description="ok: stored; frame: stored, the last of its frame (the frame assembles); finalize: stored, the last one "
        "(the job assembles); duplicate: stored before, ignored"
    )
    done: int = Field(description="tasks of this kind done in the job (0 for a duplicate)")
    total: int = Field(description="tasks of this kind in the job (0 for a duplicate)")


class BatchTileOutcome(BaseModel):
    tile: int = Field(description="the tile task")
    status: str = Field(description="as a single upload's (ok, frame, finalize, duplicate), or refused")
    done: int = Field(default=0, description="tasks of this kind done in the job (0 unless stored)")
    total: int = Field(default=0, description="tasks of this kind in the job (0 unless stored)")
    error: int | None = Field(
        default=None, description="refused: the HTTP status a single upload of the tile would have had (404, 409, 410, 422)"
    )
    detail: str | None = Field(default=None, description="refused: why")


class BatchUploadOutcome(BaseModel):
    results: list[BatchTileOutcome] = Field(description="one per uploaded tile, in the order of `tiles`")


@router.get(
    "/{job_id}/image.exr",
    response_class=FileResponse,
    dependencies=[Depends(require_client)],
    responses={200: EXR, **error_responses(401, 404, 409, 422)},
)
def get_image(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)):
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    if job.frames > 1:
        raise ApiError(409, f"job {job_id} is a sequence of {job.frames} frames: GET /v1/jobs/{job_id}/frames/{{n}}/image.exr")
    path = farm.storage.image_path(job_id)
    if job.state != JobState.done:
        raise ApiError(409, f"job {job_id} is {job.state.value}; the image exists once it is done")
    if not path.is_file():
        # (before: "job J is done; the image exists once it is done", of a job that is done)
        raise ApiError(
            409,
            f"job {job_id} is done, but its image is not in the farm's storage (jobs/{job_id}/image.exr: removed, or the "
            "storage folder moved or replaced under the API?): submit its scene again",
        )
    return FileResponse(path, media_type="image/x-exr", filename=f"{job_id}.exr", headers={"Cache-Control": RESULT})


@router.get(
    "/{job_id}/preview.png",
    dependencies=[Depends(require_client)],
    responses={200: {"content": {"image/png": {}}}, **error_responses(401, 404, 422, 503)},
)
def get_preview(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Response:
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    if job.frames > 1:
        return sequence_preview(farm, job)
    stored = farm.storage.preview_path(job_id)
    if job.state == JobState.done and stored.is_file():
        return FileResponse(stored, media_type="image/png", headers={"Cache-Control": RESULT})
    png = farm.assembler.preview_png(job_id, job.counts.total)
    if png is None:
        raise ApiError(404, f"job {job_id} not found")
    # Changes with every finished tile: keep it, but ask each time (If-None-Match: a 304 until a tile lands).
    return Response(png, media_type="image/png", headers={"Cache-Control": REVALIDATE, "ETag": etag_of(png)})


@router.get(
    "/{job_id}/tiles/{tile}.exr",
    response_class=FileResponse,
    dependencies=[Depends(require_client)],
    responses={200: EXR, **error_responses(401, 404, 409, 422)},
)
def get_tile(job_id: str = JobPath, tile: int = TilePath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)):
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    if tile >= job.counts.total:
        raise ApiError(404, f"tile: job {job_id} has {job.counts.total} tiles (0..{job.counts.total - 1})")
    path = farm.storage.tile_path(job_id, tile)
    # Done in Redis, not only present: a tile's first write creates its file under its own name
    # (`Storage.put_tile`), so a file of a tile not done may be one an API killed mid-write left torn.
    if farm.queue.task_states(job_id, "tile", [tile]) != ["done"] or not path.is_file():
        raise ApiError(409, f"tile {tile} of job {job_id} is not done yet")
    return FileResponse(path, media_type="image/x-exr", filename=f"{job_id}-{tile}.exr", headers={"Cache-Control": RESULT})


@router.put(
    "/{job_id}/tiles/{tile}.exr",
    response_model=UploadOutcome,
    dependencies=[Depends(require_worker)],
    openapi_extra={"requestBody": {"required": True, **EXR}},
    responses=error_responses(401, 404, 409, 410, 413, 422, 503, 507),
)
async def put_tile(
    request: Request,
    job_id: str = JobPath,
    tile: int = TilePath,
    fence: str = fence_query(),
    worker: str = Query(..., min_length=1, max_length=200, description="the uploading worker's id"),
    farm: Farm = Depends(get_farm),
) -> UploadOutcome:
    body = await read_body(request, farm.settings.max_upload_bytes, "tile", " (max_upload_bytes)")
    from starlette.concurrency import run_in_threadpool

    return await run_in_threadpool(_store_tile, farm, job_id, tile, fence, worker, body)


def _int_list(name: str, raw: str) -> list[int]:
    try:
        values = [int(v) for v in raw.split(",")]
    except ValueError:
        raise ApiError(422, f"{name}: a comma-separated list of integers, not {raw[:80]!r}") from None
    if any(v < 0 for v in values):
        raise ApiError(422, f"{name}: must be >= 0")
    return values


@router.put(
    "/{job_id}/tile-batch",
    response_model=BatchUploadOutcome,
    dependencies=[Depends(require_worker)],
    openapi_extra={"requestBody": {"required": True, "content": {"application/octet-stream": {"schema": BINARY}}}},
    responses=error_responses(401, 413, 422, 503, 507),
)
async def put_tile_batch(
    request: Request,
    job_id: str = JobPath,
    tiles: str = Query(..., min_length=1, max_length=20000, description="the tile tasks, comma-separated"),
    fences: str = Query(
        ..., min_length=1, max_length=20000, description="each tile's fence token, comma-separated, in the order of `tiles`"
    ),
    sizes: str = Query(
        ...,
        min_length=1,
        max_length=20000,
        description="each tile's EXR size in bytes, comma-separated: the body is the EXRs one after the other",
    ),
    worker: str = Query(..., min_length=1, max_length=200, description="the uploading worker's id"),
    farm: Farm = Depends(get_farm),
) -> BatchUploadOutcome:
    import re

    from ..uploads import FENCE_PATTERN

    tile_list, size_list, fence_list = _int_list("tiles", tiles), _int_list("sizes", sizes), fences.split(",")
    if not len(tile_list) == len(fence_list) == len(size_list):
        raise ApiError(422, f"tiles, fences, sizes: {len(tile_list)}, {len(fence_list)} and {len(size_list)} entries; one each per tile")
    if len(set(tile_list)) != len(tile_list):
        raise ApiError(422, "tiles: a tile appears twice")
    bad = next((f for f in fence_list if not re.fullmatch(FENCE_PATTERN, f)), None)
    if bad is not None:
        raise ApiError(422, f"fences: {bad[:40]!r} is not a fence token (16 hex digits)")
    body = await read_body(request, farm.settings.max_upload_bytes, "tile batch", " (max_upload_bytes)")
    if sum(size_list) != len(body):
        raise ApiError(422, f"sizes: they add up to {sum(size_list)} bytes, the body has {len(body)}")
    from starlette.concurrency import run_in_threadpool

    return await run_in_threadpool(_store_batch, farm, job_id, worker, list(zip(tile_list, fence_list, size_list, strict=True)), body)


def _store_batch(farm: Farm, job_id: str, worker: str, entries: list[tuple[int, str, int]], body: bytes) -> BatchUploadOutcome:
    """Each tile as `_store_tile` would store it, with one Redis round trip for the checks and one script call for
    the completions (`Queue.complete_many`)."""
    checks = farm.queue.upload_checks(job_id, [tile for tile, _, _ in entries])
    outcomes: list[BatchTileOutcome | None] = [None] * len(entries)
    stored: list[tuple[int, TileResult]] = []  # (entry index, result) of the tiles stored, to complete
    at = 0
    for i, ((tile, fence, size), known) in enumerate(zip(entries, checks, strict=True)):
        data, at = body[at : at + size], at + size
        try:
            result = _check_and_store(farm, job_id, tile, fence, worker, data, known)
        except ApiError as e:
            outcomes[i] = _refused(farm, tile, e)
            continue
        if result is None:
            outcomes[i] = BatchTileOutcome(tile=tile, status="duplicate")
        else:
            stored.append((i, result))
    completed = farm.queue.complete_many(job_id, worker, [(entries[i][0], entries[i][1], r.seconds) for i, r in stored])
    accepted: list[tuple[int, TileResult, str]] = []  # (tile, result, status) of the tiles completed now
    for (i, result), (status, done, total) in zip(stored, completed, strict=True):
        tile, fence, _ = entries[i]
        try:
            _refuse_unless_completed(job_id, tile, fence, status)
        except ApiError as e:
            outcomes[i] = _refused(farm, tile, e)
            continue
        outcomes[i] = BatchTileOutcome(tile=tile, status=status, done=done, total=total)
        accepted.append((tile, result, status))
    _accumulate(farm, job_id, accepted)
    return BatchUploadOutcome(results=[o for o in outcomes if o is not None])


@cache
def _redactor(storage_root: str) -> Redactor:
    return Redactor(storage_root)


def _refused(farm: Farm, tile: int, e: ApiError) -> BatchTileOutcome:
    """A batch's tile refused with what its own upload's error body would say: the server's paths taken out (an
    error body goes through the app's handlers, which redact it; a batch answers 200 with each tile's reason)."""
    return BatchTileOutcome(tile=tile, status="refused", error=e.status, detail=_redactor(str(farm.storage.root))(e.detail))


def _store_tile(farm: Farm, job_id: str, tile: int, fence: str, worker: str, data: bytes) -> UploadOutcome:
    result = _check_and_store(farm, job_id, tile, fence, worker, data, farm.queue.upload_check(job_id, tile))  # one round trip
    if result is None:
        return UploadOutcome(status="duplicate", done=0, total=0)
    status, done, total = farm.queue.complete(job_id, tile, fence, worker, result.seconds)
    return _completed(farm, job_id, tile, fence, result, status, done, total)


def _check_and_store(farm: Farm, job_id: str, tile: int, fence: str, worker: str, data: bytes, known) -> TileResult | None:
    """The upload's fence checked (``known``: `Queue.upload_check`'s answer) and its EXR vetted and
    stored: the result to complete, None for a duplicate (this claim completed it already), or ApiError."""
    state, current, claimant, samples = known
    if not fence_is_current(farm, job_id, tile, fence, worker, "tile", f"tile {tile}", known=(state, current, claimant)):
        return None
    scene, grid = farm.assembler.scene(job_id), farm.assembler.tiles(job_id)
    if scene is None or grid is None:
        raise ApiError(410, f"job {job_id} was deleted")
    expected = grid[tile % len(grid)]  # a sequence's task n is tile n % frame_tiles of its frame

    def read(path) -> TileResult:
        try:
            return TileResult.read_exr(path, data, splat_region(expected, scene.film), scene.film.window())
        except (ValueError, OSError) as e:
            raise ApiError(422, f"body: not a tile result EXR: {e}") from None

    def vet(result: TileResult) -> TileResult:
        if result.tile != expected or result.region != splat_region(expected, scene.film):
            raise ApiError(422, f"body: the EXR holds tile {result.tile}, not tile {tile} ({expected})")
        wrong_samples = refine.samples_mismatch(samples, result)
        if wrong_samples:  # rendered for another round of a refined job
            raise ApiError(409, f"body: {wrong_samples}")
        if result.light is not None:
            if scene.integrator.type != "bdpt":
                raise ApiError(422, f"body: a light image, but the job's integrator is {scene.integrator.type}, not bdpt")
            try:
                result.light.check(scene.film.window())
            except ValueError as e:
                raise ApiError(422, f"body: {e}") from None
        return result

    # Stored (only if it passes) before the fence is re-checked atomically: a stale writer can
    # only replace the file with identical bytes (the RNG is keyed by pixel and sample). A tile
    # in the workers' own layout is read and vetted in memory, then written once; any other EXR
    # is written to the temporary file OpenImageIO reads and renamed into place if it passes.
    try:
        own = TileResult.from_own_exr_bytes(data)
    except ValueError as e:
        raise ApiError(422, f"body: not a tile result EXR: {e}") from None
    if own is None:
        return farm.storage.put_tile_checked(job_id, tile, data, lambda path: vet(read(path)))
    vet(own)
    farm.storage.put_tile(job_id, tile, data)
    return own


def _completed(farm: Farm, job_id: str, tile: int, fence: str, result: TileResult, status: str, done: int, total: int) -> UploadOutcome:
    """After the tile's completion script: its outcome, and the frame's or job's assembly when it was the last."""
    _refuse_unless_completed(job_id, tile, fence, status)
    _accumulate(farm, job_id, [(tile, result, status)])
    return UploadOutcome(status=status, done=done, total=total)


def _refuse_unless_completed(job_id: str, tile: int, fence: str, status: str) -> None:
    """The HTTP error of a completion script's refusal (stale, gone); nothing for a completed tile."""
    if status == "stale":
        raise ApiError(409, f"fence: {fence} is stale (tile {tile} was taken over)")
    if status == "gone":
        raise ApiError(410, f"job {job_id} is no longer rendering (cancelled, failed or deleted)")


def _accumulate(farm: Farm, job_id: str, completed: list[tuple[int, TileResult, str]]) -> None:
    """Tiles just completed ((task, result, status)) into their films, all of them before the frame's or
    the job's assembly they complete is started (the assembly reads from storage what is not added)."""
    scene, grid = farm.assembler.scene(job_id), farm.assembler.tiles(job_id)
    if scene is None or grid is None or not completed:  # deleted since it was stored: nothing to assemble
        return
    sequence = scene.animation is not None and scene.animation.frame_count() > 1
    farm.assembler.add_tiles(job_id, [(result, tile // len(grid) if sequence else None) for tile, result, _ in completed])
    for tile, _, status in completed:
        if status == "frame":
            farm.assembler.assemble_frame_soon(job_id, tile // len(grid))
        if status == "finalize":
            farm.assembler.finalize_soon(job_id)
