"""A scene's textures packed for the device (kernels/textures/texture_lookup.cl).

Every texture becomes rows of linear-RGB texels, one texture after another in
one float4 buffer, and two float4 of `tex_info`: (offset, width, height,
flags) as int32 bits, and (scale u, scale v, 0, 0). A checkerboard is a 2×2
image repeated checks/2 times each way (with nearest filtering, exact
squares). Image textures are decoded once per distinct (source, colorspace)
and shared by every material that names them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.scene.textures import CheckerTexture, ImageTexture

from .assets import AssetSource

TEX_FLAG_NEAREST = 1


class TextureLimitError(ValueError):
    pass


@dataclass
class TextureAtlas:
    texels: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))  # (n, 4) float32
    info: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 4), np.float32))  # (k, 2, 4) float32
    _index: dict = field(default_factory=dict)
    _images: dict = field(default_factory=dict)   # (source, colorspace) -> texel offset, w, h
    _chunks: list = field(default_factory=list)
    _rows: list = field(default_factory=list)
    _count: int = 0

    def add(self, texture, assets: AssetSource, max_texels: int, where: str) -> int:
        """The index of `texture` in the atlas (added once per equal texture)."""
        key = texture.model_dump_json()
        if key in self._index:
            return self._index[key]
        if isinstance(texture, CheckerTexture):
            c0, c1 = np.asarray(texture.color0, np.float32), np.asarray(texture.color1, np.float32)
            # row 0 is the top (v = 1): color0 at the bottom left, (u, v) = (0, 0)
            image = np.stack([np.stack([c1, c0]), np.stack([c0, c1])])
            offset, w, h = self._append(image)
            scale = (texture.scale[0] * texture.checks[0] / 2.0, texture.scale[1] * texture.checks[1] / 2.0)
        elif isinstance(texture, ImageTexture):
            source = (texture.file or texture.asset, texture.format, texture.colorspace)
            if source not in self._images:
                from service.scene.texturefile import load_texture

                data = assets.file_bytes(texture.file) if texture.file else assets.asset_bytes(texture.asset)
                image = load_texture(data, texture.format, texture.colorspace)
                if self._count + image.shape[0] * image.shape[1] > max_texels:
                    raise TextureLimitError(
                        f"{where}: the textures' {self._count + image.shape[0] * image.shape[1]} texels exceed "
                        f"the limit max_texture_texels={max_texels}")
                self._images[source] = self._append(image)
            offset, w, h = self._images[source]
            scale = texture.scale
        else:  # pragma: no cover - the contract admits no other type
            raise TypeError(type(texture))
        flags = TEX_FLAG_NEAREST if texture.filter == "nearest" else 0
        row = np.zeros((2, 4), np.float32)
        row[0] = np.array([offset, w, h, flags], np.int32).view(np.float32)
        row[1, :2] = scale
        self._rows.append(row)
        self._index[key] = len(self._rows) - 1
        return self._index[key]

    def _append(self, image: np.ndarray) -> tuple[int, int, int]:
        h, w = image.shape[:2]
        rgba = np.zeros((h * w, 4), np.float32)
        rgba[:, :3] = image.reshape(-1, 3)
        offset = self._count
        self._chunks.append(rgba)
        self._count += h * w
        return offset, w, h

    def finish(self) -> "TextureAtlas":
        if self._chunks:
            self.texels = np.concatenate(self._chunks)
            self.info = np.stack(self._rows)
        return self
