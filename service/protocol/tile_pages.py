"""A big job's tiles read a page at a time, never the whole tile hash.

A job's tile hash has a few fields per task (``s:N`` state, ``a:N`` attempts,
``w:N`` worker, ... see `records.task_fields`): a 4K shot of 240 frames has
1.94M tasks, ~15M fields, and ``HGETALL`` of it takes the API over a minute
and ~285 MB of JSON. The reads here name the fields of one range of tasks
(``HMGET``), so a request's work is bounded by its page, whatever the job's
size: `tile_page` for ``GET /v1/jobs/{id}?tiles_from=&tiles_limit=`` and a
frame's tiles, `tile_states` (the state field only) for the frames listing.
"""

from __future__ import annotations

from typing import Any

from ..jobs import TileInfo
from .records import task_fields

# The fields `task_fields` reads of one task.
TASK_FIELDS = ("s", "a", "w", "e", "sec", "ts", "te", "p")


def _hmget(r: Any, key: str, start: int, count: int, fields: tuple[str, ...]) -> dict:
    names = [f"{f}:{n}" for n in range(start, start + count) for f in fields]
    if not names:
        return {}
    return {k: v for k, v in zip(names, r.hmget(key, names), strict=True) if v is not None}


def tiles_key(prefix: str, job_id: str) -> str:
    return f"{prefix}:job:{job_id}:tiles"


def tile_fields(r: Any, prefix: str, job_id: str, start: int, count: int) -> dict:
    """The tile hash's fields of tasks ``[start, start + count)`` (a partial tile hash, as `task_fields` reads it)."""
    return _hmget(r, tiles_key(prefix, job_id), start, count, TASK_FIELDS)


def tile_states(r: Any, prefix: str, job_id: str, start: int, count: int) -> dict:
    """Only the state fields (``s:N``) of tasks ``[start, start + count)``: what tile counts need."""
    return _hmget(r, tiles_key(prefix, job_id), start, count, ("s",))


def tile_page(r: Any, prefix: str, job_id: str, start: int, count: int) -> list[TileInfo]:
    """Tasks ``[start, start + count)`` of the job as `TileInfo`, by their job-wide index."""
    fields = tile_fields(r, prefix, job_id, start, count)
    return [TileInfo(**task_fields(fields, n)) for n in range(start, start + count)]
