"""Operating workers: drain, disable, enable and remove (``/v1/workers/{id}/...``, ``clfarm workers ...``).

A worker's control mark lives in ``p:worker-control`` (field: worker id), apart
from its heartbeat hash (which the worker writes and which expires), so that an
operator's decision outlives a restart of the worker with the same id:

* ``draining``: the claim script gives it nothing more; it finishes the task in
  hand (and its upload), then exits with code 0 and clears the mark (``drained``).
* ``disabled``: the claim script gives it nothing; the worker gives back the task
  in hand (it goes straight back to the queue, no attempt charged) and idles,
  heartbeating, until ``enable``.

Offline workers (no heartbeat for a lease) are removed by hand (``remove``: its
registry entry, its mark and its consumers that hold no entries), and
automatically once silent for ``worker_forget_seconds`` (the next heartbeat of
any worker prunes them). A live worker cannot be removed: drain or stop it first.
"""

from __future__ import annotations

from .connection import QueueClient

WORKER_ACTIONS = ("drain", "disable", "enable", "remove")


class WorkerControl(QueueClient):
    def control_worker(self, worker: str, action: str) -> str:
        """'ok', 'missing' (no such worker) or 'alive' (remove of a live worker)."""
        if action not in (*WORKER_ACTIONS, "drained"):
            raise ValueError(f"action: one of {', '.join(WORKER_ACTIONS)}")
        return self.scripts.worker_control(args=[self.prefix, worker, action, self.lease_ms])

    def worker_mark(self, worker: str) -> str | None:
        """The worker's control mark: 'draining', 'disabled' or None."""
        return self.r.hget(self._k("worker-control"), worker) or None  # type: ignore[return-value]
