"""An imported Mitsuba mesh's normals and outside as Mitsuba reads them, written for clfarm.

A mesh file without normals: Mitsuba smooths it (``Mesh::recompute_vertex_normals``: each
vertex the sum of its triangles' unit normals weighted by the corner angles, Thürmer and
Wüthrich's scheme), unless ``face_normals``; clfarm would shade it flat. `mitsuba_normals`
computes those normals; on clfarm's reading of bench/scene_fuzz.py's normal-less OBJ they equal
Mitsuba's ``vertex_normals`` to 1e-7 (clfarm's vertices split where Mitsuba's do: by v/vt).

The outside:
Mitsuba 3 takes a mesh's side from its shading frame (the interpolated vertex normals): a
dielectric's inside, a one-sided BSDF's front and an area emitter's lit side all follow
``vn`` whatever the triangles' winding (bench/scene_fuzz.py, scene 4012: the UV sphere with
every face's winding turned renders the same in Mitsuba, to 1e-7). clfarm takes the side
from the winding (the geometric normal, kernels/scene/scene_data.cl) and turns the shading
normal into its hemisphere. So a triangle wound against its own vertex normals would be
inside out in clfarm; `wound_against_normals` counts them, and the importer renders `rewritten`,
a copy of the mesh (a PLY beside the scene) with those triangles turned, which is exact.
"""

from __future__ import annotations

import numpy as np

from ..scene.meshfile import MeshFileError, load_mesh
from .mitsuba_uv import ply_bytes


def wound_against_normals(data: bytes, fmt: str) -> tuple[int, int]:
    """(triangles whose geometric normal points away from the sum of their vertex normals, triangles).

    (0, 0) for a mesh without vertex normals or one that does not parse (its error is reported where
    the mesh is read for rendering)."""
    try:
        mesh = load_mesh(data, fmt)
    except MeshFileError:
        return 0, 0
    if mesh.normals is None or len(mesh.faces) == 0:
        return 0, 0
    p = mesh.vertices[mesh.faces]  # (triangles, 3 corners, xyz)
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ns = mesh.normals[mesh.faces].sum(axis=1)
    against = np.einsum("ij,ij->i", ng, ns) < 0.0
    return int(against.sum()), len(mesh.faces)


def mitsuba_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mitsuba's recomputed vertex normals: the angle-weighted sum of the unit face normals at each vertex,
    normalised (0 where nothing adds up: clfarm then shades that corner by the geometric normal)."""
    p = vertices[faces]
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng = _unit(ng)
    out = np.zeros_like(vertices, dtype=np.float64)
    for i in range(3):
        d0 = _unit(p[:, (i + 1) % 3] - p[:, i])
        d1 = _unit(p[:, (i + 2) % 3] - p[:, i])
        angle = np.arccos(np.clip(np.einsum("ij,ij->i", d0, d1), -1.0, 1.0))
        np.add.at(out, faces[:, i], ng * angle[:, None])
    return _unit(out)


def _unit(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(length > 0.0, v / np.maximum(length, 1e-300), 0.0)


def smoothing_depends_on(to_world: np.ndarray) -> bool:
    """Whether Mitsuba's smoothed normals of a mesh under ``to_world`` differ from its file's smoothed normals carried
    by the transform: Mitsuba smooths the world-space mesh (after to_world), and the angle-weighted normals commute
    only with a rotation times a uniform positive scale. A non-uniform scale or shear tilts them (up to 0.044 on
    bench/scene_fuzz.py's ball scaled 0.8 × 0.6 × 0.4), a mirror turns them inward (the world-space winding turns)."""
    linear = np.asarray(to_world, np.float64)[:3, :3]
    if np.linalg.det(linear) <= 0.0:
        return True
    g = linear.T @ linear
    return not np.allclose(g, np.eye(3) * np.trace(g) / 3.0, rtol=0.0, atol=1e-9 * max(float(np.trace(g)), 1e-300))


def rewritten(data: bytes, fmt: str, turn_v: bool = False, to_world: np.ndarray | None = None) -> bytes:
    """A binary PLY of the mesh in ``data`` (an ``fmt`` file) as Mitsuba reads it: without normals, smoothed
    (`mitsuba_normals`; under ``to_world``, Mitsuba's world-space normals carried back into the file's space,
    n = Mᵀ n_world, which clfarm's inverse-transpose carries forward to n_world: `smoothing_depends_on`); then
    every triangle wound against its vertex normals turned (two corners swapped: the same surface, its geometric
    normal on the normals' side: a mirrored normal-less mesh's inward normals turn every triangle); and v turned to
    1 − v when ``turn_v`` (`mitsuba_uv.turned_ply`'s reason). Positions and uvs as clfarm reads them, exactly; a
    PLY's vertex colours kept. ValueError: the file cannot be read."""
    try:
        mesh = load_mesh(data, fmt)
    except MeshFileError as e:
        raise ValueError(str(e)) from None
    if turn_v:
        if mesh.uvs is None:
            raise ValueError("the mesh has no texture coordinates for a bitmap")
        mesh.uvs = np.stack([mesh.uvs[:, 0], 1.0 - mesh.uvs[:, 1]], axis=1)
    if mesh.normals is None and to_world is None:
        mesh.normals = mitsuba_normals(mesh.vertices, mesh.faces)
    else:
        if mesh.normals is None:
            m = np.asarray(to_world, np.float64)
            world = mitsuba_normals(mesh.vertices @ m[:3, :3].T + m[:3, 3], mesh.faces)
            mesh.normals = _unit(world @ m[:3, :3])  # Mᵀ n per row
        p = mesh.vertices[mesh.faces]
        ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        against = np.einsum("ij,ij->i", ng, mesh.normals[mesh.faces].sum(axis=1)) < 0.0
        mesh.faces = mesh.faces.copy()
        mesh.faces[against] = mesh.faces[against][:, [0, 2, 1]]
    return ply_bytes(mesh, data if fmt == "ply" else None)
