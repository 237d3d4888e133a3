"""OpenCL program binaries kept between processes: a warm `clfarm render --in-process`
loads its programs from them instead of building them from source.

PoCL keeps its own cache of compiled programs (``POCL_CACHE_DIR``), but a build from
source still runs clang's preprocessor over the whole text to find its entry there: ~35 ms
for the film's splat program and ~80 ms for the path tracer's on this 2-core machine, on
the thread that holds the GIL (pyopencl keeps it while PoCL builds), so nothing else of the
start-up runs meanwhile. Built from the binary PoCL gave for them
(``CL_PROGRAM_BINARIES``), the same programs take ~8 and ~50 ms and run the same machine
code: the images are bit-identical (tests/test_program_binaries.py).

A binary is filed under a hash of everything that makes it: the program's text (the
includes expanded: `kernels.source`), its build options, the platform's and device's names
and versions, and this machine's CPU (model and feature flags: a binary is machine code,
and a cache folder can be shared between machines). A file holds its key and a SHA-256 of the
binary ahead of it (`_framed`): PoCL takes a truncated binary's header at its word and reads past
the end (a segmentation fault, not an error), so a file cut short by a full disk or a killed
copy, changed on disk, or filed under another key never reaches PoCL. A file that fails that
check or does not build (a changed PoCL) is deleted and the program is built from source, as
without this store; so is one whose file cannot be read.

Storing costs PoCL ~1-2 s once per program text and options (it compiles the program's
generic work-group functions for the binary), so it runs on a thread of its own
(`STORE_THREAD`), after the build from source it follows; `clfarm` waits for it before
exiting (service/cli.py), as for the prepared-BVH store. Only `clfarm render --in-process`
uses a store (service/cli.py): a farm worker builds its programs once per process anyway.

Even from its binary the path tracer's program takes PoCL ~0.1-0.2 s, and which program a scene
needs is known only once the scene is compiled (its defines), near the end of the start-up. So
the store remembers the programs a process used (`remember_used`: their keys and build options,
in the `RECENT` file), and the next process builds those from their binaries at its very start
(`preload`, on the thread that opens the device: worker/device_preload.py), while the CLI's
imports and the scene's validation run; `load` then takes the program built there (the same
key: the same text, options, device and machine). A scene that needs other programs builds them
as before; what the preload built for the previous scene is only dropped.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import threading
from concurrent.futures import Future
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

from service.atomicfile import write_atomic

if TYPE_CHECKING:
    from .device import Device

# the name of the thread that stores a program's binary (service/cli.py waits for it before exiting)
STORE_THREAD = "clfarm-program-store"
# kept beside PoCL's own cache entries (two-letter folders): `beside_pocl_cache`
FOLDER = "clfarm-programs"
# what a binary's key starts with: a format change makes earlier binaries unused
KEY_VERSION = b"clfarm-program-binary-2\0"
# what a stored file starts with, before its key (32 bytes) and its binary's SHA-256 (32 bytes)
MAGIC = b"clfarm-program\0\0"
# the programs the last process used, for the next one's `preload`: a JSON list of [key, options]
RECENT = "recent.json"
# at most this many are preloaded (a scene's film and integrator programs, and a few more)
RECENT_MAX = 8


@cache
def _machine() -> bytes:
    """This machine's CPU as a binary's key takes it: /proc/cpuinfo's model and feature flags
    of the first processor (elsewhere: what `platform` knows)."""
    try:
        with open("/proc/cpuinfo", "rb") as f:
            first = f.read(1 << 16).split(b"\n\n", 1)[0]
        return b"\n".join(line for line in first.splitlines() if line.startswith((b"model name", b"flags", b"vendor_id")))
    except OSError:
        import platform

        return f"{platform.machine()} {platform.processor()}".encode()


def _framed(key: str, binary: bytes) -> bytes:
    """The file stored for ``binary`` under ``key``: `MAGIC`, the key, the binary's SHA-256, the binary."""
    return MAGIC + bytes.fromhex(key) + hashlib.sha256(binary).digest() + binary


def _unframed(key: str, data: bytes) -> bytes | None:
    """The binary a stored file holds, or None where it is not whole, not this key's or not ours."""
    head = len(MAGIC) + 64
    if len(data) <= head or not data.startswith(MAGIC) or data[len(MAGIC) : len(MAGIC) + 32] != bytes.fromhex(key):
        return None
    binary = data[head:]
    return binary if hashlib.sha256(binary).digest() == data[len(MAGIC) + 32 : head] else None


def program_key(device: Device, text: str, options: tuple[str, ...]) -> str:
    """The hex digest a program's binary is filed under (see the module's docstring)."""
    h = hashlib.sha256(KEY_VERSION)
    dev = device.device
    for part in (device.platform_name, dev.name, dev.vendor, dev.version, dev.driver_version, "\0".join(options)):
        h.update(part.encode() + b"\0")
    h.update(_machine() + b"\0")
    h.update(text.encode())
    return h.hexdigest()


class ProgramBinaries:
    """A folder of program binaries (one file per `program_key`)."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        # what `preload` is building or built, by key, with the options it was built with: each taken once by `load`
        self._preloaded: dict[str, tuple[tuple[str, ...], Future]] = {}
        self._lock = threading.Lock()
        # the (key, options) of each program this store loaded or stored, in order (`remember_used`)
        self._used: list[tuple[str, tuple[str, ...]]] = []
        self._recent: list[tuple[str, tuple[str, ...]]] | None = None  # the RECENT file as `preload` read it

    @classmethod
    def beside_pocl_cache(cls) -> ProgramBinaries:
        """The store in PoCL's cache folder (``POCL_CACHE_DIR``, which `open_device` sets from the
        ``pocl_cache_dir`` setting): one folder to clear for both."""
        from service.settings import get_settings

        return cls(Path(os.environ.get("POCL_CACHE_DIR") or get_settings().pocl_cache_dir) / FOLDER)

    def path(self, key: str) -> Path:
        return self.folder / key

    def load(self, device: Device, text: str, options: tuple[str, ...]):
        """The program built from its stored binary, or None (none stored, or one that does not
        build: that file is deleted)."""

        key = program_key(device, text, options)
        with self._lock:
            pending = self._preloaded.pop(key, None)
        # (built with the options asked for: the RECENT file names them beside the key, which cannot be checked there)
        program = pending[1].result() if pending is not None and pending[0] == options else None
        if program is None:
            program = self._build(device, key, options)
        if program is not None:
            self._use(key, options)
        return program

    def _build(self, device: Device, key: str, options: tuple[str, ...]):
        """The program built from the binary stored under ``key``, or None (that file then deleted)."""
        import pyopencl as cl

        path = self.path(key)
        try:
            binary = _unframed(key, path.read_bytes())
        except OSError:
            return None
        try:
            if binary is None:
                raise ValueError("not a whole binary of this program")
            program = cl.Program(device.ctx, [device.device], [binary]).build(options=list(options))
            with contextlib.suppress(OSError):
                os.utime(path)  # (used: worker/cache_pruning.py, which prunes this folder with PoCL's, keeps it longest)
            return program
        except (cl.Error, RuntimeError, ValueError):
            with contextlib.suppress(OSError):
                path.unlink()
            return None

    def _use(self, key: str, options: tuple[str, ...]) -> None:
        with self._lock:
            if (key, options) not in self._used:
                self._used.append((key, options))

    def preload(self, device: Device) -> None:
        """Build the programs the last process used (the `RECENT` file), from their binaries, on
        this thread, one after another: `load` takes each (waiting for one still building). A
        missing or unreadable file preloads nothing."""
        recent = self._read_recent()
        self._recent = recent
        futures: dict[str, Future] = {}
        with self._lock:
            for key, options in recent:
                if key not in self._preloaded:
                    futures[key] = Future()
                    self._preloaded[key] = (options, futures[key])
        for key, options in recent:
            future = futures.get(key)
            if future is None or not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(self._build(device, key, options))
            except BaseException:  # (a program that does not build is built from source by its user)
                future.set_result(None)

    def _read_recent(self) -> list[tuple[str, tuple[str, ...]]]:
        try:
            items = json.loads((self.folder / RECENT).read_text())
            recent = [(str(key), tuple(str(o) for o in options)) for key, options in items]
        except (OSError, ValueError, TypeError):
            return []
        return [(key, options) for key, options in recent[:RECENT_MAX] if len(key) == 64 and all(c in "0123456789abcdef" for c in key)]

    def remember_used(self) -> None:
        """Write the programs this store loaded or stored so far as the `RECENT` file, for the next
        process's `preload` (unless they are what it already says). A failed write is ignored."""
        with self._lock:
            used = list(self._used[:RECENT_MAX])
        if not used or used == self._recent:
            return
        with contextlib.suppress(OSError):
            write_atomic(self.folder / RECENT, json.dumps([[key, list(options)] for key, options in used]).encode(), durable=False)
        self._recent = used

    def store_later(self, device: Device, program, text: str, options: tuple[str, ...]) -> threading.Thread:
        """Store ``program``'s binary on a thread of its own (`STORE_THREAD`), started and returned."""
        key = program_key(device, text, options)
        self._use(key, options)
        thread = threading.Thread(target=self._store, args=(program, key), daemon=True, name=STORE_THREAD)
        thread.start()
        return thread

    def _store(self, program, key: str) -> None:
        import pyopencl as cl

        # a store that fails (a full disk, a read-only folder, a program PoCL will not give) only
        # means the next process builds from source again
        with contextlib.suppress(cl.Error, RuntimeError, OSError, ValueError):
            binaries = program.get_info(cl.program_info.BINARIES)
            if len(binaries) == 1 and len(binaries[0]):
                write_atomic(self.path(key), _framed(key, bytes(binaries[0])), durable=False)
