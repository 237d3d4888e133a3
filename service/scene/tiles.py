"""Cutting a frame into tiles.

Tile ``n`` covers the pixels [x0, x1) × [y0, y1) of the film window (the crop,
or the whole film), in row-major order of tile_size × tile_size squares.
A tile's samples are taken in its own pixels only; its result covers the
tile plus a margin of ``ceil(filter radius)`` pixels (clipped to the window),
the region that its samples' filter footprints can reach.
"""

from __future__ import annotations

from dataclasses import dataclass

from .film import Film, filter_margin


@dataclass(frozen=True)
class Tile:
    index: int
    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @property
    def pixels(self) -> int:
        return self.width * self.height


def tile_grid(film: Film, tile_size: int | None = None) -> list[Tile]:
    size = tile_size or film.tile_size
    wx0, wy0, wx1, wy1 = film.window()
    tiles: list[Tile] = []
    for y in range(wy0, wy1, size):
        for x in range(wx0, wx1, size):
            tiles.append(Tile(len(tiles), x, y, min(x + size, wx1), min(y + size, wy1)))
    return tiles


def whole_window(film: Film) -> Tile:
    x0, y0, x1, y1 = film.window()
    return Tile(0, x0, y0, x1, y1)


def splat_region(tile: Tile, film: Film) -> Tile:
    """The pixels a tile's samples reach through the filter, clipped to the window."""
    m = filter_margin(film.filter)
    wx0, wy0, wx1, wy1 = film.window()
    return Tile(tile.index, max(wx0, tile.x0 - m), max(wy0, tile.y0 - m), min(wx1, tile.x1 + m), min(wy1, tile.y1 + m))
