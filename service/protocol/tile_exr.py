"""A tile result's EXR written in memory: single-part, scanline, uncompressed, float32.

`TileResult.to_exr_bytes` is on every tile's path (the worker encodes each
tile it uploads). OpenImageIO's Python binding writes only files, so each
tile went through a temporary file, the library's set-up and a read back:
about 1.4–1.9 ms of CPU per tile, on the cores that render. The format of a
tile is fixed and simple (OpenEXR 2 file layout, "Technical Introduction"):

    magic 76 2f 31 01, version 2 (int32; flag 0x400 when a name is over 31 bytes)
    header: attributes ``name\\0 type\\0 size(int32) value``, ended by a 0 byte
    offset table: one uint64 per scanline (uncompressed: one line per block)
    scanlines: ``y(int32) size(int32)``, then each channel's row, channels sorted by name

so it is written here with numpy in one pass, no file. Reading stays with
OpenImageIO (the API vets every upload with it: untrusted input), and a test
checks that what this writes reads back equal to what OpenImageIO writes.
"""

from __future__ import annotations

import struct

import numpy as np

_MAGIC = b"\x76\x2f\x31\x01"
_VERSION, _LONG_NAMES = 2, 0x400  # the version field's flag: an attribute or channel name over 31 bytes
_FLOAT = 2  # EXR pixel type FLOAT (32-bit)


def _attr(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def _value(name: str, value: object) -> bytes:
    """One ``clfarm:*`` attribute as OpenImageIO would store it: int, float (32-bit) or string."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise TypeError(f"{name}: an EXR attribute here is an int, a float or a string, not {type(value).__name__}")
    if isinstance(value, int):
        return _attr(name, "int", struct.pack("<i", value))
    if isinstance(value, float):
        return _attr(name, "float", struct.pack("<f", value))
    return _attr(name, "string", value.encode())


def exr_bytes(
    pixels: np.ndarray, channels: tuple[str, ...], x0: int, y0: int, full_width: int, full_height: int, attributes: dict[str, object]
) -> bytes:
    """The EXR file of ``pixels`` ((h, w, len(channels)) float32) over the data window whose
    top-left pixel is (x0, y0) on a ``full_width`` x ``full_height`` display window."""
    h, w, c = pixels.shape
    if c != len(channels) or h < 1 or w < 1:
        raise ValueError(f"pixels {pixels.shape} do not match {len(channels)} channels")
    order = sorted(range(c), key=lambda i: channels[i].encode())  # EXR lists channels sorted (byte order)
    chlist = b"".join(channels[i].encode() + b"\0" + struct.pack("<iB3xii", _FLOAT, 0, 1, 1) for i in order) + b"\0"
    header = (
        b"".join(
            [
                _attr("channels", "chlist", chlist),
                _attr("compression", "compression", b"\0"),
                _attr("dataWindow", "box2i", struct.pack("<4i", x0, y0, x0 + w - 1, y0 + h - 1)),
                _attr("displayWindow", "box2i", struct.pack("<4i", 0, 0, full_width - 1, full_height - 1)),
                _attr("lineOrder", "lineOrder", b"\0"),
                _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
                _attr("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
                _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)),
                *(_value(k, v) for k, v in attributes.items()),
            ]
        )
        + b"\0"
    )
    long_names = any(len(n.encode()) > 31 for n in (*channels, *attributes))
    magic = _MAGIC + struct.pack("<i", _VERSION | (_LONG_NAMES if long_names else 0))
    line = 8 + 4 * w * c  # y, size, then the channels' rows
    start = len(magic) + len(header) + 8 * h
    offsets = (start + line * np.arange(h, dtype="<u8")).astype("<u8")
    # Each scanline as int32 words: y, byte count, then channel-major rows of float32 bits.
    lines = np.empty((h, 2 + w * c), "<i4")
    lines[:, 0] = np.arange(y0, y0 + h)
    lines[:, 1] = 4 * w * c
    rows = np.ascontiguousarray(pixels[:, :, order].transpose(0, 2, 1), dtype="<f4")  # (h, c, w)
    lines[:, 2:] = rows.reshape(h, c * w).view("<i4")
    return magic + header + offsets.tobytes() + lines.tobytes()
