"""What every upload route does: read a bounded body, and check a result's fence.

Bodies are read as a stream and refused (413, naming the limit) as soon as
they pass it, whatever the Content-Length says; an announced length past the
limit is refused before reading. A result upload carries the fence token of
its claim: a task already done answers "duplicate" (at-least-once delivery),
a stale fence 409 (the task was taken over), an unknown task 404.
"""

from __future__ import annotations

from fastapi import Request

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


def fence_is_current(farm, job_id: str, task: int, fence: int, kind: str, label: str) -> bool:
    """True to go on storing; False if the task is done already (a duplicate delivery)."""
    state, current = farm.queue.tile_fence(job_id, task, kind=kind)
    if state is None:
        raise ApiError(404, f"job {job_id} has no {label}")
    if state == TileState.done.value:
        return False
    if current != fence:
        raise ApiError(409, f"fence: {fence} is stale ({label} was taken over; current fence {current})")
    return True
