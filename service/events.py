"""Job events as Server-Sent Events.

The queue's scripts append an event to the job's event stream in the same
atomic step as each change (so no change goes unreported and none is
reported that did not happen): ``state`` (``{state, previous}``), ``tile``
(``{tile, state, worker, ...}``; a ``done`` tile carries ``done`` and
``total``), ``photon`` (the same for a photon task of a photon-mapping job,
``{kind, task, state, worker, ...}``), ``stage`` (``{stage, kind, tasks}``
when a job's next stage of tasks is released, e.g. from ``photons`` to
``gather``), ``preparing`` (``{tile, worker, step, steps, phase}``: a worker
began a step of preparing the scene for that task: ``scene``, ``bvh``,
``programs``), ``takeover``, ``error``, ``blocklisted`` and ``retry``. This
module turns them into SSE messages: the id is the stream entry id, so a
client that reconnects with ``Last-Event-ID`` resumes exactly where it left
off; a ``progress`` message follows every finished tile; a fresh connection
starts with a ``snapshot`` of the job. The stream ends after the job reaches
a terminal state (or is deleted).
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import cast

import redis.asyncio as aioredis

from .jobs import TERMINAL_STATES
from .protocol.connection import MAX_BLOCK_SECONDS
from .protocol.keys import key

TERMINAL = {s.value for s in TERMINAL_STATES}


class AsyncEvents:
    """Reads a job's event stream without tying up a thread (the SSE endpoint)."""

    def __init__(self, client: aioredis.Redis, prefix: str = "clfarm"):
        self.r = client
        self.prefix = prefix

    # The client decodes responses (decode_responses=True), which redis-py's types cannot
    # express: they say bytes | str, and the casts below say str.
    async def job_state(self, job_id: str) -> str | None:
        return cast("str | None", await self.r.hget(key(self.prefix, "job", job_id), "state"))

    async def read(self, job_id: str, after: str, block: float) -> list[tuple[str, str, dict]]:
        ms = int(max(0.001, min(block, MAX_BLOCK_SECONDS)) * 1000)
        res = cast(
            "list[tuple[str, list[tuple[str, dict[str, str]]]]]",
            await self.r.xread({key(self.prefix, "job", job_id, "events"): after}, count=500, block=ms),
        )
        return [(eid, f.get("type", ""), json.loads(f.get("data") or "{}")) for _, entries in res for eid, f in entries]

    async def last_id(self, job_id: str) -> str:
        last = cast("list[tuple[str, dict[str, str]]]", await self.r.xrevrange(key(self.prefix, "job", job_id, "events"), count=1))
        return last[0][0] if last else "0-0"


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
