"""Jobs: submit a Scene, list, inspect, cancel, retry, delete.

``POST /v1/jobs`` validates the raw JSON body itself (not through FastAPI's
body parsing) so that a bad scene gets 422 with the contract's own messages,
each naming the field (``shapes[3].material.ior: must be > 1``); the OpenAPI
document still describes the body as a `Scene`. A farm scene names meshes by
asset hash: every hash must be an uploaded asset that parses as the format
given, and asset triangles count against the limits. Nothing invalid is
stored or enqueued, so nothing invalid reaches a worker.
"""

from __future__ import annotations

import secrets
import threading
from collections import OrderedDict

from fastapi import APIRouter, Depends, Path, Query, Request, Response

from ...jobs import DEFAULT_PRIORITY, MAX_PRIORITY, MIN_PRIORITY, Job, JobList, JobStage, JobState, SubmitResult
from ...protocol.queue import Stage
from ...scene import Scene, SceneError, tile_grid, validate_scene
from ...scene.meshfile import MeshFileError, load_mesh
from ...scene.texturefile import TextureFileError, texture_size
from ...scene.volumefile import grid_problem
from ...users import User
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
from ..uploads import read_body

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_client)])
# What a worker reads to render (the scene) takes either token.
reader_router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_reader)])

JOB_PATTERN = "^[0-9a-z]{6,32}$"
JobPath = Path(..., pattern=JOB_PATTERN, description="job id")

_SCENE_BODY = {
    "requestBody": {
        "required": True,
        "description": "the scene to render (see the Scene schema); meshes are named by asset sha256",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Scene"}}},
    }
}

# Parsed asset meshes: (sha256, format) -> triangle count, or the reason it does not parse.
_mesh_facts: OrderedDict[tuple[str, str], int | str] = OrderedDict()
_mesh_lock = threading.Lock()


def _mesh_fact(farm: Farm, sha: str, fmt: str) -> int | str:
    key = (sha, fmt)
    with _mesh_lock:
        if key in _mesh_facts:
            return _mesh_facts[key]
    try:
        fact: int | str = int(load_mesh(farm.storage.asset_bytes(sha), fmt).faces.shape[0])
    except MeshFileError as e:
        fact = str(e)
    with _mesh_lock:
        _mesh_facts[key] = fact
        while len(_mesh_facts) > 256:
            _mesh_facts.popitem(last=False)
    return fact


def _check_farm_scene(scene: Scene, farm: Farm, user: User | None = None) -> list[str]:
    """What the scene contract cannot know: the assets it names exist here, are ``user``'s, and parse."""
    errors = [
        f"shapes[{i}].file: a farm scene names meshes by asset sha256; upload the file (clfarm submit does) and set asset"
        for i, _ in scene.file_refs()
    ]
    if scene.volume_file_ref() is not None:
        errors.append("volume.file: a farm scene names volume grids by asset sha256; upload the file (clfarm submit does) and set asset")
    errors += [
        f"{where}.file: a farm scene names texture images by asset sha256; upload the file (clfarm submit does) and set asset"
        for where, _, _ in scene.texture_file_refs()
    ]
    triangles = scene.inline_triangle_count()
    texels, counted = 0, set()
    textures = {f"{w}.asset": t for w, _, t in scene.textures()}
    for where, sha in scene.asset_refs():
        # Another user's asset reads exactly as one that does not exist (see deps: ownership).
        if not farm.storage.has_asset(sha) or not may_use_asset(farm, user, sha):
            errors.append(f"{where}: unknown asset {sha} (upload it with POST /v1/assets)")
            continue
        if where in textures:
            fact = _texture_fact(farm, sha, textures[where].format)
            if isinstance(fact, str):
                errors.append(f"{where}: {fact}")
            elif (sha, textures[where].colorspace) not in counted:  # decoded once per image, as workers do
                counted.add((sha, textures[where].colorspace))
                texels += fact
            continue
        if where == "volume.asset":
            reason = grid_problem(farm.storage.asset_bytes(sha), scene.volume, farm.settings.limits.max_volume_voxels)
            if reason:
                errors.append(f"{where}: {reason}")
            continue
        index = int(where[len("shapes[") :].split("]")[0])
        fmt = scene.shapes[index].format or "obj"
        fact = _mesh_fact(farm, sha, fmt)
        if isinstance(fact, str):
            errors.append(f"{where}: {fact}")
        else:
            triangles += fact
    limit = farm.settings.limits.max_triangles
    if triangles > limit and not errors:
        errors.append(f"shapes: {triangles} triangles exceed the limit max_triangles={limit}")
    texel_limit = farm.settings.limits.max_texture_texels
    if texels > texel_limit and not errors:
        errors.append(f"materials: the textures' {texels} texels exceed the limit max_texture_texels={texel_limit}")
    return errors


def _texture_fact(farm: Farm, sha: str, fmt: str) -> int | str:
    """The texel count of an uploaded image, or why it cannot be a texture (header only)."""
    try:
        w, h = texture_size(farm.storage.asset_path(sha), fmt)
    except TextureFileError as e:
        return str(e)
    return w * h


def _job_or_404(farm: Farm, job_id: str, tiles: bool = True, user: User | None = None) -> Job:
    """The job; 404 if there is none, or if ``user`` (when given) may not see it."""
    job = farm.queue.get_job(job_id, tiles=tiles)
    if job is None or (user is not None and not may_read_job(user, job.owner)):
        raise ApiError(404, f"job {job_id} not found")
    return job


@router.post(
    "",
    status_code=201,
    response_model=SubmitResult,
    openapi_extra=_SCENE_BODY,
    responses={
        200: {"model": SubmitResult, "description": "the client token named a job submitted before"},
        **error_responses(401, 409, 413, 422, 429, 503),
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
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> SubmitResult:
    body = await read_body(request, farm.settings.max_scene_bytes, "scene", " (max_scene_bytes)")
    from starlette.concurrency import run_in_threadpool

    return await run_in_threadpool(_submit, farm, body, priority, client_token, response, client_identity(request), user)


# Count and submit under one lock, so that one API process never lets a client past its limit.
_owner_lock = threading.Lock()


def _check_queued_limit(farm: Farm, owner: str) -> None:
    limit = farm.settings.max_queued_jobs_per_client
    active = farm.queue.active_jobs_of(owner)
    if active >= limit:
        raise ApiError(
            429,
            f"max_queued_jobs_per_client: this client has {active} queued or running jobs, the limit is {limit}; "
            "wait for some to finish or cancel them",
            headers={"Retry-After": "5"},
        )


def _submit(
    farm: Farm, body: bytes, priority: int, client_token: str | None, response: Response, owner: str, user: User | None = None
) -> SubmitResult:
    """``owner``: whose job it is (and whose limit it counts against); ``user``: whose assets it may name."""
    if not body.strip():
        raise ApiError(422, "body: a scene (JSON) is required")
    _check_queued_limit(farm, owner)  # early: a client over its limit costs no validation
    try:
        text = body.decode("utf-8")  # JSON is UTF-8; json.loads would raise UnicodeDecodeError (a 500)
    except UnicodeDecodeError as e:
        raise ApiError(422, "the scene is invalid", [f"body: not UTF-8 text (byte {e.start}: {e.reason})"]) from None
    try:
        scene = validate_scene(text, farm.settings.limits)
    except SceneError as e:
        raise ApiError(422, "the scene is invalid", e.messages) from None
    errors = _check_farm_scene(scene, farm, user)
    if errors:
        raise ApiError(422, "the scene is invalid", errors)
    tiles = tile_grid(scene.film)
    job_id = secrets.token_hex(6)
    farm.storage.put_scene(job_id, scene.canonical_json())
    fields = {
        "name": scene.name,
        "scene_sha256": scene.sha256(),
        "width": scene.film.width,
        "height": scene.film.height,
        "spp": scene.integrator.spp,
        "tile_size": scene.film.tile_size,
        "owner": owner,
    }
    stages, n_photon = _stages(scene, len(tiles), fields)
    with _owner_lock:
        _check_queued_limit(farm, owner)
        jid, created = farm.queue.submit(job_id, priority=priority, stages=stages, fields=fields, client_token=client_token)
        if created:
            farm.queue.own(jid, owner)
    if not created:
        farm.storage.delete_job(job_id)
        existing = _job_or_404(farm, jid, tiles=False)
        if existing.scene_sha256 != fields["scene_sha256"] or existing.priority != priority:
            raise ApiError(409, f"client_token: already used by job {jid} for a different scene or priority")
        response.status_code = 200
        n_existing = existing.photon_counts.total if existing.photon_counts else 0
        return SubmitResult(id=jid, state=existing.state, tiles=existing.counts.total, photon_tasks=n_existing, created=False)
    response.headers["Location"] = f"/v1/jobs/{jid}"
    return SubmitResult(id=jid, state=JobState.queued, tiles=len(tiles), photon_tasks=n_photon, created=True)


def _stages(scene: Scene, n_tiles: int, fields: dict) -> tuple[list[Stage], int]:
    """The job's task kinds: a photon job's gather tiles wait on its passes x photon_tasks photon tasks."""
    integ = scene.integrator
    if integ.type != "photon":
        return [Stage("tile", n_tiles, JobStage.tiles.value)], 0
    n_photon = integ.passes * integ.photon_tasks
    fields["photon_chunks"] = integ.photon_tasks
    fields["photon_passes"] = integ.passes
    return [
        Stage("photon", n_photon, JobStage.photons.value),
        Stage("tile", n_tiles, JobStage.gather.value, after="photon"),
    ], n_photon


@router.get("", response_model=JobList, responses=error_responses(401, 422, 503))
def list_jobs(
    status: JobState | None = Query(default=None, description="only jobs in this state"),
    limit: int = Query(default=50, ge=1, le=500),
    cursor: int | None = Query(default=None, ge=0, description="next_cursor of the previous page"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> JobList:
    """The user's own jobs (an admin's: everyone's), newest first."""
    return farm.queue.list_jobs(state=status, limit=limit, cursor=cursor, owner=owner_filter(user))


@router.get("/{job_id}", response_model=Job, responses=error_responses(401, 404, 422, 503))
def get_job(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    return _job_or_404(farm, job_id, user=user)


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
    return _job_or_404(farm, job_id, tiles=False)


@router.post("/{job_id}/retry", response_model=Job, responses=error_responses(401, 404, 409, 422, 503))
def retry_job(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    check_job_owner(farm, user, job_id)
    status, _ = farm.queue.retry(job_id)
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; only failed or cancelled jobs can be retried")
    farm.queue.own(job_id)  # queued again: it counts against its client's limit
    return _job_or_404(farm, job_id, tiles=False)


@router.delete("/{job_id}", status_code=204, responses=error_responses(401, 404, 409, 422, 503))
def delete_job(job_id: str = JobPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Response:
    check_job_owner(farm, user, job_id)
    status = farm.queue.delete(job_id)
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; delete it once it has been assembled")
    farm.storage.delete_job(job_id)
    farm.assembler.forget(job_id)
    return Response(status_code=204)
