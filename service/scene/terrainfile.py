"""Reading a terrain's survey points (x, y, h) from a file: CSV or .npy.

* ``csv``: one point per line, ``x,y,h`` (commas; spaces around them are fine);
  an optional first line of column names (``x,y,h``), blank lines and ``#``
  comment lines are skipped.
* ``npy``: a real-number array of shape (n, 3) (numpy's format; never pickles).

A hostile file is refused before anything costly: the number of points is known
first (the .npy header's shape, before numpy allocates the array; the CSV's
lines, before a number is parsed) and checked against what the triangulation
would make (at most 2n − 5 triangles, ``max_triangles``); then every value must
be a finite number within ``max_coordinate``, and the (x, y) must span an area
(not all on one line). The API reads an uploaded asset with this same function
(`service.asset_checks`) and workers read the file with it, so a scene whose
points would fail a worker is a 422 naming ``shapes[i].asset`` at submit.
"""

from __future__ import annotations

import io

import numpy as np

from .volumefile import VolumeFileError, _npy_header

FORMATS = ("csv", "npy")
_REAL_KINDS = "biuf"


class TerrainFileError(ValueError):
    pass


def terrain_triangles(n_points: int) -> int:
    """The most triangles Delaunay makes of n points: 2n − 5 (the contract's count)."""
    return max(1, 2 * n_points - 5)


def _check_count(n: int, max_triangles: int) -> None:
    if n < 3:
        raise TerrainFileError(f"the file holds {n} points; a terrain needs at least 3")
    if terrain_triangles(n) > max_triangles:
        raise TerrainFileError(
            f"the file's {n} points make up to {terrain_triangles(n)} triangles, beyond the limit max_triangles={max_triangles}"
        )


def _csv_lines(data: bytes) -> list[bytes]:
    lines = [line.strip() for line in data.split(b"\n")]
    lines = [line for line in lines if line and not line.startswith(b"#")]
    if lines and not _numbers_only(lines[0]):
        lines = lines[1:]  # a header of column names
    return lines


def _numbers_only(line: bytes) -> bool:
    try:
        [float(f) for f in line.split(b",")]
    except ValueError:
        return False
    return True


def _read_csv(data: bytes, max_triangles: int) -> np.ndarray:
    if b"\0" in data:
        raise TerrainFileError("not a text file (it holds NUL bytes)")
    # a first bound from the raw line count (one C-speed pass: a huge file costs no list of its lines)
    most = (max_triangles + 5) // 2
    raw = data.count(b"\n") + 1
    if raw > 2 * most + 1000:
        raise TerrainFileError(f"the file's {raw} lines are beyond the limit max_triangles={max_triangles} (at most {most} points)")
    lines = _csv_lines(data)
    _check_count(len(lines), max_triangles)  # before any number is parsed
    fields = np.array([line.count(b",") for line in lines])
    bad = np.nonzero(fields != 2)[0]
    if len(bad):
        raise TerrainFileError(f"line {int(bad[0]) + 1} of the points: needs 3 comma-separated numbers x,y,h")
    try:
        return np.array(b",".join(lines).split(b","), dtype=np.float64).reshape(-1, 3)
    except ValueError as e:
        raise TerrainFileError(f"the points hold a value that is not a number ({str(e)[:80]})") from None


def _read_npy(data: bytes, max_triangles: int) -> np.ndarray:
    try:
        shape, dtype, _, offset = _npy_header(data)
    except VolumeFileError as e:
        raise TerrainFileError(str(e)) from None
    if len(shape) != 2 or shape[1] != 3:
        raise TerrainFileError(f"the .npy array has shape {shape}; terrain points need shape (n, 3): x, y, h")
    if dtype.kind not in _REAL_KINDS or dtype.hasobject:
        raise TerrainFileError(f"the .npy array has dtype {dtype}; terrain points need real numbers")
    _check_count(int(shape[0]), max_triangles)  # before numpy allocates the array
    need = int(shape[0]) * 3 * dtype.itemsize
    if len(data) - offset != need:
        raise TerrainFileError(f"the .npy data has {len(data) - offset} bytes; shape {shape} of {dtype} needs {need}")
    try:
        return np.load(io.BytesIO(data), allow_pickle=False).astype(np.float64)
    except Exception as e:
        raise TerrainFileError(f"cannot read the .npy array: {str(e)[:200]}") from None


def load_points(data: bytes, fmt: str, max_triangles: int, max_coordinate: float) -> np.ndarray:
    """(n, 3) float64 survey points of a CSV or .npy file, checked (`TerrainFileError` says why not)."""
    if fmt not in FORMATS:
        raise TerrainFileError(f"unknown terrain points format {fmt!r} (csv or npy)")
    p = _read_csv(data, max_triangles) if fmt == "csv" else _read_npy(data, max_triangles)
    finite = np.isfinite(p).all(axis=1)
    if not finite.all():
        raise TerrainFileError(f"point {int(np.argmin(finite))} is not finite (NaN or infinity)")
    far = np.abs(p).max(axis=1) > max_coordinate
    if far.any():
        raise TerrainFileError(f"point {int(np.argmax(far))} is beyond the limit max_coordinate={max_coordinate:g}")
    xy = p[:, :2] - p[:, :2].mean(0)
    s = np.linalg.svd(xy, compute_uv=False)
    if s[-1] <= 1e-9 * max(float(s[0]), 1e-300):
        raise TerrainFileError("the (x, y) are all on one line; a terrain needs an area")
    return p
