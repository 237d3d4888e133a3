"""Ended jobs removed after ``job_retention_days``: their records in Redis and their folder under the storage.

A farm keeps every job it ever ran otherwise: its hash, tiles, events and logs in Redis, and ``jobs/<id>/``
(the scene, every tile's EXR, the image and the preview) on disk, for months. With ``job_retention_days``
set (0, the default: kept until deleted), every API's recovery loop deletes each job that ended (done,
failed or cancelled) longer ago than that, exactly as ``DELETE /v1/jobs/{id}`` does (`remove_job`): the
deletion checks, in the same Redis step, that the job is still ended and since before the cutoff, so a job
refined or retried meanwhile stays. A sweep reads `PAGE` jobs of each ended state a period, oldest
submitted first, going on from where the last one stopped (and from the start once at the end).
"""

from __future__ import annotations

import logging

from ..jobs import JobState
from .deps import Farm

log = logging.getLogger("clfarm.api.retention")

PAGE = 200
ENDED = (JobState.done.value, JobState.failed.value, JobState.cancelled.value)


def remove_job(farm: Farm, job_id: str, ended_before_ms: int | None = None) -> str:
    """Delete the job from Redis and its folder from the storage (what ``DELETE /v1/jobs/{id}`` does): 'ok',
    'missing', 'assembling' (refused), or 'kept' (``ended_before_ms`` given and the job not ended before then)."""
    status = farm.queue.delete(job_id, ended_before_ms)
    if status != "ok":
        return status
    farm.enqueuer.kick_cleanup(job_id)  # a big job's stream entries and tile hash
    farm.queue.forget_render(job_id)  # a deleted job is no render cache answer
    farm.storage.delete_job(job_id)
    farm.assembler.forget(job_id)
    return status


class RetentionSweep:
    """The recovery loop's sweep of ended jobs past ``job_retention_days`` (a page of each ended state a period)."""

    def __init__(self, farm: Farm):
        self.farm = farm
        self.cursors = dict.fromkeys(ENDED, 0)

    def run(self) -> list[str]:
        """One period's sweep: the ids of the jobs it removed."""
        days = self.farm.settings.job_retention_days
        if not days:
            return []
        cutoff = self.farm.queue.now_ms() - int(days * 86_400_000)
        removed: list[str] = []
        for state in ENDED:
            page = self.farm.queue.ended_jobs(state, self.cursors[state], PAGE)
            gone = 0
            for job_id, ended in page:
                if ended and ended < cutoff and remove_job(self.farm, job_id, cutoff) == "ok":
                    removed.append(job_id)
                    gone += 1
            self.cursors[state] = 0 if len(page) < PAGE else self.cursors[state] + len(page) - gone
        if removed:
            log.info("removed %d jobs that ended more than job_retention_days=%g ago: %s", len(removed), days, " ".join(removed[:20]))
        return removed
