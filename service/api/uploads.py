"""What every upload route does: read a bounded body, and check a result's fence.

Bodies are read as a stream and refused (413, naming the limit) as soon as
they pass it, whatever the Content-Length says; an announced length past the
limit is refused before reading. A result upload carries the fence token of
its claim and the uploading worker's id: both must be the current claim's (a
stale fence, or a worker that is not the claimant, is a 409: the task was
taken over, or was never this worker's); a task already done by this same
claim answers "duplicate" (at-least-once delivery); an unknown task is a 404.
Fences are 64 random bits written as 16 hex digits (`FENCE_PATTERN`): a
string, since JSON and JavaScript numbers hold 53 bits.
"""

from __future__ import annotations

import hmac
import json
from typing import TypeVar

from fastapi import Query, Request
from pydantic import BaseModel, ValidationError

from ..jobs import TileState
from .deps import ApiError


async def read_body(request: Request, limit: int, what: str, why: str) -> bytes:
    """The request body, at most `limit` bytes: "`what` ... exceeds the limit of N bytes`why`"."""
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit:
        raise ApiError(413, f"{what} of {length} bytes exceeds the limit of {limit} bytes{why}")
    body = bytearray()
    async for part in request.stream():
        body += part
        if len(body) > limit:
            raise ApiError(413, f"{what} exceeds the limit of {limit} bytes{why}")
    return bytes(body)


M = TypeVar("M", bound=BaseModel)


def json_body(body: bytes, model: type[M]) -> M:
    """A small JSON request body (`read_body`'s) as ``model``, or 422 naming each wrong field (``body.add_spp: ...``),
    whatever the request's Content-Type said (``curl -d`` sends a form's)."""
    try:
        data = json.loads(body or b"null")
    except (ValueError, UnicodeDecodeError) as e:  # (an integer past Python's 4300 digits is a ValueError too)
        raise ApiError(422, "the request is invalid", [f"body: not valid JSON: {e}"]) from None
    if not isinstance(data, dict):
        raise ApiError(422, "the request is invalid", ["body: must be a JSON object"])
    try:
        return model.model_validate(data)
    except ValidationError as e:
        errors = [f"{'.'.join(['body', *map(str, err['loc'])])}: {err['msg']}" for err in e.errors()]
        raise ApiError(422, "the request is invalid", errors) from None


FENCE_PATTERN = "^[0-9a-f]{1,16}$"


def fence_query():
    return Query(..., pattern=FENCE_PATTERN, description="the fence token the claim returned (16 hex digits)")


def fence_is_current(
    farm,
    job_id: str,
    task: int,
    fence: str,
    worker: str,
    kind: str,
    label: str,
    known: tuple[str | None, str | None, str | None] | None = None,
) -> bool:
    """True to go on storing; False if this claim completed the task already (a duplicate delivery).

    ``known``: the task's (state, fence, claimant) read already (`Queue.upload_check`)."""
    state, current, claimant = known if known is not None else farm.queue.tile_fence(job_id, task, kind=kind)
    if state is None:
        raise ApiError(404, f"job {job_id} has no {label}")
    # The current fence is never shown: it is what makes a claim unforgeable.
    if current is None or not hmac.compare_digest(current, fence):
        raise ApiError(409, f"fence: {fence} is stale or was never issued ({label} was taken over, or not claimed with it)")
    if claimant != worker:
        raise ApiError(409, f"worker: {worker} is not the worker that claimed {label}")
    return state != TileState.done.value
