"""The API's store of prepared BVHs: built once per geometry, fetched by every other worker.

A worker that builds a BVH uploads it (``PUT /v1/prepared/{key}``, worker
token) and every worker that prepares the same geometry later fetches it
(``GET``) instead of building it again (worker/bvh/prepared.py says what the
key covers and how a fetched blob is checked: the store trusts nothing and
the worker checks everything). The store is a least-recently-used cache of at
most ``prepared_cache_bytes`` in ``DATA/prepared/``: each read refreshes an
entry's time, each write evicts the least recently used entries past the cap.
Several API instances on one shared folder share it (the files are written
atomically; two evicting at once remove at worst an extra entry, which is
rebuilt when next needed).
"""

from __future__ import annotations

import os
import re
from collections.abc import AsyncIterator
from contextlib import contextmanager
from pathlib import Path

from .atomicfile import begin_unfinished, finish_unfinished, forget_unfinished, open_private, private_dir, tmp_name
from .storage import TooLarge

KEY = re.compile(r"^[0-9a-f]{64}$")


class PreparedStore:
    def __init__(self, directory: str | os.PathLike, capacity_bytes: int):
        self.dir = Path(directory)
        self.capacity = capacity_bytes

    def path(self, key: str) -> Path:
        if not KEY.match(key):
            raise ValueError("not a prepared-BVH key")
        return self.dir / key

    def get(self, key: str) -> Path | None:
        """The entry's file (its time refreshed: recently used), or None."""
        p = self.path(key)
        try:
            os.utime(p)
        except OSError:
            return None
        return p

    async def put_stream(self, key: str, chunks: AsyncIterator[bytes], max_bytes: int) -> int:
        """Store an upload under ``key`` (replacing any entry), then evict past the capacity; its size."""
        size = 0
        with self._entry(key) as f:
            async for chunk in chunks:
                size += len(chunk)
                if size > max_bytes:
                    raise TooLarge(max_bytes)
                f.write(chunk)
        return size

    def put_bytes(self, key: str, *parts: bytes | memoryview) -> None:
        """Store ``parts`` one after the other (no joined copy) under ``key`` (atomically), then
        evict past the capacity."""
        with self._entry(key) as f:
            for part in parts:
                f.write(part)

    @contextmanager
    def _entry(self, key: str):
        """A file to write the entry into: in place under ``key`` when the block ends (atomically,
        then the eviction), removed if it raises."""
        target = self.path(key)
        private_dir(self.dir)
        tmp = tmp_name(self.dir / ".upload")
        try:  # (known as unfinished while written: a process ending at once removes it, service/atomicfile.py)
            with begin_unfinished(tmp, lambda: open_private(tmp)) as f:
                yield f
            finish_unfinished(tmp, target)
        except BaseException:
            forget_unfinished(tmp)
            raise
        self.evict(keep=key)

    def evict(self, keep: str | None = None) -> list[str]:
        """Remove the least recently used entries until the rest fit the capacity; their keys."""
        entries = []
        for p in self.dir.iterdir() if self.dir.is_dir() else []:
            if KEY.match(p.name):
                try:
                    st = p.stat()
                except OSError:
                    continue
                entries.append((st.st_mtime_ns, st.st_size, p))
        total = sum(size for _, size, _ in entries)
        removed = []
        for _, size, p in sorted(entries, key=lambda e: e[0]):
            if total <= self.capacity:
                break
            if p.name == keep:
                continue
            p.unlink(missing_ok=True)
            total -= size
            removed.append(p.name)
        return removed
