"""The device of `clfarm render --in-process` opened on a thread of its own, before the scene is validated.

Opening the device (importing pyopencl, PoCL's platform and context: ~0.06 s, the GIL held) and
building the programs the last render used from their stored binaries (worker/program_binaries.py:
`ProgramBinaries.preload`: ~0.05-0.2 s in PoCL, the GIL released) came after the scene's validation
and the worker's imports, the builds waited for after the scene buffers; on
this thread (`DevicePreload`, started once the scene file is read: service/cli.py) it runs while the
main thread validates the scene, imports the worker and loads the meshes, and `device()` hands
over what it made. Errors (no OpenCL platform) are raised by `device()`, where the main thread
opened the device before, so a scene that fails validation still reports that first.

The thread is not a daemon: an interpreter that exits early (bad input) waits for PoCL's build
rather than tearing the process down under it.

The threads of the head start import nothing of clfarm's: what they use is imported here, by the
main thread, before they start. Two threads importing parts of one module graph at once can each
hold a module the other waits for; Python then hands one of them a partially initialised module
(an ImportError, seen when a thread imported worker.program_prebuild while the main thread
imported worker.render). pyopencl is imported before the thread starts too (`import_opencl`:
~0.04 s that the main thread paid after the worker's imports before): the thread then holds the
GIL only for PoCL's platform and context, and the builds let it go.
"""

from __future__ import annotations

import dataclasses
import threading

import kernels
from service.startup_timeline import mark

from .device import Device, default_device, import_opencl
from .program_binaries import ProgramBinaries

THREAD = "clfarm-device-open"


def _quiet_compiler_output() -> None:
    """Drop pyopencl's CompilerWarning ("non-empty compiler output") when this module's thread
    raises it: its builds are from the binaries of programs whose build log was shown when they
    were built from source, and it runs before the scene is validated, so a scene that fails
    validation would print it under its errors. Other threads' warnings are shown as before."""
    import warnings

    import pyopencl as cl

    shown = warnings.showwarning
    if getattr(shown, "clfarm_quiet_preload", False):
        return

    def showwarning(message, category, *args, **kwargs):
        if issubclass(category, cl.CompilerWarning) and threading.current_thread().name == THREAD:
            return
        shown(message, category, *args, **kwargs)

    showwarning.clfarm_quiet_preload = True  # type: ignore[attr-defined]
    warnings.showwarning = showwarning


class DevicePreload:
    """`default_device()` with a `ProgramBinaries` store beside PoCL's cache, made on `THREAD`."""

    def __init__(self) -> None:
        import_opencl()
        self._device: Device | None = None
        self._error: BaseException | None = None
        self._opened = threading.Event()  # set once the device is made, or its error caught
        self._thread = threading.Thread(target=self._open, name=THREAD)
        self._thread.start()

    def _open(self) -> None:
        try:
            # a copy: the process-wide device (what a test's later renders use) keeps building from source
            device = dataclasses.replace(default_device(), binaries=ProgramBinaries.beside_pocl_cache())
            self._device = device
            mark("device preload: device open")
        except BaseException as e:  # (raised to the caller of `device`)
            self._error = e
            return
        finally:
            self._opened.set()
        assert device.binaries is not None
        _quiet_compiler_output()
        device.binaries.preload(device)
        mark("device preload: programs built")

    def device(self) -> Device:
        """The device, once opened (its preloaded programs may still be building: `ProgramBinaries.load` waits)."""
        self._opened.wait()
        if self._error is not None:
            raise self._error
        assert self._device is not None
        return self._device


def warm_kernel_sources(integrator_type: str) -> None:
    """Expand the program texts that worker/program_prebuild.py asks for ahead of it
    (`kernels.source` keeps each file's expansion: ~40 ms of reading ~60 files and their includes
    for the path tracer's, the GIL held), for a scene of this integrator type: ``render
    --in-process`` runs it on a thread while the scene validates (service/cli.py), so that the
    prebuild after compile_scene only prepends the preludes and finds the programs built. It
    imports nothing (see the module's docstring)."""
    try:
        kernels.source("film/splat.cl")
        if integrator_type == "path":
            kernels.source("integrators/path.cl")
    except Exception:  # (the renderer's own build reports it)
        pass
    mark("kernel sources expanded")
