"""Filter reconstruction of a frame from its tiles.

Each tile result carries Σ f·L and Σ f over its region (tile + filter margin);
overlapping regions simply add, so the assembled sums equal those of an
untiled render up to float summation order, and the pixel value is the
filter-weighted average ``I = Σ f·L / Σ f`` (pbrt-v4 §8.8). Where Σ f ≤ 0 (no sample reached the pixel, or the
negative lobes of a Mitchell filter cancelled it) the pixel is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..protocol.tile_result import TileResult
from ..scene.film import Film
from ..scene.tiles import Tile


@dataclass
class Image:
    """A reconstructed frame over the film window (x0, y0)-(x1, y1)."""

    rgba: np.ndarray  # (h, w, 4) float32
    depth: np.ndarray  # (h, w) float32, first-hit distance along the ray (0 where none)
    normal: np.ndarray  # (h, w, 3) float32, first-hit shading normal (world space)
    albedo: np.ndarray  # (h, w, 3) float32, first-hit reflectance
    x0: int
    y0: int
    full_width: int
    full_height: int
    coverage: np.ndarray  # (h, w) bool: pixels that some finished tile reached
    spp: np.ndarray | None = None  # (h, w) float32: samples each pixel took (adaptive sampling varies it)


class FilmAccumulator:
    """Adds tile results into whole-window sums; `image()` divides them out."""

    def __init__(self, film: Film):
        self.film = film
        self.x0, self.y0, x1, y1 = film.window()
        self.w, self.h = x1 - self.x0, y1 - self.y0
        self.sum_wl = np.zeros((self.h, self.w, 4), np.float64)
        self.sum_w = np.zeros((self.h, self.w), np.float64)
        self.aov_sum = np.zeros((self.h, self.w, 7), np.float64)
        self.aov_count = np.zeros((self.h, self.w), np.float64)
        self.tiles_added: set[int] = set()
        self.light_sum: np.ndarray | None = None  # bdpt light images (service.imaging.light_image), summed

    def add(self, r: TileResult) -> None:
        if r.tile.index in self.tiles_added:
            return  # at-least-once delivery: a tile counts once
        ry, rx = r.region.y0 - self.y0, r.region.x0 - self.x0
        if rx < 0 or ry < 0 or rx + r.region.width > self.w or ry + r.region.height > self.h:
            raise ValueError(f"tile {r.tile.index}: region lies outside the film window")
        if r.light is not None:
            r.light.check((self.x0, self.y0, self.x0 + self.w, self.y0 + self.h))
        self.sum_wl[ry : ry + r.region.height, rx : rx + r.region.width] += r.sum_wl
        self.sum_w[ry : ry + r.region.height, rx : rx + r.region.width] += r.sum_w
        ty, tx = r.tile.y0 - self.y0, r.tile.x0 - self.x0
        self.aov_sum[ty : ty + r.tile.height, tx : tx + r.tile.width] += r.aov_sum
        self.aov_count[ty : ty + r.tile.height, tx : tx + r.tile.width] += r.aov_count
        if r.light is not None and r.light.width > 0:
            if self.light_sum is None:
                self.light_sum = np.zeros((self.h, self.w, 3), np.float64)
            ly, lx = r.light.y0 - self.y0, r.light.x0 - self.x0
            self.light_sum[ly : ly + r.light.height, lx : lx + r.light.width] += r.light.rgb
        self.tiles_added.add(r.tile.index)

    def add_base(self, r: TileResult) -> None:
        """Stored sums of the whole window (`as_result`, e.g. a refined job's earlier samples): added as they are."""
        if (r.region.x0, r.region.y0, r.region.width, r.region.height) != (self.x0, self.y0, self.w, self.h) or r.tile != r.region:
            raise ValueError("film sums: they do not cover the film window")
        self.sum_wl += r.sum_wl
        self.sum_w += r.sum_w
        self.aov_sum += r.aov_sum
        self.aov_count += r.aov_count

    def as_result(self, sample_range: tuple[int, int] | None = None) -> TileResult:
        """The sums so far as one result over the whole window (float32), to store and `add_base` later."""
        window = Tile(0, self.x0, self.y0, self.x0 + self.w, self.y0 + self.h)
        f32 = np.float32
        return TileResult(
            window,
            window,
            self.sum_wl.astype(f32),
            self.sum_w.astype(f32),
            self.aov_sum.astype(f32),
            self.aov_count.astype(f32),
            sample_range=sample_range,
        )

    def image(self) -> Image:
        """The frame: its sums divided out a band of rows at a time (`BAND_PIXELS`) into the float32
        arrays it returns, so the float64 work (the rgba and AOV quotients: ~90 bytes a pixel of a
        whole frame beside the sums, at max_pixels ~6 GiB) exists for one band only; each pixel's
        value is what the whole-frame division gave."""
        h, w = self.h, self.w
        rgba = np.empty((h, w, 4), np.float32)
        depth = np.empty((h, w), np.float32)
        normal = np.empty((h, w, 3), np.float32)
        albedo = np.empty((h, w, 3), np.float32)
        ok = self.sum_w > 0.0
        step = max(1, BAND_PIXELS // max(1, w))
        for y0 in range(0, h, step):
            rows = slice(y0, y0 + step)
            sum_wl, band_ok = self.sum_wl[rows], ok[rows]
            c = np.divide(sum_wl, self.sum_w[rows][..., None], out=np.zeros_like(sum_wl), where=band_ok[..., None])
            if self.light_sum is not None:
                c[..., :3] += self.light_sum[rows]
            rgba[rows] = c
            aov_sum, count = self.aov_sum[rows], self.aov_count[rows]
            aov = np.divide(aov_sum, count[..., None], out=np.zeros_like(aov_sum), where=(count > 0)[..., None]).astype(np.float32)
            n = aov[..., 1:4]
            length = np.linalg.norm(n, axis=-1, keepdims=True)
            normal[rows] = np.where(length > 1e-8, n / np.maximum(length, 1e-8), 0.0)
            depth[rows] = aov[..., 0]
            albedo[rows] = aov[..., 4:7]
        return Image(
            rgba=rgba,
            depth=depth,
            normal=normal,
            albedo=albedo,
            x0=self.x0,
            y0=self.y0,
            full_width=self.film.width,
            full_height=self.film.height,
            coverage=ok,
            spp=self.aov_count.astype(np.float32),
        )


BAND_PIXELS = 1 << 18
"""Pixels `FilmAccumulator.image` divides out at once (their float64 temporaries: ~200 bytes a pixel)."""
