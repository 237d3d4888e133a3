"""Build a scene's BVH once per farm: fetch the one another worker built, or build and share it.

`build_or_fetch` is what `SceneRenderer` calls for its geometry. With a
`BvhShare` (on the farm: the API's prepared-BVH store) it first asks for the BVH
of exactly this geometry (worker/bvh/prepared.py: the key, and the checks a
fetched blob must pass); one that is missing, unreachable or fails a check is
built here as always, then offered to the store in the background so that the
next worker, or the next job with the same geometry, fetches it. Rendering
never waits for the upload and never depends on the store: at worst every
worker builds its own BVH, as before.

Memory: the BVH's host arrays end up ALIGN-aligned (worker/zero_copy.py), so
that the upload makes the device buffers over them without a copy. A fetched
blob that arrives aligned (`DirectoryBvhShare` maps its file, the API client
streams into an aligned buffer) holds them where they lie: the
arrays are views of the blob (worker/bvh/prepared.py). A built BVH's arrays
(the C builder's unaligned bytes) are copied to aligned ones one at a time,
here on the build thread, and stored from those arrays: the blob's pieces
(`prepared.to_parts`), not a joined copy of them.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from service.startup_timeline import mark

from .bvh import prepared
from .bvh.build import BVH
from .geometry import GeometryBuffers
from .heap_trim import trim_heap
from .zero_copy import aligned, map_file

log = logging.getLogger("clfarm.worker.bvh")
# The name of the thread that stores a built BVH: `clfarm render --in-process` waits for it
# before its quick exit (service/cli.py), so that the next render of the geometry fetches it.
STORE_THREAD = "clfarm-bvh-store"


class BvhShare(Protocol):
    """``fetch``: the blob (any buffer: an ALIGN-aligned one is used without a copy), or None.
    ``store``: the blob as its pieces (`prepared.to_parts`), to be written one after the other."""

    def fetch(self, key: str) -> bytes | memoryview | None: ...
    def store(self, key: str, parts: list[bytes | memoryview]) -> None: ...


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

    def fetch(self, key: str) -> memoryview | None:
        path = self.store_.get(key)
        # mapped, not read (worker/zero_copy.py: map_file): the BVH's arrays are views of the page cache's
        # pages (the store replaces entries by a rename, never rewrites one in place)
        return map_file(path) if path is not None else None

    def store(self, key: str, parts: list[bytes | memoryview]) -> None:
        self.store_.put_bytes(key, *parts)


def build_or_fetch(
    triangles: np.ndarray,
    spheres: np.ndarray,
    parallelograms: np.ndarray,
    share: BvhShare | None = None,
    stats: SharingStats | None = None,
    on_no_build: Callable[[], None] | None = None,
    **build_options,
) -> GeometryBuffers:
    """``build_options``: GeometryBuffers.build's ellipsoids and moving spheres; a BVH with any of
    them is built here and not shared (their lanes are not part of the prepared format yet).
    ``on_no_build()`` is called, on this thread, as soon as the share gave a blob for the key:
    no builder's working memory is coming (unless the blob fails its checks, and then it is
    built after all), so the caller may make the buffers it holds back for the build's peak
    (SceneRenderer: the triangles' device array) while the blob is checked."""
    if any(len(v) for v in build_options.values() if v is not None):
        share = None
    if share is None:
        geo = GeometryBuffers.build(triangles, spheres, parallelograms=parallelograms, **build_options)
        align_bvh(geo.bvh)
        if stats is not None:
            stats.count("built")
        return geo
    key = prepared.geometry_key(triangles, spheres, parallelograms)
    mark("BVH: geometry key made")
    fetched = _fetched(share, key, triangles, spheres, stats, on_no_build)
    if fetched is not None:
        mark("BVH: fetched blob checked")
        return GeometryBuffers.from_bvh(fetched, triangles, spheres, parallelograms)
    geo = GeometryBuffers.build(triangles, spheres, parallelograms=parallelograms)
    if stats is not None:
        stats.count("built")
    align_bvh(geo.bvh)
    # the thread's own reference to the arrays: the upload drops the BVH's (the buffers keep them)
    bvh = dataclasses.replace(geo.bvh)
    threading.Thread(
        target=_quietly,
        args=(lambda: share.store(key, prepared.to_parts(bvh)), f"storing prepared BVH {key[:12]}"),
        daemon=True,
        name=STORE_THREAD,
    ).start()
    return geo


def _fetched(
    share: BvhShare,
    key: str,
    triangles: np.ndarray,
    spheres: np.ndarray,
    stats: SharingStats | None,
    on_no_build: Callable[[], None] | None = None,
) -> BVH | None:
    """The stored BVH of this geometry, checked (its arrays views of the fetched blob), or None:
    none stored, the store unreachable, or refused (then the blob is let go before the build)."""
    data = _quietly(lambda: share.fetch(key), f"fetching prepared BVH {key[:12]}")
    if data is None:
        return None
    if on_no_build is not None:
        on_no_build()
    try:
        bvh = prepared.from_bytes(data, triangles, spheres)
    except ValueError as e:
        log.warning("prepared BVH %s refused (%s): building it here", key[:12], e)
        if stats is not None:
            stats.count("refused")
        return None
    log.info("prepared BVH %s fetched (%d bytes): no build", key[:12], len(data))
    if stats is not None:
        stats.count("fetched")
    return bvh


def align_bvh(bvh: BVH) -> None:
    """The BVH's arrays as ALIGN-aligned float32 arrays, one at a time (the builder's output is
    freed as each is copied): the upload then uses them as they are, without a copy of its own.
    The builder's freed working memory goes back to the system first (worker/heap_trim.py): the
    copies would otherwise come on top of it (a farm worker's peak on the 1.3M-triangle statue)."""
    trim_heap()
    bvh.nodes = aligned(bvh.nodes, np.float32)
    bvh.prims = aligned(bvh.prims, np.float32)


def _quietly(call, what: str):
    try:
        return call()
    except Exception as e:  # the store is an optimisation: never a reason to fail a tile
        log.warning("%s failed: %s", what, e)
        return None
