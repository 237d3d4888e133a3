"""The light record, the light type codes and the alias-table entry (kernels/lights/light.cl).

`LIGHT`: 80 bytes per light, read as five float4: (type, index, flags, pmf),
(radiance, intensity or irradiance rgb, area), (position, cos_outer),
(direction, cos_inner), (motion, segments, 0, 0). ``index`` is the emitting triangle's or sphere's index (a disk's:
the first triangle of its bounding square, kernels/lights/light.cl: light_disk_point)
(the environment's: 1 with an image, 0 for a constant radiance); ``position``
a point or spot light's (the others' are read from their primitive);
``direction`` the unit axis a spot shines along, or the direction a directional
light travels. ``cos_outer``: a spot's cos cutoff_angle, a directional light's
cos angular_radius; ``cos_inner``: a spot's cos beam_width. ``motion`` and ``segments``: an area
emitter that moves while the shutter is open (flagged PRIM_FLAG_MOVING; worker/light_motion.py) has its
geometry at each of its K - 1 time segments in the light motion table, float4 rows after the records in
the same buffer: ``motion`` the first row's index (int bits), ``segments`` K - 1 (0: a still light, which
never reads them). Per segment a header row (t_lo, t_hi, 1 / (t_hi - t_lo), 0), the BVH segment's own
float32 interval, then a triangle's v0, e1, e2 at the segment's first step and their changes to its
second (6 rows), a disk's c, a, b and their changes (6 rows), a sphere's (c, r0) and (dc, r1) (2 rows):
the words the BVH's MOVING_TRIANGLE, MOVING_DISK and MOVING_SPHERE records interpolate
(kernels/layout/bvh.py), so a sampled point lies on the surface its shadow ray meets. A point, spot or
directional light whose keyed fields change over the shutter has 3 rows at each of its K time steps instead (``segments``
K - 1): (position, outer angle), (axis, inner angle), (intensity or irradiance, 0), the angles in radians
(a spot's cutoff and beam, a directional light's angular radius; worker/light_keys.py). `ENVMAP`: the header
of the environment image buffer (kernels/lights/envmap.cl: envmap_of). `ALIAS`: the alias table of the selection pmf
(Walker/Vose): the probability of keeping column i, and its alias (int bits).
"""

from __future__ import annotations

from .records import Constants, Field, Record

TYPES = Constants(
    {
        "LIGHT_TRIANGLE": 0,
        "LIGHT_SPHERE": 1,
        "LIGHT_POINT": 2,
        "LIGHT_ENVIRONMENT": 3,
        "LIGHT_SPOT": 4,
        "LIGHT_DIRECTIONAL": 5,
        "LIGHT_DISK": 6,
    },
    "light types",
)

LIGHT = Record(
    "LightRecord",
    "LIGHT_REC",
    80,
    (
        Field("type", "float", 0, doc="a LIGHT_* code"),
        Field("index", "float", 4, doc="triangle or sphere index"),
        Field("flags", "float", 8, doc="the emitter's PRIM_FLAG_* bits"),
        Field("pmf", "float", 12, doc="selection probability"),
        Field("le", "float", 16, 3, doc="radiance / intensity / irradiance"),
        Field("area", "float", 28),
        Field("position", "float", 32, 3),
        Field("cos_outer", "float", 44, doc="spot: cos cutoff; directional: cos angular radius"),
        Field("direction", "float", 48, 3, doc="spot axis / directional travel direction (unit)"),
        Field("cos_inner", "float", 60, doc="spot: cos beam width"),
        Field("motion", "int", 64, doc="a moving area emitter's first row in the light motion table"),
        Field("segments", "float", 68, doc="a moving area emitter's time segments K - 1 (0: still)"),
    ),
    doc="one light",
)

# The environment image buffer (SCENE_DATA_PARAMS envmap, floats): this header, then the
# radiance (H x W x 3, row 0 the top, times scale), the texel pdf (H x W), the marginal CDF
# (H + 1) and the conditional CDFs (H x (W + 1)) of worker/envmap_distribution.py.
ENVMAP = Record(
    "EnvmapHeader",
    "ENVMAP_HDR",
    64,
    (
        Field("width", "float", 0),
        Field("height", "float", 4),
        Field("radiance", "float", 8, doc="offsets in floats from the buffer's start"),
        Field("pdf", "float", 12),
        Field("marginal", "float", 16),
        Field("conditional", "float", 20),
        Field("rows", "float", 24, 9, doc="to_world, row-major"),
    ),
    doc="the environment image",
)

ALIAS = Record("AliasEntry", "ALIAS", 8, (Field("keep", "float", 0), Field("alias", "int", 4)), doc="one alias-table column")

# rows per time segment of a moving emitter in the light motion table (the header row included)
# (a point, spot or directional light: rows per time step, worker/light_keys.py)
MOTION_ROWS = Constants(
    {"LIGHT_MOTION_SURFACE_ROWS": 7, "LIGHT_MOTION_SPHERE_ROWS": 3, "LIGHT_MOTION_POINT_ROWS": 3}, "light motion table rows per segment"
)

FAMILY = (TYPES, LIGHT, ALIAS, ENVMAP, MOTION_ROWS)
