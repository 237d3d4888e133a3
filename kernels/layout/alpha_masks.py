"""The alpha masks of the geometry core (kernels/geometry/alpha_mask.cl; packed by worker/alpha_masks.py).

A scene with a cut-out material (an `opacity` texture) has one float buffer
``masks`` next to the BVH: first `ALPHA_PRIM` per triangle (in the geometry's
triangle order), then one per sphere; then `ALPHA_IMAGE` per opacity image; then
the images' texels, one float (the opacity) each, rows top first. A primitive
whose image is -1 is opaque. Programs built with -DGEOM_ALPHA_MASKS read it;
other programs (every scene without masks) never do.
"""

from __future__ import annotations

from .records import packed

ALPHA_PRIM = packed(
    "AlphaPrimRecord",
    "ALPHA_PRIM",
    [
        ("uv", "float", 6, "triangles: (u, v) of p0 p1 p2; spheres: centre and radius, 0, 0"),
        ("image", "int", 1, "index of the opacity image, or -1: opaque"),
        ("cutoff", "float", 1, "cut out where the opacity is below it"),
    ],
)
ALPHA_IMAGE = packed(
    "AlphaImageRecord",
    "ALPHA_IMAGE",
    [
        ("offset", "int", 1, "word of the first texel"),
        ("width", "int", 1),
        ("height", "int", 1),
        ("flags", "int", 1, "1: the nearest texel, else bilinear"),
        ("scale", "float", 2),
        ("pad2", "float", 2),
    ],
)

FAMILY = (ALPHA_PRIM, ALPHA_IMAGE)
