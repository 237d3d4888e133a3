"""Prepared BVHs: stored by the first worker that builds one, fetched by the others.

``PUT /v1/prepared/{key}`` stores a worker's BVH under the hash of the geometry it
was built from; ``GET`` returns it (404 when it was never stored or has been
evicted: the worker then builds it). Worker token only: clients never need these,
and a worker checks every blob it fetches (worker/bvh/prepared.py), so the store
holds bytes, not trust. service/prepared_store.py keeps them in a size-capped LRU.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import FileResponse

from ...prepared_store import PreparedStore
from ...storage import TooLarge
from ..deps import ApiError, Farm, error_responses, get_farm, require_worker

router = APIRouter(prefix="/v1/prepared", tags=["prepared"], dependencies=[Depends(require_worker)])

KeyPath = Path(..., pattern="^[0-9a-f]{64}$", description="sha256 of the geometry the BVH was built from (and the builder version)")


def _store(farm: Farm) -> PreparedStore:
    return PreparedStore(farm.settings.data / "prepared", farm.settings.prepared_cache_bytes)


@router.put(
    "/{key}",
    status_code=204,
    openapi_extra={
        "requestBody": {"required": True, "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}
    },
    responses=error_responses(401, 413, 422, 503, 507),
)
async def put_prepared(request: Request, key: str = KeyPath, farm: Farm = Depends(get_farm)) -> None:
    limit = min(farm.settings.max_prepared_bytes, farm.settings.prepared_cache_bytes)
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit:
        raise ApiError(413, f"prepared BVH of {length} bytes exceeds the limit of {limit} bytes (max_prepared_bytes, prepared_cache_bytes)")
    try:
        size = await _store(farm).put_stream(key, request.stream(), limit)
    except TooLarge:
        raise ApiError(413, f"prepared BVH exceeds the limit of {limit} bytes (max_prepared_bytes, prepared_cache_bytes)") from None
    if size == 0:
        raise ApiError(422, "body: a prepared BVH cannot be empty")


@router.get(
    "/{key}", response_class=FileResponse, responses={200: {"content": {"application/octet-stream": {}}}, **error_responses(401, 404, 422)}
)
def get_prepared(key: str = KeyPath, farm: Farm = Depends(get_farm)):
    path = _store(farm).get(key)
    if path is None:
        raise ApiError(404, f"no prepared BVH {key}")
    return FileResponse(path, media_type="application/octet-stream")
