"""The worker registry: heartbeats, the list of workers, and the queue's own clock.

A worker heartbeats every lease/4 (``heartbeat`` script): ``p:workers`` scores
it by the Redis clock and ``p:worker:<id>`` holds what it reports (host,
device, the task in hand, counts), with a TTL of ten leases; workers silent
that long are pruned by the next heartbeat. A worker is *alive* while its last
heartbeat is less than a lease old.

*Outages of the queue*: Redis's PEL idle times run on while Redis is frozen
or down (they are delivery timestamps, and an AOF restart keeps them), so
after an outage longer than the lease every task in hand would look
abandoned. The scripts workers run stamp the queue's own heartbeat
(``p:clock``); a silence of more than half a lease after which workers had
been alive is an outage, and for one lease after it nothing is taken over,
so that every live worker renews first and no attempt is charged for the
queue's own absence (`clock` says how many outages it saw).
"""

from __future__ import annotations

from typing import Any, cast

from ..jobs import WorkerInfo
from .connection import QueueClient
from .records import worker_from


class WorkerRegistration(QueueClient):
    def heartbeat(self, worker: str, info: dict[str, Any]) -> None:
        self.scripts.heartbeat(args=self.heartbeat_args(worker, info))

    def heartbeat_args(self, worker: str, info: dict[str, Any]) -> list[Any]:
        """The heartbeat script's arguments (`heartbeat`, and the lease round of `Queue.lease_round`)."""
        flat: list[Any] = []
        for k, v in info.items():
            flat += [k, "" if v is None else v]
        prune = getattr(self, "forget_ms", self.lease_ms * 10)  # offline this long: forgotten (worker_forget_seconds)
        ttl = max(self.lease_ms * 10, prune)
        return [self.prefix, worker, ttl, prune, self.lease_ms, *flat]

    def clock(self) -> dict[str, int]:
        """The queue's own heartbeat: seen (ms, last worker-facing script), grace_until (ms), outages seen."""
        h = self.r.hgetall(self._k("clock"))
        return {k: int(h.get(k, 0)) for k in ("seen", "grace_until", "outages")}

    def deregister(self, worker: str) -> None:
        p = self.r.pipeline()
        p.zrem(self._k("workers"), worker)
        p.delete(self._k("worker", worker))
        p.execute()

    def registration(self, worker: str) -> tuple[str, str, int] | None:
        """(host, pid, last heartbeat in ms by the Redis clock) that ``worker`` last heartbeated with, or None
        (never, deregistered, forgotten). A worker starting reads it to tell a live twin under its id from a
        predecessor that died (`worker.loop.Worker.check_id_free`)."""
        # decode_responses=True: the values are str (redis-py's types say bytes | str)
        host, pid, seen = cast("list[str | None]", self.r.hmget(self._k("worker", worker), ["host", "pid", "last_seen"]))
        return None if seen is None else (host or "", pid or "", int(seen))

    def workers(self) -> list[WorkerInfo]:
        now = self.now()
        # decode_responses=True: members are str (redis-py's types say bytes | str)
        rows = cast("list[tuple[str, float]]", self.r.zrange(self._k("workers"), 0, -1, withscores=True))
        p = self.r.pipeline(transaction=False)
        for wid, _ in rows:
            p.hgetall(self._k("worker", wid))
        p.hgetall(self._k("worker-control"))
        out = p.execute()
        marks = out.pop()
        workers = [worker_from(wid, score, h, now, self.lease_ms, marks.get(wid)) for (wid, score), h in zip(rows, out, strict=False)]
        # Live workers first, then the offline ones; each by id.
        return sorted(workers, key=lambda w: (not w.alive, w.id))
