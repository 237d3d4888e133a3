"""The light record, the light type codes and the alias-table entry (kernels/lights/light.cl).

`LIGHT`: 64 bytes per light, read as four float4: (type, index, flags, pmf),
(radiance, intensity or irradiance rgb, area), (position, cos_outer),
(direction, cos_inner). ``index`` is the emitting triangle's or sphere's index (a disk's:
the first triangle of its bounding square, kernels/lights/light.cl: light_disk_point)
(the environment's: 1 with an image, 0 for a constant radiance); ``position``
a point or spot light's (the others' are read from their primitive);
``direction`` the unit axis a spot shines along, or the direction a directional
light travels. ``cos_outer``: a spot's cos cutoff_angle, a directional light's
cos angular_radius; ``cos_inner``: a spot's cos beam_width. `ENVMAP`: the header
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
    64,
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

FAMILY = (TYPES, LIGHT, ALIAS, ENVMAP)
