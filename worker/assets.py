"""Where a worker finds the files a scene names.

A scene given on the command line names meshes by path (``file``, relative to
the scene file's folder); a scene submitted to the farm names them by sha256
(``asset``), and a worker fetches those from the API (and caches them on
disk). `AssetSource` is what the renderer asks, whichever it is.

With ``confine`` (what ``clfarm render --in-process`` uses unless
``--allow-outside-files``), a named file must resolve (``..``, absolute paths,
symlinks) inside ``base_dir``: the CLI checks every field before rendering, and
this refuses a file swapped for a symlink in between.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path


class AssetError(RuntimeError):
    pass


class AssetSource:
    """Resolves the files a scene names (meshes, textures, volume grids) by path, relative to
    ``base_dir``, and assets by sha256 (``fetch``)."""

    def __init__(self, base_dir: str | Path | None = None, fetch: Callable[[str], bytes] | None = None, confine: bool = False):
        self.base_dir = Path(base_dir) if base_dir is not None else None
        self._fetch = fetch
        self.confine = confine

    def file_bytes(self, name: str) -> bytes:
        path = Path(name)
        if not path.is_absolute():
            if self.base_dir is None:
                raise AssetError(f"relative path {name!r} but no scene folder to resolve it against")
            path = self.base_dir / path
        if self.confine:
            folder = (self.base_dir or Path("/nonexistent")).resolve()
            if not path.resolve().is_relative_to(folder):
                raise AssetError(f"{name} is outside the scene's folder {folder}")
        try:
            return path.read_bytes()
        except OSError as e:
            raise AssetError(f"cannot read {path}: {e.strerror}") from None

    def asset_bytes(self, sha256: str) -> bytes:
        if self._fetch is None:
            raise AssetError(f"scene references asset {sha256} but no farm is connected to fetch it")
        data = self._fetch(sha256)
        if hashlib.sha256(data).hexdigest() != sha256:
            raise AssetError(f"asset {sha256}: fetched bytes do not match their hash")
        return data

    def source_bytes(self, file: str | None, asset: str | None) -> bytes:
        """The bytes of a scene item's source: its ``file`` when it names one, else its ``asset``
        (the scene contract requires exactly one of the two)."""
        if file:
            return self.file_bytes(file)
        if asset is None:
            raise AssetError("names neither a file nor an asset")
        return self.asset_bytes(asset)
