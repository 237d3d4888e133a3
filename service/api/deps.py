"""What routes depend on, in one place: the farm's state, auth, and the error type.

`Farm` is built once per app (`app.state.farm`) and holds the settings, the
Redis queue, the storage directory and the assembler. Routes take it through
`Depends(get_farm)`. Auth is a bearer token: ``CLFARM_TOKEN`` for clients,
``CLFARM_WORKER_TOKEN`` for worker-only routes (with none set, the API is
open, as a laptop farm on loopback is).
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass

from fastapi import Depends, Request

from ..protocol.queue import AsyncEvents, Queue
from ..settings import Settings
from ..storage import Storage
from .assembly import Assembler


class ApiError(Exception):
    """An HTTP error whose body is ``{"detail": ..., "errors": [...]}`` (see `jobs.ErrorBody`)."""

    def __init__(self, status: int, detail: str, errors: list[str] | None = None, headers: dict | None = None):
        self.status = status
        self.detail = detail
        self.errors = errors if errors is not None else [detail]
        self.headers = headers
        super().__init__(detail)


@dataclass
class Farm:
    settings: Settings
    queue: Queue
    events: AsyncEvents
    storage: Storage
    assembler: Assembler


def get_farm(request: Request) -> Farm:
    return request.app.state.farm


def _bearer(request: Request) -> str | None:
    value = request.headers.get("authorization", "")
    scheme, _, token = value.partition(" ")
    return token.strip() if scheme.lower() == "bearer" and token.strip() else None


def _matches(given: str | None, *expected: str | None) -> bool:
    return given is not None and any(e and hmac.compare_digest(given, e) for e in expected)


def require_client(request: Request, farm: Farm = Depends(get_farm)) -> None:
    s = farm.settings
    if not (s.token or s.worker_token):
        return
    if not _matches(_bearer(request), s.token, s.worker_token):
        raise ApiError(401, "missing or wrong bearer token (CLFARM_TOKEN)", headers={"WWW-Authenticate": "Bearer"})


def require_worker(request: Request, farm: Farm = Depends(get_farm)) -> None:
    s = farm.settings
    expected = s.worker_token or s.token
    if expected and not _matches(_bearer(request), expected):
        raise ApiError(401, "missing or wrong worker token (CLFARM_WORKER_TOKEN)", headers={"WWW-Authenticate": "Bearer"})


def error_responses(*codes: int) -> dict:
    """OpenAPI response entries for the error codes a route can return."""
    from ..jobs import ErrorBody

    return {code: {"model": ErrorBody} for code in codes}
