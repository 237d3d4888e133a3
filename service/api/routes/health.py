"""Liveness (the process answers) and readiness (Redis reachable, storage writable)."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from ... import __version__
from ..deps import Farm, error_responses, get_farm, require_reader

router = APIRouter(tags=["health"])


class Health(BaseModel):
    status: str = Field(description="ok, or unavailable (readyz: Redis or the storage is not)")
    version: str = Field(default=__version__, description="the clfarm version serving")
    redis: bool | None = Field(default=None, description="readyz: Redis answered a ping")
    storage: bool | None = Field(default=None, description="readyz: the storage folder is writable")


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    return Health(status="ok")


@router.get(
    "/readyz", response_model=Health, dependencies=[Depends(require_reader)], responses={503: {"model": Health}, **error_responses(401)}
)
def readyz(farm: Farm = Depends(get_farm)):
    try:
        redis_ok = farm.queue.ping()
    except Exception:
        redis_ok = False
    storage_ok = farm.storage.writable()
    body = Health(status="ok" if redis_ok and storage_ok else "unavailable", redis=redis_ok, storage=storage_ok)
    return JSONResponse(body.model_dump(), status_code=200 if redis_ok and storage_ok else 503)
