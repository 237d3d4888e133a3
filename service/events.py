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
starts with a ``snapshot`` of the job.

Every message of a stream has its own id. A message made from an entry
(``progress``, after a finished ``tile``) has the entry's id plus ``.1``
(`derived_id`): resuming after ``<entry>`` sends that entry's ``progress``
first, resuming after ``<entry>.1`` goes on with the next entry. The
``snapshot`` stands for everything up to the entry that was last when it was
taken, so its id is that entry's, with ``.1`` (``0-0.1`` for a job without
events yet). The stream ends after the job reaches
a terminal state (or is deleted).

Events are read in bursts: after a read that found some, the stream waits
`GATHER_SECONDS` before the next, so that a busy job's events (several per
tile, a tile every few milliseconds on a farm) come a few dozen per read
rather than one: each read of the stream cost the API about as much CPU as
storing a small tile (docs/farm-overhead.md). A watcher sees them at most
that much later. Each read's messages go out as one write (`job_event_bursts`,
`encode_burst`): the same bytes as one message per write, without passing the
API's ASGI middleware once per message.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import cast

import redis.asyncio as aioredis
from sse_starlette.event import ServerSentEvent

from .jobs import TERMINAL_STATES
from .protocol.connection import MAX_BLOCK_SECONDS
from .protocol.keys import key

TERMINAL = {s.value for s in TERMINAL_STATES}
GATHER_SECONDS = 0.1  # after a read that found events, the wait before the next (see the module's docstring)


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

    async def read_one(self, job_id: str, entry_id: str) -> list[tuple[str, str, dict]]:
        """The entry ``entry_id`` of the job's stream ([] if there is none)."""
        res = cast("list[tuple[str, dict[str, str]]]", await self.r.xrange(key(self.prefix, "job", job_id, "events"), entry_id, entry_id))
        return [(eid, f.get("type", ""), json.loads(f.get("data") or "{}")) for eid, f in res]

    async def last_id(self, job_id: str) -> str:
        last = cast("list[tuple[str, dict[str, str]]]", await self.r.xrevrange(key(self.prefix, "job", job_id, "events"), count=1))
        return last[0][0] if last else "0-0"


DERIVED = ".1"


def derived_id(entry_id: str) -> str:
    """The id of the message made from entry ``entry_id`` (its ``progress``), after the entry's own."""
    return entry_id + DERIVED


def split_id(event_id: str) -> tuple[str, bool]:
    """(stream entry id, whether the messages derived from it were sent too) of an SSE id."""
    if event_id.endswith(DERIVED):
        return event_id[: -len(DERIVED)], True
    return event_id, False


def _derived(kind: str, data: dict) -> dict | None:
    """The message that follows an entry: ``progress`` after a finished tile (with counts), else None."""
    if kind == "tile" and data.get("state") == "done" and data.get("total"):
        done, total = int(data["done"]), int(data["total"])
        return {"done": done, "total": total, "fraction": done / total}
    return None


def sse(event: str, data: dict, event_id: str | None = None) -> dict:
    msg = {"event": event, "data": json.dumps(data, separators=(",", ":"))}
    if event_id:
        msg["id"] = event_id
    return msg


def encode_burst(burst: list[dict], sep: str = "\r\n") -> bytes:
    """A burst of SSE messages as the bytes of one write: what they would be sent as one by one, joined."""
    return b"".join(ServerSentEvent(**message, sep=sep).encode() for message in burst)


async def job_event_bursts(
    events: AsyncEvents,
    job_id: str,
    last_event_id: str | None,
    snapshot: Callable[[], Awaitable[dict | None]],
) -> AsyncIterator[list[dict]]:
    """The job's SSE messages, a list per read of its stream: the SSE endpoint sends each list
    as one write (each message through the ASGI stack on its own cost the API about a tenth of
    a millisecond, three messages per tile)."""
    if last_event_id:
        after, derived_sent = split_id(last_event_id)
        if not derived_sent:
            # The entry itself was received, the message made from it perhaps not: send it first.
            for eid, kind, data in await events.read_one(job_id, after):
                progress = _derived(kind, data)
                if progress is not None:
                    yield [sse("progress", progress, derived_id(eid))]
    else:
        # Read the position first: an event between this and the snapshot is sent
        # twice at worst (harmless), never lost.
        after = await events.last_id(job_id)
        snap = await snapshot()
        if snap is None:
            yield [sse("error", {"message": f"job {job_id} not found"})]
            return
        yield [sse("snapshot", snap, derived_id(after))]
        if snap.get("state") in TERMINAL:
            return
    while True:
        batch = await events.read(job_id, after, block=1.0)
        ended = False
        burst = []
        for eid, kind, data in batch:
            after = eid
            burst.append(sse(kind, data, eid))
            progress = _derived(kind, data)
            if progress is not None:
                burst.append(sse("progress", progress, derived_id(eid)))
            if kind == "state" and data.get("state") in TERMINAL:
                ended = True
        if burst:
            yield burst
        if ended:
            return
        if batch:
            await asyncio.sleep(GATHER_SECONDS)
        else:
            state = await events.job_state(job_id)
            if state is None:
                yield [sse("error", {"message": f"job {job_id} was deleted"})]
                return
            if state in TERMINAL and not await events.read(job_id, after, block=0.001):
                yield [sse("state", {"state": state, "previous": None})]
                return
