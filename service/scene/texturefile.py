"""Reading texture images with OpenImageIO (PNG, JPEG, TIFF, OpenEXR).

`texture_size` reads only the header, so the API can check an uploaded image
against ``max_texture_texels`` without decoding it; `load_texture` returns the
linear-RGB reflectance, float32 ``(height, width, 3)`` with row 0 the top of
the picture, clamped to [0, 1]. Grey images are broadcast to RGB; alpha is
dropped. An image that does not parse, or holds non-finite values, raises
`TextureFileError` with the reason.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..imagefiles import bytes_to_file


class TextureFileError(ValueError):
    pass


def _open(path: str):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise TextureFileError(f"not a readable image: {oiio.geterror().strip() or 'unknown format'}")
    return inp


def texture_size(source: bytes | Path, format: str) -> tuple[int, int]:
    """(width, height) of an image, from its header: the image's bytes, or a file (read in
    place, so an API checks a stored asset without copying it; OpenImageIO recognises the
    format by content when the name has no suffix)."""

    def read(path: str) -> tuple[int, int]:
        inp = _open(path)
        try:
            spec = inp.spec()
            return int(spec.width), int(spec.height)
        finally:
            inp.close()

    if isinstance(source, Path):
        return read(str(source))
    return bytes_to_file(source, read, "." + format)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function undone (IEC 61966-2-1)."""
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def load_texture(data: bytes, format: str, colorspace: str = "auto") -> np.ndarray:
    import OpenImageIO as oiio

    def read(path: str) -> tuple[np.ndarray, bool]:
        inp = _open(path)
        try:
            spec = inp.spec()
            if spec.width < 1 or spec.height < 1:
                raise TextureFileError("the image has no pixels")
            px = inp.read_image(0, 0, 0, min(spec.nchannels, 3), oiio.FLOAT)
            if px is None:
                raise TextureFileError(f"cannot decode the image: {inp.geterror()}")
            integer = spec.format.basetype in (oiio.UINT8, oiio.UINT16, oiio.INT8, oiio.INT16)
            return np.asarray(px, np.float32).reshape(spec.height, spec.width, -1), integer
        finally:
            inp.close()

    px, integer = bytes_to_file(data, read, "." + format)
    if not np.all(np.isfinite(px)):
        raise TextureFileError("the image holds non-finite values")
    if px.shape[2] == 1:
        px = np.repeat(px, 3, axis=2)
    elif px.shape[2] == 2:  # grey + alpha
        px = np.repeat(px[..., :1], 3, axis=2)
    px = np.clip(px, 0.0, 1.0)
    if colorspace == "srgb" or (colorspace == "auto" and integer):
        px = srgb_to_linear(px)
    return np.ascontiguousarray(px, np.float32)
