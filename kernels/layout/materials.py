"""The material record and the device codes of the contract's material types.

The scene contract (service/scene/materials.py) names the types; the worker
maps them to these codes (worker/scene_compile.py: material_record) and the
BSDFs (kernels/bsdfs/bsdf.cl) switch on them.

`MATERIAL`: 64 bytes per material, read as four float4 (material_load_from):
type code and flags (as floats), two scalar parameters, three RGB triples.
Per type: p0 = exponent (blinn_phong) or ior (dielectric); p1 = texture index
+ 1 of the textured field (0: none); c0 = reflectance / kd / eta / tint, c1 =
ks / k (0 elsewhere; a Blinn-Phong kd texture is clamped to 1 - c1), c2 =
conductor tint.
"""

from __future__ import annotations

from .records import Constants, Field, Record

MATERIAL_CODES = {"diffuse": 0, "blinn_phong": 1, "mirror": 2, "conductor": 3, "dielectric": 4}

CODES = Constants({f"MAT_{t.upper()}": c for t, c in MATERIAL_CODES.items()}, "material type codes")
FLAGS = Constants({"MAT_FLAG_TWO_SIDED": 1}, "material flags")

MATERIAL = Record(
    "MaterialRecord",
    "MAT_REC",
    64,
    (
        Field("type", "float", 0, doc="a MAT_* code"),
        Field("flags", "float", 4, doc="MAT_FLAG_* bits"),
        Field("p0", "float", 8),
        Field("p1", "float", 12, doc="texture index + 1, or 0"),
        Field("c0", "float", 16, 3),
        Field("c1", "float", 32, 3),
        Field("c2", "float", 48, 3),
    ),
    doc="one material",
)

FAMILY = (CODES, FLAGS, MATERIAL)
