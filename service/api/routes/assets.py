"""Assets: meshes and volumes, uploaded once and addressed by their sha256.

``POST /v1/assets`` streams the request body to disk while hashing it, so an
upload never sits in memory; a body over ``max_upload_bytes`` gets 413 (at
once when its Content-Length says so). ``?sha256=`` lets a client have the
upload checked against the hash it expects.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import FileResponse

from ...jobs import AssetInfo
from ...storage import TooLarge
from ...users import User
from ..deps import ApiError, Farm, current_user, error_responses, get_farm, may_use_asset, require_client, require_reader
from ..http_caching import IMMUTABLE

# Clients upload; clients and workers (which fetch a job's meshes and grids) read. The bytes are
# stored once, whoever uploads them; the farm records who did (every uploader of the same bytes),
# and a client reads, and names in a scene, only what it uploaded: another user's asset is a 404,
# like one that does not exist. Admins and the worker token read any.
router = APIRouter(prefix="/v1/assets", tags=["assets"])

SHA_PATTERN = "^[0-9a-f]{64}$"
ShaPath = Path(..., pattern=SHA_PATTERN, description="lowercase hex sha256 of the asset's bytes")

_BODY = {
    "requestBody": {
        "required": True,
        "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
    }
}


@router.post(
    "",
    status_code=201,
    response_model=AssetInfo,
    dependencies=[Depends(require_client)],
    openapi_extra=_BODY,
    responses={200: {"model": AssetInfo, "description": "already stored"}, **error_responses(401, 411, 413, 422, 503, 507)},
)
async def upload_asset(
    request: Request,
    response: Response,
    sha256: str | None = Query(default=None, pattern=SHA_PATTERN, description="expected sha256; a mismatch is refused"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> AssetInfo:
    limit = farm.settings.max_upload_bytes
    length = request.headers.get("content-length")
    if length is not None:
        if not length.isdigit():
            raise ApiError(400, "Content-Length: not a number")
        if int(length) > limit:
            raise ApiError(413, f"asset of {length} bytes exceeds the limit of {limit} bytes (max_upload_bytes)")
    try:
        sha, size, created = await farm.storage.put_asset_stream(request.stream(), limit)
    except TooLarge:
        raise ApiError(413, f"asset exceeds the limit of {limit} bytes (max_upload_bytes)") from None
    if size == 0:
        raise ApiError(422, "body: an asset cannot be empty")
    if sha256 is not None and sha256 != sha:
        raise ApiError(422, f"sha256: the upload hashes to {sha}, not {sha256}")
    farm.queue.add_asset_owner(sha, user.name)  # sent in full: the user has the bytes, stored before or not
    if not created:
        response.status_code = 200
    return AssetInfo(sha256=sha, size=size, created=created)


@router.get(
    "/{sha256}",
    response_class=FileResponse,
    dependencies=[Depends(require_reader)],
    responses={200: {"content": {"application/octet-stream": {}}}, **error_responses(401, 404, 422)},
)
def get_asset(sha256: str = ShaPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)):
    if not farm.storage.has_asset(sha256) or not may_use_asset(farm, user, sha256):
        raise ApiError(404, f"asset {sha256} not found")
    # Content-addressed: the bytes under a sha256 never change.
    return FileResponse(farm.storage.asset_path(sha256), media_type="application/octet-stream", headers={"Cache-Control": IMMUTABLE})


@router.head("/{sha256}", dependencies=[Depends(require_reader)], responses=error_responses(401, 404, 422))
def head_asset(sha256: str = ShaPath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Response:
    if not farm.storage.has_asset(sha256) or not may_use_asset(farm, user, sha256):
        raise ApiError(404, f"asset {sha256} not found")
    # The GET's headers (length, ETag, Cache-Control); FileResponse sends no body to a HEAD.
    return get_asset(sha256, farm, user)
