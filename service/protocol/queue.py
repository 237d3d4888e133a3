"""The Redis protocol of the farm: jobs and their tasks (the `Queue` class).

Where each concern lives (``service/protocol/``)::

    queue.py                `Queue`: submit, list and end jobs; claim, renew, fail, release and
                            complete tasks; assembly. The parts below are mixed in, so every
                            operation is ``Queue(client).method()``
    tasks.py                `Task`, `Stage`, fence tokens (fencing, tickets, task kinds)
    keys.py                 every key and stream name (the key layout)
    scripts.py, lua/*.lua   the Lua scripts, one file each after ``lua/prelude.lua``, registered once
    connection.py           `connect`, timeouts, `QueueClient` (what the parts share: client, prefix,
                            lease, scripts, the Redis clock)
    records.py              hashes → `Job`, `TileInfo`, `PhotonTaskInfo`, `WorkerInfo`
    worker_registration.py  heartbeats, the worker list, the queue's own clock (outages)
    accounting.py           per-client counts, per-user job index, asset owners, session key
    stats.py                the figures of ``/metrics``
    farm_metrics.py         failures, retries, takeovers, job/assembly/scene-prepare histograms, per-worker rates
    tile_logs.py            the log records of each failed task attempt (GET .../tiles/{n}/log)
    frames.py               a sequence's frames: frames × tiles as tile tasks, per-frame assembly
    render_cache_index.py   a user's done job by its render key (service.render_cache)
    refine.py               a done job's next samples (service.refine), a job's sample range
    enqueueing.py           a big job's tiles enqueued in chunks after its submit (`Enqueueing`)
    service/events.py       `AsyncEvents`: a job's event stream read for SSE

A new operation goes in the module of its concern (a new script: a ``.lua``
file, see `scripts`); `Queue` gets it by inheritance.

Design
------
*Tasks* (one per tile) are entries ``{job, tile, ticket}`` of Redis Streams read
through one consumer group, ``workers``; each worker is a consumer named by
its id. Delivery is at-least-once: an entry stays in the group's pending list
(PEL) of its worker until the API has stored the tile's result and XACKs it.

*Priorities* are one stream per priority level, ``{p}:tasks:NNN`` (0–100),
created when first used and listed in the sorted set ``{p}:bands``. A claim
is one Lua script that walks the bands from the highest priority down and, in
each, first takes over an expired task (XAUTOCLAIM) and then reads a new one
(XREADGROUP ``>``): streams are FIFO, so one stream per level serves
priorities strictly in order and jobs of equal priority first come first
served, with a single round trip per claim and no separate index to keep
consistent with the streams. (A single stream plus a sorted-set index would
need its own claim bookkeeping and could not use XAUTOCLAIM per priority.)

*Leases*: a worker renews its lease on a task by XCLAIM-ing its own entry
(JUSTID), which resets the entry's idle time; any worker's next claim takes
over (XAUTOCLAIM) an entry idle for longer than the lease. A worker never
takes over a task it still holds (a claim names the tasks in hand: one
uploading, one waiting for that upload): its own lapsed entry is renewed by
the XAUTOCLAIM, not charged an attempt. (After an outage of Redis itself
nothing is taken over for a lease: see `worker_registration`.)

*Finalize* happens once: the completion script that takes the done counts of
every kind to their task counts moves the job to ``assembling`` and SET-NX-es ``:finalize`` with a
TTL; the API instance that got it assembles and calls `finish_assembly`. If
that API dies, the TTL lapses and `recover_assembly` (run by every API
periodically) hands the job to exactly one API again; ``done`` is set once.

Fencing, tickets and task kinds: see `tasks`; all or nothing: see `scripts`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from typing import Any, cast

import redis

from ..jobs import Job, JobList, JobState, TileState
from .accounting import Accounting
from .connection import MAX_BLOCK_SECONDS, SOCKET_TIMEOUT, QueueUnavailable, connect
from .enqueueing import DEFAULT_ENQUEUE_CHUNK, Enqueueing
from .farm_metrics import FarmMetrics
from .frames import Frames
from .job_control import JobControl
from .keys import GROUP
from .records import job_from
from .refine import RefineQueue
from .render_cache_index import RenderCacheIndex
from .scripts import Scripts
from .stats import TILE_SECONDS_BUCKETS, QueueStats
from .tasks import FENCE_HEX_DIGITS, TASK_KINDS, Stage, Task, new_fence
from .tile_logs import TileLogs
from .worker_control import WorkerControl
from .worker_registration import WorkerRegistration

MAX_CLAIM_BATCH = 65  # tasks one claim hands out at most (claim.lua: `more` <= 64)
CLAIM_FIELDS = 10  # claim.lua's fields per task

__all__ = [
    "FENCE_HEX_DIGITS",
    "GROUP",
    "MAX_BLOCK_SECONDS",
    "MAX_CLAIM_BATCH",
    "SOCKET_TIMEOUT",
    "TASK_KINDS",
    "TILE_SECONDS_BUCKETS",
    "Queue",
    "QueueUnavailable",
    "Stage",
    "Task",
    "connect",
    "new_fence",
]


def _stream_id(entry_id: str) -> tuple[int, int]:
    ms, _, seq = entry_id.partition("-")
    return int(ms), int(seq or 0)


def _finite_seconds(name: str, value: Any) -> float:
    """``value`` as a finite float >= 0, or ValueError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, not {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name}: must be a finite number >= 0, not {value!r}")
    return v


class Queue(
    Accounting,
    WorkerRegistration,
    QueueStats,
    RenderCacheIndex,
    JobControl,
    WorkerControl,
    FarmMetrics,
    TileLogs,
    Frames,
    RefineQueue,
    Enqueueing,
):
    """The farm's Redis protocol. Thread-safe (redis-py pools connections)."""

    def __init__(
        self,
        client: redis.Redis,
        *,
        prefix: str = "clfarm",
        lease_seconds: float = 30.0,
        max_attempts: int = 3,
        blocklist_failures: int = 3,
        forget_offline_seconds: float | None = None,
        enqueue_chunk: int = DEFAULT_ENQUEUE_CHUNK,
    ):
        self.r = client
        self.prefix = prefix
        self.lease_ms = max(1, int(lease_seconds * 1000))
        self.max_attempts = max_attempts
        self.blocklist_failures = blocklist_failures
        # Offline workers leave the registry after this long (default: ten leases).
        self.forget_ms = max(1, int(forget_offline_seconds * 1000)) if forget_offline_seconds else self.lease_ms * 10
        self.scripts = Scripts(client)
        if enqueue_chunk < 1:
            raise ValueError(f"enqueue_chunk: must be >= 1, not {enqueue_chunk}")
        self.enqueue_chunk = enqueue_chunk

    @classmethod
    def from_settings(cls, settings, client: redis.Redis | None = None) -> Queue:
        if client is None:
            if not settings.redis_url:
                raise QueueUnavailable("no Redis configured (set CLFARM_REDIS_URL)")
            client = connect(settings.redis_url)
        return cls(
            client,
            lease_seconds=settings.lease_seconds,
            max_attempts=settings.max_attempts,
            blocklist_failures=settings.blocklist_failures,
            forget_offline_seconds=settings.worker_forget_seconds,
            enqueue_chunk=settings.enqueue_chunk,
        )

    # -- jobs ---------------------------------------------------------------------------
    def submit(
        self,
        job_id: str,
        *,
        priority: int,
        tiles: int | None = None,
        fields: dict[str, Any],
        client_token: str | None = None,
        stages: list[Stage] | None = None,
    ) -> tuple[str, bool]:
        """Create the job and enqueue its tasks; (job id, created). An existing client token returns its job.

        ``stages`` (prerequisites first) gives tasks of several kinds and their
        dependencies; the default is one stage of ``tiles`` tiles. Tiles without
        prerequisites are enqueued here up to ``enqueue_chunk``; the rest by
        `enqueue_more` (see `Enqueueing`: `tiles_to_enqueue` says whether any are left).
        """
        if stages is None:
            stages = [Stage("tile", int(tiles or 0), "tiles")]
        for st in stages:
            if st.kind not in TASK_KINDS:
                raise ValueError(f"unknown task kind {st.kind!r}")
        flat: list[Any] = []
        for k, v in fields.items():
            flat += [k, v]
        spec = json.dumps([st.as_json() for st in stages])
        res = self.scripts.submit(args=[self.prefix, job_id, priority, spec, client_token or "", self.enqueue_chunk, *flat])
        return res[1], res[0] == "created"

    def get_job(self, job_id: str, *, tiles: bool = True) -> Job | None:
        jk = self._k("job", job_id)
        p = self.r.pipeline(transaction=False)
        p.hgetall(jk)
        p.lrange(jk + ":log", -50, -1)
        p.smembers(jk + ":blocklist")
        if tiles:
            p.hgetall(jk + ":tiles")
            p.hgetall(jk + ":photons")
        out = p.execute()
        h = out[0]
        if not h:
            return None
        return job_from(h, out[1], sorted(out[2]), out[3] if tiles else None, out[4] if tiles else None)

    def list_jobs(self, *, state: JobState | None = None, limit: int = 50, cursor: int | None = None, owner: str | None = None) -> JobList:
        """Newest first; ``cursor`` is the sequence number below which the next page starts.

        ``owner``: only that user's jobs, read from the user's own index (a page costs
        O(page), whatever the other users have); with a ``state`` too, the user's jobs are
        read newest first in batches and kept when in that state.
        """
        top = f"({cursor}" if cursor is not None else "+inf"
        rows: Any
        if owner is None:
            key = self._k("jobs", state.value) if state else self._k("jobs")
            rows = self.r.zrevrangebyscore(key, top, "-inf", start=0, num=limit + 1, withscores=True)
        else:
            rows = self._owner_rows(owner, state, top, limit + 1)
        page, more = rows[:limit], len(rows) > limit
        p = self.r.pipeline(transaction=False)
        for jid, _ in page:
            jk = self._k("job", jid)
            p.hgetall(jk)
            p.smembers(jk + ":blocklist")
        out = p.execute()
        jobs = [job_from(out[2 * i], [], sorted(out[2 * i + 1]), None) for i in range(len(page)) if out[2 * i]]
        return JobList(jobs=jobs, next_cursor=int(page[-1][1]) if more and page else None)

    def cancel(self, job_id: str) -> str:
        """'ok', 'missing', or the state that cannot be cancelled. The job is cancelled at once (claims skip its
        tasks, uploads are refused); its tasks after the first ``enqueue_chunk`` are cleaned up by
        `clean_up_more` (the API's `Enqueuer.kick_cleanup` and recovery loop; see `Enqueueing`)."""
        return self.scripts.cancel(args=[self.prefix, job_id])

    def retry(self, job_id: str) -> tuple[str, int]:
        """('ok', tiles requeued), ('finalize', 0) for a job with every task done (it failed at its
        assembly: the caller must assemble it, as after `complete`'s 'finalize'), or ('missing' | the
        state that cannot be retried, 0). The first ``enqueue_chunk`` tiles are enqueued now, the rest
        by `enqueue_more` (see `Enqueueing`)."""
        args = [self.prefix, job_id, self.enqueue_chunk, self.lease_ms]
        status, n = self.scripts.retry(args=args)
        if status == "cleaning":  # cancelled or failed a moment ago: its clean-up ends first, a chunk a script
            self.clean_up_all(job_id)
            status, n = self.scripts.retry(args=args)
        return status, int(n)

    def delete(self, job_id: str, ended_before_ms: int | None = None) -> str:
        """'ok', 'missing' or 'assembling'. The job is gone at once; a big one's stream entries and tile hash
        leave by `clean_up_more` (as for `cancel`). With ``ended_before_ms`` (Redis time), only a job that ended
        (done, failed, cancelled) before then is deleted, in the same step; else 'kept'."""
        args = [self.prefix, job_id] + ([int(ended_before_ms)] if ended_before_ms is not None else [])
        return self.scripts.delete(args=args)

    def ended_jobs(self, state: str, start: int, count: int) -> list[tuple[str, int]]:
        """A page of the jobs in the ended ``state`` (done, failed, cancelled), oldest submitted first: (id, when it
        ended, ms of Redis time; 0 where the record has no such time)."""
        ids = cast("list[str]", self.r.zrange(self._k("jobs", state), start, start + count - 1))
        p = self.r.pipeline(transaction=False)
        for jid in ids:
            p.hget(self._k("job", jid), f"{state}_at")
        return [(jid, int(float(at)) if at else 0) for jid, at in zip(ids, p.execute(), strict=True)]

    def now_ms(self) -> int:
        """Redis's clock, in ms (the time every record is stamped with)."""
        sec, usec = cast("tuple[int, int]", self.r.time())
        return sec * 1000 + usec // 1000

    # -- worker side ------------------------------------------------------------------------
    def claim(self, worker: str, scan: int = 64, held: Iterable[Task] = (), tags: Iterable[str] = ()) -> tuple[Task | None, str]:
        """The highest-priority task (an expired one first), or (None, doorbell id to wait from).

        ``held`` are the tasks the worker still has in hand (uploading, waiting to
        upload): if their leases lapsed, the claim renews them instead of taking them over.
        ``tags`` are the worker's: a job that requires tags is claimed only by a worker with all of them.
        """
        task, doorbell, _ = self.claim_for(worker, scan, held, tags)
        return task, doorbell

    def claim_for(
        self, worker: str, scan: int = 64, held: Iterable[Task] = (), tags: Iterable[str] = ()
    ) -> tuple[Task | None, str, str | None]:
        """`claim`, and why nothing was handed out: 'draining' or 'disabled' (the worker's control mark), else None."""
        tasks, doorbell, why = self.claim_batch(worker, 0, "", scan, held, tags)
        return (tasks[0] if tasks else None), doorbell, why

    def claim_batch(
        self, worker: str, more: int, more_job: str, scan: int = 64, held: Iterable[Task] = (), tags: Iterable[str] = ()
    ) -> tuple[list[Task], str, str | None]:
        """`claim_for`, and up to ``more`` more tiles at once where the first task is a tile of job ``more_job``:
        the tiles that follow it in the queue, while they are that job's (and of its frame, in a sequence).
        Each is claimed exactly as one claim takes a tile (its own fence, lease, attempt and events): the
        worker renews every one it holds until its upload is answered, so a worker killed with tiles still
        waiting loses only them to their leases. ([], doorbell, why) when nothing was handed out."""
        if not 0 <= more <= MAX_CLAIM_BATCH - 1:
            raise ValueError(f"more: {more} is not in [0, {MAX_CLAIM_BATCH - 1}]")
        fences = new_fence(), new_fence()
        while fences[0] == fences[1]:
            fences = fences[0], new_fence()
        mine = ",".join(f"{t.stream} {t.entry_id}" for t in held)
        res = self.scripts.claim(
            args=[self.prefix, worker, self.lease_ms, self.max_attempts, int(scan), *fences, mine, ",".join(tags), int(more), more_job]
        )
        if res[0] == "":
            return [], res[1], res[2] if len(res) > 2 else None
        tasks = []
        for i in range(0, len(res), CLAIM_FIELDS):
            sk, eid, jid, n, fence, attempts, ticket, kind, first, spp = res[i : i + CLAIM_FIELDS]
            samples = (int(first or 0), int(spp)) if spp else None
            tasks.append(Task(jid, int(n), fence, int(attempts), sk, eid, int(ticket), kind, samples))
        return tasks, "", None

    def work_above(self, stream: str) -> bool:
        """Whether a band of a higher priority than the task stream ``stream``'s has a task not handed out
        yet: a worker holding tiles it claimed together gives back those not started (plain reads: a
        sorted-set range, and only where there are higher bands, their streams' ends and group)."""
        priority = int(stream.rsplit(":", 1)[1])
        bands = cast("list[str]", self.r.zrangebyscore(self._k("bands"), f"({priority}", "+inf"))
        if not bands:
            return False
        p = self.r.pipeline(transaction=False)
        for b in bands:
            sk = self._k("tasks", f"{int(float(b)):03d}")
            p.xrevrange(sk, count=1)
            p.xinfo_groups(sk)
        out = p.execute(raise_on_error=False)
        for last, groups in zip(out[::2], out[1::2], strict=True):
            if isinstance(last, Exception) or isinstance(groups, Exception) or not last:
                continue
            delivered = next((g["last-delivered-id"] for g in groups if g["name"] == GROUP), "0-0")
            if _stream_id(last[0][0]) > _stream_id(delivered):
                return True
        return False

    def wait_for_work(self, after: str, timeout: float) -> bool:
        """Block until the doorbell rings after ``after`` (or the timeout); True if it rang."""
        ms = int(max(0.001, min(timeout, MAX_BLOCK_SECONDS)) * 1000)
        return bool(self.r.xread({self._k("doorbell"): after or "$"}, count=1, block=ms))

    def renew(self, worker: str, task: Task, progress: str = "") -> str:
        """Extend the lease: 'ok', 'cancelled' (job no longer active), 'done' (this claim's
        upload completed the task: stop renewing), 'lost' (taken over) or 'gone' (no record of its job:
        Redis lost its data, or the job was deleted)."""
        return self.scripts.renew(
            args=[self.prefix, worker, task.job, task.tile, task.fence, task.stream, task.entry_id, progress, task.kind, self.lease_ms]
        )

    def renew_many(self, worker: str, tasks: Iterable[Task]) -> list[str]:
        """`renew` of each task (no progress) in one round trip: a worker's tiles waiting to render or upload."""
        p = self.r.pipeline(transaction=False)
        for task in tasks:
            args = [self.prefix, worker, task.job, task.tile, task.fence, task.stream, task.entry_id, "", task.kind, self.lease_ms]
            self.scripts.renew(args=args, client=p)
        return cast("list[str]", p.execute())

    def lease_round(
        self, worker: str, info: dict[str, Any], current: Task | None, progress: str, held: list[Task]
    ) -> tuple[str | None, str | None, list[str]]:
        """A worker's lease round in one round trip: its heartbeat (`heartbeat`), its operator's mark
        (`worker_mark`), the renewal of the task it renders (`renew` with ``progress``; None: none) and of those it
        holds besides (`renew_many`). Returns (mark, the current task's renewal or None, the held ones').

        One pipeline of EVALSHAs, not the scripts' own calls: those were a round trip each (and a pipeline of
        scripts adds a SCRIPT EXISTS before it), so under a slow Redis (a reply 0.3 leases late) the round took more
        than a lease and the worker's tiles were taken over from it. A script Redis no longer has (restarted) is
        loaded and the round made again."""
        calls: list[tuple[Any, list[Any]]] = [(self.scripts.heartbeat, self.heartbeat_args(worker, info))]
        for task, prog in ([(current, progress)] if current is not None else []) + [(t, "") for t in held]:
            args = [self.prefix, worker, task.job, task.tile, task.fence, task.stream, task.entry_id, prog, task.kind, self.lease_ms]
            calls.append((self.scripts.renew, args))
        for _ in range(2):
            p = self.r.pipeline(transaction=False)
            p.evalsha(calls[0][0].sha, 0, *calls[0][1])
            p.hget(self._k("worker-control"), worker)
            for script, args in calls[1:]:
                p.evalsha(script.sha, 0, *args)
            out = p.execute(raise_on_error=False)
            if any(isinstance(o, redis.exceptions.NoScriptError) for o in out):
                for script in {id(s): s for s, _ in calls}.values():
                    self.r.script_load(script.script)
                continue
            for o in out:
                if isinstance(o, Exception):
                    raise o
            break
        else:
            raise redis.exceptions.NoScriptError("the lease round's scripts are not loaded")
        mark = out[1] or None
        statuses = [str(o) for o in out[2:]]
        if current is None:
            return mark, None, statuses
        return mark, statuses[0], statuses[1:]

    def fail(self, worker: str, task: Task, error: str, log_lines: list[str]) -> str:
        """Report a failed tile: 'requeued', 'failed' (the job failed) or 'stale'."""
        return self.scripts.fail(
            args=[
                self.prefix,
                worker,
                task.job,
                task.tile,
                task.fence,
                task.stream,
                task.entry_id,
                error[:4000],
                json.dumps([line[:500] for line in log_lines[-40:]]),
                self.max_attempts,
                self.blocklist_failures,
                self.lease_ms,
                task.kind,
            ]
        )

    def release(self, worker: str, task: Task) -> str:
        """Give a task back unfinished (shutdown, cancel): 'requeued', 'dropped' or 'stale'."""
        return self.scripts.release(
            args=[self.prefix, worker, task.job, task.tile, task.fence, task.stream, task.entry_id, task.kind, self.lease_ms]
        )

    # -- API side: results and assembly -----------------------------------------------------
    def tile_fence(self, job_id: str, tile: int, kind: str = "tile") -> tuple[str | None, str | None, str | None]:
        """(task state, current fence, claimant worker) — a cheap check before storing an upload."""
        # decode_responses=True: str values (redis-py's types say bytes | str)
        s, f, w = cast("list[str | None]", self.r.hmget(self._k("job", job_id, f"{kind}s"), [f"s:{tile}", f"f:{tile}", f"w:{tile}"]))
        return s, f or None, w or None

    def upload_check(self, job_id: str, tile: int) -> tuple[str | None, str | None, str | None, tuple[int, int] | None]:
        """`tile_fence` and `sample_range` in one round trip: what a tile upload is checked against."""
        pipe = self.r.pipeline(transaction=False)
        pipe.hmget(self._k("job", job_id, "tiles"), [f"s:{tile}", f"f:{tile}", f"w:{tile}"])
        pipe.hmget(self._k("job", job_id), ["first_sample", "spp"])
        (s, f, w), (first, spp) = cast("list[list[str | None]]", pipe.execute())
        return s, f or None, w or None, None if spp is None else (int(first or 0), int(spp))

    def upload_checks(self, job_id: str, tiles: list[int]) -> list[tuple[str | None, str | None, str | None, tuple[int, int] | None]]:
        """`upload_check` of several tiles of a job in one round trip (a batch upload)."""
        pipe = self.r.pipeline(transaction=False)
        pipe.hmget(self._k("job", job_id, "tiles"), [f"{field}:{tile}" for tile in tiles for field in ("s", "f", "w")])
        pipe.hmget(self._k("job", job_id), ["first_sample", "spp"])
        values, (first, spp) = cast("list[list[str | None]]", pipe.execute())
        samples = None if spp is None else (int(first or 0), int(spp))
        return [(values[3 * i], values[3 * i + 1] or None, values[3 * i + 2] or None, samples) for i in range(len(tiles))]

    def complete_many(self, job_id: str, worker: str, done: list[tuple[int, str, float]]) -> list[tuple[str, int, int]]:
        """`complete` of several tiles one worker stored ((tile, fence, seconds)) in one script call: each
        completed exactly as its own `complete` would be, in order (its own fence and claimant checked, its
        own outcome and event), so a stale one is refused alone; the batch is atomic as a whole."""
        if not done:
            return []
        args: list = [self.prefix, job_id, worker, self.lease_ms, "tile", len(TILE_SECONDS_BUCKETS), *TILE_SECONDS_BUCKETS]
        for tile, fence, seconds in done:
            args += [int(tile), fence, repr(_finite_seconds("seconds", seconds))]
        res = self.scripts.complete_batch(args=args)
        if res[0] == "invalid":
            raise ValueError(res[1])
        return [(res[i], int(res[i + 1]), int(res[i + 2])) for i in range(0, len(res), 3)]

    def complete(self, job_id: str, tile: int, fence: str, worker: str, seconds: float, kind: str = "tile") -> tuple[str, int, int]:
        """Mark a stored task done and XACK it: ('ok' | 'finalize' | 'duplicate' | 'stale' | 'gone', done, total).

        done and total count the tasks of ``kind``. 'finalize' is returned to exactly
        one caller per job: it must assemble the frame. Completing the last task of a
        kind that others wait on enqueues those (in the same script). Only the claimant
        (``worker``) with its claim's ``fence`` completes; anyone else gets 'stale'.
        ``seconds`` must be finite and >= 0 (ValueError, before anything changes).
        """
        secs = _finite_seconds("seconds", seconds)
        res = self.scripts.complete(args=[self.prefix, job_id, tile, fence, worker, repr(secs), self.lease_ms, kind, *TILE_SECONDS_BUCKETS])
        if res[0] == "invalid":
            raise ValueError(res[1])
        return res[0], int(res[1]) if len(res) > 1 else 0, int(res[2]) if len(res) > 2 else 0

    def job_states(self, job_ids: list[str]) -> list[str | None]:
        """The states of these jobs, in one round trip (None: no such job, e.g. deleted)."""
        pipe = self.r.pipeline(transaction=False)
        for job_id in job_ids:
            pipe.hget(self._k("job", job_id), "state")
        return cast("list[str | None]", pipe.execute()) if job_ids else []

    def task_states(self, job_id: str, kind: str, indices: list[int]) -> list[str | None]:
        """The states of tasks ``indices`` of ``kind`` (None: no such task)."""
        if not indices:
            return []
        return cast("list[str | None]", self.r.hmget(self._k("job", job_id, f"{kind}s"), [f"s:{n}" for n in indices]))

    def done_tiles(self, job_id: str, total: int) -> list[int]:
        states = self.r.hmget(self._k("job", job_id, "tiles"), [f"s:{n}" for n in range(total)]) if total else []
        return [n for n, s in enumerate(states) if s == TileState.done.value]

    def extend_assembly(self, job_id: str) -> None:
        self.r.pexpire(self._k("job", job_id, "finalize"), self.lease_ms)

    def finish_assembly(self, job_id: str, render_seconds: float) -> bool:
        return self.scripts.finish(args=[self.prefix, job_id, repr(_finite_seconds("render_seconds", render_seconds))]) == "ok"

    def reopen_tiles(self, job_id: str, tiles: list[int]) -> bool:
        """Send tiles whose stored results are missing back to the queue (the job returns to running)."""
        return self.scripts.reopen(args=[self.prefix, job_id, *tiles]) == "ok"

    def abort_assembly(self, job_id: str, message: str) -> bool:
        return self.scripts.abort(args=[self.prefix, job_id, message[:4000]]) == "ok"

    def recover_assembly(self) -> list[str]:
        """Jobs whose assembler vanished; each is returned to exactly one caller."""
        return list(self.scripts.recover(args=[self.prefix, self.lease_ms]))

    def fail_lost_jobs(self, cursor: int = 0, count: int = 500) -> tuple[int, list[str], dict[str, int]]:
        """One page (``count`` jobs, by seq after ``cursor``) of the sweep for active jobs whose task records Redis
        lost (lua/lost_records.lua): a job whose task hash is gone fails, saying so; the tasks of a job whose task
        stream went (evicted or deleted alone) are enqueued again. Returns (the next page's cursor, 0 once the sweep
        has gone round; the ids of the jobs failed; job id → tasks enqueued again, for each job whose pass ended)."""
        if cursor < 0 or count < 1:
            raise ValueError("fail_lost_jobs: cursor >= 0 and count >= 1")
        out = self.scripts.lost_records(args=[self.prefix, cursor, count])
        again = list(out[2])
        return int(out[0]), list(out[1]), {again[i]: int(again[i + 1]) for i in range(0, len(again), 2)}
