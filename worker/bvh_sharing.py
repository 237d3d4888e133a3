"""Build a scene's BVH once per farm: fetch the one another worker built, or build and share it.

`build_or_fetch` is what `SceneRenderer` calls for its geometry. With a
`BvhShare` (on the farm: the API's prepared-BVH store) it first asks for the BVH
of exactly this geometry (worker/bvh/prepared.py: the key, and the checks a
fetched blob must pass); one that is missing, unreachable or fails a check is
built here as always, then offered to the store in the background so that the
next worker, or the next job with the same geometry, fetches it. Rendering
never waits for the upload and never depends on the store: at worst every
worker builds its own BVH, as before.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Protocol

import numpy as np

from .bvh import prepared
from .geometry import GeometryBuffers

log = logging.getLogger("clfarm.worker.bvh")


class BvhShare(Protocol):
    def fetch(self, key: str) -> bytes | None: ...
    def store(self, key: str, data: bytes) -> None: ...


class SharingStats:
    """How this process's BVHs came to be (the worker's heartbeat reports them)."""

    def __init__(self) -> None:
        self.built = 0
        self.fetched = 0
        self.refused = 0  # fetched but failed the checks: built here instead
        self._lock = threading.Lock()

    def count(self, what: str) -> None:
        with self._lock:
            setattr(self, what, getattr(self, what) + 1)


class DirectoryBvhShare:
    """A BvhShare in a folder of this machine (service/prepared_store.py's LRU): what
    ``clfarm render --in-process`` uses, so that rendering a scene again (a new camera, other
    materials, more samples) skips its BVH build. Blobs are checked as if they came from afar."""

    def __init__(self, folder: str | Path, capacity_bytes: int):
        from service.prepared_store import PreparedStore

        self.store_ = PreparedStore(folder, capacity_bytes)

    def fetch(self, key: str) -> bytes | None:
        path = self.store_.get(key)
        return path.read_bytes() if path is not None else None

    def store(self, key: str, data: bytes) -> None:
        self.store_.put_bytes(key, data)


def build_or_fetch(
    triangles: np.ndarray,
    spheres: np.ndarray,
    parallelograms: np.ndarray,
    share: BvhShare | None = None,
    stats: SharingStats | None = None,
    **build_options,
) -> GeometryBuffers:
    """``build_options``: GeometryBuffers.build's ellipsoids and moving spheres; a BVH with any of
    them is built here and not shared (their lanes are not part of the prepared format yet)."""
    if any(len(v) for v in build_options.values() if v is not None):
        share = None
    if share is None:
        geo = GeometryBuffers.build(triangles, spheres, parallelograms=parallelograms, **build_options)
        if stats is not None:
            stats.count("built")
        return geo
    key = prepared.geometry_key(triangles, spheres, parallelograms)
    data = _quietly(lambda: share.fetch(key), f"fetching prepared BVH {key[:12]}")
    if data is not None:
        try:
            bvh = prepared.from_bytes(data, triangles, spheres)
        except ValueError as e:
            log.warning("prepared BVH %s refused (%s): building it here", key[:12], e)
            if stats is not None:
                stats.count("refused")
        else:
            log.info("prepared BVH %s fetched (%d bytes): no build", key[:12], len(data))
            if stats is not None:
                stats.count("fetched")
            return GeometryBuffers.from_bvh(bvh, triangles, spheres, parallelograms)
    geo = GeometryBuffers.build(triangles, spheres, parallelograms=parallelograms)
    if stats is not None:
        stats.count("built")
    blob = prepared.to_bytes(geo.bvh)  # now: the host buffers are dropped once uploaded
    threading.Thread(target=_quietly, args=(lambda: share.store(key, blob), f"storing prepared BVH {key[:12]}"), daemon=True).start()
    return geo


def _quietly(call, what: str):
    try:
        return call()
    except Exception as e:  # the store is an optimisation: never a reason to fail a tile
        log.warning("%s failed: %s", what, e)
        return None
