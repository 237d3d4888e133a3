"""The BVH and its leaf packets: written by worker/bvh/_build.c, read by kernels/geometry/.

* `NODE`: one 8-wide node, 256 bytes: the child boxes as SoA rows of 8 floats
  (lo.x, hi.x, lo.y, hi.y, lo.z, hi.z: each hi row right after its lo row, at
  an offset with bit 3 of the word index set, which the traversal's
  ``row ^ 8`` relies on), 8 child references (int), 8 words of padding.
* child reference: >= 0 an inner node's index; ``BVH_EMPTY_REF`` no child;
  other negatives are leaves ``~code``, code = kind << LEAF_KIND_SHIFT |
  (packets - 1) << LEAF_PACKETS_SHIFT | offset, the offset in units of
  2 GEOM_PACKET_W floats into prims (every packet has an even number of rows),
  kind one of `LEAF_KINDS` (kind 3, whose all-ones code is BVH_EMPTY_REF, is
  never made). A leaf holds one kind, at most LEAF_MAX_PACKETS packets.
* prims: packets of GEOM_PACKET_W primitives as SoA rows of GEOM_PACKET_W
  floats (`TRIANGLE`, `PARALLELOGRAM`, `SPHERE`): e1 = v1 - v0, e2 = v2 - v0,
  tolbase = r (r + |c|_inf), id the original index (int bits). A
  parallelogram is the triangles ida = (p0, p1, p2) and idb = (p0, p2, p3),
  e1 = p1 - p0, e2 = p3 - p0, dk its closure slack
  (kernels/geometry/parallelogram_intersector.cl). Unused lanes repeat a
  primitive of the same leaf.
* An ellipsoid (a sphere under a non-uniform scale) is a lane of a sphere packet
  marked by radius < 0: its centre rows are NaN (the sphere test never hits it),
  its tolbase row holds (int bits) the offset in floats, from the packet's first
  float, of its `ELLIPSOID` record, 16 floats appended after the tree's packets:
  the centre, the inverse of the 3x3 map A from the unit sphere (x = c + A u),
  row-major, and the tolerance base of the unit-sphere test in object space
  (kernels/geometry/ellipsoid_intersector.cl; worker/bvh/ellipsoids.py).
  A segment of a sphere that moves while the shutter is open (one of K - 1 over
  the shutter's K time steps, worker/motion_blur.py) is such a lane too, with a
  `MOVING_SPHERE` record (the record's word 15 says which; a moving ellipsoid's goes on as
  `MOVING_ELLIPSOID`, its maps at the segment's two steps), and so is a
  segment of a triangle that moves while the shutter is open: the sphere tree is the tree of
  primitives with boxes of their own, and a moving triangle's segment is a lane of it over
  the union of its boxes at the segment's two steps, with a `MOVING_TRIANGLE` record
  (24 words; kernels/geometry/moving_triangle_intersector.cl). Its hit reports the
  triangle (prim >= 0, barycentric u, v) as the triangle tree's do. A disk is a record lane
  too (`DISK`, kind LANE_DISK; kernels/geometry/disk_intersector.cl; worker/bvh/disks.py):
  its hit reports the first triangle of its bounding square with that triangle's
  barycentrics (affine over the whole square), so that shading reads the triangle's data. A
  segment of a disk that moves while the shutter is open is such a lane too, its record marked
  moving and going on as `MOVING_DISK` (c, a, b at the segment's two steps).
"""

from __future__ import annotations

from .records import Constants, Rows, packed

WIDE = 8

NODE = packed(
    "BvhNode",
    "BVH_NODE",
    [
        ("lo_x", "float", WIDE, "child boxes, one lane per child"),
        ("hi_x", "float", WIDE),
        ("lo_y", "float", WIDE),
        ("hi_y", "float", WIDE),
        ("lo_z", "float", WIDE),
        ("hi_z", "float", WIDE),
        ("child", "int", WIDE, "child references"),
        ("pad", "uint", WIDE),
    ],
    doc="one 8-wide BVH node",
)

TRIANGLE = Rows("TRI", ("v0_x", "v0_y", "v0_z", "e1_x", "e1_y", "e1_z", "e2_x", "e2_y", "e2_z", "id"))
PARALLELOGRAM = Rows("PAR", ("p0_x", "p0_y", "p0_z", "e1_x", "e1_y", "e1_z", "e2_x", "e2_y", "e2_z", "ida", "dk", "idb"))
SPHERE = Rows("SPH", ("c_x", "c_y", "c_z", "radius", "tolbase", "id"))
ELLIPSOID = Rows(
    "ELL",
    ("c_x", "c_y", "c_z", "m00", "m01", "m02", "m10", "m11", "m12", "m20", "m21", "m22", "tolbase", "pad0", "pad1", "kind"),
    doc="one ellipsoid's record (words, not rows): centre, inverse map A^-1 row-major, tolerance base, kind LANE_ELLIPSOID",
)
MOVING_SPHERE = Rows(
    "MSP",
    ("c_x", "c_y", "c_z", "d_x", "d_y", "d_z", "r0", "r1", "tolbase", "t_lo", "t_hi", "t_inv", "id", "mapped", "pad1", "kind"),
    doc="one moving sphere segment's record (words): centre at the segment's first time step, its displacement to "
    "its second, the radii at both (linear in between), tolerance base, the segment's time interval [t_lo, t_hi) "
    "over the shutter and 1 / its width, the sphere's index (int bits), mapped (1: a moving ellipsoid, whose "
    "record goes on as MOVING_ELLIPSOID's), kind LANE_MOVING_SPHERE",
)
_MAP = tuple(f"a{i}{j}" for i in range(3) for j in range(3))
MOVING_ELLIPSOID = Rows(
    "MEL",
    (*MOVING_SPHERE.rows, *_MAP, *(f"d{a}" for a in _MAP), "pad2", "pad3"),
    doc="one moving ellipsoid segment's record (words): a MOVING_SPHERE record with mapped 1 (the radii unused), "
    "then the map A from the unit sphere (x = c + A u) at the segment's first time step, row-major, and its change "
    "to its second (linear in between, as the centre)",
)
MOVING_TRIANGLE = Rows(
    "MTR",
    (
        *("v0_x", "v0_y", "v0_z", "e1_x", "e1_y", "e1_z", "e2_x", "e2_y", "e2_z"),
        *("dv0_x", "dv0_y", "dv0_z", "de1_x", "de1_y", "de1_z", "kind"),
        *("de2_x", "de2_y", "de2_z", "id", "t_lo", "t_hi", "t_inv", "pad0"),
    ),
    doc="one moving triangle segment's record (words): v0, e1 = v1 - v0, e2 = v2 - v0 at the segment's first time "
    "step, their changes to its second (linear in between; de2 after the kind word, which is word 15 in every "
    "record), the triangle's id, the segment's time interval [t_lo, t_hi) over the shutter and 1 / its width",
)
DISK = Rows(
    "DSK",
    ("c_x", "c_y", "c_z", "n_x", "n_y", "n_z", "gx_x", "gx_y", "gx_z", "gy_x", "gy_y", "gy_z", "id", "moving", "pad1", "kind"),
    doc="one disk's record (words): centre c, unit normal n, the dual vectors gx, gy of its half-axes a, b "
    "(x = gx.(p - c), y = gy.(p - c) for p = c + x a + y b), the id of the triangle whose barycentrics a hit reports, "
    "moving (1: a segment of a disk that moves while the shutter is open, whose record goes on as MOVING_DISK's)",
)
MOVING_DISK = Rows(
    "MDK",
    (
        *DISK.rows,
        *(f"{v}_{a}" for v in ("c0", "dc", "a0", "da", "b0", "db") for a in "xyz"),
        *("t_lo", "t_hi", "t_inv", "pad2", "pad3", "pad4"),
    ),
    doc="one moving disk segment's record (words): a DISK record with moving 1 (its c, n, gx, gy unused), then the "
    "centre c and half-axes a, b at the segment's first time step and their changes to its second (linear in "
    "between), the segment's time interval [t_lo, t_hi) over the shutter and 1 / its width",
)
LANE_RECORDS = Constants(
    {"LANE_ELLIPSOID": 0, "LANE_MOVING_SPHERE": 1, "LANE_MOVING_TRIANGLE": 2, "LANE_DISK": 3}, "the kinds of a sphere packet's record lanes"
)

LEAF_KINDS = Constants({"LEAF_TRI": 0, "LEAF_SPH": 1, "LEAF_PAR": 2}, "the primitive kind of a leaf")

CONSTANTS = Constants(
    {
        "BVH_WIDE": WIDE,
        "BVH_NODE_FLOATS": NODE.words,
        "BVH_CHILD_OFFSET": NODE.word("child"),
        "BVH_EMPTY_REF": -(2**31),
        "LEAF_KIND_SHIFT": 29,
        "LEAF_PACKETS_SHIFT": 26,
        "LEAF_OFFSET_BITS": 26,
        "LEAF_MAX_PACKETS": 8,
    },
    "BVH node and leaf-code constants",
)

FAMILY = (
    NODE,
    TRIANGLE,
    PARALLELOGRAM,
    SPHERE,
    ELLIPSOID,
    MOVING_SPHERE,
    MOVING_ELLIPSOID,
    MOVING_TRIANGLE,
    DISK,
    MOVING_DISK,
    LANE_RECORDS,
    LEAF_KINDS,
    CONSTANTS,
)
