"""Building a scene's OpenCL programs while the scene is still being made resident.

A warm run builds no program from scratch (PoCL's cache), but each still costs PoCL a
preprocessing of its source and the load of its cached binaries: ~0.1-0.2 s for the path
tracer's and the film's, on the thread that makes the renderer (worker/render.py), after the
scene buffers and the BVH. Both programs are fixed once the scene is compiled: the film's by
its filter, the path tracer's by the compiled scene's defines (`scene_device.scene_options`,
`geometry.alpha_mask_options`). `prebuild` builds them into the device's program cache
(`Device.program`: once per process and text, behind a lock) on a thread of its own while the
scene buffers are made (pyopencl releases the GIL while PoCL builds), so that the integrator
and film the renderer makes next find them built. It asks for exactly what they will ask
for; a program it did not foresee is built by them as before, and an error is theirs to
report (here it is dropped).
"""

from __future__ import annotations

from service.scene import Scene
from service.startup_timeline import mark

from .device import Device
from .film import splat_program
from .geometry import alpha_mask_options
from .scene_compile import CompiledScene
from .scene_device import scene_options


def prebuild(device: Device, scene: Scene, cs: CompiledScene) -> None:
    """The film's program and, for the path tracer, the integrator's, into ``device``'s cache."""
    try:
        mark("programs: prebuild starts")
        splat_program(device, scene.film)
        mark("programs: film's built")
        if scene.integrator.type == "path":
            from .integrators.path import path_program

            # kernel_binding.scene_build_options' order: the geometry's defines, then the scene's
            path_program(device, alpha_mask_options(cs.alpha_masks) + scene_options(cs))
            mark("programs: path tracer's built")
    except Exception:  # (the renderer's own build of the program reports it)
        pass
