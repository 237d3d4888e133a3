"""The material record and the device codes of the contract's material types.

The scene contract (service/scene/materials.py) names the types; the worker
maps them to these codes (worker/scene_compile.py: material_record) and the
BSDFs (kernels/bsdfs/bsdf.cl) switch on them.

`MATERIAL`: 64 bytes per material, read as four float4 (material_load_from):
type code and flags (as floats), two scalar parameters, three RGB triples.
Per type: p0 = exponent (blinn_phong) or ior (dielectric); p1 = texture index
+ 1 of the textured field (0: none); c0 = reflectance / kd / eta / tint, c1 =
ks / k (0 elsewhere; a Blinn-Phong kd texture is clamped to 1 - c1), c2 =
conductor tint. The microfacet-era types (codes >= MAT_ROUGH_CONDUCTOR: their
p1 is a parameter, not a texture index, but for the two plastics, whose p1 is
the texture index + 1 of diffuse_reflectance: kernels/scene/scene_data.cl,
material_apply_texture; flag MAT_FLAG_BECKMANN: rough_conductor, rough_dielectric
and rough_plastic use the Beckmann distribution, else GGX):

  rough_conductor   p0 = alpha_u, p1 = alpha_v; c0 = eta | F0, c1 = k | F82 tint
                    (flags MAT_FLAG_F82: the reflectance-colour mode), c2 = scale
  rough_dielectric  p0 = eta (interior / exterior); c0 = reflection tint,
                    c1 = transmission tint, c2 = (alpha_u, alpha_v, 0)
  thin_dielectric   p0 = eta; c0 = reflection tint, c1 = transmission tint
  rough_plastic     p0 = eta; p1 = diffuse_reflectance's texture index + 1 (0: none);
                    c0 = the albedo rho' the device's series
                    rho' / (1 - F_dr rho') takes (rho; in the linear mode
                    rho / (1 - F_dr + F_dr rho), so that the sum is rho / (1 - F_dr);
                    a texel is mapped so on the device: flags MAT_FLAG_NONLINEAR
                    says which mode), c1 = the coat's specular reflectance,
                    c2 = (alpha_u, alpha_v, R_int: the coat's reflectance from inside),
                    coat = the float index in the materials buffer of its coat's
                    transmittance table (worker/rough_coat_transmittance.py: 64 floats,
                    t(cos) at cos = k / 63, after the maps records; R_int is then the
                    rough coat's, as Mitsuba's roughplastic), or 0: the smooth coat's
                    1 - F and F_dr (a roughness_texture)
  gltf_pbr          p0 = metallic, p1 = roughness; c0 = base colour
  phong             p0 = exponent; c0 = kd, c1 = ks, c2 = ambient (the path
                    integrator adds beta * c2 where a path meets it: non-physical)
  plastic           p0 = eta; p1 = diffuse_reflectance's texture index + 1 (0: none);
                    c0 = rho (diffuse_reflectance), c1 = specular_reflectance,
                    c2 = (the specular lobe's sampling weight w_s, F_dr of the coat
                    from inside, 0); flags MAT_FLAG_NONLINEAR (kernels/bsdfs/plastic.cl)

(The record has room in c0's and c1's fourth words, but a Material with more
fields costs the classic materials' packets registers: 2 % of the Cornell box. `coat`,
c2's fourth word, is loaded with c1 and c2: for the microfacet-era types only.)

`MATERIAL_MAPS`: the surface maps of a material that has any (flag MAT_FLAG_MAPS):
one more 64-byte record in the materials buffer after the scene's materials, whose
index is the material's flags >> MAT_MAPS_SHIFT (kernels/scene/scene_data.cl:
material_apply_maps, compiled only into programs built with -DSCENE_MAPS, so a scene
without maps runs the same code as before). Texture indices + 1 (0: none):

  roughness         rough_*: the perceptual roughness r in its first channel, alpha = r^2
                    (both alpha_u and alpha_v); gltf_pbr: the metallicRoughness texture,
                    G x the roughness factor, B x the metallic factor (glTF's channels)
  base_color        gltf_pbr: x the base colour factor
  normal            a tangent-space normal map, (x, y) scaled by normal_scale
  uv_frame          1: the shading frame's first tangent is the surface's uv tangent
                    (anisotropic roughness along u), 0: any tangent
"""

from __future__ import annotations

from .records import Constants, Field, Record

MATERIAL_CODES = {
    "diffuse": 0,
    "blinn_phong": 1,
    "mirror": 2,
    "conductor": 3,
    "dielectric": 4,
    # the microfacet-era types: every code from MAT_ROUGH_CONDUCTOR up loads c1 and c2 (p1: a parameter)
    "rough_conductor": 5,
    "rough_dielectric": 6,
    "thin_dielectric": 7,
    "rough_plastic": 8,
    "gltf_pbr": 9,
    "phong": 10,
    "plastic": 11,
}

CODES = Constants({f"MAT_{t.upper()}": c for t, c in MATERIAL_CODES.items()}, "material type codes")
FLAGS = Constants(
    {"MAT_FLAG_TWO_SIDED": 1, "MAT_FLAG_F82": 2, "MAT_FLAG_MAPS": 4, "MAT_FLAG_NONLINEAR": 8, "MAT_FLAG_BECKMANN": 16, "MAT_MAPS_SHIFT": 8},
    "material flags (MAT_FLAG_NONLINEAR: plastic, rough_plastic; MAT_FLAG_BECKMANN: the rough types' Beckmann "
    "distribution, else GGX); the maps record's index at MAT_MAPS_SHIFT (materials with MAT_FLAG_MAPS)",
)

MATERIAL = Record(
    "MaterialRecord",
    "MAT_REC",
    64,
    (
        Field("type", "float", 0, doc="a MAT_* code"),
        Field("flags", "float", 4, doc="MAT_FLAG_* bits"),
        Field("p0", "float", 8),
        Field("p1", "float", 12, doc="texture index + 1, or 0; a parameter of the microfacet types"),
        Field("c0", "float", 16, 3),
        Field("c1", "float", 32, 3),
        Field("c2", "float", 48, 3),
        Field("coat", "float", 60, doc="rough_plastic: its coat table's float index in the materials buffer, or 0"),
    ),
    doc="one material",
)

MATERIAL_MAPS = Record(
    "MaterialMapsRecord",
    "MAT_MAPS",
    64,
    (
        Field("roughness", "float", 0, doc="texture index + 1, or 0"),
        Field("base_color", "float", 4, doc="texture index + 1, or 0"),
        Field("normal", "float", 8, doc="texture index + 1, or 0"),
        Field("normal_scale", "float", 12),
        Field("uv_frame", "float", 16, doc="1: the frame follows the uv tangent"),
    ),
    doc="a material's surface maps",
)

FAMILY = (CODES, FLAGS, MATERIAL, MATERIAL_MAPS)
