"""A tone-mapped sRGB preview (PNG) of a linear frame.

Exposure, then the sRGB transfer function (IEC 61966-2-1), clamped to [0, 1]
and quantised to 8 bits. Pixels that no finished tile has reached yet are
drawn as a dark checkerboard, so a preview of a job in progress shows which
tiles are done.
"""

from __future__ import annotations

import os

import numpy as np

from ..imagefiles import image_bytes, write_image
from .assemble import Image


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


BAND_PIXELS = 1 << 18
"""Pixels `tonemap` encodes at once (their float temporaries: ~60 bytes a pixel, at max_pixels ~4 GiB whole)."""


def tonemap(image: Image, exposure: float = 0.0) -> np.ndarray:
    """(h, w, 3) uint8 sRGB of the full film (pixels outside the crop are black), encoded a band of
    rows at a time into the uint8 image (each pixel as the whole-frame encoding gave it)."""
    h, w = image.rgba.shape[:2]
    full = np.zeros((image.full_height, image.full_width, 3), np.uint8)
    out = full[image.y0 : image.y0 + h, image.x0 : image.x0 + w]
    step = max(1, BAND_PIXELS // max(1, w))
    xx = np.arange(w)[None, :]
    for y0 in range(0, h, step):
        rows = slice(y0, y0 + step)
        rgb = image.rgba[rows, :, :3] * (2.0**exposure)
        band = (srgb_encode(rgb) * 255.0 + 0.5).astype(np.uint8)
        yy = np.arange(y0, y0 + band.shape[0])[:, None]
        checker = np.where(((xx // 8) + (yy // 8)) % 2 == 0, 40, 56).astype(np.uint8)
        uncovered = ~image.coverage[rows]
        band[uncovered] = checker[uncovered][:, None]
        out[rows] = band
    return full


def png_bytes(image: Image, exposure: float = 0.0) -> bytes:
    return image_bytes(lambda path: write_png(path, image, exposure), ".png")


def write_png(path: str | os.PathLike, image: Image, exposure: float = 0.0) -> None:
    import OpenImageIO as oiio

    px = tonemap(image, exposure)
    write_image(path, oiio.ImageSpec(px.shape[1], px.shape[0], 3, oiio.UINT8), px)
