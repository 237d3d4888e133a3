"""OpenCL device setup: pick the platform by a setting, one context and queue per process.

PoCL compiles slowly the first time, so the binary cache must persist:
``POCL_CACHE_DIR`` is set (to the ``pocl_cache_dir`` setting) before
pyopencl is imported. Programs are built once per process and source text
(`Device.program`), never inside a per-tile loop.

PoCL finds no device at all when its cache folder cannot be made or written
("no devices found": it writes each build there): a worker whose cache folder is on a
full or read-only disk, or is a file, uses a fresh temporary folder instead, with one
warning, and renders (every program is built from source in that process). A cache file
cut short, which PoCL would take at its word (and abort the process at), is deleted first
(worker/pocl_cache_check.py).
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from service.settings import Settings, get_settings

from .cache_pruning import START_INTERVAL_SECONDS, pocl_entries, prune_in_background
from .pocl_cache_check import remove_truncated_files

log = logging.getLogger("clfarm.worker.device")
# the PoCL cache folders this process has checked for truncated files
_checked_caches: set[str] = set()
# the pocl_cache_bytes setting of the process's first device (`prune_pocl_cache`); None: not known yet
_pocl_cache_bytes: int | None = None


def _prepare_environment(settings: Settings) -> None:
    cache = os.environ.setdefault("POCL_CACHE_DIR", str(settings.pocl_cache_dir))
    try:
        os.makedirs(cache, exist_ok=True)
        with tempfile.TemporaryFile(dir=cache) as probe:  # writable, with room for a byte
            probe.write(b"x")
            probe.flush()
            os.fsync(probe.fileno())
    except OSError as e:
        fallback = tempfile.mkdtemp(prefix="clfarm-pocl-")
        log.warning("PoCL's cache folder %s cannot be used (%s); programs are built in %s, not kept", cache, e, fallback)
        os.environ["POCL_CACHE_DIR"] = fallback
        return
    if cache not in _checked_caches:  # (once a process: `import_opencl` runs before each `open_device`)
        _checked_caches.add(cache)
        global _pocl_cache_bytes
        _pocl_cache_bytes = settings.pocl_cache_bytes
        # on a thread of its own (a scan of the whole cache, tens of ms, kept off `clfarm render --in-process`'s start;
        # at most once an hour at a start, else one stat): an entry this process loads meanwhile was used within the
        # hour (PoCL touches it on each hit) and stays, and one renamed away before PoCL opens it is built again
        prune_in_background(
            Path(cache),
            pocl_entries,
            settings.pocl_cache_bytes,
            what="PoCL's cache",
            setting="pocl_cache_bytes",
            interval=START_INTERVAL_SECONDS,
        )
        remove_truncated_files(cache)


def prune_pocl_cache() -> None:
    """PoCL's cache folder (clfarm's program binaries in it too) pruned to ``pocl_cache_bytes`` on a thread of its
    own, at most once a minute (worker/cache_pruning.py): after each build from source, where PoCL may have stored
    a new program (the process's start prunes it in `_prepare_environment`)."""
    cache = os.environ.get("POCL_CACHE_DIR")
    if cache and _pocl_cache_bytes is not None:
        prune_in_background(Path(cache), pocl_entries, _pocl_cache_bytes, what="PoCL's cache", setting="pocl_cache_bytes")


if TYPE_CHECKING:
    import pyopencl as cl

    from .program_binaries import ProgramBinaries


class DeviceError(RuntimeError):
    pass


@dataclass
class Device:
    """An OpenCL context, queue and program cache on one device."""

    ctx: cl.Context
    queue: cl.CommandQueue
    device: cl.Device
    platform_name: str
    local_size: int
    _programs: dict = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    # where programs are loaded from as binaries, and stored once built from source
    # (worker/program_binaries.py); None: always from source (PoCL's own cache)
    binaries: ProgramBinaries | None = None

    @property
    def name(self) -> str:
        return self.device.name.strip()

    @property
    def compute_units(self) -> int:
        return int(self.device.max_compute_units)

    def description(self) -> str:
        return f"{self.name} ({self.compute_units} CU) on {self.platform_name}"

    def program(self, text: str, options: tuple[str, ...] = ()):
        """Build (once per process) and return the program for this source text: from its
        stored binary where ``binaries`` has one, else from source (then stored there)."""
        import pyopencl as cl

        key = (text, options)
        with self._lock:
            prog = self._programs.get(key)
            if prog is None:
                prog = self.binaries.load(self, text, options) if self.binaries is not None else None
                if prog is None:
                    try:
                        prog = cl.Program(self.ctx, text).build(options=list(options))
                    except cl.RuntimeError as e:  # build log in the message
                        raise DeviceError(f"OpenCL program failed to build: {e}") from e
                    if self.binaries is not None:
                        self.binaries.store_later(self, prog, text, options)
                    prune_pocl_cache()
                self._programs[key] = prog
            return prog

    def global_size(self, n: int) -> int:
        """n rounded up to a multiple of the local size (kernels guard the tail)."""
        ls = self.local_size
        return max(ls, (n + ls - 1) // ls * ls)


class KernelLauncher:
    """A kernel whose arguments are laid out as: fixed ones, per-launch int32s, fixed ones, outputs.

    The fixed arguments are set once (pyopencl re-sets every argument on each
    call otherwise: ~0.7 ms for the path tracer's 45); a launch sets only the
    per-launch integers (by their bytes) and the output buffers.
    """

    def __init__(self, kernel, head: list, n_varying: int, tail: list):
        self.kernel = kernel
        for i, a in enumerate(head):
            kernel.set_arg(i, a)
        self.first_varying = len(head)
        self.n_varying = n_varying
        for i, a in enumerate(tail):
            kernel.set_arg(len(head) + n_varying + i, a)
        self.first_out = len(head) + n_varying + len(tail)
        self._outs: list | None = None
        # (`_set_arg_buf`: the bytes of the int as they are, what pyopencl's own invokers call for
        # scalars of known type; `set_arg` first tries each scalar as a buffer, a sampler and so
        # on, one C++ exception each: ~11 us an argument against ~0.6. A pyopencl without it: the public call.)
        self._set_int = getattr(kernel, "_set_arg_buf", None) or kernel.set_arg

    def launch(self, device: Device, n_items: int, varying, outs: list, global_size: int = 0, local_size: int = 0) -> None:
        """Set the per-launch arguments and enqueue; global/local size 0: n_items rounded up
        to the device's local size, and that local size."""
        import numpy as np
        import pyopencl as cl

        for i, v in enumerate(varying):
            self._set_int(self.first_varying + i, np.int32(v))
        if self._outs is None or any(a is not b for a, b in zip(self._outs, outs, strict=False)):
            for i, a in enumerate(outs):
                self.kernel.set_arg(self.first_out + i, a)
            self._outs = list(outs)
        gs = (global_size or device.global_size(n_items),)
        cl.enqueue_nd_range_kernel(device.queue, self.kernel, gs, (local_size or device.local_size,))


_default: Device | None = None
_default_lock = threading.Lock()


def import_opencl(settings: Settings | None = None):
    """pyopencl, imported after ``POCL_CACHE_DIR`` is set (what `open_device` does first)."""
    _prepare_environment(settings or get_settings())
    import pyopencl as cl

    return cl


def open_device(settings: Settings | None = None) -> Device:
    settings = settings or get_settings()
    cl = import_opencl(settings)

    platforms = cl.get_platforms()
    wanted = settings.opencl_platform.lower()
    # Matched against name, version and vendor: two PoCLs share a name ("PoCL 3.1" vs "PoCL 3.0-rc2").
    matches = [p for p in platforms if wanted in f"{p.name} {p.version} {p.vendor}".lower()]
    if not matches:
        names = ", ".join(repr(f"{p.name} {p.version}") for p in platforms) or "none"
        raise DeviceError(f"no OpenCL platform matches opencl_platform={settings.opencl_platform!r} (found: {names})")
    platform = matches[0]
    devices = platform.get_devices()
    if settings.opencl_device:
        devices = [d for d in devices if settings.opencl_device.lower() in d.name.lower()]
    if not devices:
        raise DeviceError(f"platform {platform.name!r} has no device matching {settings.opencl_device!r}")
    dev = devices[0]
    ctx = cl.Context([dev])
    queue = cl.CommandQueue(ctx)
    return Device(
        ctx=ctx, queue=queue, device=dev, platform_name=f"{platform.name} {platform.version}".strip(), local_size=settings.local_size
    )


def default_device() -> Device:
    """The process-wide device (one context per worker process)."""
    global _default
    with _default_lock:
        if _default is None:
            _default = open_device()
        return _default
