"""Per-primitive shading records of kernels/scene/scene_data.cl (written by worker/scene_compile.py).

`PRIM_INFO` (int4 per triangle and per sphere): material index, light index
or -1, emission index or -1, `PRIM_FLAGS` bits. `SPHERE`: centre and radius.
`TRI_UV`: the vertices' (u, v), then the (u, v) units per world unit,
sqrt(uv area / area) (0 for a degenerate triangle), the row in tri_normals
of the triangle's three vertex tangents (xyz, w the bitangent's sign; int bits, -1:
none; scenes with surface maps only), read only on primitives flagged textured, and
the row in tri_normals of its three vertex colours (linear RGB, w 0; int bits, -1:
none), read only on triangles flagged PRIM_FLAG_VERTEX_COLOR, and the first row in
tri_normals of its shape's motion over the shutter (int bits, -1: none; read only on
triangles flagged PRIM_FLAG_MOVING): K steps of three rows, the columns of the linear map
that carries the frame's geometry to that step (w of the very first: K - 1, the segments;
worker/motion_blur.py: motion_table).
"""

from __future__ import annotations

from .records import Constants, packed

PRIM_FLAGS = Constants(
    {
        "PRIM_FLAG_EMIT_TWO_SIDED": 1,
        "PRIM_FLAG_FLIPPED": 2,
        "PRIM_FLAG_TEXTURED": 4,
        "PRIM_FLAG_ELLIPSOID": 8,
        "PRIM_FLAG_VERTEX_COLOR": 16,
        "PRIM_FLAG_DISK": 32,
        "PRIM_FLAG_MOVING": 64,
        "PRIM_FLAG_BACK_MATERIAL": 128,
    },
    "primitive flags: emission two-sided, normals flipped (spheres), textured material (the hit computes its (u, v)), "
    "an ellipsoid (a sphere record whose hit (u, v) is its world normal, octahedral), vertex colours (a mesh's "
    "`colors`: the hit interpolates them and they multiply the base colour), a disk (the triangle's interpolated (u, v) "
    "are the disk's local (x, y): the hit turns them into its polar (u, v)), a triangle that moves while the shutter is "
    "open (its normals are turned to the ray's time by its shape's motion rows, TRI_UV.motion), a material with a back "
    "face's material (a two_sided with `back`: its record follows the front one's, the hit takes it from behind)",
)

PRIM_INFO = packed("PrimInfo", "PRIM_INFO", [("material", "int", 1), ("light", "int", 1), ("emission", "int", 1), ("flags", "int", 1)])
SPHERE = packed("SphereRecord", "SPHERE_REC", [("center", "float", 3), ("radius", "float", 1)])
TRI_UV = packed(
    "TriUvRecord",
    "TRI_UV",
    [
        ("uv", "float", 6, "(u, v) of p0 p1 p2"),
        ("uv_per_world", "float", 1),
        ("tangents", "int", 1),
        ("colors", "int", 1),
        ("motion", "int", 1),
    ],
)

FAMILY = (PRIM_FLAGS, PRIM_INFO, SPHERE, TRI_UV)
