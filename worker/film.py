"""Device-side film of one tile: per-sample buffers, filtered splatting, read-back.

The integrator kernel writes each sample's radiance, film position and AOVs
into the sample buffers; kernels/film/splat.cl filters them into the tile
region's Σ f·L and Σ f, which are read back once, at the end of the tile.
Filters of margin ≤ 3 (``TABLE_MAX_MARGIN``) take the table path: every pass
adds its samples' filter-weighted values into per-tile-pixel tables
(`splat_table`), which one `splat_resolve` turns into the region's sums at
the end of the tile; larger filters gather per pass (`filter_weights`,
`splat_gather`).
Buffers are sized once per renderer for the largest tile and pass, so no
tile allocates device memory.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

import kernels
from kernels.layout.film import FILTER_CODES, SPLAT
from kernels.layout.kernel_args import SAMPLE_PARAMS
from service.protocol.tile_result import TileResult
from service.scene.film import Film, Filter, GaussianFilter, MitchellFilter, filter_margin
from service.scene.tiles import Tile

from .device import Device

if TYPE_CHECKING:
    import pyopencl as cl

TABLE_MAX_MARGIN = SPLAT["SPLAT_TABLE_MAX_MARGIN"]
TABLE_CHANNELS = SPLAT["SPLAT_CHANNELS"]

# The splat kernels' argument types (None: a buffer), in kernels/film/splat.cl's order. Given
# to pyopencl once (`set_scalar_arg_dtypes`), a call packs the scalars itself: without them
# pyopencl's `set_arg` tries each scalar as a buffer, a sampler and so on first, a C++
# exception each (~11 us a scalar: ~0.15 ms of the 13-scalar `splat_table` call, per pass).
_I, _F = np.int32, np.float32
SPLAT_TABLE_ARGS = [_I] * 8 + [_F] * 3 + [None] * 7
SPLAT_RESOLVE_ARGS = [_I] * 9 + [None] * 3
FILTER_WEIGHTS_ARGS = [_I] * 7 + [_F] * 3 + [None] * 2
SPLAT_GATHER_ARGS = [_I] * 10 + [None] * 8


def filter_params(f: Filter) -> tuple[int, float, float, float]:
    """(code, radius, p0, p1) as the film kernels take them (kernels/film/filters.cl)."""
    if isinstance(f, GaussianFilter):
        k = -0.5 / (f.sigma * f.sigma)
        return FILTER_CODES["gaussian"], f.radius, k, math.exp(k * f.radius * f.radius)
    if isinstance(f, MitchellFilter):
        return FILTER_CODES["mitchell"], f.radius, f.b, f.c
    return FILTER_CODES[f.type], f.radius, 0.0, 0.0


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
        """SAMPLE_PARAMS (kernels/layout/kernel_args.py)."""
        return SAMPLE_PARAMS.bind({"radiance": self.radiance, "film": self.film, "aov0": self.aov0, "aov1": self.aov1})


def splat_program(device: Device, film: Film):
    """The film's splat program (kernels/film/splat.cl), built once per process and filter
    footprint (`Device.program`): the table kernels are specialised to the margin and filter."""
    margin = filter_margin(film.filter)
    filter_type = filter_params(film.filter)[0]
    margin_define = f"#define SPLAT_MARGIN {margin}\n#define SPLAT_FILTER {filter_type}\n" if margin <= TABLE_MAX_MARGIN else ""
    return device.program(kernels.source("film/splat.cl", margin_define), ("-cl-mad-enable",))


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
        program = splat_program(device, film)
        self.kernel = cl.Kernel(program, "splat_gather")
        self.kernel.set_scalar_arg_dtypes(SPLAT_GATHER_ARGS)
        self.weights_kernel = cl.Kernel(program, "filter_weights")
        self.weights_kernel.set_scalar_arg_dtypes(FILTER_WEIGHTS_ARGS)
        self._weights: cl.Buffer | None = None
        self.use_table = self.margin <= TABLE_MAX_MARGIN
        if self.use_table:
            span = 2 * self.margin + 1
            self.table_floats = span * TABLE_CHANNELS * 8
            self.table = cl.Buffer(device.ctx, mf.READ_WRITE, 4 * self.table_floats * max_tile * max_tile)
            self.table_kernel = cl.Kernel(program, "splat_table")
            self.table_kernel.set_scalar_arg_dtypes(SPLAT_TABLE_ARGS)
            self.resolve_kernel = cl.Kernel(program, "splat_resolve")
            self.resolve_kernel.set_scalar_arg_dtypes(SPLAT_RESOLVE_ARGS)

    def begin(self, tile: Tile, region: Tile) -> None:
        import pyopencl as cl

        self._first_pass = True
        if self.use_table:  # the first pass writes the tables and AOV sums, the resolve the region sums
            return
        q = self.device.queue
        zero = np.zeros(1, np.float32)
        cl.enqueue_fill_buffer(q, self.sum_wl, zero, 0, 16 * region.pixels)
        cl.enqueue_fill_buffer(q, self.sum_w, zero, 0, 4 * region.pixels)
        cl.enqueue_fill_buffer(q, self.aov0, zero, 0, 16 * tile.pixels)
        cl.enqueue_fill_buffer(q, self.aov1, zero, 0, 16 * tile.pixels)

    def _weights_buffer(self, samples: SampleBuffers) -> cl.Buffer:
        import pyopencl as cl

        if self._weights is None:
            nbytes = 4 * samples.capacity * 2 * (2 * self.margin + 1)
            self._weights = cl.Buffer(self.device.ctx, cl.mem_flags.READ_WRITE, nbytes)
        return self._weights

    def splat(self, tile: Tile, region: Tile, samples: SampleBuffers, n_samples: int) -> None:
        i32, f32 = np.int32, np.float32
        q, ls = self.device.queue, (self.device.local_size,)
        if self.use_table:
            self.table_kernel(
                q,
                (self.device.global_size(tile.pixels),),
                ls,
                i32(tile.x0),
                i32(tile.y0),
                i32(tile.width),
                i32(tile.height),
                i32(n_samples),
                i32(self.margin),
                i32(0 if self._first_pass else 1),
                i32(self.filter_type),
                f32(self.filter_r),
                f32(self.filter_p0),
                f32(self.filter_p1),
                samples.radiance,
                samples.film,
                samples.aov0,
                samples.aov1,
                self.table,
                self.aov0,
                self.aov1,
            )
            self._first_pass = False
            return
        weights = self._weights_buffer(samples)
        self.weights_kernel(
            q,
            (self.device.global_size(tile.pixels * n_samples),),
            ls,
            i32(tile.x0),
            i32(tile.y0),
            i32(tile.width),
            i32(tile.height),
            i32(n_samples),
            i32(self.margin),
            i32(self.filter_type),
            f32(self.filter_r),
            f32(self.filter_p0),
            f32(self.filter_p1),
            samples.film,
            weights,
        )
        self.kernel(
            q,
            (self.device.global_size(region.pixels),),
            ls,
            i32(tile.x0),
            i32(tile.y0),
            i32(tile.width),
            i32(tile.height),
            i32(region.x0),
            i32(region.y0),
            i32(region.width),
            i32(region.height),
            i32(n_samples),
            i32(self.margin),
            samples.radiance,
            weights,
            samples.aov0,
            samples.aov1,
            self.sum_wl,
            self.sum_w,
            self.aov0,
            self.aov1,
        )

    def read(self, tile: Tile, region: Tile) -> tuple[np.ndarray, ...]:
        import pyopencl as cl

        q = self.device.queue
        if self.use_table and self._first_pass:  # no samples were splatted
            zero = np.zeros(1, np.float32)
            for buf, n in (
                (self.sum_wl, 16 * region.pixels),
                (self.sum_w, 4 * region.pixels),
                (self.aov0, 16 * tile.pixels),
                (self.aov1, 16 * tile.pixels),
            ):
                cl.enqueue_fill_buffer(q, buf, zero, 0, n)
        elif self.use_table:
            i32 = np.int32
            self.resolve_kernel(
                q,
                (self.device.global_size(region.pixels),),
                (self.device.local_size,),
                i32(tile.x0),
                i32(tile.y0),
                i32(tile.width),
                i32(tile.height),
                i32(region.x0),
                i32(region.y0),
                i32(region.width),
                i32(region.height),
                i32(self.margin),
                self.table,
                self.sum_wl,
                self.sum_w,
            )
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
            tile=tile,
            region=region,
            sum_wl=sum_wl,
            sum_w=sum_w,
            aov_sum=aov,
            aov_count=a1[..., 3].copy(),
            samples=samples,
            seconds=seconds,
        )
