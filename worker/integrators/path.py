"""Host driver of the path tracer (kernels/integrators/path.cl).

The program is built once per process; `launch` enqueues one sample pass of
a tile: ``tile.pixels × n_samples`` work-items, padded to the fixed local size.
"""

from __future__ import annotations

import numpy as np

import kernels
from service.scene import Scene
from service.scene.tiles import Tile

from ..device import Device, KernelLauncher
from ..film import SampleBuffers

SAMPLER_KIND = {"sobol": 0, "independent": 1}
BUILD_OPTIONS = ("-cl-mad-enable",)


class PathTracer:
    def __init__(self, device: Device, scene: Scene, geometry_args: list, scene_args: list, camera: dict):
        import pyopencl as cl

        self.device = device
        self.scene = scene
        program = device.program(kernels.source("integrators/path.cl"), BUILD_OPTIONS)
        self.kernel = cl.Kernel(program, "path_trace")
        integ = scene.integrator
        film = scene.film
        self.fixed_args = [
            *geometry_args,
            *scene_args,
            camera["origin"], camera["right"], camera["up"], camera["forward"],
            np.int32(film.width), np.int32(film.height),
        ]
        self.settings_args = [
            np.uint32(integ.seed),
            np.uint32(SAMPLER_KIND[getattr(integ, "sampler", "sobol")]),
            np.int32(integ.max_depth),
            np.int32(integ.rr_depth),
        ]
        self.launcher = KernelLauncher(self.kernel, self.fixed_args, 6, self.settings_args)

    def launch(self, tile: Tile, sample0: int, n_samples: int, out: SampleBuffers) -> None:
        n = tile.pixels * n_samples
        if n > out.capacity:
            raise ValueError("sample pass larger than the sample buffers")
        self.launcher.launch(
            self.device, n, (tile.x0, tile.y0, tile.width, tile.height, sample0, n_samples), out.args
        )
