"""A tile's result, and its encoding as an OpenEXR file.

A tile's samples are filter-splatted into the tile's *region* (the tile plus
the filter margin): ``sum_wl = Σ f·L`` (RGB) and ``sum_w = Σ f`` per region
pixel. Adding the regions of all tiles and dividing gives the untiled image.
The first-hit AOVs (depth Z, normal N, albedo) are plain per-pixel sums over
the tile's own samples; ``aov_count`` is how many samples each pixel took
(0 in the margin).

On the wire and on disk a tile result is a float32 EXR whose data window is
the region: channels R G B A (Σ f·L, Σ f·α), W (Σ f), Z, N.X N.Y N.Z, albedo.R/G/B
(AOV sums) and count, plus ``clfarm:*`` attributes naming the tile and
``clfarm:sample_range`` ("first end": the sample indices it holds, which a
refine's upload must match; absent in tiles from before refines).
Channels are read back by name (EXR stores them sorted).

A tile read back is checked (`TileResult.check`): every pixel of every channel
finite, sample counts and ``clfarm:seconds`` finite and >= 0, so that a NaN
from a broken or hostile worker never reaches the assembled frame or the
queue's statistics.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..imagefiles import image_bytes, write_image, write_images
from ..imaging.light_image import LightImage, light_pixels, light_spec, read_light_subimage
from ..scene.file_bytes import bytes_to_file
from ..scene.tiles import Tile
from .tile_exr import ExrTile, exr_bytes, read_exr_bytes

COLOR = ("R", "G", "B", "A")
AOV_CHANNELS = ("Z", "N.X", "N.Y", "N.Z", "albedo.R", "albedo.G", "albedo.B")
CHANNELS = COLOR + ("W",) + AOV_CHANNELS + ("count",)


@dataclass
class TileResult:
    tile: Tile  # the tile's own pixels
    region: Tile  # tile + filter margin, clipped to the film window
    sum_wl: np.ndarray  # (region.h, region.w, 4) float32: Σ f·(R, G, B, α)
    sum_w: np.ndarray  # (region.h, region.w) float32
    aov_sum: np.ndarray  # (tile.h, tile.w, 7) float32: Z, N.xyz, albedo.rgb summed over samples
    aov_count: np.ndarray  # (tile.h, tile.w) float32: samples per pixel
    samples: int = 0  # samples taken (tile pixels × spp)
    seconds: float = 0.0  # render time on the worker
    attributes: dict = field(default_factory=dict)
    sample_range: tuple[int, int] | None = None  # samples [first, end) of every pixel (None: not stated)
    light: LightImage | None = None  # bdpt: the task's light-tracing splats (service.imaging.light_image)

    def __post_init__(self) -> None:
        rh, rw = self.region.height, self.region.width
        th, tw = self.tile.height, self.tile.width
        if self.sum_wl.shape != (rh, rw, 4) or self.sum_w.shape != (rh, rw):
            raise ValueError(f"tile {self.tile.index}: region arrays do not match the region {rw}x{rh}")
        if self.aov_sum.shape != (th, tw, 7) or self.aov_count.shape != (th, tw):
            raise ValueError(f"tile {self.tile.index}: AOV arrays do not match the tile {tw}x{th}")

    # -- EXR encoding ------------------------------------------------------------------
    def to_pixels(self) -> np.ndarray:
        """All channels over the region, (h, w, len(CHANNELS)) float32, in CHANNELS order."""
        rh, rw = self.region.height, self.region.width
        px = np.zeros((rh, rw, len(CHANNELS)), np.float32)
        px[..., 0:4] = self.sum_wl
        px[..., 4] = self.sum_w
        oy, ox = self.tile.y0 - self.region.y0, self.tile.x0 - self.region.x0
        th, tw = self.tile.height, self.tile.width
        px[oy : oy + th, ox : ox + tw, 5:12] = self.aov_sum
        px[oy : oy + th, ox : ox + tw, 12] = self.aov_count
        return px

    def exr_attributes(self) -> dict:
        """The ``clfarm:*`` attributes of the tile's EXR."""
        return {
            "clfarm:tile": self.tile.index,
            "clfarm:tile_window": f"{self.tile.x0} {self.tile.y0} {self.tile.x1} {self.tile.y1}",
            "clfarm:samples": int(self.samples),
            "clfarm:seconds": float(self.seconds),
            **({"clfarm:sample_range": f"{self.sample_range[0]} {self.sample_range[1]}"} if self.sample_range else {}),
            **self.attributes,
        }

    def write_exr(self, path: str | os.PathLike, full_width: int, full_height: int) -> None:
        import OpenImageIO as oiio

        px = self.to_pixels()
        spec = oiio.ImageSpec(self.region.width, self.region.height, len(CHANNELS), oiio.FLOAT)
        spec.channelnames = CHANNELS
        spec.x, spec.y = self.region.x0, self.region.y0
        spec.full_x, spec.full_y, spec.full_width, spec.full_height = 0, 0, full_width, full_height
        # Tiles are transient (the final EXR is zip-compressed); uncompressed they encode
        # 2.5-4x faster (0.85 vs 2-3.4 ms for a 36x36 tile) and float sums barely compress.
        spec.attribute("compression", "none")
        for k, v in self.exr_attributes().items():
            spec.attribute(k, v)
        if self.light is None:
            write_image(path, spec, px)
        else:  # a second subimage: the light image, over its own window
            write_images(path, [(spec, px), (light_spec(self.light, full_width, full_height), light_pixels(self.light))])

    def to_exr_bytes(self, full_width: int, full_height: int) -> bytes:
        """The EXR file's bytes: written in memory (`tile_exr`), a tile with a light image by OpenImageIO."""
        if self.light is None:
            px = self.to_pixels()
            return exr_bytes(px, CHANNELS, self.region.x0, self.region.y0, full_width, full_height, self.exr_attributes())
        return image_bytes(lambda path: self.write_exr(path, full_width, full_height), ".exr")

    @classmethod
    def read_exr(
        cls,
        path: str | os.PathLike,
        data: bytes | None = None,
        region: Tile | None = None,
        film_window: tuple[int, int, int, int] | None = None,
    ) -> TileResult:
        """The tile result in the EXR file at ``path`` (``data``: its bytes, when in memory already),
        checked (ValueError naming the channel or attribute). A file in the layout `to_exr_bytes`
        writes is read by `tile_exr.read_exr_bytes`, any other by OpenImageIO. With ``region`` (an
        upload's expected splat region), an EXR whose data window is another is refused from its header,
        and with ``film_window`` a light image (BDPT) whose window lies outside it."""
        fast = read_exr_bytes(Path(path).read_bytes() if data is None else data)
        return cls._from_exr_tile(fast) if fast is not None else cls._read_exr_oiio(path, region, film_window)

    @classmethod
    def from_exr_bytes(cls, data: bytes) -> TileResult:
        fast = read_exr_bytes(data)
        return cls._from_exr_tile(fast) if fast is not None else bytes_to_file(data, cls._read_exr_oiio, ".exr")

    @classmethod
    def from_own_exr_bytes(cls, data: bytes) -> TileResult | None:
        """The checked tile result of EXR bytes in exactly `to_exr_bytes`' layout (ValueError as
        `read_exr`), or None for any other EXR: those need a file (OpenImageIO), `read_exr`.
        The API's upload path: a tile vetted in memory is then written once, with no file to read back."""
        fast = read_exr_bytes(data)
        return None if fast is None else cls._from_exr_tile(fast)

    @classmethod
    def _from_exr_tile(cls, exr: ExrTile) -> TileResult:
        h, w, _ = exr.pixels.shape
        return cls._from_pixels(list(exr.channels), exr.pixels, exr.x, exr.y, w, h, exr.attributes.get, None)

    @classmethod
    def _read_exr_oiio(
        cls, path: str | os.PathLike, region: Tile | None = None, film_window: tuple[int, int, int, int] | None = None
    ) -> TileResult:
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            raise ValueError(f"not a readable EXR: {oiio.geterror()}")
        try:
            spec = inp.spec()
            names = list(spec.channelnames)
            missing = [c for c in CHANNELS if c not in names]
            if missing:
                raise ValueError(f"tile EXR lacks channels {missing}")
            window = (spec.x, spec.y, spec.x + spec.width, spec.y + spec.height)
            if region is not None and window != (region.x0, region.y0, region.x1, region.y1):
                # before the decode: a compressed EXR of zeros claiming 16384x16384 was decoded whole (GiBs) first
                raise ValueError(
                    f"the EXR's data window [{window[0]}, {window[2]}) x [{window[1]}, {window[3]}) is not the tile's "
                    f"splat region [{region.x0}, {region.x1}) x [{region.y0}, {region.y1})"
                )
            px = inp.read_image(0, 0, 0, len(names), oiio.FLOAT)
            if px is None:
                raise ValueError(f"cannot read tile EXR pixels: {inp.geterror()}")
            px = np.asarray(px, np.float32).reshape(spec.height, spec.width, len(names))
            return cls._from_pixels(
                names, px, spec.x, spec.y, spec.width, spec.height, spec.getattribute, read_light_subimage(inp, film_window)
            )
        finally:
            inp.close()

    @classmethod
    def _from_pixels(
        cls, names: list[str], px: np.ndarray, x: int, y: int, width: int, height: int, attribute: Callable[[str], Any], light
    ) -> TileResult:
        """The checked result of a tile EXR's pixels (channels ``names``) over the data window at (x, y)."""
        missing = [c for c in CHANNELS if c not in names]
        if missing:
            raise ValueError(f"tile EXR lacks channels {missing}")
        window = str(attribute("clfarm:tile_window") or "")
        try:
            tx0, ty0, tx1, ty1 = (int(v) for v in window.split())
        except ValueError:
            raise ValueError("tile EXR lacks a valid clfarm:tile_window attribute") from None
        try:
            index = int(attribute("clfarm:tile") or 0)
        except (TypeError, ValueError):
            raise ValueError("clfarm:tile: must be a tile index") from None
        region = Tile(index, x, y, x + width, y + height)
        tile = Tile(index, tx0, ty0, tx1, ty1)
        if not (region.x0 <= tx0 < tx1 <= region.x1 and region.y0 <= ty0 < ty1 <= region.y1):
            raise ValueError("tile window lies outside the tile EXR's data window")
        ch = {c: names.index(c) for c in CHANNELS}
        oy, ox = ty0 - region.y0, tx0 - region.x0
        inner = px[oy : oy + tile.height, ox : ox + tile.width]
        for c in CHANNELS if not np.isfinite(px).all() else ():  # one pass over all; each channel only to name the bad one
            bad = np.argwhere(~np.isfinite(px[..., ch[c]]))
            if len(bad):
                by, bx = (int(v) for v in bad[0])
                raise ValueError(f"channel {c}: non-finite value at pixel ({region.x0 + bx}, {region.y0 + by}) ({len(bad)} such pixels)")
        result = cls(
            tile=tile,
            region=region,
            sum_wl=np.ascontiguousarray(px[..., [ch[c] for c in COLOR]]),
            sum_w=np.ascontiguousarray(px[..., ch["W"]]),
            aov_sum=np.ascontiguousarray(inner[..., [ch[c] for c in AOV_CHANNELS]]),
            aov_count=np.ascontiguousarray(inner[..., ch["count"]]),
            samples=_attribute(attribute, "clfarm:samples", int),
            seconds=_attribute(attribute, "clfarm:seconds", float),
            sample_range=_sample_range(attribute),
            light=light,
        )
        result.check(finite_checked=True)  # every array is a part of px, checked above
        return result

    def check(self, finite_checked: bool = False) -> None:
        """ValueError naming the field unless every value is finite and the counts and seconds are >= 0
        (``finite_checked``: the caller has checked the arrays' values are finite; a second pass
        over them was a tenth of an upload's vetting)."""
        if not math.isfinite(self.seconds) or self.seconds < 0:
            raise ValueError(f"clfarm:seconds: must be a finite number >= 0, not {self.seconds!r}")
        if self.samples < 0:
            raise ValueError(f"clfarm:samples: must be >= 0, not {self.samples}")
        arrays = (("Σ f·L (R G B A)", self.sum_wl), ("W", self.sum_w), ("AOVs", self.aov_sum), ("count", self.aov_count))
        for name, arr in () if finite_checked else arrays:
            if not np.isfinite(arr).all():
                raise ValueError(f"{name}: non-finite values (NaN or infinity)")
        if (self.aov_count < 0).any():
            raise ValueError("count: sample counts must be >= 0")


def _sample_range(attribute: Callable[[str], Any]) -> tuple[int, int] | None:
    """``clfarm:sample_range`` as (first, end), None when absent, or ValueError naming it."""
    raw = attribute("clfarm:sample_range")
    if raw is None or raw == "":
        return None
    try:
        first, end = (int(v) for v in str(raw).split())
    except ValueError:
        raise ValueError(f"clfarm:sample_range: must be two sample indices 'first end', not {raw!r}") from None
    if not 0 <= first <= end:
        raise ValueError(f"clfarm:sample_range: [{first}, {end}) is not a range of sample indices")
    return first, end


def _attribute(attribute: Callable[[str], Any], name: str, kind: type) -> Any:
    """A numeric ``clfarm:*`` attribute (0 when absent), or ValueError naming it."""
    raw = attribute(name)
    if raw is None or raw == "":
        return kind(0)
    try:
        return kind(raw)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}: must be a number, not {raw!r}") from None
