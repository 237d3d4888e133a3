"""Which side of an imported Mitsuba mesh is its outside: Mitsuba's and clfarm's answers.

Mitsuba 3 takes a mesh's side from its shading frame (the interpolated vertex normals): a
dielectric's inside, a one-sided BSDF's front and an area emitter's lit side all follow
``vn`` whatever the triangles' winding (bench/scene_fuzz.py, scene 4012: the UV sphere with
every face's winding turned renders the same in Mitsuba, to 1e-7). clfarm takes the side
from the winding (the geometric normal, kernels/scene/scene_data.cl) and turns the shading
normal into its hemisphere. So a triangle wound against its own vertex normals would be
inside out in clfarm; `wound_against_normals` counts them, and the importer renders `rewound`,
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


def rewound(data: bytes, fmt: str, turn_v: bool = False) -> bytes:
    """A binary PLY of the mesh in ``data`` (an ``fmt`` file) with every triangle wound against its vertex normals
    turned (two corners swapped: the same surface, its geometric normal on the normals' side, as Mitsuba reads
    it), and with v turned to 1 − v when ``turn_v`` (`mitsuba_uv.turned_ply`'s reason). Positions, normals and uvs
    as clfarm reads them, exactly; a PLY's vertex colours kept. ValueError: the file cannot be read."""
    try:
        mesh = load_mesh(data, fmt)
    except MeshFileError as e:
        raise ValueError(str(e)) from None
    if turn_v:
        if mesh.uvs is None:
            raise ValueError("the mesh has no texture coordinates for a bitmap")
        mesh.uvs = np.stack([mesh.uvs[:, 0], 1.0 - mesh.uvs[:, 1]], axis=1)
    if mesh.normals is not None:
        p = mesh.vertices[mesh.faces]
        ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        against = np.einsum("ij,ij->i", ng, mesh.normals[mesh.faces].sum(axis=1)) < 0.0
        mesh.faces = mesh.faces.copy()
        mesh.faces[against] = mesh.faces[against][:, [0, 2, 1]]
    return ply_bytes(mesh, data if fmt == "ply" else None)
