"""Host driver of bidirectional path tracing (kernels/integrators/bdpt.cl).

`launch` enqueues one sample pass of a tile: one work-item per camera sample,
each with its own light subpath. The camera strategies (t >= 2) write the
sample buffers that the film filters like every integrator's; the light-tracing
strategies (t = 1) write up to ``max_depth`` splats per sample, which
`collect` reads back after the pass and adds, in sample order, into the tile's
`LightFilm` (service.imaging.light_image): a deterministic light image per tile,
which `light_image` hands to the tile result.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

import kernels
from service.imaging.light_image import LightFilm, LightImage
from service.scene import Scene
from service.scene.integrator import BdptIntegrator
from service.scene.tiles import Tile

from ..device import Device
from ..film import SampleBuffers
from .kernel_binding import camera_args, scene_build_options, tile_args

if TYPE_CHECKING:
    from ..geometry import GeometryArgs

BUILD_OPTIONS = ("-cl-mad-enable",)
MOTION = "-DSCENE_MOTION"
"""The one scene define bdpt takes (kernel_binding.scene_build_options): where a shape or an emitter moves over an
open shutter, its subpaths at the sample's time (kernels/integrators/bdpt.cl); bdpt reads no maps."""


class BidirectionalTracer:
    def __init__(self, device: Device, scene: Scene, geometry_args: GeometryArgs, scene_args: list, camera: dict):
        import pyopencl as cl

        integ = scene.integrator
        if not isinstance(integ, BdptIntegrator):
            raise ValueError(f"integrator: the bidirectional tracer renders bdpt scenes, not {integ.type}")
        self.device = device
        self.scene = scene
        self.integ = integ
        self.max_depth = integ.max_depth
        motion = tuple(o for o in scene_build_options(geometry_args, scene_args) if o == MOTION)
        source = kernels.source("integrators/bdpt.cl", f"#define BDPT_MAX_DEPTH {self.max_depth}\n")
        program = device.program(source, BUILD_OPTIONS + motion)
        self.kernel = cl.Kernel(program, "bdpt_trace")
        self.fixed_args = [*geometry_args, *scene_args, *camera_args(camera, scene.film, device.ctx)]
        s, t = integ.strategy if integ.strategy is not None else (-1, -1)
        self.settings_args = [np.uint32(integ.seed), np.int32(self.max_depth), np.int32(s), np.int32(t)]
        self.light_film = LightFilm(scene.film)
        self._splat_capacity = 0
        self._splat: cl.Buffer | None = None
        self._splat_film: cl.Buffer | None = None
        self._pending = 0

    def _splat_buffers(self, n: int) -> None:
        import pyopencl as cl

        if n <= self._splat_capacity:
            return
        mf = cl.mem_flags
        slots = n * self.max_depth
        self._splat = cl.Buffer(self.device.ctx, mf.READ_WRITE, 16 * slots)
        self._splat_film = cl.Buffer(self.device.ctx, mf.READ_WRITE, 8 * slots)
        self._splat_capacity = n

    def begin_tile(self) -> None:
        """Start a tile's light image."""
        self.light_film.clear()
        self._pending = 0

    def launch(self, tile: Tile, sample0: int, n_samples: int, out: SampleBuffers) -> None:
        n = tile.pixels * n_samples
        if n > out.capacity:
            raise ValueError("sample pass larger than the sample buffers")
        self._splat_buffers(n)
        self.kernel(
            self.device.queue,
            (self.device.global_size(n),),
            (self.device.local_size,),
            *self.fixed_args,
            *(np.int32(v) for v in tile_args(tile, sample0, n_samples)),
            *self.settings_args,
            *out.args,
            self._splat,
            self._splat_film,
        )
        self._pending = n

    def collect(self) -> None:
        """Add the splats of the last pass into the tile's light image (after the pass ran)."""
        import pyopencl as cl

        n = self._pending * self.max_depth
        self._pending = 0
        if n == 0 or self._splat is None or self._splat_film is None:
            return
        rgbw = np.empty((n, 4), np.float32)
        xy = np.empty((n, 2), np.float32)
        cl.enqueue_copy(self.device.queue, rgbw, self._splat, is_blocking=False)
        cl.enqueue_copy(self.device.queue, xy, self._splat_film, is_blocking=True)
        keep = rgbw[:, 3] > 0.0
        self.light_film.add(xy[keep], rgbw[keep, :3])

    def light_image(self, spp: int) -> LightImage:
        """The tile's light image: the splats' sums over the samples per pixel. With a crop
        only the window's pixels trace light paths, so each counts for W·H / (window pixels)."""
        film = self.scene.film
        x0, y0, x1, y1 = film.window()
        return self.light_film.image(film.width * film.height / ((x1 - x0) * (y1 - y0)) / spp)
