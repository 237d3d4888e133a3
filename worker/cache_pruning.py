"""Size-capped pruning of the cache folders that processes share: PoCL's, the program binaries', the worker's assets.

A cache folder that nothing prunes grows with every program text, build option and asset a farm ever
saw: for months. `prune` removes its least recently used *entries* until the rest fit a cap in bytes.
What an entry is, and when it was last used, depends on the folder (`pocl_entries`, `file_entries`):

* PoCL's cache (``POCL_CACHE_DIR``): an entry is a program's folder ``<XX>/<hash>/`` (its bitcode, its
  kernels' ``.so`` files, a build log). PoCL sets the modification time of the folder's ``last_accessed``
  file each time a process builds the program from the cache, so an entry's last use is the newest
  modification time in it. Access times are not used: worker/pocl_cache_check.py reads every file's
  header at each process's start, this scan lists every folder, and a ``noatime`` mount keeps none.
  PoCL also leaves an empty ``tempfile_XXXXXX`` at the top for each process that builds (~600 in three
  hours of this project's tests): a *leftover*, removed once `IN_USE_SECONDS` old whatever the size.
* clfarm's program binaries (``POCL_CACHE_DIR/clfarm-programs/<key>``, worker/program_binaries.py) and
  the worker's asset cache (``<aa>/<sha256>``): one file each; a process that uses one refreshes its
  modification time (`touch`).

What is in use is never removed: an entry used or written within `IN_USE_SECONDS` is kept whatever the
size (a PoCL folder being written gets new files; a process that builds from an entry touches it at that
moment, loads what it needs within seconds, and keeps it in memory; a worker opens a cached asset right
after it checks or touches it). So the folder can exceed the cap by what was used within that window.
An entry is re-checked just before it goes and, for a folder, renamed away first (``.clfarm-pruned.*``,
atomically) then removed, so a process that looks for it finds it whole or not at all (it then builds or
fetches it again, as on a fresh machine). One process prunes a folder at a time (an ``flock`` on
``.clfarm-prune.lock``; the others skip), and a folder is scanned at most once per `MIN_INTERVAL_SECONDS`
after a store or a build, once per `START_INTERVAL_SECONDS` at a process's start (the modification time of
``.clfarm-pruned-at``), so pruning at every start and after every store costs one ``stat`` most of the time.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import re
import secrets
import shutil
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from .program_binaries import FOLDER

log = logging.getLogger("clfarm.worker.cache_pruning")

IN_USE_SECONDS = 3600.0
"""An entry used or written within this long is never removed (see the module's docstring)."""
MIN_INTERVAL_SECONDS = 60.0
# at a process's start (`worker/device.py`): a `clfarm render --in-process` is a process of its own each time, and a
# scan holds the GIL beside its start-up for tens of ms; an hour between them keeps that off all but one render an hour
START_INTERVAL_SECONDS = 3600.0
"""A folder is scanned at most this often (a process that finds it scanned since does nothing)."""

LOCK = ".clfarm-prune.lock"
STAMP = ".clfarm-pruned-at"
TRASH = ".clfarm-pruned."

_POCL_TOP = re.compile(r"^[A-Z]{2}$")
_POCL_TEMP = re.compile(r"^tempfile_")


@dataclass(frozen=True)
class Entry:
    path: Path
    size: int  # bytes of its files
    last_used: float  # epoch seconds: the newest modification time in it
    leftover: bool = False  # not a cache entry but what a process left behind: removed once not in use, whatever the size


def _tree(path: Path) -> Entry | None:
    """A folder's (or a file's) entry: the bytes and newest modification time of everything in it; None if it went meanwhile."""
    try:
        st = path.lstat()
    except OSError:
        return None
    if not (path.is_dir() and not path.is_symlink()):
        return Entry(path, st.st_size, st.st_mtime)
    size, newest = 0, st.st_mtime
    for root, dirs, files in os.walk(path):
        for name in dirs + files:
            try:
                s = os.lstat(os.path.join(root, name))
            except OSError:
                continue
            newest = max(newest, s.st_mtime)
            if name in files:
                size += s.st_size
    return Entry(path, size, newest)


def pocl_entries(cache: Path) -> list[Entry]:
    """The entries of PoCL's cache folder ``cache``: each program folder ``<XX>/<hash>/``, each leftover
    ``tempfile_*`` at its top, and the program binaries of `worker/program_binaries.py` in it."""
    out: list[Entry] = []
    with contextlib.suppress(OSError):
        for top in os.scandir(cache):
            if _POCL_TOP.match(top.name) and top.is_dir(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    for sub in os.scandir(top.path):
                        if sub.is_dir(follow_symlinks=False) and (e := _tree(Path(sub.path))) is not None:
                            out.append(e)
            elif _POCL_TEMP.match(top.name) and (e := _tree(Path(top.path))) is not None:
                out.append(Entry(e.path, e.size, e.last_used, leftover=True))
    out += file_entries(cache / FOLDER, re.compile(r"^[0-9a-f]{64}$"))
    return out


def file_entries(folder: Path, name: re.Pattern[str], depth: int = 0) -> list[Entry]:
    """The files of ``folder`` (``depth`` levels of subfolders down) whose name matches ``name``, as entries."""
    out: list[Entry] = []
    with contextlib.suppress(OSError):
        for item in os.scandir(folder):
            if depth and item.is_dir(follow_symlinks=False):
                out += file_entries(Path(item.path), name, depth - 1)
            elif not depth and name.match(item.name) and item.is_file(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    st = item.stat(follow_symlinks=False)
                    out.append(Entry(Path(item.path), st.st_size, st.st_mtime))
    return out


def asset_entries(cache: Path) -> list[Entry]:
    """The worker's asset cache ``<aa>/<sha256>`` as entries."""
    return file_entries(cache, re.compile(r"^[0-9a-f]{64}$"), depth=1)


def touch(path: Path) -> None:
    """Mark a cache file used now (its modification time), so `prune` keeps it longest; a failure is ignored."""
    with contextlib.suppress(OSError):
        os.utime(path)


def prune(
    folder: Path,
    entries: Callable[[Path], Iterable[Entry]],
    cap_bytes: int,
    *,
    what: str,
    setting: str,
    now: float | None = None,
    force: bool = False,
    interval: float = MIN_INTERVAL_SECONDS,
) -> list[Path]:
    """Remove ``folder``'s least recently used entries until the rest fit ``cap_bytes``; the paths removed.

    Nothing is done (an empty list) where another process prunes the folder now, or one scanned it within
    ``interval`` (`MIN_INTERVAL_SECONDS`; unless ``force``). Entries used within `IN_USE_SECONDS` of ``now`` stay.
    ``what`` and ``setting`` name the folder and its cap in the one INFO line a pruning that removed
    something logs. A folder that cannot be read or written is left as it is (a cache: never an error)."""
    given_now = now
    now = time.time() if now is None else now
    stamp = folder / STAMP
    if not force:
        with contextlib.suppress(OSError):
            if now - stamp.stat().st_mtime < interval:
                return []
    try:
        lock = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:
        return []
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return []  # another process prunes it now
        with contextlib.suppress(OSError):
            stamp.touch()
            if given_now is None:
                # ages by the folder's own clock (the stamp's time as the file system set it), not this process's: a
                # process whose clock ran an hour ahead (tests/test_clock_skew.py's worker; a cache on a file server)
                # took the temporaries other processes' PoCL was writing at that moment for hour-old leftovers and
                # removed them, and PoCL aborted those processes when it renamed them into place
                os.utime(stamp)
                now = stamp.stat().st_mtime
            else:
                os.utime(stamp, (now, now))
        _remove_trash(folder)
        found = sorted(entries(folder), key=lambda e: e.last_used)
        total = sum(e.size for e in found)
        removed: list[Path] = []
        freed = 0
        for e in [e for e in found if e.leftover] + [e for e in found if not e.leftover]:
            if total <= cap_bytes and not e.leftover:
                break
            if now - e.last_used < IN_USE_SECONDS:
                continue
            again = _tree(e.path)  # (used since the scan: kept)
            if again is None or now - again.last_used < IN_USE_SECONDS:
                continue
            if _remove(folder, e.path):
                total -= e.size
                freed += e.size
                removed.append(e.path)
        if removed:
            log.info(
                "%s %s: removed %d entries (%.1f MiB), the least recently used and leftovers, to fit %s=%d; %.1f MiB left",
                what,
                folder,
                len(removed),
                freed / 2**20,
                setting,
                cap_bytes,
                total / 2**20,
            )
        return removed
    finally:
        os.close(lock)  # (releases the flock)


def _remove(folder: Path, path: Path) -> bool:
    """Remove one entry: a folder renamed away first (whole or gone for any process that looks), then deleted."""
    try:
        if path.is_dir() and not path.is_symlink():
            trash = folder / f"{TRASH}{secrets.token_hex(6)}"
            os.rename(path, trash)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            path.unlink()
        return True
    except OSError:
        return False


def _remove_trash(folder: Path) -> None:
    """Finish removals cut short (a process killed mid-way)."""
    with contextlib.suppress(OSError):
        for item in os.scandir(folder):
            if item.name.startswith(TRASH):
                shutil.rmtree(item.path, ignore_errors=True)


def prune_in_background(
    folder: Path,
    entries: Callable[[Path], Iterable[Entry]],
    cap_bytes: int,
    *,
    what: str,
    setting: str,
    interval: float = MIN_INTERVAL_SECONDS,
) -> None:
    """`prune` on a daemon thread of its own (it never delays a start or a render; a process that exits
    mid-way leaves a renamed folder that the next pruning removes)."""

    def run() -> None:
        try:
            prune(folder, entries, cap_bytes, what=what, setting=setting, interval=interval)
        except Exception:  # a cache's pruning is never a reason for a process to fail
            log.warning("pruning %s %s failed", what, folder, exc_info=True)

    threading.Thread(target=run, name="clfarm-cache-prune", daemon=True).start()
