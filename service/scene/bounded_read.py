"""Inflating compressed asset data in bounded steps: a decompression bomb stops at its bound.

A 1 MB gzip stream can inflate to gigabytes. Every compressed input the farm
accepts (today: gzip and bzip2 NRRD data) is inflated here, a chunk at a time,
and never past ``limit`` bytes: the size its header promises, ``prod(sizes) ×
itemsize`` for a grid. A stream that would inflate to more raises `TooLarge`
after at most ``limit + 1`` bytes were produced, so a bomb costs its bound in
memory, not its expansion. Images (PNG's zlib, EXR's codecs) are decoded by
OpenImageIO into a buffer sized from their header, which `texturefile` checks
against ``max_texture_texels`` first; `.npy` and meshes are not compressed.
"""

from __future__ import annotations

import bz2
import zlib

# Compressed bytes fed per step; the output of one step is capped separately.
CHUNK = 1 << 16

CODECS = ("gzip", "bzip2")


class TooLarge(ValueError):
    """The data inflates to more than its bound."""


class Corrupt(ValueError):
    """The compressed stream does not decode, or ends early."""


def inflate(data: bytes, codec: str, limit: int) -> bytearray:
    """The decompressed ``data`` (``gzip`` or ``bzip2``), at most ``limit`` bytes.

    Raises `TooLarge` as soon as the output would pass ``limit`` and `Corrupt`
    when the stream is malformed or ends before its end-of-stream marker.
    Bytes after the end of the stream are ignored (as pynrrd does). The buffer it filled is
    returned as it is (a bytearray): a copy to ``bytes`` held the grid twice at its peak.
    """
    if codec not in CODECS:
        raise ValueError(f"unknown codec {codec!r} (one of {', '.join(CODECS)})")
    out = bytearray()

    def room() -> int:
        # One byte past the bound proves the bound is passed; never 0 (zlib reads 0 as unbounded).
        return limit + 1 - len(out)

    def take(piece: bytes) -> None:
        out.extend(piece)
        if len(out) > limit:
            raise TooLarge(f"the {codec} data inflates to more than {limit} bytes")

    try:
        if codec == "gzip":
            z = zlib.decompressobj(zlib.MAX_WBITS | 16)
            for start in range(0, len(data), CHUNK):
                tail = data[start : start + CHUNK]
                while tail and not z.eof:
                    take(z.decompress(tail, room()))
                    tail = z.unconsumed_tail
                if z.eof:
                    break
            while not z.eof:  # output still held inside the decompressor
                piece = z.decompress(b"", room())
                if not piece:
                    break
                take(piece)
            done = z.eof
        else:
            b = bz2.BZ2Decompressor()
            for start in range(0, len(data), CHUNK):
                take(b.decompress(data[start : start + CHUNK], room()))
                while not b.eof and not b.needs_input:
                    take(b.decompress(b"", room()))
                if b.eof:
                    break
            done = b.eof
    except (OSError, EOFError, zlib.error) as e:
        raise Corrupt(f"the {codec} data does not decode ({e})") from None
    if not done:
        raise Corrupt(f"the {codec} data ends early (truncated)")
    return out
