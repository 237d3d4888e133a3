"""The scenes a worker keeps resident: job id → SceneRenderer, least recently used first out.

Building a renderer parses the meshes, builds the BVH and uploads the
buffers; it happens once per job per worker, and consecutive tiles of a job
reuse it. A job evicted (more than ``capacity`` jobs since) is rebuilt if it
comes back.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

R = TypeVar("R")


class SceneCache(Generic[R]):
    def __init__(self, capacity: int):
        self.capacity = max(1, capacity)
        self._items: OrderedDict[str, R] = OrderedDict()
        self.builds = 0

    def get(self, job_id: str, build: Callable[[], R]) -> R:
        if job_id in self._items:
            self._items.move_to_end(job_id)
            return self._items[job_id]
        item = build()
        self.builds += 1
        self._items[job_id] = item
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)
        return item

    def drop(self, job_id: str) -> None:
        self._items.pop(job_id, None)

    def __len__(self) -> int:
        return len(self._items)
