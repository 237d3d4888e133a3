"""The light image of a task: what bidirectional path tracing's light tracing (the
t = 1 strategies) adds to the film, wherever on it the light paths land.

A bdpt tile's camera samples are filtered into the tile's region like every
integrator's; its light paths (one per camera sample, keyed by the same pixel
and sample index, so a tile's light image is a function of the tile alone) splat
anywhere. Each splat is spread over the pixels whose centres lie within the
film filter's radius with the *normalised* filter ``f / ∫∫f`` (an estimate of
the same filtered pixel value the camera samples make), and the whole image is
divided by the samples per pixel (Veach's light tracing estimator: N = W·H·spp
light paths, pixel importance W·H·We·filter). The assembled frame is then
``Σ f·L / Σ f + Σ_tasks light image``.

On the wire a light image is a second subimage of the tile's EXR (see
`service.protocol.tile_result`): R G B over the bounding box of its nonzero
pixels, zip-compressed. Since it belongs to its tile result, the accumulator
counts it exactly when it counts the tile: once, whatever the retries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scene.film import BoxFilter, Film, GaussianFilter, LanczosFilter, MitchellFilter, TentFilter

CHANNELS = ("R", "G", "B")


@dataclass
class LightImage:
    """Light-tracing radiance over a window of the film (already divided by spp)."""

    x0: int  # film coordinates of rgb[0, 0]
    y0: int
    rgb: np.ndarray  # (h, w, 3) float32

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    def check(self, window: tuple[int, int, int, int]) -> None:
        """ValueError naming the problem unless finite and inside the film window (x0, y0, x1, y1)."""
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3:
            raise ValueError("light image: must have channels R G B")
        if not np.isfinite(self.rgb).all():
            raise ValueError("light image: non-finite values (NaN or infinity)")
        x0, y0, x1, y1 = window
        if self.x0 < x0 or self.y0 < y0 or self.x0 + self.width > x1 or self.y0 + self.height > y1:
            raise ValueError(f"light image: window {self.x0},{self.y0} {self.width}x{self.height} lies outside the film window {window}")


def filter1(f, x: np.ndarray) -> np.ndarray:
    """One axis of the film filter (kernels/film/filters.cl: filter1), in numpy."""
    r = f.radius
    if isinstance(f, BoxFilter):
        v = np.ones_like(x)
    elif isinstance(f, TentFilter):
        v = np.maximum(0.0, 1.0 - np.abs(x) / r)
    elif isinstance(f, GaussianFilter):
        k = -0.5 / (f.sigma * f.sigma)
        v = np.maximum(0.0, np.exp(k * x * x) - math.exp(k * r * r))
    elif isinstance(f, MitchellFilter):
        a = np.abs(2.0 * x / r)
        b, c = f.b, f.c
        near = ((12 - 9 * b - 6 * c) * a**3 + (-18 + 12 * b + 6 * c) * a**2 + (6 - 2 * b)) / 6.0
        far = ((-b - 6 * c) * a**3 + (6 * b + 30 * c) * a**2 + (-12 * b - 48 * c) * a + (8 * b + 24 * c)) / 6.0
        v = np.where(a < 1.0, near, np.where(a < 2.0, far, 0.0))
    elif isinstance(f, LanczosFilter):
        v = np.sinc(x) * np.sinc(x / r)  # numpy's sinc is sin(πt)/(πt)
    else:
        raise ValueError(f"film.filter: unknown filter {f!r}")
    return np.where((x < -r) | (x >= r), 0.0, v)


def filter1_integral(f) -> float:
    """∫ f1 over its support (midpoint rule, 1e-6 relative)."""
    n = 1 << 16
    x = (np.arange(n) + 0.5) / n * 2.0 * f.radius - f.radius
    return float(filter1(f, x).sum() * 2.0 * f.radius / n)


class LightFilm:
    """Adds light-tracing splats (film position, rgb) into a window of the film."""

    def __init__(self, film: Film):
        self.filter = film.filter
        self.x0, self.y0, x1, y1 = film.window()
        self.w, self.h = x1 - self.x0, y1 - self.y0
        self.norm = 1.0 / filter1_integral(self.filter) ** 2
        self.reach = int(math.ceil(self.filter.radius))
        self.sum = np.zeros((self.h, self.w, 3), np.float64)

    def clear(self) -> None:
        self.sum[:] = 0.0

    def add(self, film_xy: np.ndarray, rgb: np.ndarray) -> None:
        """Splat each (x, y) (pixels) with its rgb, in order (a deterministic sum)."""
        if len(film_xy) == 0:
            return
        fx, fy = film_xy[:, 0].astype(np.float64), film_xy[:, 1].astype(np.float64)
        px, py = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        value = rgb.astype(np.float64) * self.norm
        # The filter is separable: one row of weights per axis and splat, then their outer product.
        offsets = np.arange(-self.reach, self.reach + 1)
        xs, ys = px[:, None] + offsets, py[:, None] + offsets  # (n, k) pixel columns and rows
        wx = filter1(self.filter, xs + 0.5 - fx[:, None]) * ((xs >= self.x0) & (xs < self.x0 + self.w))
        wy = filter1(self.filter, ys + 0.5 - fy[:, None]) * ((ys >= self.y0) & (ys < self.y0 + self.h))
        w2 = (wy[:, :, None] * wx[:, None, :]).reshape(len(fx), -1)
        idx = ((ys[:, :, None] - self.y0) * self.w + (xs[:, None, :] - self.x0)).reshape(len(fx), -1)
        keep = w2 != 0.0
        idx, w2 = idx[keep], w2[keep]
        src = np.nonzero(keep)[0]
        flat = self.sum.reshape(-1, 3)
        for c in range(3):  # bincount sums in input order: the same bits wherever it runs
            flat[:, c] += np.bincount(idx, weights=value[src, c] * w2, minlength=self.w * self.h)

    def image(self, scale: float) -> LightImage:
        """The sums times ``scale`` (1 / spp), cut to the bounding box of their nonzero pixels."""
        nz = np.nonzero(np.any(self.sum != 0.0, axis=2))
        if len(nz[0]) == 0:
            return LightImage(self.x0, self.y0, np.zeros((0, 0, 3), np.float32))
        ya, yb, xa, xb = nz[0].min(), nz[0].max() + 1, nz[1].min(), nz[1].max() + 1
        rgb = (self.sum[ya:yb, xa:xb] * scale).astype(np.float32)
        return LightImage(self.x0 + int(xa), self.y0 + int(ya), rgb)


def light_spec(light: LightImage, full_width: int, full_height: int):
    """The OpenImageIO spec of a light image's EXR subimage."""
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(max(light.width, 1), max(light.height, 1), len(CHANNELS), oiio.FLOAT)
    spec.channelnames = CHANNELS
    spec.x, spec.y = light.x0, light.y0
    spec.full_x, spec.full_y, spec.full_width, spec.full_height = 0, 0, full_width, full_height
    spec.attribute("compression", "zip")
    spec.attribute("clfarm:light_image", 1)
    spec.attribute("clfarm:light_empty", int(light.width == 0 or light.height == 0))
    return spec


def light_pixels(light: LightImage) -> np.ndarray:
    if light.width == 0 or light.height == 0:
        return np.zeros((1, 1, 3), np.float32)
    return np.ascontiguousarray(light.rgb, np.float32)


def read_light_subimage(inp, window: tuple[int, int, int, int] | None = None) -> LightImage | None:
    """The light image of an open EXR (OpenImageIO ImageInput), or None if it has none. With ``window``
    (the film window x0, y0, x1, y1), a data window outside it is refused from the header, undecoded
    (`LightImage.check` compared it after reading: a compressed part of zeros can claim gigabytes)."""
    import OpenImageIO as oiio

    if not inp.seek_subimage(1, 0):
        return None
    spec = inp.spec()
    if not spec.getattribute("clfarm:light_image"):
        return None
    names = list(spec.channelnames)
    missing = [c for c in CHANNELS if c not in names]
    if missing:
        raise ValueError(f"light image: lacks channels {missing}")
    if window is not None and not spec.getattribute("clfarm:light_empty"):
        x0, y0, x1, y1 = window
        if spec.x < x0 or spec.y < y0 or spec.x + spec.width > x1 or spec.y + spec.height > y1:
            raise ValueError(f"light image: window {spec.x},{spec.y} {spec.width}x{spec.height} lies outside the film window {window}")
    px = inp.read_image(1, 0, 0, len(names), oiio.FLOAT)
    if px is None:
        raise ValueError(f"light image: cannot read its pixels: {inp.geterror()}")
    px = np.asarray(px, np.float32).reshape(spec.height, spec.width, len(names))
    if spec.getattribute("clfarm:light_empty"):
        return LightImage(spec.x, spec.y, np.zeros((0, 0, 3), np.float32))
    rgb = np.ascontiguousarray(px[..., [names.index(c) for c in CHANNELS]])
    light = LightImage(spec.x, spec.y, rgb)
    if not np.isfinite(rgb).all():
        raise ValueError("light image: non-finite values (NaN or infinity)")
    return light
