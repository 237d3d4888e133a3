"""Device-side film of one tile: per-sample buffers, filtered splatting, read-back.

The integrator kernel writes each sample's radiance, film position and AOVs
into the sample buffers; `splat_gather` (kernels/film/splat.cl) filters them
into the tile region's Σ f·L and Σ f, which stay on the device across the
tile's sample passes and are read back once, at the end of the tile.
Buffers are sized once per renderer for the largest tile and pass, so no
tile allocates device memory.
"""

from __future__ import annotations

import numpy as np

import kernels
from service.protocol.tile_result import TileResult
from service.scene.film import Film, filter_margin, filter_params
from service.scene.tiles import Tile

from .device import Device


class SampleBuffers:
    """Per-sample outputs of one pass: radiance+coverage, film position, two AOV float4s."""

    def __init__(self, device: Device, capacity: int):
        import pyopencl as cl

        mf = cl.mem_flags
        self.capacity = capacity
        self.radiance = cl.Buffer(device.ctx, mf.READ_WRITE, 16 * capacity)
        self.film = cl.Buffer(device.ctx, mf.READ_WRITE, 8 * capacity)
        self.aov0 = cl.Buffer(device.ctx, mf.READ_WRITE, 16 * capacity)
        self.aov1 = cl.Buffer(device.ctx, mf.READ_WRITE, 16 * capacity)

    @property
    def args(self) -> list:
        return [self.radiance, self.film, self.aov0, self.aov1]


class TileFilm:
    def __init__(self, device: Device, film: Film, max_tile: int):
        import pyopencl as cl

        self.device = device
        self.film = film
        self.margin = filter_margin(film.filter)
        self.filter_type, self.filter_r, self.filter_p0, self.filter_p1 = filter_params(film.filter)
        region = (max_tile + 2 * self.margin) ** 2
        mf = cl.mem_flags
        self.sum_wl = cl.Buffer(device.ctx, mf.READ_WRITE, 16 * region)
        self.sum_w = cl.Buffer(device.ctx, mf.READ_WRITE, 4 * region)
        self.aov0 = cl.Buffer(device.ctx, mf.READ_WRITE, 16 * max_tile * max_tile)
        self.aov1 = cl.Buffer(device.ctx, mf.READ_WRITE, 16 * max_tile * max_tile)
        program = device.program(kernels.source("film/splat.cl"), ("-cl-mad-enable",))
        self.kernel = cl.Kernel(program, "splat_gather")
        self.weights_kernel = cl.Kernel(program, "filter_weights")
        self._weights = None

    def begin(self, tile: Tile, region: Tile) -> None:
        import pyopencl as cl

        q = self.device.queue
        zero = np.zeros(1, np.float32)
        cl.enqueue_fill_buffer(q, self.sum_wl, zero, 0, 16 * region.pixels)
        cl.enqueue_fill_buffer(q, self.sum_w, zero, 0, 4 * region.pixels)
        cl.enqueue_fill_buffer(q, self.aov0, zero, 0, 16 * tile.pixels)
        cl.enqueue_fill_buffer(q, self.aov1, zero, 0, 16 * tile.pixels)

    def _weights_buffer(self, samples: SampleBuffers):
        import pyopencl as cl

        if self._weights is None:
            nbytes = 4 * samples.capacity * 2 * (2 * self.margin + 1)
            self._weights = cl.Buffer(self.device.ctx, cl.mem_flags.READ_WRITE, nbytes)
        return self._weights

    def splat(self, tile: Tile, region: Tile, samples: SampleBuffers, n_samples: int) -> None:
        i32, f32 = np.int32, np.float32
        q, ls = self.device.queue, (self.device.local_size,)
        weights = self._weights_buffer(samples)
        self.weights_kernel(
            q, (self.device.global_size(tile.pixels * n_samples),), ls,
            i32(tile.x0), i32(tile.y0), i32(tile.width), i32(tile.height), i32(n_samples), i32(self.margin),
            i32(self.filter_type), f32(self.filter_r), f32(self.filter_p0), f32(self.filter_p1),
            samples.film, weights,
        )
        self.kernel(
            q, (self.device.global_size(region.pixels),), ls,
            i32(tile.x0), i32(tile.y0), i32(tile.width), i32(tile.height),
            i32(region.x0), i32(region.y0), i32(region.width), i32(region.height),
            i32(n_samples), i32(self.margin),
            samples.radiance, weights, samples.aov0, samples.aov1,
            self.sum_wl, self.sum_w, self.aov0, self.aov1,
        )

    def read(self, tile: Tile, region: Tile) -> tuple[np.ndarray, ...]:
        import pyopencl as cl

        q = self.device.queue
        sum_wl = np.empty((region.height, region.width, 4), np.float32)
        sum_w = np.empty((region.height, region.width), np.float32)
        a0 = np.empty((tile.height, tile.width, 4), np.float32)
        a1 = np.empty((tile.height, tile.width, 4), np.float32)
        cl.enqueue_copy(q, sum_wl, self.sum_wl, is_blocking=False)
        cl.enqueue_copy(q, sum_w, self.sum_w, is_blocking=False)
        cl.enqueue_copy(q, a0, self.aov0, is_blocking=False)
        cl.enqueue_copy(q, a1, self.aov1, is_blocking=True)
        return sum_wl, sum_w, a0, a1

    def result(self, tile: Tile, region: Tile, samples: int, seconds: float) -> TileResult:
        sum_wl, sum_w, a0, a1 = self.read(tile, region)
        aov = np.concatenate([a0, a1[..., :3]], axis=-1)
        return TileResult(
            tile=tile, region=region, sum_wl=sum_wl, sum_w=sum_w,
            aov_sum=aov, aov_count=a1[..., 3].copy(), samples=samples, seconds=seconds,
        )
