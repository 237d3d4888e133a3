"""The API's side of enqueueing big jobs in chunks (service/protocol/enqueueing.py): `Enqueuer`.

Right after a submit or retry that left tiles to enqueue, `kick` starts a thread that calls
`Queue.enqueue_all` for the job; between two chunks Redis serves every other client. `recover`
(every recovery period of every API, service/api/app.py) kicks each job of `enqueuing_jobs`, so
a job whose API was killed mid-enqueue is continued by the next API that runs (the same one
restarted, or another), where the chunk script left it. Two APIs, or a thread and a recovery,
working on one job only share its chunks: each chunk moves the job's cursor atomically.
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
        self._busy: set[str] = set()  # the jobs a thread of this process is enqueueing

    def kick(self, job_id: str) -> None:
        """Enqueue the job's remaining tiles in a thread (none started when one is at it already)."""
        with self._lock:
            if job_id in self._busy:
                return
            self._busy.add(job_id)
        threading.Thread(target=self._run, args=(job_id,), name=f"enqueue-{job_id}", daemon=True).start()

    def _run(self, job_id: str) -> None:
        try:
            self.queue.enqueue_all(job_id)
        except redis.RedisError as e:  # Redis away: the next recovery period continues
            log.warning("job %s: enqueueing its tiles stopped (%s); the recovery continues it", job_id, e)
        except Exception:
            log.exception("job %s: enqueueing its tiles failed", job_id)
        finally:
            with self._lock:
                self._busy.discard(job_id)

    def recover(self) -> list[str]:
        """Kick every job with tiles not enqueued yet (a suspended one returns at once); their ids."""
        jobs = self.queue.enqueuing_jobs()
        for job_id in jobs:
            self.kick(job_id)
        return jobs
