"""Which (u, v) an imported Mitsuba shape holds, and turning a checkerboard to it.

clfarm keeps a mesh file's texture coordinates as the file has them; Mitsuba's
loaders do not all do so. Measured with Mitsuba 3.9.1 (``si.uv`` at a ray hit
on a quad whose file uvs are (0.1..0.9, 0.2..0.7)):

* ``obj``: Mitsuba reads ``vt u v`` as (u, 1 − v), clfarm as
  (u, v): clfarm's v′ = 1 − v.
* ``ply``: both take the file's (u, v): the same. With a bitmap it is replaced by
  `turned_ply`, the same mesh with v′ = 1 − v, so that the bitmap's rows land right.
* ``rectangle`` kept as clfarm's rectangle: the same (u, v) = ((x + 1)/2, (y + 1)/2).
  With a bitmap it becomes a two-triangle mesh whose uvs are turned (v′ = 1 − v),
  so that the bitmap's rows land where Mitsuba's do (`mitsuba_plugins.texture`).
* ``disk``: the same polar (u, v); with a bitmap it is mirrored in its own y,
  which turns v (v′ = 1 − v) for the same reason.
* ``cube``, ``sphere``: a different parameterisation altogether (a warning).

A bitmap is written for the turned v (its offset 1 − s_v − t_v). A checkerboard is
written for Mitsuba's v; on a turned shape it becomes `turned_checkerboard`, so a
material shared by shapes of both kinds is held twice (`TURNED_SUFFIX`).
"""

from __future__ import annotations

import copy

import numpy as np

from ..scene.meshfile import MeshData, MeshFileError, load_mesh
from ..scene.plycolors import ply_vertex_colors

TURNED_SUFFIX = "-v-turned"
"""The name of a named material's copy for the shapes whose v is turned."""


def turns_v(shape_type: str, bitmap_textured: bool) -> bool:
    """Whether clfarm's v on this imported shape is 1 − Mitsuba's v (see the module's list)."""
    if shape_type == "obj":
        return True
    if shape_type in ("rectangle", "disk", "ply", "cube"):
        # a bitmap turns them: the rectangle and the cube become meshes, the disk is mirrored, the ply rewritten
        return bitmap_textured
    return False


def turned_checkerboard(tex: dict) -> dict:
    """The clfarm checkerboard that reads on v′ = 1 − v what ``tex`` reads on v.

    Mitsuba's checkerboard (2×2 checks) is color0 where frac(x) > ½ equals frac(y) > ½, at
    (x, y) = (s_u·u + t_u, s_v·v + t_v). On v′: y = s_v − s_v·v′ + t_v = −y′ with y′ = s_v·v′ − s_v − t_v,
    and frac(−y′) > ½ exactly where frac(y′) < ½ (off the checks' edges): the v half of the
    test flips, which swaps the two colours. So: offset v −s_v − t_v, color0 and color1 swapped.
    """
    scale_v = tex.get("scale", [1.0, 1.0])[1]
    offset_u, offset_v = tex.get("offset", [0.0, 0.0])
    out = {**tex, "color0": tex["color1"], "color1": tex["color0"]}
    out["offset"] = [offset_u, -scale_v - offset_v]
    return out


def turned_material(material: dict) -> dict:
    """A copy of the material with every checkerboard in it (nested ones too) turned for v′ = 1 − v."""
    out = copy.deepcopy(material)
    _turn_in_place(out)
    return out


def has_checkerboard(material) -> bool:
    """Whether a checkerboard lies anywhere in the material."""
    if isinstance(material, dict):
        return material.get("type") == "checkerboard" or any(has_checkerboard(v) for v in material.values())
    if isinstance(material, list):
        return any(has_checkerboard(v) for v in material)
    return False


def inexact_mask(material) -> bool:
    """Whether the material has a checkerboard opacity that a turned v cannot read exactly (s_v not whole)."""
    if isinstance(material, dict):
        mask = material.get("opacity")
        if isinstance(mask, dict) and mask.get("type") == "checkerboard" and float(mask.get("scale", [1.0, 1.0])[1]) % 1.0 != 0.0:
            return True
        return any(inexact_mask(v) for v in material.values())
    return False


def _turn_in_place(node) -> None:
    if isinstance(node, dict):
        for key, value in node.items():
            if isinstance(value, dict) and value.get("type") == "checkerboard":
                node[key] = turned_checkerboard(value)
                if key == "opacity":
                    # an alpha mask takes no offset: without it the lookup is s_v·v′ where the turn wants
                    # s_v·v′ − s_v, the same checks where s_v is a whole number (`inexact_mask`)
                    del node[key]["offset"]
            else:
                _turn_in_place(value)
    elif isinstance(node, list):
        for value in node:
            _turn_in_place(value)


def material_for_turned_shape(material, materials: dict, copies: dict[str, str]):
    """The material (inline dict or a name into ``materials``) for a shape whose v is turned.

    An inline one is turned itself; a named one gets one shared copy under NAME + `TURNED_SUFFIX`
    (added to ``materials`` the first time; ``copies`` maps each name to its copy's), so that the
    shapes that keep Mitsuba's v still read the original."""
    if not isinstance(material, str):
        return turned_material(material) if has_checkerboard(material) else material
    if not has_checkerboard(materials[material]):
        return material
    if material not in copies:
        name = material + TURNED_SUFFIX
        while name in materials:
            name += TURNED_SUFFIX  # the file has an id of this name already
        materials[name] = turned_material(materials[material])
        copies[material] = name
    return copies[material]


def turned_ply(data: bytes) -> bytes:
    """A binary PLY of the mesh clfarm reads from ``data`` with every v turned to 1 − v (doubles: the
    positions, normals and uvs as clfarm reads them, exactly; vertex colours as the linear floats clfarm
    decodes them to). ValueError: the file has no uvs or cannot be read."""
    try:
        mesh = load_mesh(data, "ply")
    except MeshFileError as e:
        raise ValueError(str(e)) from None
    if mesh.uvs is None:
        raise ValueError("the ply has no texture coordinates for a bitmap")
    mesh.uvs = np.stack([mesh.uvs[:, 0], 1.0 - mesh.uvs[:, 1]], axis=1)
    return ply_bytes(mesh, data)


def ply_bytes(mesh: MeshData, source: bytes | None = None) -> bytes:
    """``mesh`` as a binary PLY (doubles: positions, normals and uvs exactly as given), with the vertex colours
    of ``source`` (the PLY it was read from) where it has one per vertex, else the mesh's own ``colors``
    (an OBJ's, linear floats)."""
    columns = [("x", mesh.vertices[:, 0]), ("y", mesh.vertices[:, 1]), ("z", mesh.vertices[:, 2])]
    if mesh.normals is not None:
        columns += [("nx", mesh.normals[:, 0]), ("ny", mesh.normals[:, 1]), ("nz", mesh.normals[:, 2])]
    if mesh.uvs is not None:
        columns += [("u", mesh.uvs[:, 0]), ("v", mesh.uvs[:, 1])]
    rgb = mesh.colors  # (an OBJ's vertex colours, linear)
    if source is not None:
        try:
            rgb = ply_vertex_colors(source, len(mesh.vertices))
        except MeshFileError:
            rgb = None  # no colours (or not one per vertex)
    fields = [(name, "<f8") for name, _ in columns] + ([(c, "<f4") for c in ("red", "green", "blue")] if rgb is not None else [])
    vertex = np.empty(len(mesh.vertices), np.dtype(fields))
    for name, values in columns:
        vertex[name] = values
    if rgb is not None:
        for i, c in enumerate(("red", "green", "blue")):
            vertex[c] = rgb[:, i]
    face = np.empty(len(mesh.faces), np.dtype([("n", "u1"), ("i", "<i4", 3)]))
    face["n"], face["i"] = 3, mesh.faces
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(vertex)}"]
    header += [f"property {'double' if t == '<f8' else 'float'} {name}" for name, t in fields]
    header += [f"element face {len(face)}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode() + vertex.tobytes() + face.tobytes()
