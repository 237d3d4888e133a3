"""Where an imported scene's referenced files come from, confined.

A glTF or Mitsuba file names other files by relative URI (buffers, images,
meshes, included XML). Every such name goes through `confine`: no absolute
paths, no drive letters, no ``..`` segments, no backslashes, no NUL; then a
source resolves it:

* `FolderSource` — the scene's folder on this machine (the CLI). The resolved
  path, symlinks followed, must still lie inside the folder.
* `UploadedSource` — the files a REST import names: ``{"relative/uri": sha256}``
  of uploaded assets. Only the names listed exist.

Reads are bounded (``max_bytes``), so a reference to a huge file costs nothing.
"""

from __future__ import annotations

import os
import posixpath
import stat
from collections.abc import Callable
from pathlib import Path
from urllib.parse import unquote

from .errors import ImportRefused

MAX_FILE_BYTES = 1 << 30


def confine(uri: str, where: str) -> str:
    """The normalised relative name of ``uri``, or a refusal naming ``where``."""
    if not isinstance(uri, str) or not uri:
        raise ImportRefused(f"{where}: a file reference must be a non-empty string")
    name = unquote(uri) if "%" in uri else uri
    if "\x00" in name or "\\" in name:
        raise ImportRefused(f"{where}: '{uri}' is not a plain relative path (backslash or NUL)")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":") or "://" in name or name.startswith("file:"):
        raise ImportRefused(f"{where}: '{uri}' is an absolute path or URL; only files beside the scene can be referenced")
    parts = name.split("/")
    if any(p == ".." for p in parts):
        raise ImportRefused(f"{where}: '{uri}' leaves the scene's folder ('..'); only files beside the scene can be referenced")
    norm = posixpath.normpath(name)
    if norm in (".", ""):
        raise ImportRefused(f"{where}: '{uri}' names no file")
    return norm


class FolderSource:
    """Files in the scene's folder (symlinks resolved; they must stay inside it)."""

    def __init__(self, root: Path, max_bytes: int = MAX_FILE_BYTES):
        self.root = Path(root).resolve()
        self.max_bytes = max_bytes

    def path(self, uri: str, where: str) -> Path:
        name = confine(uri, where)
        try:
            path = (self.root / name).resolve()
        except (OSError, RuntimeError) as e:  # a link loop is Python 3.11's RuntimeError: that was a traceback
            raise ImportRefused(f"{where}: '{uri}' cannot be a path here: {getattr(e, 'strerror', None) or e}") from None
        if path != self.root and self.root not in path.parents:
            raise ImportRefused(f"{where}: '{uri}' resolves (through a link) outside the scene's folder")
        return path

    def read(self, uri: str, where: str) -> bytes:
        """The file's bytes. Only a regular file is read: a FIFO (opened without blocking, then
        refused) would have hung the import, a device such as a link to ``/dev/zero`` never ends."""
        path = self.path(uri, where)
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as e:
            raise ImportRefused(f"{where}: cannot read '{uri}': {e.strerror}") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise ImportRefused(f"{where}: '{uri}' is not a regular file")
            if st.st_size > self.max_bytes:
                raise ImportRefused(f"{where}: '{uri}' is {st.st_size} bytes, more than the {self.max_bytes} a referenced file may have")
            with os.fdopen(fd, "rb", closefd=False) as f:
                return f.read()  # (read(max_bytes + 1) would allocate its 1 GiB first)
        except OSError as e:
            raise ImportRefused(f"{where}: cannot read '{uri}': {e.strerror}") from None
        finally:
            os.close(fd)

    def exists(self, uri: str, where: str) -> bool:
        path = self.path(uri, where)
        try:
            return path.is_file()
        except OSError as e:  # a name past 255 bytes (ENAMETOOLONG, which is_file() raises): that was a traceback
            raise ImportRefused(f"{where}: '{uri}' cannot be a path here: {e.strerror}") from None

    def key(self, uri: str, where: str) -> str:
        """An identity of the file (include cycles): its resolved path."""
        return str(self.path(uri, where))


class UploadedSource:
    """The uploaded files a REST import names: relative URI -> sha256 (read by ``read_asset``)."""

    def __init__(self, files: dict[str, str], read_asset: Callable[[str], bytes], max_bytes: int = MAX_FILE_BYTES):
        self.files = {}
        for uri, sha in files.items():
            self.files[confine(uri, f"import.files['{uri}']")] = sha
        self.read_asset = read_asset
        self.max_bytes = max_bytes

    def sha(self, uri: str, where: str) -> str:
        name = confine(uri, where)
        if name not in self.files:
            listed = ", ".join(sorted(self.files)) or "none"
            raise ImportRefused(f"{where}: '{uri}' is not among the import's files (listed: {listed})")
        return self.files[name]

    def read(self, uri: str, where: str) -> bytes:
        data = self.read_asset(self.sha(uri, where))
        if len(data) > self.max_bytes:
            raise ImportRefused(f"{where}: '{uri}' is {len(data)} bytes, more than the {self.max_bytes} a referenced file may have")
        return data

    def exists(self, uri: str, where: str) -> bool:
        try:
            return confine(uri, where) in self.files
        except ImportRefused:
            return False

    def key(self, uri: str, where: str) -> str:
        return confine(uri, where)


Source = FolderSource | UploadedSource
