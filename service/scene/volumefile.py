"""Reading volume density grids: .npy (numpy), raw voxels and NRRD (through pynrrd).

`grid_dims` reads only what it takes to know the dimensions (the .npy or
NRRD header; raw dims come from the scene), so an API can check a grid
against ``max_volume_voxels`` before loading it; `grid_problem` then reads
the whole grid as a worker would, so the API refuses what a worker could not
render. `load_grid` returns a C-contiguous float32 array indexed ``[z, y, x]``. A file that does not
parse, is not 3-D, does not match its stated size or holds non-finite
values raises `VolumeFileError` with the reason.

Hostile files are refused, not followed. An NRRD header that names a
detached data file (``data file:``/``datafile:`` in any case, the ``LIST``
form included) is refused outright: a grid is the bytes that were uploaded,
never a path on the machine that reads it. Gzip and bzip2 NRRD data is
inflated in bounded steps (`bounded_read`) and stops at ``prod(sizes) ×
itemsize``; a .npy file must hold exactly the bytes its header promises
before numpy allocates anything. Only the encodings raw, ascii, gzip and
bzip2 are read.
"""

from __future__ import annotations

import io
import math
import mmap
import re
from collections.abc import Callable, Iterator

import numpy as np
from numpy.lib import format as npy_format

from .bounded_read import Corrupt, Inflater, TooLarge
from .volume import Volume, check_voxel_count


class VolumeFileError(ValueError):
    pass


_REAL_KINDS = "biuf"
_NPY_MAX_HEADER = 10_000  # numpy's own default max_header_size


def _npy_header(data: bytes | memoryview) -> tuple[tuple[int, ...], np.dtype, bool, int]:
    """(shape, dtype, fortran_order, data offset) of a .npy file, from its header only
    (numpy's own reader, `numpy.lib.format`, which stops at ``_NPY_MAX_HEADER`` bytes
    before it evaluates the header)."""
    # A mapped file (a worker's memoryview): its header's bytes only (a BytesIO of it would copy the whole
    # grid; a BytesIO of bytes shares them). The API, which refuses a header with its length, has bytes.
    head = data if isinstance(data, bytes) else bytes(data[: npy_format.MAGIC_LEN + 4 + _NPY_MAX_HEADER + 1])
    stream = io.BytesIO(head)
    try:
        major, _ = npy_format.read_magic(stream)
    except ValueError:
        raise VolumeFileError("not a .npy file (bad magic)") from None
    # Version 3.0 differs from 2.0 only in decoding the header as UTF-8, not latin-1: the
    # same for every header of a real-number dtype (ASCII), and any other is refused below.
    read_header = {1: npy_format.read_array_header_1_0, 2: npy_format.read_array_header_2_0, 3: npy_format.read_array_header_2_0}
    if major not in read_header:
        raise VolumeFileError(f"unsupported .npy version {major}")
    start = npy_format.MAGIC_LEN + (2 if major == 1 else 4)  # after the header's length field
    try:
        shape, fortran, dtype = read_header[major](stream, max_header_size=_NPY_MAX_HEADER)
    except Exception as e:  # malformed header of any kind
        hlen = stream.tell() - start  # how far numpy read: the header, when its length is what it refused
        if hlen > _NPY_MAX_HEADER:
            raise VolumeFileError(f"the .npy header is {hlen} bytes long, more than {_NPY_MAX_HEADER}") from None
        raise VolumeFileError(f"cannot parse the .npy header: {str(e)[:200]}") from None
    return tuple(shape), dtype, fortran, stream.tell()


# NRRD field names compare without spaces and case ("data file", "datafile", "DATA FILE").
_NRRD_FIELD = re.compile(rb"^([^:#][^:]*):")
_NRRD_ENCODINGS = {
    **{"raw": "raw", "ascii": "ascii", "text": "ascii", "txt": "ascii"},
    **{"gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2"},
}


_NRRD_MAX_HEADER = 64 * 1024
"""Bytes an NRRD header may take (a real one takes a few hundred): pynrrd parses some 50 000 lines a
second, so a header of 400 000 key/value lines held the API for 8 s, and an upload may be 512 MB."""


def _refuse_detached_data(data: bytes) -> None:
    """Refuse an NRRD header that points at another file for its data, one past `_NRRD_MAX_HEADER`, or
    sizes that are not plain integers (before pynrrd sees it)."""
    read = 0
    for line in io.BytesIO(data):
        read += len(line)
        if read > _NRRD_MAX_HEADER:
            raise VolumeFileError(f"the NRRD header is longer than {_NRRD_MAX_HEADER} bytes (no blank line ends it before)")
        line = line.rstrip(b"\r\n")
        if not line.strip():
            break  # the blank line that ends the header
        m = _NRRD_FIELD.match(line)
        field = re.sub(rb"\s+", b"", m.group(1)).lower() if m else b""
        if field == b"datafile":
            raise VolumeFileError("the NRRD header names a detached data file ('data file'); upload an NRRD file with its data attached")
        if m and field == b"sizes" and not all(re.fullmatch(rb"[0-9]{1,18}", w) for w in line[m.end() :].split()):
            # pynrrd casts each to int64: 2.5 was read as 2, 9223372036854775807 and longer wrapped to -2^63
            sizes = line[m.end() :].decode("ascii", "replace").strip()
            raise VolumeFileError(f"the NRRD sizes {sizes[:80]!r} are not all integers of at most 18 digits")


def _nrrd_header(data: bytes) -> dict:
    try:
        import nrrd
    except ImportError:  # pragma: no cover - pynrrd is a dependency
        raise VolumeFileError("NRRD grids need the pynrrd package (pip install pynrrd)") from None
    _refuse_detached_data(data)
    try:
        return nrrd.read_header(io.BytesIO(data))
    except Exception as e:
        raise VolumeFileError(f"cannot parse the NRRD header: {e}") from None


def _read_nrrd(data: bytes, dims: tuple[int, int, int]) -> np.ndarray | Iterator[np.ndarray]:
    """The NRRD grid as [z, y, x]; gzip or bzip2 data as an iterator of its slabs [k, y, x], inflated
    one slab at a time (`Inflater`: never past the grid's size), so a reader converting each slab
    holds no whole inflated grid (the float32 copy of a 512³ float32 grid was beside its inflated
    bytes: 2x the grid). A byte skip of -1 (the data's last bytes) is refused with compressed data, as
    teem refuses it (it would need the whole inflated length before the first voxel)."""
    import nrrd
    from nrrd.reader import _determine_datatype

    _refuse_detached_data(data)
    stream = io.BytesIO(data)
    try:
        header = nrrd.read_header(stream)
        dtype = _determine_datatype(header)
    except Exception as e:
        raise VolumeFileError(f"cannot read the NRRD data: {e}") from None
    given = str(header.get("encoding", ""))
    encoding = _NRRD_ENCODINGS.get(given.lower())
    if encoding is None:
        raise VolumeFileError(f"the NRRD encoding {given!r} is not supported (raw, ascii, gzip or bzip2)")
    byte_skip, line_skip = _skips(header, data, stream.tell())
    if encoding in ("gzip", "bzip2"):
        expected = math.prod(dims) * dtype.itemsize
        for _ in range(line_skip):
            stream.readline()
        compressed = memoryview(data)[stream.tell() :]  # (a view: the compressed bytes are not copied)
        if byte_skip == -1:  # (teem's reader, the format's own, refuses it the same way: nrrdByteSkip)
            raise VolumeFileError(f"the NRRD byte skip -1 (the data's last bytes) is only valid with raw encoding, not {given}")
        if dtype.kind not in _REAL_KINDS:
            raise VolumeFileError(f"the NRRD file has type {dtype}; a volume needs real numbers")
        return _inflated_slabs(Inflater(compressed, encoding, expected + byte_skip), byte_skip, dims, dtype)
    try:
        return nrrd.read_data(header, stream, index_order="C")
    except Exception as e:
        raise VolumeFileError(f"cannot read the NRRD data: {e}") from None


def _skips(header: dict, data: bytes, at: int) -> tuple[int, int]:
    """The header's (byte skip, line skip), checked against the data after the header (at ``at``): pynrrd
    reads a line per line skipped, also past the end, so a 100-byte file's ``line skip: 999999999999`` kept
    the API's thread reading empty lines for hours."""
    try:
        byte_skip = int(header.get("byteskip", header.get("byte skip", 0)))
        line_skip = int(header.get("lineskip", header.get("line skip", 0)))
    except (TypeError, ValueError):
        raise VolumeFileError("the NRRD byte skip or line skip is not an integer") from None
    if byte_skip < -1 or line_skip < 0:
        raise VolumeFileError("the NRRD byte skip or line skip is negative")
    if line_skip > data.count(b"\n", at):
        raise VolumeFileError(f"the NRRD line skip {line_skip} passes the end of the file")
    if byte_skip > len(data) - at:
        raise VolumeFileError(f"the NRRD byte skip {byte_skip} passes the end of the file")
    return byte_skip, line_skip


def _inflated_slabs(reader: Inflater, skip: int, dims: tuple[int, int, int], dtype: np.dtype) -> Iterator[np.ndarray]:
    """The grid's slabs [k, y, x] of `FINITE_CHECK_VOXELS` or fewer voxels (whole z planes) from ``reader``
    after ``skip`` bytes; the stream checked to its end after the last one."""
    nx, ny, nz = dims
    plane = nx * ny
    rows = max(1, FINITE_CHECK_VOXELS // plane)
    expected = math.prod(dims) * dtype.itemsize
    try:
        scratch, left = bytearray(min(skip, 1 << 20)), skip  # (in pieces: the header's byte skip is untrusted)
        while left:
            n = min(left, len(scratch))
            if reader.readinto(memoryview(scratch)[:n]) < n:
                raise VolumeFileError(
                    f"the NRRD data inflates to {reader.produced} bytes; sizes {dims} of {dtype} need {expected} after a byte skip {skip}"
                )
            left -= n
        del scratch
        for z in range(0, nz, rows):
            k = min(rows, nz - z)
            slab = np.empty((k, ny, nx), dtype)
            if reader.readinto(slab.reshape(-1).view(np.uint8)) < slab.nbytes:
                raise VolumeFileError(f"the NRRD data inflates to {reader.produced - skip} bytes; sizes {dims} of {dtype} need {expected}")
            yield slab
            del slab
        reader.finish()
    except (TooLarge, Corrupt) as e:
        raise VolumeFileError(f"the NRRD data: {e}") from None


def grid_dims(data: bytes, volume: Volume) -> tuple[int, int, int]:
    """(nx, ny, nz) of the grid in ``data``, reading headers only."""
    if volume.format == "raw":
        return tuple(int(n) for n in volume.dims)  # type: ignore[return-value, union-attr]
    if volume.format == "npy":
        shape = _npy_header(data)[0]
        if len(shape) != 3:
            raise VolumeFileError(f"the .npy array has shape {shape}; a volume needs 3 dimensions (nz, ny, nx)")
        _positive(shape, "the .npy array's shape")
        return shape[2], shape[1], shape[0]
    header = _nrrd_header(data)
    sizes = [int(n) for n in header.get("sizes", [])]
    if len(sizes) != 3:
        raise VolumeFileError(f"the NRRD file has sizes {sizes}; a volume needs 3 dimensions (x, y, z)")
    _positive(sizes, "the NRRD sizes")
    return sizes[0], sizes[1], sizes[2]


def _positive(dims, what: str) -> None:
    if any(n < 1 for n in dims):
        raise VolumeFileError(f"{what} {tuple(dims)} has a dimension < 1")


def load_grid(
    data: bytes | memoryview,
    volume: Volume,
    max_voxels: int | None = None,
    into: Callable[[tuple[int, int, int]], np.ndarray] | None = None,
) -> np.ndarray:
    """The density grid (before ``density_scale``) as float32 [z, y, x]: converted from its stored type and
    checked a slab at a time (`FINITE_CHECK_VOXELS`) into ``into((nz, ny, nx))``, the array a caller
    gives (a worker's aligned device array), else a fresh one; no whole-grid temporary (numpy's copy
    of a .npy, a mask of non-finite values) besides it. ``data`` may be a read-only mapping of the file
    (`memoryview` of an `mmap.mmap`, raw and .npy): each slab's pages are let go once it is converted, so
    the file's bytes never sit in memory beside the grid (they are read again from the file if touched)."""
    shape, slabs = _stored_slabs(data, volume, max_voxels)
    out = into(shape) if into is not None else np.empty(shape, np.float32)
    z = 0
    for stored in slabs:
        part = out[z : z + stored.shape[0]]
        part[...] = stored
        if stored.dtype.kind == "f" and not np.all(np.isfinite(part)):
            raise VolumeFileError("the grid holds NaN or infinite values")
        _let_go(data, stored)
        z += stored.shape[0]
    return out


def _let_go(data: bytes | memoryview, part: np.ndarray) -> None:
    """Drop the resident pages of ``part`` (a view of ``data``) when ``data`` maps a file: they are the
    file's, clean, and come back from it if read again (MADV_DONTNEED on a read-only mapping loses nothing)."""
    mapping = data.obj if isinstance(data, memoryview) else None
    if not isinstance(mapping, mmap.mmap) or not part.flags.c_contiguous or not hasattr(mmap, "MADV_DONTNEED"):
        return
    start = part.ctypes.data - np.frombuffer(data, np.uint8, count=1).ctypes.data
    first = start - start % mmap.PAGESIZE
    end = min(len(data), start + part.nbytes)
    if end > first:
        mapping.madvise(mmap.MADV_DONTNEED, first, end - first)


FINITE_CHECK_VOXELS = 1 << 22
"""Voxels `grid_problem` checks for finite values at once."""


def grid_problem(data: bytes, volume: Volume, max_voxels: int) -> str | None:
    """Why the grid in ``data`` cannot be used, or None: the whole grid is read (bounded) as a worker reads it,
    but kept in its stored type, its values checked a slab at a time: the API never holds the float32 copy
    (a uint8 grid's is four times the grid) nor a mask of the whole grid."""
    try:
        for stored in _stored_slabs(data, volume, max_voxels)[1]:
            if stored.dtype.kind == "f" and not np.all(np.isfinite(stored)):  # integers are always finite
                raise VolumeFileError("the grid holds NaN or infinite values")
    except VolumeFileError as e:
        return str(e)
    return None


def _stored_slabs(data: bytes, volume: Volume, max_voxels: int | None) -> tuple[tuple[int, int, int], Iterator[np.ndarray]]:
    """The grid's shape (nz, ny, nx) and its slabs [k, y, x] (whole z planes, `FINITE_CHECK_VOXELS` or
    fewer voxels each) in the type it is stored in, checked as `_stored_grid` checks it: views of the
    stored grid, or, for compressed NRRD data, each inflated when it is reached (so an error in the
    data may come from the iterator)."""
    grid = _stored_grid(data, volume, max_voxels)
    if not isinstance(grid, np.ndarray):
        nx, ny, nz = grid_dims(data, volume)
        return (nz, ny, nx), grid
    rows = max(1, FINITE_CHECK_VOXELS // max(1, grid.shape[1] * grid.shape[2]))
    return grid.shape, (grid[z : z + rows] for z in range(0, grid.shape[0], rows))


def _stored_grid(data: bytes, volume: Volume, max_voxels: int | None) -> np.ndarray | Iterator[np.ndarray]:
    """The grid [z, y, x] in the type it is stored in, its size and type checked: a view of ``data``
    where it is stored as it is (raw, .npy, raw NRRD), not a copy; compressed NRRD data as an iterator
    of its slabs (`_read_nrrd`)."""
    dims = grid_dims(data, volume)
    if max_voxels is not None:
        try:
            check_voxel_count(dims, max_voxels, "grid")
        except ValueError as e:
            raise VolumeFileError(str(e)) from None
    nx, ny, nz = dims
    if volume.format == "raw":
        dt = np.dtype(volume.dtype).newbyteorder("<" if volume.byte_order == "little" else ">")
        expected = nx * ny * nz * dt.itemsize
        if len(data) != expected:
            raise VolumeFileError(f"the raw file has {len(data)} bytes; dims {nx}x{ny}x{nz} of {volume.dtype} need {expected}")
        grid = np.frombuffer(data, dtype=dt).reshape(nz, ny, nx)
    elif volume.format == "npy":
        _, dtype, _, offset = _npy_header(data)
        if dtype.kind not in _REAL_KINDS or dtype.hasobject:
            raise VolumeFileError(f"the .npy array has dtype {dtype}; a volume needs real numbers")
        need = nx * ny * nz * dtype.itemsize
        if len(data) - offset != need:  # before numpy allocates the array its header promises
            raise VolumeFileError(f"the .npy data has {len(data) - offset} bytes; shape {(nz, ny, nx)} of {dtype} needs {need}")
        try:  # (the header promised exactly these bytes: checked above)
            fortran = _npy_header(data)[2]
            grid = np.frombuffer(data, dtype, count=nx * ny * nz, offset=offset).reshape((nz, ny, nx), order="F" if fortran else "C")
        except Exception as e:
            raise VolumeFileError(f"cannot read the .npy array: {e}") from None
    else:
        read = _read_nrrd(data, dims)
        if not isinstance(read, np.ndarray):
            return read  # (its type checked by _read_nrrd)
        grid = read
        if grid.dtype.kind not in _REAL_KINDS:
            raise VolumeFileError(f"the NRRD file has type {grid.dtype}; a volume needs real numbers")
        if grid.shape != (nz, ny, nx):
            raise VolumeFileError(f"the NRRD data has shape {grid.shape}, expected {(nz, ny, nx)}")
    return grid
