"""A big job's tiles enqueued in chunks: `Enqueueing` (``lua/enqueue.lua``, ``enqueue_chunk`` in the prelude).

Enqueueing a tile costs Redis ~25 µs (its stream entry, its state, ticket and entry id), and a
script holds Redis alone while it runs: a 4K shot of 32-px tiles over 240 frames (1.94M tiles)
in one script would stop every other client of the farm for ~50 s, longer than a tile lease.
So the submit (and a retry) enqueues only the first ``enqueue_chunk`` tiles (in index order,
which is frame order), and the rest go by further calls of `enqueue_more`, each one script of at
most ``enqueue_chunk`` tiles, with other clients served in between.

The job's hash keeps ``enqueued``, the next tile index to look at, and ``{p}:enqueuing`` lists
the jobs that have one. A tile at or after it is counted ``queued`` from the submit on, with no
state of its own yet (a retried one: ``cancelled`` or ``failed``); the chunk that reaches it
gives it its entry and moves ``enqueued`` on in the same script. A caller killed between chunks
(the API, kill -9) therefore leaves the job consistent: whoever calls `enqueue_more` next
continues at ``enqueued``, and every tile is enqueued exactly once. The API calls it right after
a submit or retry and, on every recovery period, for each job of `enqueuing_jobs`
(service/api/enqueuer.py).

A cancel or a failure of the job (``abandon``) and a delete remove ``enqueued`` in their own
script, so no tile is enqueued after them; the tiles never enqueued are cancelled with the rest
(a retry enqueues them again, in chunks). While a job is suspended nothing is enqueued; after
the resume the next call continues. A job's priority is read at every chunk.
"""

from __future__ import annotations

from typing import cast

from .connection import QueueClient

DEFAULT_ENQUEUE_CHUNK = 5_000
"""Tiles a submit, a retry or one `enqueue_more` enqueues at most (settings.enqueue_chunk)."""


class Enqueueing(QueueClient):
    enqueue_chunk: int

    def enqueue_more(self, job_id: str, chunk: int | None = None) -> tuple[str, int, int]:
        """The next chunk of the job's tiles not yet enqueued: (status, tiles enqueued now, tiles left).
        Status ``more`` (call again), ``done`` (nothing left, or the job has ended), ``gone`` (no such
        job) or ``suspended`` (nothing while it is suspended: call again after the resume)."""
        size = self.enqueue_chunk if chunk is None else chunk
        if size < 1:
            raise ValueError(f"chunk: must be >= 1, not {size}")
        status, count, left = self.scripts.enqueue(args=[self.prefix, job_id, size])
        return str(status), int(count), int(left)

    def enqueue_all(self, job_id: str) -> str:
        """`enqueue_more` until nothing is left (or the job is suspended): its last status."""
        while True:
            status, _, _ = self.enqueue_more(job_id)
            if status != "more":
                return status

    def enqueuing_jobs(self) -> list[str]:
        """The jobs with tiles not enqueued yet, oldest first."""
        return cast("list[str]", self.r.zrange(self._k("enqueuing"), 0, -1))

    def clean_up_more(self, job_id: str, chunk: int | None = None) -> tuple[str, int]:
        """The next chunk of an ended job's per-task clean-up (``lua/cleanup.lua``): (status, tasks left).
        Status ``more`` (call again) or ``done``. A cancel, a failure or a delete changes the job at once and
        does its first chunk itself; the tiles after it (a big job's) are visited here, a chunk per script.
        The same for a priority or suspension change (`control_job`): the queued tiles after its first chunk."""
        size = self.enqueue_chunk if chunk is None else chunk
        if size < 1:
            raise ValueError(f"chunk: must be >= 1, not {size}")
        status, left = self.scripts.cleanup(args=[self.prefix, job_id, size])
        return str(status), int(left)

    def clean_up_all(self, job_id: str) -> None:
        """`clean_up_more` until the job's clean-up is done."""
        while self.clean_up_more(job_id)[0] == "more":
            pass

    def cleaning_jobs(self) -> list[str]:
        """The ended jobs (cancelled, failed, deleted) whose per-task clean-up has tasks left, and the
        active ones whose priority or suspension change has tiles left to bring in line (`control_job`)."""
        p = self.r.pipeline(transaction=False)
        for what in ("cleaning", "deleting", "controlling"):
            p.zrange(self._k(what), 0, -1)
        return [job for jobs in p.execute() for job in cast("list[str]", jobs)]

    def tiles_to_enqueue(self, job_id: str) -> bool:
        """Whether the job has tiles that `enqueue_more` has not reached yet."""
        return bool(self.r.hexists(self._k("job", job_id), "enqueued"))
