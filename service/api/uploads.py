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

from fastapi import Query, Request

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
