"""A job reply's page of tiles (``GET /v1/jobs/{id}?tiles_from=&tiles_limit=``).

Up to `TILES_PAGE_MAX` tiles a reply: a job of that many or fewer gets every tile
in the one reply it always did; a bigger one pages on ``tiles_next``. Before pages,
the reply read every tile: 100k tiles took 3.5 s and 14.7 MiB, a 4K shot of 240
frames (1.94M tiles) ~70 s and ~285 MB, on every poll.
"""

from __future__ import annotations

from typing import Any

from ..jobs import Job
from ..protocol.records import photon_passes, photon_task_info, task_fields
from ..protocol.tile_pages import tile_page

TILES_PAGE_MAX = 10_000  # ~1.5 MB of JSON, ~0.3 s: a 4K still (8160 tiles of 32) in one page


def add_tile_page(queue: Any, job: Job, start: int, limit: int) -> None:
    """Fill ``job.tiles`` with tiles ``[start, start + limit)`` (fewer at the end), ``tiles_next``, and a photon
    job's photon tasks (a few hundred at most: they are not paged)."""
    total = job.counts.total
    end = min(total, start + limit)
    job.tiles = tile_page(queue.r, queue.prefix, job.id, start, max(0, end - start))
    job.tiles_next = end if end < total else None
    if job.photon_counts is not None:
        jk = f"{queue.prefix}:job:{job.id}"
        names = ("photon_chunks", "photon_passes", "frames")
        h = dict(zip(names, queue.r.hmget(jk, *names), strict=True))
        chunks, passes = max(1, int(h["photon_chunks"] or 1)), photon_passes(h, job.photon_counts.total)
        photons = queue.r.hgetall(jk + ":photons")
        job.photon_tasks = [photon_task_info(n, passes, chunks, task_fields(photons, n)) for n in range(job.photon_counts.total)]
