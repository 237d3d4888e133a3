"""Adaptive sampling (``integrator.noise_threshold``): each pixel block stops when its error estimate is low.

*Blocks* are the ``BLOCK`` x ``BLOCK`` squares of the film's pixel grid
(``x // BLOCK``, ``y // BLOCK``), cut by the tile's edges: a block never
straddles two tiles, and with a ``tile_size`` that is a multiple of ``BLOCK``
the blocks, and so every stopping decision, are the same whatever the tiling
(an untiled render included).

A block is rendered as a small tile of its own, in *rounds* of consecutive
sample indices: ``h = ceil(min_spp / 2)`` samples, ``h`` more, then as many as
the estimate asks for (at most doubling), never past ``spp``. After each round
from the second on (and ``min_spp`` samples) the block's error is estimated
from the spread of the rounds' pixel values: with round r of ``n_r`` samples
giving pixel luminance ``m_r`` and their weighted mean ``M``, the per-sample
variance is ``s² = Σ n_r (m_r − M)² / (R − 1)`` (an unbiased estimate for
independent rounds), the standard error of ``M`` is ``sqrt(s² / N)``, and the
pixel's relative error is that over ``max(M, RELATIVE_FLOOR)``. The block's
error is the RMS of its pixels' relative errors; it stops once that is at
most the threshold. The next round is sized by the 1/N law: ``N (e / t)² ·
1.1`` samples in all are expected to meet the target.

With Owen-scrambled Sobol' samples the rounds are stretches of one
low-discrepancy sequence, whose union converges faster than independent
rounds would: the estimate is then conservative (the error is over-, not
under-estimated).

*Density*: a block's filter sums (Σ f·L, Σ f) are scaled to ``spp`` samples
per pixel before they join the tile's. A pixel near a block edge gathers
samples of its neighbour blocks through the filter; unscaled, a block that
took more samples would outweigh its neighbour there, and the pixel's value
(Σ f·L / Σ f) would lean towards the denser block's radiance: a visible bias
along bright edges (a light's rim next to a dark ceiling). Scaled, every block
weighs as if all took ``spp`` samples, and the image converges to the uniform
render's. The AOV sums and ``aov_count`` (each pixel's own samples) stay as
taken.

Determinism: a block's rounds depend only on its own samples, which the
counter-based RNG fixes, and each round is launched in chunks of a fixed size
(``CHUNK_ITEMS`` samples, not the worker's ``samples_per_pass``), so every
worker makes the same decisions and draws the same image. ``aov_count`` holds
each pixel's samples: the frame EXR's ``spp`` channel.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from service.protocol.tile_result import TileResult
from service.scene.integrator import PathIntegrator
from service.scene.tiles import Tile, splat_region

if TYPE_CHECKING:
    from .render import SceneRenderer

BLOCK = 8
RELATIVE_FLOOR = 0.01  # darker pixels count absolute error (below what an 8-bit display shows in the darks)
CHUNK_ITEMS = 32768  # samples per launch (render.MIN_PASS_ITEMS: every renderer's sample buffers hold them)
GROWTH_MARGIN = 1.1
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709, the film's RGB


def pixel_blocks(tile: Tile, block: int = BLOCK) -> list[Tile]:
    """The tile cut along the film's ``block`` grid, row-major (each block keeps the tile's index)."""
    out = []
    for y in range(tile.y0 - tile.y0 % block, tile.y1, block):
        for x in range(tile.x0 - tile.x0 % block, tile.x1, block):
            out.append(Tile(tile.index, max(x, tile.x0), max(y, tile.y0), min(x + block, tile.x1), min(y + block, tile.y1)))
    return out


class BlockError:
    """The running error estimate of one block from its rounds (see the module docstring)."""

    def __init__(self, shape: tuple[int, int]):
        self.s1 = np.zeros(shape)  # Σ n_r m_r
        self.s2 = np.zeros(shape)  # Σ n_r m_r²
        self.valid = np.ones(shape, bool)  # pixels whose every round had a positive filter weight
        self.samples = 0
        self.rounds = 0

    def add(self, sum_wl: np.ndarray, sum_w: np.ndarray, n: int) -> None:
        """One round of ``n`` samples per pixel: the block's own pixels' Σ f·L and Σ f."""
        ok = sum_w > 0
        m = np.where(ok, (sum_wl[..., :3].astype(np.float64) @ LUMINANCE) / np.where(ok, sum_w, 1.0), 0.0)
        self.valid &= ok
        self.s1 += n * m
        self.s2 += n * m * m
        self.samples += n
        self.rounds += 1

    def error(self) -> float:
        """RMS over the block's pixels of the relative standard error of their mean (inf before two rounds)."""
        if self.rounds < 2 or not self.valid.any():
            return math.inf if self.rounds < 2 else 0.0
        n = self.samples
        mean = self.s1 / n
        spread = np.maximum(self.s2 - n * mean * mean, 0.0)  # Σ n_r (m_r − M)²
        var_mean = spread / (self.rounds - 1) / n
        rel = np.sqrt(var_mean) / np.maximum(np.abs(mean), RELATIVE_FLOOR)
        return float(np.sqrt(np.mean(rel[self.valid] ** 2)))


def next_round(done: int, error: float, threshold: float, first: int, spp: int) -> int:
    """Samples per pixel of the next round: what the 1/N law expects to meet the target, between ``first`` and ``done``."""
    if math.isinf(error):
        want = first
    else:
        want = math.ceil(done * (error / threshold) ** 2 * GROWTH_MARGIN) - done
    return max(1, min(max(want, first), done, spp - done))


class TileSums:
    """A tile's result summed from its blocks' results (each block's region lies inside the tile's)."""

    def __init__(self, tile: Tile, region: Tile):
        self.tile, self.region = tile, region
        self.sum_wl = np.zeros((region.height, region.width, 4), np.float32)
        self.sum_w = np.zeros((region.height, region.width), np.float32)
        self.aov_sum = np.zeros((tile.height, tile.width, 7), np.float32)
        self.aov_count = np.zeros((tile.height, tile.width), np.float32)
        self.samples = 0

    def add(self, r: TileResult) -> None:
        ry, rx = r.region.y0 - self.region.y0, r.region.x0 - self.region.x0
        self.sum_wl[ry : ry + r.region.height, rx : rx + r.region.width] += r.sum_wl
        self.sum_w[ry : ry + r.region.height, rx : rx + r.region.width] += r.sum_w
        ty, tx = r.tile.y0 - self.tile.y0, r.tile.x0 - self.tile.x0
        self.aov_sum[ty : ty + r.tile.height, tx : tx + r.tile.width] += r.aov_sum
        self.aov_count[ty : ty + r.tile.height, tx : tx + r.tile.width] += r.aov_count
        self.samples += r.samples

    def at_density(self, spp: int, taken: int) -> TileResult:
        """The filter sums scaled from ``taken`` to ``spp`` samples per pixel (the AOV sums and counts as taken)."""
        scale = np.float32(spp / taken)
        return TileResult(self.tile, self.region, self.sum_wl * scale, self.sum_w * scale, self.aov_sum, self.aov_count, self.samples, 0.0)

    def result(self, seconds: float) -> TileResult:
        return TileResult(self.tile, self.region, self.sum_wl, self.sum_w, self.aov_sum, self.aov_count, self.samples, seconds)


def _render_round(renderer: SceneRenderer, block: Tile, region: Tile, first: int, n: int) -> TileResult:
    """Samples [first, first + n) of the block's pixels, in launches of CHUNK_ITEMS samples."""
    film = renderer.film
    film.begin(block, region)
    per_launch = max(1, CHUNK_ITEMS // block.pixels)
    done = 0
    while done < n:
        k = min(per_launch, n - done)
        renderer.integrator.launch(block, first + done, k, renderer.samples)
        film.splat(block, region, renderer.samples, k)
        done += k
    renderer.device.queue.finish()
    return film.result(block, region, samples=block.pixels * n, seconds=0.0)


def render_adaptive(
    renderer: SceneRenderer,
    tile: Tile,
    should_stop: Callable[[], bool] | None = None,
    on_pass: Callable[[int, int], None] | None = None,
) -> TileResult:
    """The tile, each of its blocks sampled until its error estimate meets ``integrator.noise_threshold``."""
    from .render import RenderCancelled

    t0 = time.perf_counter()
    integ = renderer.scene.integrator
    if not isinstance(integ, PathIntegrator) or integ.noise_threshold is None:
        raise ValueError("integrator.noise_threshold: adaptive sampling is a setting of the path integrator")
    threshold = float(integ.noise_threshold)
    spp, min_spp = integ.spp, min(integ.min_spp, integ.spp)
    first = max(1, math.ceil(min_spp / 2))
    film = renderer.scene.film
    sums = TileSums(tile, splat_region(tile, film))
    blocks = pixel_blocks(tile)
    for b, block in enumerate(blocks):
        region = splat_region(block, film)
        oy, ox = block.y0 - region.y0, block.x0 - region.x0
        estimate = BlockError((block.height, block.width))
        own = TileSums(block, region)
        done = 0
        n = min(first, spp)
        while n > 0:
            if should_stop is not None and should_stop():
                raise RenderCancelled(f"tile {tile.index} stopped in block {b} of {len(blocks)}")
            res = _render_round(renderer, block, region, done, n)
            own.add(res)
            inner = (slice(oy, oy + block.height), slice(ox, ox + block.width))
            estimate.add(res.sum_wl[inner], res.sum_w[inner], n)
            done += n
            error = estimate.error()
            if done >= spp or (done >= min_spp and error <= threshold):
                break
            n = next_round(done, error, threshold, first, spp)
        sums.add(own.at_density(spp, done))
        if on_pass is not None:
            on_pass(b + 1, len(blocks))
    result = sums.result(time.perf_counter() - t0)
    result.sample_range = (0, spp)  # the job's samples: each pixel took those of [0, spp) its block asked for
    return result
