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


def tonemap(image: Image, exposure: float = 0.0) -> np.ndarray:
    """(h, w, 3) uint8 sRGB of the full film (pixels outside the crop are black)."""
    rgb = image.rgba[..., :3] * (2.0**exposure)
    out = (srgb_encode(rgb) * 255.0 + 0.5).astype(np.uint8)
    h, w = out.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    checker = np.where(((xx // 8) + (yy // 8)) % 2 == 0, 40, 56).astype(np.uint8)
    out[~image.coverage] = checker[~image.coverage][:, None]
    full = np.zeros((image.full_height, image.full_width, 3), np.uint8)
    full[image.y0 : image.y0 + h, image.x0 : image.x0 + w] = out
    return full


def png_bytes(image: Image, exposure: float = 0.0) -> bytes:
    return image_bytes(lambda path: write_png(path, image, exposure), ".png")


def write_png(path: str | os.PathLike, image: Image, exposure: float = 0.0) -> None:
    import OpenImageIO as oiio

    px = tonemap(image, exposure)
    write_image(path, oiio.ImageSpec(px.shape[1], px.shape[0], 3, oiio.UINT8), px)
