"""The render cache's index (service.render_cache): a user's done job by its render key.

``p:cache:<owner>:<key>`` -> job id, and ``p:cache-of:<job>`` -> ``"<owner> <key>"`` to clear
it when the job is deleted. Plain SET/GET/DEL: a lost race costs one cache miss, or one
stale entry that the reader checks (the job must still be done and its image stored).
"""

from __future__ import annotations

from .connection import QueueClient


class RenderCacheIndex(QueueClient):
    def cached_render(self, owner: str, key: str) -> str | None:
        """The job id recorded for ``owner``'s render ``key`` (the caller checks that it is still done)."""
        jid = self.r.get(self._k("cache", owner, key))
        return str(jid) if jid else None

    def remember_render(self, owner: str, key: str, job_id: str) -> None:
        p = self.r.pipeline(transaction=True)
        p.set(self._k("cache", owner, key), job_id)
        p.set(self._k("cache-of", job_id), f"{owner} {key}")
        p.execute()

    def forget_render(self, job_id: str, owner: str | None = None, key: str | None = None) -> None:
        """Drop the job's cache entry (its own, or the one named, if it still names this job)."""
        rev = self._k("cache-of", job_id)
        if owner is None or key is None:
            entry = self.r.get(rev)
            if not entry:
                return
            owner, _, key = str(entry).rpartition(" ")
        fwd = self._k("cache", owner, key)
        if self.r.get(fwd) == job_id:
            self.r.delete(fwd)
        self.r.delete(rev)
