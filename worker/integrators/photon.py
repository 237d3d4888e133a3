"""Host drivers of photon mapping: the photon pass and the gather pass.

`PhotonTracer.trace(pass, photon0, count)` runs kernels/integrators/photon_trace.cl
for a chunk of photons and returns the stored photons (a `PHOTON_DTYPE` array):
on the farm each chunk is a task. `PhotonGatherer` is the tile integrator: it
gathers from the photon grid of the current pass (`use_pass`), one per pass.
"""

from __future__ import annotations

import logging

import numpy as np

import kernels
from service.scene import Scene
from service.scene.integrator import PhotonIntegrator
from service.scene.tiles import Tile
from service.scene.timeline import shutter_open

from ..device import Device
from ..film import SampleBuffers
from ..photon_map import PHOTON_DTYPE, PhotonGrid, build_grid, radius_for_pass
from ..photon_time import one_time_note, pass_time
from .kernel_binding import camera_args, scene_build_options, tile_args

BUILD_OPTIONS = ("-cl-mad-enable",)
MAX_NEAREST = 64  # PHOTON_MAX_NEAREST in photon_gather.cl
log = logging.getLogger("clfarm.worker")


def scene_sphere(bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    return np.array([*center, radius], np.float32)


def default_radius(bounds: np.ndarray) -> float:
    """1/100 of the scene's bounding diagonal: a start that suits most scenes."""
    lo, hi = bounds
    return max(0.01 * float(np.linalg.norm(hi - lo)), 1e-4)


def photon_settings(scene: Scene) -> PhotonIntegrator:
    """The scene's integrator block, which photon tracing and the gather both need."""
    integ = scene.integrator
    if not isinstance(integ, PhotonIntegrator):
        raise ValueError(f"integrator: photon mapping needs the photon integrator, not {integ.type!r}")
    return integ


class PhotonTracer:
    def __init__(self, device: Device, scene: Scene, geometry_args: list, scene_args: list, bounds: np.ndarray):
        import pyopencl as cl

        self.device = device
        self.scene = scene
        self.integ = photon_settings(scene)
        note = one_time_note(shutter_open(scene), self.integ.passes)
        if note:
            log.warning("%s", note)  # once per renderer of the scene (render_frame has one per core)
        program = device.program(
            kernels.source("integrators/photon_trace.cl"), BUILD_OPTIONS + scene_build_options(geometry_args, scene_args)
        )
        self.kernel = cl.Kernel(program, "photon_trace")
        self.fixed_args = [*geometry_args, *scene_args, scene_sphere(bounds)]
        self._capacity = 0

    def _ensure(self, n: int, depth: int) -> None:
        import pyopencl as cl

        if n * depth <= self._capacity:
            return
        mf = cl.mem_flags
        self._capacity = n * depth
        self.pos = cl.Buffer(self.device.ctx, mf.READ_WRITE, 16 * n * depth)
        self.dir = cl.Buffer(self.device.ctx, mf.READ_WRITE, 16 * n * depth)
        self.power = cl.Buffer(self.device.ctx, mf.READ_WRITE, 16 * n * depth)
        self.count = cl.Buffer(self.device.ctx, mf.READ_WRITE, 4 * n)

    def trace(self, pass_index: int, photon0: int, count: int, store_direct: bool | None = None) -> np.ndarray:
        """The photons stored by photons [photon0, photon0 + count) of a pass.

        Photons are stored at their first hit too (store_direct) when the gather
        takes direct light from the photon map instead of next-event estimation.
        """
        if store_direct is None:
            store_direct = self.integ.direct_lighting == "photons"
        import pyopencl as cl

        integ = self.integ
        depth = integ.max_depth
        self._ensure(count, depth)
        self.kernel(
            self.device.queue,
            (self.device.global_size(count),),
            (self.device.local_size,),
            *self.fixed_args,
            np.uint32(integ.seed),
            np.uint32(pass_index),
            np.float32(pass_time(integ.seed, pass_index, integ.passes)),
            np.int32(photon0),
            np.int32(count),
            np.float32(1.0 / integ.photons),
            np.int32(depth),
            np.int32(integ.rr_depth),
            np.int32(int(store_direct)),
            self.pos,
            self.dir,
            self.power,
            self.count,
        )
        counts = np.empty(count, np.int32)
        pos = np.empty((count, depth, 4), np.float32)
        dirs = np.empty((count, depth, 4), np.float32)
        power = np.empty((count, depth, 4), np.float32)
        q = self.device.queue
        cl.enqueue_copy(q, counts, self.count, is_blocking=False)
        cl.enqueue_copy(q, pos, self.pos, is_blocking=False)
        cl.enqueue_copy(q, dirs, self.dir, is_blocking=False)
        cl.enqueue_copy(q, power, self.power, is_blocking=True)
        keep = np.arange(depth)[None, :] < counts[:, None]
        out = np.empty(int(keep.sum()), PHOTON_DTYPE)
        out["pos"] = pos[keep][:, :3]
        out["normal"] = pos[keep][:, 3].view(np.uint32)
        out["dir"] = dirs[keep][:, :3]
        out["power"] = power[keep][:, :3]
        return out


class PhotonGatherer:
    def __init__(self, device: Device, scene: Scene, geometry_args: list, scene_args: list, camera: dict, bounds: np.ndarray):
        import pyopencl as cl

        self.device = device
        self.scene = scene
        self.integ = photon_settings(scene)
        note = one_time_note(shutter_open(scene), self.integ.passes)
        if note:
            log.warning("%s", note)  # once per renderer of the scene (render_frame has one per core)
        program = device.program(
            kernels.source("integrators/photon_gather.cl"), BUILD_OPTIONS + scene_build_options(geometry_args, scene_args)
        )
        self.kernel = cl.Kernel(program, "photon_gather")
        film = scene.film
        self.fixed_args = [
            *geometry_args,
            *scene_args,
            *camera_args(camera, film, device.ctx),
        ]
        integ = self.integ
        self.r1 = integ.radius if integ.radius is not None else default_radius(bounds)
        self.k = min(integ.nearest, MAX_NEAREST)
        self.grids: dict[int, tuple[PhotonGrid, list]] = {}
        self.grid: PhotonGrid | None = None
        self.grid_buffers: list = []
        self.pass_index = 0

    def radius(self, pass_index: int) -> float:
        return radius_for_pass(self.r1, pass_index, self.integ.alpha)

    def load_pass(self, pass_index: int, photons: np.ndarray) -> None:
        """Build and upload the grid of one pass's photons (once per pass and renderer)."""
        import pyopencl as cl

        grid = build_grid(photons, self.radius(pass_index), k=self.k)
        mf = cl.mem_flags

        def buf(a):
            a = np.ascontiguousarray(a)
            if a.nbytes == 0:
                a = np.zeros(4, a.dtype)
            return cl.Buffer(self.device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)

        self.grids[pass_index] = (
            grid,
            [buf(grid.pos), buf(grid.dir_power), buf(grid.table)],
        )

    def use_pass(self, pass_index: int) -> None:
        self.grid, self.grid_buffers = self.grids[pass_index]
        self.pass_index = pass_index

    def launch(self, tile: Tile, sample0: int, n_samples: int, out: SampleBuffers) -> None:
        if self.grid is None:
            raise RuntimeError("photon gather before any photon pass was loaded")
        integ = self.integ
        i32 = np.int32
        n = tile.pixels * n_samples
        # Each pass draws its own camera samples: pass p takes sample indices [p spp, (p + 1) spp).
        s0 = self.pass_index * integ.spp + sample0
        self.kernel(
            self.device.queue,
            (self.device.global_size(n),),
            (self.device.local_size,),
            *self.fixed_args,
            *(i32(v) for v in tile_args(tile, s0, n_samples)),
            np.uint32(integ.seed),
            np.float32(pass_time(integ.seed, self.pass_index, integ.passes)),
            i32(integ.max_depth),
            i32(integ.direct_lighting == "nee"),
            self.grid_buffers[0],
            i32(self.grid.pos.shape[1]),
            *self.grid_buffers[1:],
            i32(self.grid.reach),
            np.uint32(self.grid.mask),
            self.grid.grid_arg,
            np.float32(self.grid.r_max),
            i32(self.k),
            *out.args,
        )
