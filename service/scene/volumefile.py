"""Reading volume density grids: .npy (numpy), raw voxels and NRRD (through pynrrd).

`grid_dims` reads only what it takes to know the dimensions (the .npy or
NRRD header; raw dims come from the scene), so an API can check a grid
against ``max_volume_voxels`` without loading it. `load_grid` returns a
C-contiguous float32 array indexed ``[z, y, x]``. A file that does not
parse, is not 3-D, does not match its stated size or holds non-finite
values raises `VolumeFileError` with the reason.
"""

from __future__ import annotations

import ast
import io

import numpy as np

from .volume import Volume, check_voxel_count


class VolumeFileError(ValueError):
    pass


_REAL_KINDS = "biuf"


def _npy_header(data: bytes) -> tuple[tuple[int, ...], np.dtype, bool, int]:
    """(shape, dtype, fortran_order, data offset) of a .npy file, from its header only."""
    if data[:6] != b"\x93NUMPY" or len(data) < 10:
        raise VolumeFileError("not a .npy file (bad magic)")
    major = data[6]
    if major == 1:
        hlen, start = int.from_bytes(data[8:10], "little"), 10
    elif major in (2, 3):
        hlen, start = int.from_bytes(data[8:12], "little"), 12
    else:
        raise VolumeFileError(f"unsupported .npy version {major}")
    try:
        header = ast.literal_eval(data[start : start + hlen].decode("latin1"))
        shape = tuple(int(n) for n in header["shape"])
        dtype = np.dtype(header["descr"])
        fortran = bool(header["fortran_order"])
    except Exception as e:  # malformed header of any kind
        raise VolumeFileError(f"cannot parse the .npy header: {e}") from None
    return shape, dtype, fortran, start + hlen


def _nrrd_header(data: bytes) -> dict:
    try:
        import nrrd
    except ImportError:  # pragma: no cover - pynrrd is a dependency
        raise VolumeFileError("NRRD grids need the pynrrd package (pip install pynrrd)") from None
    try:
        return nrrd.read_header(io.BytesIO(data))
    except Exception as e:
        raise VolumeFileError(f"cannot parse the NRRD header: {e}") from None


def grid_dims(data: bytes, volume: Volume) -> tuple[int, int, int]:
    """(nx, ny, nz) of the grid in ``data``, reading headers only."""
    if volume.format == "raw":
        return tuple(int(n) for n in volume.dims)  # type: ignore[return-value]
    if volume.format == "npy":
        shape = _npy_header(data)[0]
        if len(shape) != 3:
            raise VolumeFileError(f"the .npy array has shape {shape}; a volume needs 3 dimensions (nz, ny, nx)")
        return shape[2], shape[1], shape[0]
    header = _nrrd_header(data)
    sizes = [int(n) for n in header.get("sizes", [])]
    if len(sizes) != 3:
        raise VolumeFileError(f"the NRRD file has sizes {sizes}; a volume needs 3 dimensions (x, y, z)")
    return sizes[0], sizes[1], sizes[2]


def load_grid(data: bytes, volume: Volume, max_voxels: int | None = None) -> np.ndarray:
    """The density grid (before ``density_scale``) as float32 [z, y, x]."""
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
        _, dtype, _, _ = _npy_header(data)
        if dtype.kind not in _REAL_KINDS or dtype.hasobject:
            raise VolumeFileError(f"the .npy array has dtype {dtype}; a volume needs real numbers")
        try:
            grid = np.load(io.BytesIO(data), allow_pickle=False)
        except Exception as e:
            raise VolumeFileError(f"cannot read the .npy array: {e}") from None
    else:
        import nrrd

        stream = io.BytesIO(data)
        try:
            header = nrrd.read_header(stream)
            grid = nrrd.read_data(header, stream, index_order="C")
        except Exception as e:
            raise VolumeFileError(f"cannot read the NRRD data: {e}") from None
        if grid.dtype.kind not in _REAL_KINDS:
            raise VolumeFileError(f"the NRRD file has type {grid.dtype}; a volume needs real numbers")
        if grid.shape != (nz, ny, nx):
            raise VolumeFileError(f"the NRRD data has shape {grid.shape}, expected {(nz, ny, nx)}")
    out = np.ascontiguousarray(grid, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise VolumeFileError("the grid holds NaN or infinite values")
    return out


def grid_problem(data: bytes, volume: Volume, max_voxels: int) -> str | None:
    """Why the grid in ``data`` cannot be used (headers and sizes only), or None."""
    try:
        dims = grid_dims(data, volume)
        check_voxel_count(dims, max_voxels, "grid")
    except ValueError as e:
        return str(e)
    if volume.format == "raw":
        need = dims[0] * dims[1] * dims[2] * np.dtype(volume.dtype).itemsize
        if len(data) != need:
            return f"the raw file has {len(data)} bytes; dims {dims[0]}x{dims[1]}x{dims[2]} of {volume.dtype} need {need}"
    return None
