"""Writing a file atomically and privately: the one way the farm writes the files it keeps.

`write_atomic` (bytes) and `atomic_path` (for writers that want a path, such as
OpenImageIO's) write to a temporary file in the target's folder and rename it
over the target, so a reader (or a crash) never sees half a file and a file
written twice (at-least-once delivery) is replaced whole. The temporary files
being written are known (`abandon_unfinished` removes them): a process that must
end at once (Ctrl-C while `clfarm render` waits for its stores) leaves none behind. The file is 0600 and
every folder they create is 0700 (`private_dir`), whatever the umask: the
storage directory, the private Redis's folder, the logs and a worker's asset
cache hold scenes, images and the queue, which are only the farm's to read.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

FILE_MODE = 0o600
DIR_MODE = 0o700


class FolderGone(FileNotFoundError):
    """A folder was to be made in a folder of `protect_children` (a deleted job's, say): only its owner makes those."""


_protected: set[str] = set()


def protect_children(folder: str | os.PathLike) -> None:
    """From now on, in this process, `private_dir` makes no folder directly inside ``folder`` (it raises `FolderGone`):
    those are made by `make_child` alone. The storage's ``jobs/``: a job's folder is made by its submit, so a write
    into a deleted job's folder that was on its way (a tile upload, an assembly) fails instead of making it again,
    which left the folder behind for good."""
    _protected.add(os.path.abspath(folder))


def make_child(folder: str | os.PathLike, name: str) -> Path:
    """``folder/name`` as a 0700 folder (``folder`` must exist; one that exists is left as it is)."""
    path = Path(folder) / name
    with contextlib.suppress(FileExistsError):
        path.mkdir(mode=DIR_MODE)
        os.chmod(path, DIR_MODE)
    return path


def private_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` and any missing parents as 0700 folders (``Path.mkdir(mode=...)`` would apply
    the mode to the last one only, and through the umask). Folders that exist are left as they are:
    a user's own folder is theirs; the farm's own roots are made 0700 by `make_private`. A folder that
    would go directly inside a `protect_children` folder is not made: `FolderGone`."""
    path = Path(path)
    missing = []
    p = path
    while not p.exists() and p != p.parent:
        if _protected and os.path.abspath(p.parent) in _protected:
            raise FolderGone(errno.ENOENT, "no such folder (its job was deleted?)", str(p))
        missing.append(p)
        p = p.parent
    for folder in reversed(missing):
        with contextlib.suppress(FileExistsError):  # another process made it meanwhile
            folder.mkdir(mode=DIR_MODE)
        os.chmod(folder, DIR_MODE)
    return path


def make_private(root: str | os.PathLike) -> Path:
    """The farm's own folder (storage, logs, Redis, asset cache): created or made 0700."""
    root = private_dir(root)
    if (root.stat().st_mode & 0o777) != DIR_MODE:
        os.chmod(root, DIR_MODE)
    return root


def open_private(path: str | os.PathLike, append: bool = False):
    """Open ``path`` for binary writing as a 0600 file (an existing one is made 0600)."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
    fd = os.open(path, flags, FILE_MODE)
    os.fchmod(fd, FILE_MODE)
    return os.fdopen(fd, "ab" if append else "wb")


def _tmp_name(target: Path, suffix: str = "") -> Path:
    return target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{suffix}")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str = "", durable: bool = False) -> Iterator[Path]:
    """A temporary path beside ``target`` to write; renamed over ``target`` (0600) when the block succeeds.

    ``suffix`` ends the temporary name (writers that choose the format by extension need it);
    ``durable`` fsyncs the file before the rename.
    """
    target = Path(target)
    private_dir(target.parent)
    tmp = _tmp_name(target, suffix)
    try:
        yield begin_unfinished(tmp, lambda: tmp)  # (the caller's writer creates it)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fchmod(fd, FILE_MODE)
            if durable:
                os.fsync(fd)
        finally:
            os.close(fd)
        finish_unfinished(tmp, target)
    except BaseException:
        forget_unfinished(tmp)
        raise


def write_atomic(target: str | os.PathLike, data: bytes, durable: bool = True) -> None:
    """Write ``data`` to ``target`` atomically (temporary file + rename), 0600; ``durable`` fsyncs before the rename."""
    target = Path(target)
    private_dir(target.parent)
    tmp = _tmp_name(target)
    try:
        # Plain descriptor calls, no file object: this runs for every uploaded tile.
        fd = begin_unfinished(tmp, lambda: os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE))
        try:
            os.fchmod(fd, FILE_MODE)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            if durable:
                os.fsync(fd)
        finally:
            os.close(fd)
        finish_unfinished(tmp, target)
    except BaseException:
        forget_unfinished(tmp)
        raise


def write_new(target: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``target`` under its own name where no file of that name exists yet, else as
    `write_atomic` does (not durable): 0600 either way, and a file written twice is replaced whole.

    Creating the final name saves the temporary name and the rename (half the CPU of a small
    file's write here), at a price: a writer killed mid-write leaves a torn file under the final
    name, which the next write of it replaces whole. Only for files whose readers learn elsewhere
    that one is complete (a tile is read once Redis marks it done, which follows its write); a
    file read because it exists needs `write_atomic`."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
    try:
        try:
            fd = os.open(target, flags, FILE_MODE)
        except FileNotFoundError:  # the folder's first file (its existence is not looked up for every one)
            private_dir(Path(target).parent)
            fd = os.open(target, flags, FILE_MODE)
    except FileExistsError:  # a repeat (or a torn one): replaced whole
        write_atomic(target, data, durable=False)
        return
    try:
        os.fchmod(fd, FILE_MODE)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
    finally:
        os.close(fd)


T = TypeVar("T")


class ProcessEnding(OSError):
    """A file was to be started or put in place after `abandon_unfinished`: the process is ending."""


_unfinished_lock = threading.Lock()
_unfinished: set[Path] = set()
_abandoned = False


def begin_unfinished(tmp: Path, create: Callable[[], T]) -> T:
    """``create()`` (which creates the temporary file ``tmp``), with ``tmp`` then known as unfinished."""
    with _unfinished_lock:
        if _abandoned:
            raise ProcessEnding(f"{tmp.name}: the process is ending")
        made = create()
        _unfinished.add(tmp)
    return made


def finish_unfinished(tmp: Path, target: Path) -> None:
    """Rename the unfinished ``tmp`` over ``target``: no longer unfinished."""
    with _unfinished_lock:
        if _abandoned:
            raise ProcessEnding(f"{target.name}: the process is ending")
        os.replace(tmp, target)
        _unfinished.discard(tmp)


def forget_unfinished(tmp: Path) -> None:
    """``tmp`` removed (its writer failed) and no longer unfinished."""
    with _unfinished_lock:
        _unfinished.discard(tmp)
    tmp.unlink(missing_ok=True)


def abandon_unfinished() -> list[Path]:
    """Remove every temporary file being written in this process and refuse to start or rename any
    other (`ProcessEnding`): called by a process about to end without waiting for its writers. The
    lock makes it whole: a writer renames before it (its file is complete) or never. The removed paths."""
    global _abandoned
    with _unfinished_lock:
        _abandoned = True
        removed = sorted(_unfinished)
        for tmp in removed:
            tmp.unlink(missing_ok=True)
        _unfinished.clear()
    return removed


_TMP_NAME = re.compile(r"^\..+\.\d+\.[0-9a-f]{8}\.tmp(\.[a-z]+)?$")
"""The names `_tmp_name` makes."""


def remove_abandoned(folder: str | os.PathLike, idle_seconds: float, now: float | None = None) -> list[Path]:
    """Remove the temporary files (`tmp_name`'s) in ``folder`` that nothing has written for ``idle_seconds``:
    those of a process killed mid-write (kill -9, a crash, a power cut), which nothing else removes (an
    upload's, a prepared BVH's: the disk filled up with them, one per upload cut short). Their age is read
    as `idle_files` reads it."""
    removed = []
    for path in idle_files(folder, idle_seconds, _TMP_NAME, now):
        try:
            path.unlink()
            removed.append(path)
        except OSError:  # renamed into place or removed meanwhile
            continue
    return removed


def filesystem_now(folder: str | os.PathLike) -> float:
    """The time now by the clock of the filesystem that holds ``folder`` (the mtime of a file made there); OSError
    when none can be made there."""
    probe = Path(folder) / f".probe.{os.getpid()}.{secrets.token_hex(4)}"
    with open_private(probe):
        pass
    try:
        return probe.stat().st_mtime
    finally:
        probe.unlink(missing_ok=True)


def idle_files(folder: str | os.PathLike, idle_seconds: float, name: re.Pattern[str], now: float | None = None) -> list[Path]:
    """The files of ``folder`` whose names match ``name`` and that nothing has written for ``idle_seconds``. The
    files' age is measured against the mtime of a file made there now, by the filesystem's clock, not this
    machine's: a process whose clock is off (or another host's, on shared storage) never takes a live file for idle.
    ``now``: that time, read already (`filesystem_now`) for a walk over many folders of one filesystem."""
    folder = Path(folder)
    try:
        if now is None:
            now = filesystem_now(folder)
        names = [p for p in folder.iterdir() if name.match(p.name)]
    except OSError:  # no such folder yet, or not writable: nothing of ours there
        return []
    idle = []
    for path in names:
        try:
            if now - path.stat().st_mtime > idle_seconds:
                idle.append(path)
        except OSError:  # removed meanwhile
            continue
    return idle


def tmp_name(target: str | os.PathLike) -> Path:
    """A fresh temporary name beside ``target`` (for writers that stream into it, then rename)."""
    return _tmp_name(Path(target))
