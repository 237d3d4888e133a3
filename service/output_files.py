"""The files a render writes (``clfarm render -o OUT.exr --preview P.png``), checked before it starts.

A render can take minutes; an output it cannot write (a folder that is a file, a read-only
or pseudo file system) would otherwise be found only at its end, as a traceback, with the
image lost. `check_writable` tries each path's folder as the writers will use it (a
temporary file next to the target, then renamed: service/imaging/exr.py, preview.py) and
says which option cannot be written and why.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class OutputPathError(OSError):
    """An output path that cannot be written: its message names the option and the reason."""


def check_writable(option: str, path: Path) -> None:
    """Raise `OutputPathError` naming ``option`` (e.g. ``-o``) unless a file can be written in
    ``path``'s folder (created if missing, as the writers do) and ``path`` is not a folder."""
    folder = path.parent if str(path.parent) else Path(".")
    try:
        if path.is_dir():
            raise IsADirectoryError(21, "is a folder", str(path))
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(20, f"{folder} is not a folder", str(folder))
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputPathError(f"{option} {path}: cannot be written ({e.strerror or e})") from None
