"""Reading triangle meshes from Wavefront OBJ and PLY files (through trimesh).

Polygons are triangulated by the loader; vertex normals are kept when the
file has them (smooth shading) and dropped otherwise (flat shading from the
geometric normal); so are texture coordinates (OBJ ``vt``, PLY's). A file that does not parse, or holds no triangles, raises
`MeshFileError` with the reason; so does a vertex beyond ``max_coordinate``
when the caller gives that bound (the API does: a vertex at 1e308 is finite,
but no kernel can intersect it). Mesh files are read as they are, never
decompressed: a gzip'd OBJ or PLY does not parse, so it cannot inflate.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class MeshFileError(ValueError):
    pass


@dataclass
class MeshData:
    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64
    normals: np.ndarray | None  # (n, 3) float64 or None
    uvs: np.ndarray | None = None  # (n, 2) float64 or None


def _triangulate(faces) -> np.ndarray:
    """Fan-triangulate polygons (convex polygons, as OBJ and PLY files hold)."""
    arr = np.asarray(faces, dtype=object) if not isinstance(faces, np.ndarray) else faces
    if isinstance(arr, np.ndarray) and arr.dtype != object and arr.ndim == 2:
        k = arr.shape[1]
        if k < 3:
            raise MeshFileError("the mesh file has faces with fewer than 3 vertices")
        arr = arr.astype(np.int64)
        return np.concatenate([arr[:, [0, i, i + 1]] for i in range(1, k - 1)]) if k > 3 else arr
    tris: list[tuple[int, int, int]] = []
    for poly in faces:
        poly = [int(i) for i in poly]
        if len(poly) < 3:
            raise MeshFileError("the mesh file has faces with fewer than 3 vertices")
        tris.extend((poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1))
    return np.asarray(tris, np.int64).reshape(-1, 3)


def _parts(source: str | Path | bytes, fmt: str) -> list[dict]:
    """The loader's keyword dictionaries, one per object in the file."""
    import warnings

    from trimesh.exchange.obj import load_obj
    from trimesh.exchange.ply import load_ply

    if isinstance(source, (bytes, bytearray)):
        stream = io.BytesIO(source)
    else:
        path = Path(source)
        if not path.is_file():
            raise MeshFileError(f"mesh file not found: {path}")
        stream = io.BytesIO(path.read_bytes())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if fmt == "ply":
            return [load_ply(stream)]
        loaded = load_obj(io.TextIOWrapper(stream, encoding="utf-8", errors="replace"))
        return list(loaded.get("geometry", {}).values()) if "geometry" in loaded else [loaded]


def load_mesh(source: str | Path | bytes, format: str, max_coordinate: float | None = None) -> MeshData:
    """Load an OBJ or PLY mesh from a path or from the file's bytes."""
    fmt = format.lower()
    if fmt not in ("obj", "ply"):
        raise MeshFileError(f"unsupported mesh format {format!r} (obj or ply)")
    try:
        parts = _parts(source, fmt)
    except MeshFileError:
        raise
    except Exception as e:  # the loaders raise many kinds on malformed input
        raise MeshFileError(f"cannot parse {fmt.upper()} mesh: {e}") from None
    vertices, faces, normals, uvs = [], [], [], []
    offset = 0
    keep_normals = keep_uvs = True
    for part in parts:
        v = np.asarray(part.get("vertices", np.zeros((0, 3))), np.float64).reshape(-1, 3)
        f = part.get("faces")
        if f is None or len(f) == 0:
            continue
        f = _triangulate(f)
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshFileError("the mesh file has faces that are not triangles and could not be triangulated")
        if f.min() < 0 or f.max() >= len(v):
            raise MeshFileError("the mesh file has face indices out of range")
        n = part.get("vertex_normals")
        if n is None or np.asarray(n).shape != v.shape:
            keep_normals = False
        else:
            normals.append(np.asarray(n, np.float64))
        uv = getattr(part.get("visual"), "uv", None)
        if uv is None or np.asarray(uv).shape != (len(v), 2):
            keep_uvs = False
        else:
            uvs.append(np.asarray(uv, np.float64))
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    if not faces:
        raise MeshFileError("the mesh file holds no triangles")
    v = np.concatenate(vertices)
    if not np.all(np.isfinite(v)):
        raise MeshFileError("the mesh file has non-finite vertex coordinates")
    if max_coordinate is not None and v.size and float(np.abs(v).max()) > max_coordinate:
        raise MeshFileError(
            f"the mesh file has a vertex coordinate of {float(np.abs(v).max()):g}, beyond the limit max_coordinate={max_coordinate}"
        )
    n = np.concatenate(normals) if keep_normals and normals else None
    if n is not None and not np.all(np.isfinite(n)):
        n = None
    uv = np.concatenate(uvs) if keep_uvs and uvs else None
    if uv is not None and not np.all(np.isfinite(uv)):
        uv = None
    return MeshData(vertices=v, faces=np.concatenate(faces), normals=n, uvs=uv)
