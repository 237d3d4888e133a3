"""The light record, the light type codes and the alias-table entry (kernels/lights/light.cl).

`LIGHT`: 48 bytes per light, read as three float4: (type, index, flags, pmf),
(radiance or intensity rgb, area), (position, 0). ``index`` is the emitting
triangle's or sphere's index; ``position`` a point light's (the others' are
read from their primitive). `ALIAS`: the alias table of the selection pmf
(Walker/Vose): the probability of keeping column i, and its alias (int bits).
"""

from __future__ import annotations

from .records import Constants, Field, Record

TYPES = Constants({"LIGHT_TRIANGLE": 0, "LIGHT_SPHERE": 1, "LIGHT_POINT": 2, "LIGHT_ENVIRONMENT": 3}, "light types")

LIGHT = Record(
    "LightRecord",
    "LIGHT_REC",
    48,
    (
        Field("type", "float", 0, doc="a LIGHT_* code"),
        Field("index", "float", 4, doc="triangle or sphere index"),
        Field("flags", "float", 8, doc="the emitter's PRIM_FLAG_* bits"),
        Field("pmf", "float", 12, doc="selection probability"),
        Field("le", "float", 16, 3, doc="radiance / intensity"),
        Field("area", "float", 28),
        Field("position", "float", 32, 3),
    ),
    doc="one light",
)

ALIAS = Record("AliasEntry", "ALIAS", 8, (Field("keep", "float", 0), Field("alias", "int", 4)), doc="one alias-table column")

FAMILY = (TYPES, LIGHT, ALIAS)
