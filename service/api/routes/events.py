"""Live job events as Server-Sent Events (see `service.events`).

``Last-Event-ID`` resumes a stream after the event of that id (a stream entry
id, ``<ms>-<seq>``, or ``<ms>-<seq>.1`` for the ``progress`` made from that
entry and the ``snapshot``: see `service.events`). An id that is not one (another shape, or a part past
2^64 - 1, which Redis refuses) is a 422 naming the header, before the stream
starts: never a 200 cut short. A well-formed id past the job's last event
was never sent for this job (it is another job's, or the events after it
were lost with a Redis that restarted without them): the stream starts
afresh, as a new connection does, with a ``snapshot`` of the job, so a
client that resumes with it misses nothing.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Header, Request
from sse_starlette.sse import EventSourceResponse
from starlette.concurrency import run_in_threadpool

from ...events import DERIVED, encode_burst, job_event_bursts, split_id, sse
from ...users import User
from ..deps import ApiError, Farm, current_user, error_responses, get_farm, require_client
from .jobs import JobPath, _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["events"], dependencies=[Depends(require_client)])

_ID_PART_MAX = 2**64 - 1  # a stream id is two unsigned 64-bit numbers
SEP = "\r\n"  # the line separator of every message (sse_starlette's default)
_REVOKED = "this stream's token is no longer valid (its user was removed or its token rotated)"


def _event_id(value: str) -> tuple[int, int]:
    """(ms, seq) of a ``Last-Event-ID``; a 422 naming the header if Redis could not take it."""
    ms, _, seq = split_id(value)[0].partition("-")
    # The header's pattern allows any Unicode digits; Redis reads ASCII ones only.
    if not (ms.isascii() and seq.isascii()) or max(int(ms), int(seq)) > _ID_PART_MAX:
        shown = value[:64].encode("ascii", "backslashreplace").decode()
        raise ApiError(422, f"header.last-event-id: {shown} is not an event id (<ms>-<seq>, ASCII digits, each part below 2^64)")
    return int(ms), int(seq)


@router.get(
    "/{job_id}/events",
    response_class=EventSourceResponse,
    responses={
        200: {
            "content": {"text/event-stream": {}},
            "description": "snapshot, state, stage, preparing, tile, photon, progress, takeover, error, blocklisted, retry",
        },
        **error_responses(401, 404, 422, 503),
    },
)
async def job_event_stream(
    request: Request,
    job_id: str = JobPath,
    last_event_id: str | None = Header(
        default=None,
        pattern=r"^\d+-\d+(\.1)?$",
        description="resume after this event; one past the job's last event starts afresh, with a snapshot",
    ),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
):
    await run_in_threadpool(_job_or_404, farm, job_id, False, user)
    if last_event_id is not None:
        after = _event_id(last_event_id)
        derived = DERIVED if split_id(last_event_id)[1] else ""
        last_event_id = None if after > _event_id(await farm.events.last_id(job_id)) else f"{after[0]}-{after[1]}{derived}"

    async def snapshot():
        job = await run_in_threadpool(farm.queue.get_job, job_id, tiles=False)
        return None if job is None else job.model_dump(mode="json")

    async def writes():
        # One write per burst of the stream (bytes pass through EventSourceResponse as they are). The token was
        # checked when the stream opened: a user removed or a token rotated since gets nothing more (the stream
        # would otherwise go on until the job ends, hours perhaps), and the browser's reconnection a 401.
        async for burst in job_event_bursts(farm.events, job_id, last_event_id, snapshot):
            if not farm.users.holds(user):
                yield encode_burst([sse("error", {"message": _REVOKED})], SEP)
                return
            yield encode_burst(burst, SEP)

    return EventSourceResponse(writes(), ping=10, sep=SEP)
