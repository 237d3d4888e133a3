"""Writes uv-grid.png beside this file: the texture of examples/textured.json.

A 128×128 8-bit sRGB test grid: 8×8 cells whose hue runs with u and whose
brightness runs with v, dark lines between the cells, and a white marker in
the top-left cell (u ≈ 0, v ≈ 1) that shows which way up a texture lands.
Run: python examples/textures/make_uv_grid.py
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

SIZE, CELLS = 128, 8


def uv_grid() -> np.ndarray:
    img = np.zeros((SIZE, SIZE, 3), np.float64)
    cell = SIZE // CELLS
    for row in range(CELLS):
        for col in range(CELLS):
            v = 1.0 - (row + 0.5) / CELLS  # row 0 is the top: v = 1
            rgb = colorsys.hsv_to_rgb(col / CELLS, 0.65, 0.35 + 0.6 * v)
            img[row * cell : (row + 1) * cell, col * cell : (col + 1) * cell] = rgb
    lines = (np.arange(SIZE) % cell) < 2
    img[lines, :] *= 0.25
    img[:, lines] *= 0.25
    img[4:12, 4:12] = 1.0  # the marker: top left
    return np.round(img * 255).astype(np.uint8)


def main() -> None:
    import OpenImageIO as oiio

    path = Path(__file__).with_name("uv-grid.png")
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), oiio.ImageSpec(SIZE, SIZE, 3, oiio.UINT8)):
        raise SystemExit(f"cannot write {path}: {oiio.geterror()}")
    out.write_image(uv_grid())
    out.close()
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
