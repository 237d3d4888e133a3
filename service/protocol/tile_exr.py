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

so it is written here with numpy in one pass, no file, and read back the same
way (`read_exr_bytes`: the API vets every upload, untrusted input): a file in
exactly this layout, every size, offset and scanline header checked, is read
here; any other EXR (a bdpt tile's two subimages, a file from another writer)
goes to OpenImageIO. Tests check that both writers' files read back equal
through both readers.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass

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


@dataclass(frozen=True)
class ExrTile:
    """What `read_exr_bytes` found: float32 pixels over the data window, as OpenImageIO reports them."""

    pixels: np.ndarray  # (height, width, len(channels)) float32
    channels: tuple[str, ...]  # in file order (sorted by name)
    x: int  # the data window's top-left pixel
    y: int
    attributes: dict[str, object]  # the int, float and string attributes besides the standard ones


_MAX_EDGE = 1 << 20  # film edges above this are not tiles of ours
_MAX_NAME = 256  # OpenEXR's limit on attribute and channel names (with the long-names flag)


def _cstring(data: bytes, at: int) -> tuple[str, int] | None:
    end = data.find(b"\0", at, at + _MAX_NAME)
    if end < 0:
        return None
    try:
        return data[at:end].decode(), end + 1
    except UnicodeDecodeError:
        return None


def _header(data: bytes) -> tuple[dict[str, tuple[str, bytes]], int] | None:
    """The header's attributes {name: (type, value)} and where the offset table starts; None if malformed."""
    # Written for speed (it runs for every uploaded tile): a name and a type are found with
    # two finds, decoded once each; the checks are those of reading them one string at a time.
    attrs: dict[str, tuple[str, bytes]] = {}
    at, n, find = 8, len(data), data.find
    while at < n:
        if data[at] == 0:
            return attrs, at + 1
        name_end = find(b"\0", at, at + _MAX_NAME)
        kind_end = -1 if name_end < 0 else find(b"\0", name_end + 1, name_end + 1 + _MAX_NAME)
        if kind_end < 0 or kind_end + 5 > n:
            return None
        size = int.from_bytes(data[kind_end + 1 : kind_end + 5], "little", signed=True)
        value_at, end = kind_end + 5, kind_end + 5 + size
        try:
            name, kind = data[at:name_end].decode(), data[name_end + 1 : kind_end].decode()
        except UnicodeDecodeError:
            return None
        if size < 0 or end > n or name in attrs:
            return None
        attrs[name] = (kind, data[value_at:end])
        at = end
    return None


@functools.lru_cache(maxsize=64)  # every tile of a job has the same channel list
def _channels(chlist: bytes) -> tuple[str, ...] | None:
    """The names of a chlist of float32 channels sampled 1:1; None for anything else."""
    names: list[str] = []
    at = 0
    while at < len(chlist) and chlist[at] != 0:
        name = _cstring(chlist, at)
        if name is None or name[1] + 16 > len(chlist):
            return None
        kind, linear, reserved, xs, ys = struct.unpack_from("<iB3sii", chlist, name[1])
        if kind != _FLOAT or linear != 0 or reserved != b"\0\0\0" or xs != 1 or ys != 1:
            return None
        names.append(name[0])
        at = name[1] + 16
    # OpenEXR keeps channels sorted by name, and the scanlines follow that order whatever the list's.
    if at != len(chlist) - 1 or not names or [n.encode() for n in names] != sorted({n.encode() for n in names}):
        return None
    return tuple(names)


def _attribute_value(kind: str, value: bytes) -> object:
    if kind == "int" and len(value) == 4:
        return struct.unpack("<i", value)[0]
    if kind == "float" and len(value) == 4:
        return float(struct.unpack("<f", value)[0])
    if kind == "string":
        return value.decode(errors="replace")
    return None


# The standard attributes as `exr_bytes` writes them: (type, value bytes, or None where the value varies).
_EXPECTED = {
    "channels": ("chlist", None),
    "compression": ("compression", b"\0"),
    "dataWindow": ("box2i", None),
    "displayWindow": ("box2i", None),
    "lineOrder": ("lineOrder", b"\0"),
    "pixelAspectRatio": ("float", struct.pack("<f", 1.0)),
    "screenWindowCenter": ("v2f", struct.pack("<2f", 0.0, 0.0)),
    "screenWindowWidth": ("float", struct.pack("<f", 1.0)),
}


def _standard_attributes(attrs: dict[str, tuple[str, bytes]]) -> bool:
    """Every attribute OpenEXR requires is there, of its type, with the value this writer gives it."""
    for name, (kind, value) in _EXPECTED.items():
        if name not in attrs or attrs[name][0] != kind or (value is not None and attrs[name][1] != value):
            return False
    if len(attrs["dataWindow"][1]) != 16 or len(attrs["displayWindow"][1]) != 16:
        return False
    x0, y0, x1, y1 = struct.unpack("<4i", attrs["dataWindow"][1])
    fx0, fy0, fx1, fy1 = struct.unpack("<4i", attrs["displayWindow"][1])
    # A tile's data window (its region) lies in the film, the display window from (0, 0).
    if (fx0, fy0) != (0, 0) or not (0 <= fx1 < _MAX_EDGE and 0 <= fy1 < _MAX_EDGE):
        return False
    return 0 <= x0 <= x1 <= fx1 and 0 <= y0 <= y1 <= fy1


def read_exr_bytes(data: bytes) -> ExrTile | None:
    """The tile of an EXR file in exactly the layout `exr_bytes` writes, or None for any other
    file (another layout, compression, pixel type, or anything inconsistent or truncated).

    For the API's uploads: OpenImageIO reading a 17 KB tile costs about a millisecond of
    set-up, a tenth of the upload's cost. Every size, offset and scanline header is checked
    against the one contiguous layout, so a file this accepts has one meaning; whatever it
    does not accept goes to OpenImageIO (which reads, or refuses, any EXR), so nothing is
    refused here that OpenImageIO would have read.
    """
    if len(data) < 8 or data[:4] != _MAGIC:
        return None
    (version,) = struct.unpack_from("<i", data, 4)
    if version not in (_VERSION, _VERSION | _LONG_NAMES):  # tiled, deep or multi-part: not ours
        return None
    parsed = _header(data)
    if parsed is None:
        return None
    attrs, table = parsed
    if not _standard_attributes(attrs):
        return None
    channels = _channels(attrs["channels"][1])
    if channels is None:
        return None
    x0, y0, x1, y1 = struct.unpack("<4i", attrs["dataWindow"][1])
    w, h, c = x1 - x0 + 1, y1 - y0 + 1, len(channels)
    line = 8 + 4 * w * c
    if w < 1 or h < 1 or len(data) != table + 8 * h + line * h:
        return None
    start = table + 8 * h
    if not np.array_equal(np.frombuffer(data, "<u8", h, table), start + line * np.arange(h, dtype=np.uint64)):
        return None
    lines = np.frombuffer(data, "<i4", h * (line // 4), start).reshape(h, line // 4)
    if not (np.array_equal(lines[:, 0], np.arange(y0, y0 + h)) and (lines[:, 1] == 4 * w * c).all()):
        return None
    pixels = lines[:, 2:].view("<f4").reshape(h, c, w).transpose(0, 2, 1)
    extra = {name: _attribute_value(kind, value) for name, (kind, value) in attrs.items() if name not in _EXPECTED}
    if any(v is None for name, v in extra.items() if name.startswith("clfarm:")):
        return None  # one of ours of a type this reader does not decode: OpenImageIO decides
    return ExrTile(np.ascontiguousarray(pixels, np.float32), channels, x0, y0, {k: v for k, v in extra.items() if v is not None})
