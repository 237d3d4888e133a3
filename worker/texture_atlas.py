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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kernels.layout import textures as layout
from service.scene.textures import CheckerTexture, ImageTexture

from .assets import AssetSource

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
                image = load_texture(source, texture.format, texture.colorspace)
                total = self._base_texels + image.shape[0] * image.shape[1]
                if total > max_texels:
                    raise TextureLimitError(f"{where}: the textures' {total} texels exceed the limit max_texture_texels={max_texels}")
                self.add_decoded(texture, image)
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
        texels = np.concatenate(self._chunks)[start : start + n, :3] if self._chunks else np.zeros((0, 3))
        return float(texels.mean()) if n else 0.0

    @staticmethod
    def _source(texture: ImageTexture) -> tuple:
        return (texture.file or texture.asset, texture.format, texture.colorspace, texture.filter == "bilinear")

    def add_decoded(self, texture: ImageTexture, image: np.ndarray) -> None:
        """Store the decoded linear-RGB image (h, w, 3) of an image texture's source; a
        later `add` of any texture with that source uses it instead of reading the file."""
        if self._source(texture) not in self._images:
            self._images[self._source(texture)] = self._append(np.asarray(image, np.float32), texture.filter == "bilinear")

    def _append(self, image: np.ndarray, mipmapped: bool) -> tuple[int, int]:
        """Store an image (and its mip levels): (first level row, number of levels)."""
        first = len(self._level_rows)
        self._base_texels += image.shape[0] * image.shape[1]
        for level in mip_levels(image) if mipmapped else [image]:
            h, w = level.shape[:2]
            rgba = np.zeros((h * w, 4), np.float32)
            rgba[:, :3] = level.reshape(-1, 3)
            rec = np.zeros(1, _LEVEL)
            rec["offset"], rec["width"], rec["height"] = self._count, w, h
            self._level_rows.append(rec.view(np.float32))
            self._chunks.append(rgba)
            self._count += h * w
        return first, len(self._level_rows) - first

    def finish(self) -> TextureAtlas:
        if self._chunks:
            self.texels = np.concatenate(self._chunks)
            self.info = np.stack(self._rows)
            self.levels = np.stack(self._level_rows)
        return self


def mip_levels(image: np.ndarray) -> list[np.ndarray]:
    """The image and each coarser level down to 1×1: a level is the last one with each
    2×2 block averaged (an odd edge repeats its last row or column first), so its size is
    the last's halved and rounded up."""
    levels = [np.asarray(image, np.float32)]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        a = levels[-1].astype(np.float64)
        if a.shape[0] > 1 and a.shape[0] % 2:
            a = np.concatenate([a, a[-1:]], axis=0)
        if a.shape[1] > 1 and a.shape[1] % 2:
            a = np.concatenate([a, a[:, -1:]], axis=1)
        h, w = max(1, a.shape[0] // 2), max(1, a.shape[1] // 2)
        a = a.reshape(h, a.shape[0] // h, w, a.shape[1] // w, 3).mean(axis=(1, 3))
        levels.append(a.astype(np.float32))
    return levels
