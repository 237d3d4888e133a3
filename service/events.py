"""Job events as Server-Sent Events.

The queue's scripts append an event to the job's event stream in the same
atomic step as each change (so no change goes unreported and none is
reported that did not happen): ``state`` (``{state, previous}``), ``tile``
(``{tile, state, worker, ...}``; a ``done`` tile carries ``done`` and
``total``), ``photon`` (the same for a photon task of a photon-mapping job,
``{kind, task, state, worker, ...}``), ``stage`` (``{stage, kind, tasks}``
when a job's next stage of tasks is released, e.g. from ``photons`` to
``gather``), ``takeover``, ``error``, ``blocklisted`` and ``retry``. This
module turns them into SSE messages: the id is the stream entry id, so a
client that reconnects with ``Last-Event-ID`` resumes exactly where it left
off; a ``progress`` message follows every finished tile; a fresh connection
starts with a ``snapshot`` of the job. The stream ends after the job reaches
a terminal state (or is deleted).
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Awaitable, Callable

from .jobs import TERMINAL_STATES
from .protocol.queue import AsyncEvents

TERMINAL = {s.value for s in TERMINAL_STATES}


def sse(event: str, data: dict, event_id: str | None = None) -> dict:
    msg = {"event": event, "data": json.dumps(data, separators=(",", ":"))}
    if event_id:
        msg["id"] = event_id
    return msg


async def job_events(
    events: AsyncEvents,
    job_id: str,
    last_event_id: str | None,
    snapshot: Callable[[], Awaitable[dict | None]],
) -> AsyncIterator[dict]:
    if last_event_id:
        after = last_event_id
    else:
        # Read the position first: an event between this and the snapshot is sent
        # twice at worst (harmless), never lost.
        after = await events.last_id(job_id)
        snap = await snapshot()
        if snap is None:
            yield sse("error", {"message": f"job {job_id} not found"})
            return
        yield sse("snapshot", snap, after)
        if snap.get("state") in TERMINAL:
            return
    while True:
        batch = await events.read(job_id, after, block=1.0)
        ended = False
        for eid, kind, data in batch:
            after = eid
            yield sse(kind, data, eid)
            if kind == "tile" and data.get("state") == "done" and data.get("total"):
                done, total = int(data["done"]), int(data["total"])
                yield sse("progress", {"done": done, "total": total, "fraction": done / total}, eid)
            if kind == "state" and data.get("state") in TERMINAL:
                ended = True
        if ended:
            return
        if not batch:
            state = await events.job_state(job_id)
            if state is None:
                yield sse("error", {"message": f"job {job_id} was deleted"})
                return
            if state in TERMINAL and not await events.read(job_id, after, block=0.001):
                yield sse("state", {"state": state, "previous": None})
                return
