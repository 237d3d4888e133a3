"""The log of each failed task attempt: what the worker logged while it worked on that task.

A worker captures the log records of the task in hand (worker.task_log) and,
when the task fails, stores them here before it reports the failure, so the
log is in place when the failure (and perhaps the job's end) is seen.
``p:job:<id>:tasklogs`` is a HASH, one field per failed attempt,
``<kind>:<n>:<attempt>`` → JSON ``{attempt, worker, error, at, lines}``
(``at``: the Redis clock, seconds). Writing an attempt twice (a retry after a
Redis hiccup) replaces it, so the log never repeats itself. The hash goes
with the job (``delete.lua``) and expires `RETENTION_SECONDS` after its last
write in any case, so no log outlives its job for long.

``GET /v1/jobs/{id}/tiles/{n}/log`` reads them (`task_log`).
"""

from __future__ import annotations

import json
from typing import Any, cast

from .connection import QueueClient

MAX_LINES = 200
MAX_LINE_CHARS = 1000
RETENTION_SECONDS = 30 * 24 * 3600


class TileLogs(QueueClient):
    def store_task_log(self, job_id: str, kind: str, n: int, attempt: int, worker: str, error: str, lines: list[str]) -> None:
        """Keep the log of a failed attempt (the last `MAX_LINES` lines, each cut at `MAX_LINE_CHARS`)."""
        record = {
            "attempt": int(attempt),
            "worker": worker,
            "error": error[:4000],
            "at": self.now(),
            "lines": [line[:MAX_LINE_CHARS] for line in lines[-MAX_LINES:]],
        }
        jk = self._k("job", job_id)
        if not self.r.exists(jk):
            return  # deleted meanwhile: no log without its job
        p = self.r.pipeline(transaction=True)
        p.hset(jk + ":tasklogs", f"{kind}:{int(n)}:{int(attempt)}", json.dumps(record))
        p.expire(jk + ":tasklogs", RETENTION_SECONDS)
        p.execute()

    def task_log(self, job_id: str, kind: str, n: int) -> list[dict[str, Any]]:
        """The failed attempts of task ``n`` of ``kind``, first attempt first ([] if none failed)."""
        prefix = f"{kind}:{int(n)}:"
        fields = cast("dict[str, str]", self.r.hgetall(self._k("job", job_id, "tasklogs")))
        records = [json.loads(v) for k, v in fields.items() if k.startswith(prefix)]
        return sorted(records, key=lambda r: (r["attempt"], r["at"]))
