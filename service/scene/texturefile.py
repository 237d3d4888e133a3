"""Reading texture images with OpenImageIO (PNG, JPEG, TIFF, OpenEXR).

`texture_size` reads only the header, so the API can check an uploaded image
against ``max_texture_texels`` without decoding it; `load_texture` returns the
linear-RGB reflectance, float32 ``(height, width, 3)`` with row 0 the top of
the picture, clamped to [0, 1]. Grey images are broadcast to RGB; alpha is
dropped (the colour as stored, not multiplied by it). An image that does not parse, is truncated or corrupt (a decoder
that reports an error, even one that filled the rest with grey, as libjpeg
does), or holds non-finite values, raises `TextureFileError` with the reason.

Decoding is bounded: with ``max_texels`` the header's width × height is checked
before a pixel is decoded, so a small compressed file that claims a huge
image (a PNG or EXR bomb) is refused at its header. `texture_problem` is the
API's check: the header, then the whole decode a worker would do, a band of rows at a time.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .file_bytes import bytes_to_file


class TextureFileError(ValueError):
    pass


_READERS = {"png": "png", "jpg": "jpeg", "jpeg": "jpeg", "tif": "tiff", "tiff": "tiff", "exr": "openexr", "hdr": "hdr"}
"""OpenImageIO's reader for each format a scene may name. OpenImageIO opens a file with whichever of its
~25 readers accepts it (a stored asset has no suffix; a wrong suffix falls through to the others), so
without this check a file declared ``png`` reached the PSD, IFF, DDS, RLA, FITS... parsers in the API.
Only these readers may open a texture."""

_ALLOWED = ("png", "jpeg", "tiff", "openexr", "hdr")


def _open(path: str, format: str):
    """The image opened by one of the texture formats' readers only (`_READERS`): the declared format's first,
    then the others by their magic numbers, since exporters do write a JPEG named ``.png`` (its colour
    handling follows the decoded pixel type, not the name). A file none of them recognises is refused
    before any other reader parses its header."""
    import OpenImageIO as oiio

    declared = _READERS.get(format.lower())
    order = ([declared] if declared else []) + [r for r in _ALLOWED if r != declared]
    if not any((reader := oiio.ImageInput.create(name)) is not None and reader.valid_file(path) for name in order):
        raise TextureFileError(
            f"not a readable image: the file is not {format.upper()} (nor PNG, JPEG, TIFF, OpenEXR or HDR: its content is another format)"
        )
    # the pixels as stored: OpenImageIO's PNG (and TIFF, TGA) readers multiply a straight-alpha image's colour by
    # its alpha unless told the file is unassociated, and a texture's colour is its RGB alone (glTF: "any alpha
    # value is ignored" in OPAQUE, a MASK's kept texels keep their colour): an RGBA texel of alpha 0.5 rendered
    # at half its colour (bench/gltf_against_blender.py's mask case against Cycles). EXR is associated by
    # definition; its reader ignores the hint.
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(path, config)
    if inp is None:
        raise TextureFileError(f"not a readable image: {oiio.geterror().strip() or 'unknown format'}")
    if inp.format_name() not in _ALLOWED:  # another reader took a file the texture readers rejected on open
        name = inp.format_name()
        inp.close()
        raise TextureFileError(f"not a readable image: the file is not {format.upper()} (OpenImageIO reads it as {name})")
    return inp


def texture_size(source: bytes | Path, format: str) -> tuple[int, int]:
    """(width, height) of an image, from its header: the image's bytes, or a file (read in
    place, so an API checks a stored asset without copying it; OpenImageIO recognises the
    format by content when the name has no suffix)."""

    def read(path: str) -> tuple[int, int]:
        inp = _open(path, format)
        try:
            spec = inp.spec()
            return int(spec.width), int(spec.height)
        finally:
            inp.close()

    if isinstance(source, Path):
        return read(str(source))
    return bytes_to_file(source, read, "." + format)


def _first_line(message: str) -> str:
    return (message.strip().splitlines() or ["unknown error"])[0]


def texture_problem(source: bytes | Path, format: str, max_texels: int) -> tuple[int, str | None]:
    """(texels, None) of an image a worker can decode, or (0, why not): header first, then the whole decode.

    An image whose header alone exceeds ``max_texels`` is not decoded: its texel
    count comes back for the caller's sum over all textures to refuse.
    """
    try:
        w, h = texture_size(source, format)
        if w * h > max_texels:
            return w * h, None
        if isinstance(source, Path):
            _decode_in_bands(str(source), format)
        else:
            bytes_to_file(source, lambda path: _decode_in_bands(path, format), "." + format)
    except TextureFileError as e:
        return 0, str(e)
    return w * h, None


BAND_TEXELS = 1 << 20
"""Texels `texture_problem` decodes at once (12 MiB of float RGB): the whole image never sits in
memory, so a small PNG of max_texture_texels zeros (186 KB for 8000×8000) costs the API ~12 MiB to
check, not the 1.5 GiB its full float decode took, once per submission and per concurrent request."""


def _decode_in_bands(path: str, format: str) -> None:
    """Decode the whole image as `load_texture` does (every pixel, the decoder's errors, finite
    values), a band of rows (or of tile rows) at a time; `TextureFileError` with the reason."""
    inp = _open(path, format)
    try:
        spec = inp.spec()
        if spec.width < 1 or spec.height < 1:
            raise TextureFileError("the image has no pixels")
        for _, px in _bands(inp, spec):
            if px is None or inp.has_error:
                raise TextureFileError(f"cannot decode the image (truncated or corrupt): {_first_line(inp.geterror())}")
            if not np.all(np.isfinite(px)):
                raise TextureFileError("the image holds non-finite values")
    finally:
        inp.close()


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function undone (IEC 61966-2-1)."""
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def load_opacity(data: bytes | Path, format: str) -> np.ndarray:
    """An alpha mask's opacity, float32 (height, width) in [0, 1], row 0 the top: the image's
    alpha channel (the last of two or four), or its first channel if it has none. Linear: an
    alpha channel is never sRGB-encoded."""
    import OpenImageIO as oiio

    def read(path: str) -> np.ndarray:
        inp = _open(path, format)
        try:
            spec = inp.spec()
            if spec.width < 1 or spec.height < 1:
                raise TextureFileError("the image has no pixels")
            channel = spec.nchannels - 1 if spec.nchannels in (2, 4) else 0
            px = inp.read_image(0, 0, channel, channel + 1, oiio.FLOAT)
            if px is None or inp.has_error:
                raise TextureFileError(f"cannot decode the image (truncated or corrupt): {_first_line(inp.geterror())}")
            return np.asarray(px, np.float32).reshape(spec.height, spec.width)
        finally:
            inp.close()

    px = read(str(data)) if isinstance(data, Path) else bytes_to_file(data, read, "." + format)
    if not np.all(np.isfinite(px)):
        raise TextureFileError("the image holds non-finite values")
    return np.ascontiguousarray(np.clip(px, 0.0, 1.0), np.float32)


def load_texture(
    data: bytes | Path,
    format: str,
    colorspace: str = "auto",
    max_texels: int | None = None,
    clamp: bool = True,
    into: Callable[[int, int], np.ndarray] | None = None,
) -> np.ndarray:
    """The image as linear RGB, float32 (height, width, 3); ``data`` is its bytes or a file. ``clamp``
    False keeps values outside [0, 1] but negatives (an HDR environment map's radiance).

    ``into(height, width)``, called once the header is read, gives the array to decode into, float32
    (height, width, c) with c >= 3 (RGB in the first three; a texture atlas's RGBA rows): the image is
    decoded there a band of rows at a time (`BAND_TEXELS`), converted and checked band by band, so
    nothing of the image's size exists but that array (a whole-image decode, its float copy and the
    atlas's RGBA copy took a worker to 4 GiB for a max_texture_texels image). The RGB view of that
    array is returned. It may raise (a caller's own size limit) before anything is decoded."""
    import OpenImageIO as oiio

    def read(path: str) -> np.ndarray:
        inp = _open(path, format)
        try:
            spec = inp.spec()
            if spec.width < 1 or spec.height < 1:
                raise TextureFileError("the image has no pixels")
            if max_texels is not None and spec.width * spec.height > max_texels:
                raise TextureFileError(
                    f"the image is {spec.width}x{spec.height} = {spec.width * spec.height} texels, "
                    f"more than the limit max_texture_texels={max_texels}"
                )
            out = into(spec.height, spec.width) if into is not None else np.empty((spec.height, spec.width, 3), np.float32)
            rgb = out[..., :3]
            integer = spec.format.basetype in (oiio.UINT8, oiio.UINT16, oiio.INT8, oiio.INT16)
            srgb = colorspace == "srgb" or (colorspace == "auto" and integer)
            for y0, px in _bands(inp, spec):
                if px is None or inp.has_error:
                    raise TextureFileError(f"cannot decode the image (truncated or corrupt): {_first_line(inp.geterror())}")
                px = np.asarray(px, np.float32).reshape(-1, spec.width, px.shape[-1] if px.ndim == 3 else 1)
                _store_band(px, rgb[y0 - spec.y : y0 - spec.y + px.shape[0]], srgb, clamp)
            return rgb
        finally:
            inp.close()

    return read(str(data)) if isinstance(data, Path) else bytes_to_file(data, read, "." + format)


def _bands(inp, spec):
    """(first row, pixels) of each band of rows (or of tile rows) of the image's RGB channels, as floats."""
    import OpenImageIO as oiio

    chend = min(spec.nchannels, 3)
    step = max(1, BAND_TEXELS // spec.width)
    if spec.tile_width > 0:  # tiled (EXR, TIFF): bands of whole tile rows
        step = max(1, step // spec.tile_height) * spec.tile_height
    y_end = spec.y + spec.height
    for y in range(spec.y, y_end, step):
        y1 = min(y + step, y_end)
        if spec.tile_width > 0:
            yield y, inp.read_tiles(0, 0, spec.x, spec.x + spec.width, y, y1, spec.z, spec.z + max(1, spec.depth), 0, chend, oiio.FLOAT)
        else:
            yield y, inp.read_scanlines(0, 0, y, y1, spec.z, 0, chend, oiio.FLOAT)


def _store_band(px: np.ndarray, out: np.ndarray, srgb: bool, clamp: bool) -> None:
    """A band's decoded channels (rows, width, 1..3) as linear RGB into ``out`` (rows, width, 3):
    grey (and grey + alpha) broadcast, checked finite, clamped, the sRGB curve undone."""
    if not np.all(np.isfinite(px)):
        raise TextureFileError("the image holds non-finite values")
    band = np.repeat(px[..., :1], 3, axis=2) if px.shape[2] < 3 else np.array(px, np.float32)
    np.clip(band, 0.0, 1.0 if clamp else None, out=band)
    out[...] = srgb_to_linear(band) if srgb else band
