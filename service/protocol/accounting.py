"""Who owns what: per-client queued-job counts, per-user job indexes, asset uploaders, the session key.

``p:owner:<client>`` holds the jobs a client submitted, for the API's limit on
queued jobs per client (``owned_count`` prunes the ended ones as it counts;
``own`` adds one). ``p:jobs:owner:<user>`` indexes each user's jobs by seq so
that listing them costs O(page); the jobs from before users are put into the
index of the user ``default`` once per farm (`index_owners`). See
`service.users` for what the users are.
"""

from __future__ import annotations

import secrets
from typing import Any

from ..jobs import JobState
from ..users import owner_name
from .connection import QueueClient


class Accounting(QueueClient):
    # -- per-client accounting (the API's limit on queued jobs per client) -----------------
    def active_jobs_of(self, owner: str) -> int:
        """Jobs of ``owner`` still queued or running (the others leave its set as they are counted)."""
        return int(self.scripts.owned_count(args=[self.prefix, owner]))

    def own(self, job_id: str, owner: str | None = None) -> None:
        """Count the job against ``owner`` (None: the ``owner`` field it was submitted with; retry)."""
        self.scripts.own(args=[self.prefix, job_id, owner or ""])

    # -- users (see service.users): per-user job index, asset uploaders, session key -------------
    _owners_indexed = False

    def index_owners(self, batch: int = 500) -> None:
        """Put the jobs from before users into the index of their user (default), once per farm."""
        if self._owners_indexed:
            return
        if self.r.get(self._k("owner-index")) != "1":
            after = 0  # by seq, not by rank: jobs submitted or deleted meanwhile move no other job's place
            while after >= 0:
                after = int(self.scripts.index_owners(args=[self.prefix, after, batch]))
            self.r.set(self._k("owner-index"), "1")
        self._owners_indexed = True

    def _owner_rows(self, owner: str, state: JobState | None, top: str, want: int) -> list[tuple[str, float]]:
        """Up to ``want`` (job id, seq) of ``owner``'s jobs below ``top``, newest first (in ``state`` only, if given)."""
        self.index_owners()
        key = self._k("jobs", "owner", owner)
        if state is None:
            return self.r.zrevrangebyscore(key, top, "-inf", start=0, num=want, withscores=True)  # type: ignore[return-value]
        out: list[tuple[str, float]] = []
        batch = max(64, 2 * want)
        while len(out) < want:
            rows: Any = self.r.zrevrangebyscore(key, top, "-inf", start=0, num=batch, withscores=True)
            if not rows:
                break
            p = self.r.pipeline(transaction=False)
            for jid, _ in rows:
                p.hget(self._k("job", jid), "state")
            out += [row for row, st in zip(rows, p.execute(), strict=True) if st == state.value]
            top = f"({int(rows[-1][1])}"
        return out[:want]

    def job_owner(self, job_id: str) -> str | None:
        """The user who owns the job, or None if there is no such job."""
        h: Any = self.r.hmget(self._k("job", job_id), ["id", "owner"])
        return owner_name(h[1]) if h[0] else None

    def job_owners(self, job_ids: list[str]) -> list[str | None]:
        p = self.r.pipeline(transaction=False)
        for jid in job_ids:
            p.hmget(self._k("job", jid), ["id", "owner"])
        return [owner_name(h[1]) if h[0] else None for h in p.execute()]

    def add_asset_owner(self, sha256: str, user: str) -> None:
        self.r.sadd(self._k("asset", sha256, "owners"), user)

    def asset_owned_by(self, sha256: str, user: str) -> bool:
        """Whether ``user`` uploaded the asset; an asset from before users (no uploader recorded) is default's."""
        key = self._k("asset", sha256, "owners")
        p = self.r.pipeline(transaction=False)
        p.sismember(key, user)
        p.exists(key)
        member, exists = p.execute()
        return bool(member) or (not exists and user == "default")

    def session_secret(self) -> bytes:
        """The farm's key for session cookies: made once (SET NX), the same for every API instance."""
        key = self._k("session-secret")
        self.r.set(key, secrets.token_hex(32), nx=True)
        return bytes.fromhex(str(self.r.get(key)))
