"""Changing a job after submit: its priority and its suspension (``PATCH /v1/jobs/{id}``), and
why a job's queued tasks are not being claimed (``Job.waiting_for``).

*Priority*: a job's tasks are entries of the stream of its priority level
(``p:tasks:NNN``, see `queue`). A new priority moves every entry no worker has
read yet to the new level's stream, in one script (``lua/job_control.lua``), so
the very next claim sees the new order; tasks in hand finish where they are, and a
task that is requeued later (a failure, a release) goes to the new level.

*Suspension*: a suspended job (``suspended`` = 1 in its hash) keeps its state
(queued or running) and hands out nothing: its queued entries leave the streams at
once, a claim that meets one (a requeue, a dependency opening) parks it (no
attempt is charged), and its tasks in hand run to the end and are stored. Resuming
enqueues every queued task again at the job's priority.

*Big jobs*: the script makes the change itself (a claim parks a suspended job's entries from
then on) and brings the job's photon tasks and first ``enqueue_chunk`` tiles in line; the
tiles after them follow a chunk per script (``control_chunk`` in ``lua/job_gates.lua``,
`Queue.clean_up_more`, run by the API's thread and recovery loop), so for a bigger job the
counts returned are those of the first chunk (docs/big-jobs.md).

*Why waiting* (`explain_waits`): an active job with queued tasks says
``suspended``, or that no live worker may claim it (none alive, all draining or
disabled, or none with its required tags). It is computed when a job is read, from
the live workers' heartbeats, so it is never stale.
"""

from __future__ import annotations

from typing import cast

from ..jobs import ACTIVE_STATES, Job
from .connection import QueueClient


class JobControl(QueueClient):
    def control_job(self, job_id: str, *, priority: int | None = None, suspended: bool | None = None) -> tuple[str, int, int]:
        """(status, tasks moved to the new priority, tasks re-enqueued by a resume); status is
        'ok', 'missing' or the state of a job that can no longer change (done, assembling, ...)."""
        if priority is not None and not (0 <= int(priority) <= 100):
            raise ValueError("priority: must be 0 to 100")
        res = self.scripts.job_control(
            args=[self.prefix, job_id, "" if priority is None else int(priority), "" if suspended is None else int(bool(suspended))]
        )
        if res[0] != "ok":
            return res[0], 0, 0
        return "ok", int(res[1]), int(res[2])

    def live_worker_tags(self) -> list[tuple[str, frozenset[str]]]:
        """(id, tags) of every live worker that may claim (not draining, not disabled)."""
        now_ms = int(self.now() * 1000)
        ids = cast("list[str]", self.r.zrangebyscore(self._k("workers"), now_ms - self.lease_ms, "+inf"))
        if not ids:
            return []
        p = self.r.pipeline(transaction=False)
        for wid in ids:
            p.hget(self._k("worker", wid), "tags")
        p.hmget(self._k("worker-control"), ids)
        out = p.execute()
        controls = out[-1]
        return [
            (wid, frozenset(t for t in (tags or "").split(",") if t))
            for wid, tags, control in zip(ids, out[:-1], controls, strict=True)
            if control not in ("draining", "disabled")
        ]

    def explain_waits(self, jobs: list[Job]) -> list[Job]:
        """Set ``waiting_for`` on each active job with queued tasks that nothing will claim now."""
        pending = [j for j in jobs if j.state in ACTIVE_STATES and (j.counts.queued or (j.photon_counts and j.photon_counts.queued))]
        if not pending:
            return jobs
        live = None
        for j in pending:
            if j.suspended:
                j.waiting_for = "suspended: resume it (clfarm resume, or PATCH suspended=false) to go on"
                continue
            if live is None:
                live = self.live_worker_tags()
            need = frozenset(j.require_tags)
            if not live:
                j.waiting_for = "no live worker may claim it (none alive, or all draining or disabled)"
            elif not any(need <= tags for _, tags in live):
                j.waiting_for = f"no live worker has the tags it requires: {','.join(sorted(need))}"
        return jobs
