"""Writes the surface maps of examples/materials.json beside this file (docs/surface-maps.md).

* ``roughness-stripes.png``: 256×128 8-bit grey, a roughness texture (linear data):
  perceptual roughness r running 0.1 → 0.7 → 0.1 in 8 smooth bands around u (a
  sphere's longitude), so a polished metal shows sharp and blurred reflections side by side.
* ``normal-bumps.png``: 256×128 8-bit RGB, a tangent-space normal map (OpenGL
  convention, the scene format's: x along +u, y along +v, RGB = (n + 1) / 2) of a
  height field of 16 × 8 round bumps, so that on a sphere (u spans 2πr, v πr)
  they are round. The normals are the height field's, n ∝ (−∂h/∂x, −∂h/∂y, 1) in
  texel units, rows top first (row 0 is v = 1).

Run: python examples/textures/make_material_maps.py. Deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

W, H = 256, 128
BANDS = 8
BUMPS_U, BUMPS_V = 16, 8
BUMP_HEIGHT = 5.0  # texels: the relief's height against its 16-texel width


def roughness_stripes() -> np.ndarray:
    u = (np.arange(W) + 0.5) / W
    r = 0.4 - 0.3 * np.cos(2.0 * np.pi * BANDS * u)
    return np.round(np.tile(r, (H, 1)) * 255).astype(np.uint8)


def bump_height() -> np.ndarray:
    """(H, W) heights in texels: a dome per cell, 0 between them."""
    x = (np.arange(W) + 0.5) / W * BUMPS_U
    y = (np.arange(H) + 0.5) / H * BUMPS_V
    fx, fy = x - np.floor(x) - 0.5, y[:, None] - np.floor(y[:, None]) - 0.5
    d2 = (fx**2 + fy**2) / 0.4**2
    return BUMP_HEIGHT * np.where(d2 < 1.0, np.sqrt(np.clip(1.0 - d2, 0.0, 1.0)), 0.0) ** 1.5


def normal_bumps() -> np.ndarray:
    h = bump_height()
    dh_dx = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) / 2.0  # along +u (columns)
    dh_dy = -(np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) / 2.0  # along +v: up the image (rows run down)
    n = np.stack([-dh_dx, -dh_dy, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.round((n + 1.0) / 2.0 * 255).astype(np.uint8)


def write_png(path: Path, pixels: np.ndarray) -> None:
    import OpenImageIO as oiio

    if pixels.ndim == 2:
        pixels = pixels[..., None]  # (h, w, 1): OpenImageIO reads a 2-D array as rows of interleaved channels
    channels = pixels.shape[2]
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), oiio.ImageSpec(pixels.shape[1], pixels.shape[0], channels, oiio.UINT8)):
        raise SystemExit(f"cannot write {path}: {oiio.geterror()}")
    out.write_image(np.ascontiguousarray(pixels))
    out.close()
    print(f"wrote {path}")


def main() -> None:
    here = Path(__file__).parent
    write_png(here / "roughness-stripes.png", roughness_stripes())
    write_png(here / "normal-bumps.png", normal_bumps())


if __name__ == "__main__":
    main()
