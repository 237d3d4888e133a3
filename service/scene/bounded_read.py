"""Inflating compressed asset data in bounded steps: a decompression bomb stops at its bound.

A 1 MB gzip stream can inflate to gigabytes. Every compressed input the farm
accepts (today: gzip and bzip2 NRRD data) is inflated here, a chunk at a time (`Inflater`: a
piece at a time, for a reader that converts each piece),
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


STEP = 1 << 20
"""Bytes of output one decompression step makes at most: what an `Inflater` holds beyond what is read."""


class Inflater:
    """A compressed stream (``gzip`` or ``bzip2``) read a piece at a time, at most ``limit`` bytes in all.

    `read` gives the next bytes; `finish` reads what is left (still bounded) and checks that the stream
    ends with its end-of-stream marker. Nothing of the data's inflated size is held: a reader that
    converts each piece (a volume grid's slabs, service/scene/volumefile.py) needs the grid once, not
    the inflated bytes beside it. Raises `TooLarge` as soon as the output passes ``limit`` and `Corrupt`
    when the stream is malformed or ends early. Bytes after the end of the stream are ignored."""

    def __init__(self, data: bytes | memoryview, codec: str, limit: int):
        if codec not in CODECS:
            raise ValueError(f"unknown codec {codec!r} (one of {', '.join(CODECS)})")
        self.codec, self.limit = codec, limit
        self.produced = 0  # bytes inflated so far (read or buffered)
        self._data, self._pos = data, 0
        self._tail = b""  # input fed but not consumed (zlib's unconsumed_tail)
        self._z = zlib.decompressobj(zlib.MAX_WBITS | 16) if codec == "gzip" else None
        self._b = bz2.BZ2Decompressor() if codec == "bzip2" else None
        self._buf = bytearray()
        self._done = False  # no more output will come (end of stream, or of the input)
        self.eof = False  # the end-of-stream marker was reached

    def _room(self) -> int:
        # One byte past the bound proves the bound is passed; never 0 (zlib reads 0 as unbounded).
        return min(STEP, self.limit + 1 - self.produced)

    def _take(self, piece: bytes) -> None:
        self._buf += piece
        self.produced += len(piece)
        if self.produced > self.limit:
            raise TooLarge(f"the {self.codec} data inflates to more than {self.limit} bytes")

    def _next_input(self) -> bytes | None:
        if self._pos >= len(self._data):
            return None
        chunk = bytes(self._data[self._pos : self._pos + CHUNK])
        self._pos += CHUNK
        return chunk

    def _step(self) -> None:
        """One decompression step: some output added to the buffer, or ``_done`` set."""
        try:
            if self._z is not None:
                z = self._z
                if z.eof:
                    self._done = self.eof = True
                    return
                if not self._tail:
                    chunk = self._next_input()
                    if chunk is None:  # input all fed: output still held inside the decompressor, if any
                        piece = z.decompress(b"", self._room())
                        self._done, self.eof = not piece, z.eof
                        self._take(piece)
                        return
                    self._tail = chunk
                self._take(z.decompress(self._tail, self._room()))
                self._tail = z.unconsumed_tail
                self.eof = z.eof
                return
            b = self._b
            assert b is not None
            if b.eof:
                self._done = self.eof = True
                return
            if b.needs_input:
                chunk = self._next_input()
                if chunk is None:
                    self._done = True
                    return
                self._take(b.decompress(chunk, self._room()))
            else:
                self._take(b.decompress(b"", self._room()))
            self.eof = b.eof
        except (OSError, EOFError, zlib.error) as e:
            raise Corrupt(f"the {self.codec} data does not decode ({e})") from None

    def readinto(self, out) -> int:
        """Fill ``out`` (a writable buffer: a numpy slab) with the next bytes; how many (fewer only where
        the stream ends first). The decompressor steps only when its output is used up, so what it
        holds stays under `STEP`: nothing of the slab's size is made beside ``out``."""
        view = memoryview(out).cast("B")
        got = 0
        while got < len(view):
            if not self._buf:
                if self._done:
                    break
                self._step()
                continue
            k = min(len(self._buf), len(view) - got)
            view[got : got + k] = self._buf[:k]
            del self._buf[:k]
            got += k
        return got

    def read(self, n: int) -> bytearray:
        """The next ``n`` bytes of output (fewer only where the stream ends first)."""
        out = bytearray(n)
        del out[self.readinto(out) :]
        return out

    def finish(self) -> None:
        """Inflate the rest (bounded by ``limit``, dropped) and check the stream ended properly."""
        while not self._done:
            self._step()
            self._buf.clear()
        self._buf.clear()
        if not self.eof:
            raise Corrupt(f"the {self.codec} data ends early (truncated)")


def inflate(data: bytes, codec: str, limit: int) -> bytearray:
    """The decompressed ``data`` (``gzip`` or ``bzip2``), at most ``limit`` bytes.

    Raises `TooLarge` as soon as the output would pass ``limit`` and `Corrupt`
    when the stream is malformed or ends before its end-of-stream marker.
    Bytes after the end of the stream are ignored (as pynrrd does). The buffer it filled is
    returned as it is (a bytearray): a copy to ``bytes`` held the grid twice at its peak.
    `Inflater` reads it a piece at a time instead.
    """
    reader = Inflater(data, codec, limit)
    out = bytearray()
    while not reader._done:  # (grown as it comes: a bomb's bound is never allocated up front)
        reader._step()
        out += reader._buf
        reader._buf.clear()
    reader.finish()
    return out
