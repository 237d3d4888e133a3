"""The API's side of enqueueing big jobs in chunks (service/protocol/enqueueing.py): `Enqueuer`.

Right after a submit or retry that left tiles to enqueue, `kick` starts a thread that calls
`Queue.enqueue_all` for the job; between two chunks Redis serves every other client. `recover`
(every recovery period of every API, service/api/app.py) kicks each job of `enqueuing_jobs`, so
a job whose API was killed mid-enqueue is continued by the next API that runs (the same one
restarted, or another), where the chunk script left it. Two APIs, or a thread and a recovery,
working on one job only share its chunks: each chunk moves the job's cursor atomically.

An ended job's per-task clean-up (a cancel, a failure, a delete of a big job: `Queue.clean_up_more`)
goes the same way: `kick_cleanup` after a cancel or delete, and `recover` for `cleaning_jobs`.
"""

from __future__ import annotations

import logging
import threading

import redis

from ..protocol.queue import Queue

log = logging.getLogger(__name__)


class Enqueuer:
    def __init__(self, queue: Queue):
        self.queue = queue
        self._lock = threading.Lock()
        self._busy: set[tuple[str, str]] = set()  # (what, job) a thread of this process is at

    def kick(self, job_id: str) -> None:
        """Enqueue the job's remaining tiles in a thread (none started when one is at it already)."""
        self._start("enqueue", job_id)

    def kick_cleanup(self, job_id: str) -> None:
        """Clean up the ended job's remaining tasks in a thread (none started when one is at it already)."""
        self._start("cleanup", job_id)

    def _start(self, what: str, job_id: str) -> None:
        with self._lock:
            if (what, job_id) in self._busy:
                return
            self._busy.add((what, job_id))
        threading.Thread(target=self._run, args=(what, job_id), name=f"{what}-{job_id}", daemon=True).start()

    def _run(self, what: str, job_id: str) -> None:
        try:
            if what == "enqueue":
                self.queue.enqueue_all(job_id)
            else:
                self.queue.clean_up_all(job_id)
        except redis.RedisError as e:  # Redis away: the next recovery period continues
            log.warning("job %s: %s stopped (%s); the recovery continues it", job_id, what, e)
        except Exception:
            log.exception("job %s: %s failed", job_id, what)
        finally:
            with self._lock:
                self._busy.discard((what, job_id))

    def recover(self) -> list[str]:
        """Kick every job with tiles not enqueued yet (a suspended one returns at once) and every ended job
        with a clean-up left; their ids."""
        jobs = self.queue.enqueuing_jobs()
        for job_id in jobs:
            self.kick(job_id)
        ended = self.queue.cleaning_jobs()
        for job_id in ended:
            self.kick_cleanup(job_id)
        return [*jobs, *ended]
