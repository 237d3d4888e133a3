"""The queue's side of refining a finished render (service.refine): `refine` and `sample_range`.

A job's hash holds ``spp`` (the samples per pixel its image has once done) and
``first_sample`` (absent: 0): the tiles of its current round render samples
[first_sample, spp) of every pixel. A refine (``lua/refine.lua``, one atomic
step) takes a ``done`` job to ``running`` with ``first_sample`` = the old spp and
``spp`` = the new one, and queues every tile again (attempts reset, a new
ticket each), so that the round is an ordinary round of tiles to the rest of
the queue: claims, leases, takeovers and the single finalize work unchanged.
``refines`` counts the refines; ``scene_sha256`` becomes the refined scene's.
"""

from __future__ import annotations

from .connection import QueueClient


class RefineQueue(QueueClient):
    def refine(self, job_id: str, spp: int, new_spp: int, scene_sha256: str) -> tuple[str, int]:
        """(status, tiles queued): ``ok``; ``missing``; ``changed`` (its spp is not ``spp`` any more:
        another refine came first); ``invalid`` (new_spp <= spp); or the job's state when it is not done."""
        if not (isinstance(spp, int) and isinstance(new_spp, int) and 0 <= spp < new_spp):
            raise ValueError(f"new spp: must exceed the job's spp {spp}, not {new_spp!r}")
        status, tiles = self.scripts.refine(args=[self.prefix, job_id, spp, new_spp, scene_sha256])
        return str(status), int(tiles)

    def sample_range(self, job_id: str) -> tuple[int, int] | None:
        """The samples [first, end) of every pixel that the job's current round of tiles renders (None: no such job)."""
        first, spp = self.r.hmget(self._k("job", job_id), ["first_sample", "spp"])
        if spp is None:
            return None
        return int(first or 0), int(spp)
