"""The scenes a worker keeps resident: job id → SceneRenderer, least recently used first out.

Building a renderer parses the meshes, builds the BVH and uploads the
buffers; it happens once per job per worker, and consecutive tiles of a job
reuse it. A job evicted (more than ``capacity`` jobs since) is rebuilt if it
comes back.

A sequence's frames are scenes of their own (``scene_at(scene, k)``), but
their geometry is keyed by its content (`geometry_key`, `GeometryCache`), not
by the frame: only a frame whose geometry moved prepares a BVH, and one whose
shapes moved without changing the primitives refits the resident tree
(worker/resident_geometry.py) instead of building one.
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


def geometry_key(triangles, spheres, parallelograms) -> str:
    """The content address of a scene's world-space geometry: what its BVH is built from
    (worker/bvh/prepared.py's key, which the farm's prepared-BVH store uses too).

    A frame whose camera, lights or materials moved has the same key as the
    frame before it, so its BVH (and the uploaded copy) is reused; a frame
    whose geometry moved has another, and is built."""
    import numpy as np

    from .bvh.prepared import geometry_key as content_key

    def given(a):
        return a if a is not None else np.zeros(0, np.float32)

    return content_key(given(triangles), given(spheres), given(parallelograms))


class GeometryCache(Generic[R]):
    """Prepared geometry (worker/resident_geometry.py: a BVH and its device buffers) by `geometry_key`,
    least recently used first out.

    ``builds`` counts the BVHs built: a camera-only or material-only sequence builds one per
    worker, whatever its number of frames; ``refits`` the BVHs refit from a resident one of the
    same topology (a frame whose shapes moved), which a refit tree's SAH cost above
    ``max_sah_ratio`` times the last build's turns into a build (setting
    ``bvh_refit_max_sah_ratio``; default: the settings')."""

    def __init__(self, capacity: int = 2, max_sah_ratio: float | None = None):
        if max_sah_ratio is None:
            from service.settings import get_settings

            max_sah_ratio = get_settings().bvh_refit_max_sah_ratio
        self.capacity = max(1, capacity)
        self.max_sah_ratio = float(max_sah_ratio)
        self._items: OrderedDict[str, R] = OrderedDict()
        self.builds = 0
        self.refits = 0

    def lookup(self, key: str) -> R | None:
        item = self._items.get(key)
        if item is not None:
            self._items.move_to_end(key)
        return item

    def latest(self, match: Callable[[R], bool]) -> R | None:
        """The most recently used item that ``match``es (a refit's source: the same topology)."""
        return next((item for item in reversed(self._items.values()) if match(item)), None)

    def put(self, key: str, item: R, refit: bool = False) -> None:
        """Keep ``item``, counted as a refit or a build."""
        if refit:
            self.refits += 1
        else:
            self.builds += 1
        self._items[key] = item
        self._items.move_to_end(key)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def __len__(self) -> int:
        return len(self._items)
