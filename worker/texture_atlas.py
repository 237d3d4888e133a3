"""A scene's textures packed for the device (kernels/textures/texture_lookup.cl).

Every texture becomes rows of linear-RGB texels, one texture after another in
one float4 buffer, and a `tex_info` record (kernels/layout/textures.py: TEXTURE,
three float4): (offset, width, height, flags | wrap modes << 1 | levels << 8) as int32
bits, (scale u, scale v, first level, 0) and (offset u, offset v, 0, 0).
A bilinear texture carries its mip pyramid (`mip_levels`: each level half the
last, rounded up, by averaging 2×2 blocks, down to 1×1), one `tex_levels` row
(offset, width, height, 0) per level; a nearest one has only level 0. A
checkerboard is a 2×2 image repeated checks/2 times each way (with nearest
filtering, exact squares). Image textures are decoded once per distinct
(source, colorspace) and shared by every material that names them.

Memory: an image is decoded a band of rows at a time straight into its own block of
RGBA rows, sized for the image and all its mip levels (`level_sizes`), and each mip
level is built from the last one inside that block, a band at a time; the atlas of one
image is that block itself (the device buffer is made over it: worker/zero_copy.py), and
several images' blocks are copied into one fresh array block by block, each freed once
copied. A max_texture_texels image peaked at 3x its device bytes over the baseline
(whole-image decodes, float64 mip copies, a concatenation and an aligned copy of it);
now ~1x (bench/asset_memory.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kernels.layout import textures as layout
from service.scene.textures import CheckerTexture, ImageTexture

from .assets import AssetSource
from .zero_copy import aligned_zeros

TEX_FLAG_NEAREST = layout.FLAGS["TEX_FLAG_NEAREST"]
_TEXTURE = np.dtype(layout.TEXTURE.numpy_dtype())
_LEVEL = np.dtype(layout.TEX_LEVEL.numpy_dtype())


class TextureLimitError(ValueError):
    pass


@dataclass
class TextureAtlas:
    texels: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))  # (n, 4) float32
    info: np.ndarray = field(default_factory=lambda: np.zeros((0, _TEXTURE.itemsize // 16, 4), np.float32))  # (k, 3, 4) float32
    levels: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))  # (l, 4) float32
    _index: dict = field(default_factory=dict)
    _images: dict = field(default_factory=dict)  # _source(texture) -> (first level row, number of levels)
    _chunks: list = field(default_factory=list)
    _rows: list = field(default_factory=list)
    _level_rows: list = field(default_factory=list)
    _count: int = 0
    _base_texels: int = 0  # level-0 texels: what max_texture_texels counts

    def add(self, texture, assets: AssetSource | None, max_texels: int, where: str, data: bool = False) -> int:
        """The index of `texture` in the atlas (added once per equal texture). data: the texture
        holds numbers, not colours (roughness, normals): ``colorspace: auto`` reads it linear."""
        if data and isinstance(texture, ImageTexture) and texture.colorspace == "auto":
            texture = texture.model_copy(update={"colorspace": "linear"})
        key = texture.model_dump_json()
        if key in self._index:
            return self._index[key]
        mipmapped = texture.filter == "bilinear"
        if isinstance(texture, CheckerTexture):
            c0, c1 = np.asarray(texture.color0, np.float32), np.asarray(texture.color1, np.float32)
            # row 0 is the top (v = 1): color0 at the bottom left, (u, v) = (0, 0)
            first, n_levels = self._append(np.stack([np.stack([c1, c0]), np.stack([c0, c1])]), mipmapped)
            scale = (texture.scale[0] * texture.checks[0] / 2.0, texture.scale[1] * texture.checks[1] / 2.0)
            # the 2×2 image holds checks/2 × checks/2 of the unit square: an offset in (u, v) units scales with it
            offset = (texture.offset[0] * texture.checks[0] / 2.0, texture.offset[1] * texture.checks[1] / 2.0)
        elif isinstance(texture, ImageTexture):
            if self._source(texture) not in self._images:
                from service.scene.texturefile import load_texture

                source = (assets or AssetSource()).source_bytes(texture.file, texture.asset)
                assert texture.format is not None, "ImageTexture's validator fills in the format"
                block: list[tuple[np.ndarray, int, int]] = []

                def into(height: int, width: int) -> np.ndarray:
                    total = self._base_texels + height * width
                    if total > max_texels:  # from the header: before anything is decoded
                        raise TextureLimitError(f"{where}: the textures' {total} texels exceed the limit max_texture_texels={max_texels}")
                    block.append((self._new_block(height, width, mipmapped), height, width))
                    return block[0][0][: height * width].reshape(height, width, 4)

                load_texture(source, texture.format, texture.colorspace, into=into)
                self._images[self._source(texture)] = self._store_block(*block[0], mipmapped)
            first, n_levels = self._images[self._source(texture)]
            scale, offset = texture.scale, texture.offset
        else:  # pragma: no cover - the contract admits no other type
            raise TypeError(type(texture))
        level = self._level_rows[first].view(_LEVEL)[0]
        rec = np.zeros(1, _TEXTURE)
        rec["offset"], rec["width"], rec["height"] = level["offset"], level["width"], level["height"]
        wrap_u, wrap_v = (layout.WRAP_CODES[m] for m in texture.wrap_modes())
        rec["flags"] = (
            (0 if mipmapped else TEX_FLAG_NEAREST)
            | (wrap_u << layout.FLAGS["TEX_WRAP_U_SHIFT"])
            | (wrap_v << layout.FLAGS["TEX_WRAP_V_SHIFT"])
            | (n_levels << layout.FLAGS["TEX_LEVELS_SHIFT"])
        )
        rec["scale"] = scale
        rec["first_level"] = first
        rec["uv_offset"] = offset
        self._rows.append(rec.view(np.float32).reshape(-1, 4))
        self._index[key] = len(self._rows) - 1
        return self._index[key]

    def mean(self, index: int) -> float:
        """The mean over the texels (level 0) and RGB channels of texture `index`: Mitsuba's
        Texture::mean, which a plastic's lobe choice takes (a checkerboard: its two colours' mean)."""
        rec = self._rows[index].reshape(-1).view(_TEXTURE)[0]
        start, n = int(rec["offset"]), int(rec["width"]) * int(rec["height"])
        if not n:
            return 0.0
        for at, chunk in self._chunks:
            if at <= start < at + len(chunk):
                return float(chunk[start - at : start - at + n, :3].mean())
        raise IndexError(index)  # pragma: no cover - every texture's texels are in a chunk

    @staticmethod
    def _source(texture: ImageTexture) -> tuple:
        return (texture.file or texture.asset, texture.format, texture.colorspace, texture.filter == "bilinear")

    def add_decoded(self, texture: ImageTexture, image: np.ndarray) -> None:
        """Store the decoded linear-RGB image (h, w, 3) of an image texture's source; a
        later `add` of any texture with that source uses it instead of reading the file."""
        if self._source(texture) not in self._images:
            self._images[self._source(texture)] = self._append(np.asarray(image, np.float32), texture.filter == "bilinear")

    def _new_block(self, height: int, width: int, mipmapped: bool) -> np.ndarray:
        """Zeroed RGBA rows for an image of this size and (``mipmapped``) its mip levels."""
        sizes = level_sizes(height, width) if mipmapped else [(height, width)]
        return aligned_zeros((sum(h * w for h, w in sizes), 4), np.float32)

    def _append(self, image: np.ndarray, mipmapped: bool) -> tuple[int, int]:
        """Store an image (and its mip levels): (first level row, number of levels)."""
        h, w = image.shape[:2]
        block = self._new_block(h, w, mipmapped)
        block[: h * w, :3] = image.reshape(-1, 3)
        return self._store_block(block, h, w, mipmapped)

    def _store_block(self, block: np.ndarray, height: int, width: int, mipmapped: bool) -> tuple[int, int]:
        """Take a block whose level 0 is filled (`_new_block`): its mip levels built in place,
        its level rows recorded; (first level row, number of levels)."""
        first = len(self._level_rows)
        levels = fill_levels(block, height, width) if mipmapped else [(height, width)]
        self._base_texels += levels[0][0] * levels[0][1]
        at = self._count
        for h, w in levels:
            rec = np.zeros(1, _LEVEL)
            rec["offset"], rec["width"], rec["height"] = self._count, w, h
            self._level_rows.append(rec.view(np.float32))
            self._count += h * w
        self._chunks.append((at, block))
        return first, len(self._level_rows) - first

    def finish(self) -> TextureAtlas:
        """The atlas's arrays: one image's block is the texels itself; several are copied into one
        array, each freed once copied (an array of zeroed fresh pages, so the memory taken stays
        the atlas plus one block)."""
        if self._chunks:
            if len(self._chunks) == 1:
                self.texels = self._chunks[0][1]
            else:
                self.texels = aligned_zeros((self._count, 4), np.float32)
                chunks, self._chunks = self._chunks, []
                while chunks:
                    at, chunk = chunks.pop(0)
                    self.texels[at : at + len(chunk)] = chunk
                    del chunk
            self._chunks = [(0, self.texels)]
            self.info = np.stack(self._rows)
            self.levels = np.stack(self._level_rows)
        return self


def level_sizes(height: int, width: int) -> list[tuple[int, int]]:
    """(height, width) of an image's mip levels, level 0 first, down to 1×1: each the last's halved, rounded up."""
    sizes = [(height, width)]
    while sizes[-1] != (1, 1):
        h, w = sizes[-1]
        sizes.append(((h + 1) // 2, (w + 1) // 2))
    return sizes


LEVEL_BAND_TEXELS = 1 << 20
"""Texels of a finer level `fill_levels` averages at once (24 MiB as float64 RGB)."""


def fill_levels(block: np.ndarray, height: int, width: int) -> list[tuple[int, int]]:
    """Build the mip levels of the image in ``block``'s first height × width RGBA rows into the rows
    after it, level after level (`level_sizes`), a band of rows at a time: a level is the last one
    with each 2×2 block averaged in float64 (an odd edge repeats its last row or column first).
    Returns the levels' sizes."""
    sizes = level_sizes(height, width)
    at = 0
    for (h, w), (h2, w2) in zip(sizes, sizes[1:], strict=False):
        fine = block[at : at + h * w].reshape(h, w, 4)
        at += h * w
        coarse = block[at : at + h2 * w2].reshape(h2, w2, 4)
        step = max(1, LEVEL_BAND_TEXELS // (2 * w))  # coarse rows per band
        for r0 in range(0, h2, step):
            r1 = min(r0 + step, h2)
            coarse[r0:r1, :, :3] = _halve(fine[2 * r0 : min(2 * r1, h), :, :3], r1 - r0, h > 1)
    return sizes


def _halve(rows: np.ndarray, n_out: int, tall: bool) -> np.ndarray:
    """``n_out`` rows of the next level from the finer level's rows: 2 per row (the last repeated
    when the level ends on an odd row) where the finer level is ``tall`` (more than one row), else 1."""
    a = rows.astype(np.float64)
    if tall and a.shape[0] < 2 * n_out:  # an odd level's last row, repeated
        a = np.concatenate([a, a[-1:]], axis=0)
    if a.shape[1] > 1 and a.shape[1] % 2:
        a = np.concatenate([a, a[:, -1:]], axis=1)
    w = max(1, a.shape[1] // 2)
    return a.reshape(n_out, a.shape[0] // n_out, w, a.shape[1] // w, 3).mean(axis=(1, 3)).astype(np.float32)


def mip_levels(image: np.ndarray) -> list[np.ndarray]:
    """The image and each coarser level down to 1×1, as `fill_levels` builds them in an atlas."""
    h, w = image.shape[:2]
    block = np.zeros((sum(a * b for a, b in level_sizes(h, w)), 4), np.float32)
    block[: h * w, :3] = np.asarray(image, np.float32).reshape(-1, 3)
    levels, at = [], 0
    for lh, lw in fill_levels(block, h, w):
        levels.append(block[at : at + lh * lw, :3].reshape(lh, lw, 3).copy())
        at += lh * lw
    return levels
