"""glTF materials → clfarm materials: the one place the mapping lives.

glTF has one material model (metallic-roughness, with extensions); clfarm has
diffuse, blinn_phong, mirror, conductor and dielectric. Until the rough
(microfacet) materials land, `map_material` picks the nearest and says what it
approximated, naming the material (``materials[2] "Paint"``):

=============================================  ==========================================================
glTF                                           clfarm
=============================================  ==========================================================
KHR_materials_transmission > 0                 ``dielectric``, ior from KHR_materials_ior (default 1.5);
                                               roughness dropped
metallic >= 0.5, roughness < 0.5               ``mirror`` of reflectance baseColorFactor (Schlick's
                                               Fresnel and the roughness dropped)
metallic >= 0.5, roughness >= 0.5              ``diffuse`` of baseColor (a rough metal's lobe is wide)
metallic < 0.5                                 ``blinn_phong``: kd = baseColor·0.96, ks = 0.04 (the
                                               dielectric's F0), exponent 2/α² − 2 with α = roughness²
baseColorTexture                               an ``image`` texture on reflectance / kd (sRGB); the
                                               factor is dropped unless it is 1 (warning)
emissiveFactor × KHR_materials_emissive_       the shape's ``emission`` (two-sided when doubleSided);
strength                                       emissiveTexture dropped
normalTexture, occlusionTexture,               dropped (warning)
metallicRoughnessTexture, alphaMode MASK/BLEND
=============================================  ==========================================================

A primitive with no material gets glTF's default (baseColor 1, metallic 1,
roughness 1), which the table maps like any other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

DEFAULT_MATERIAL: dict = {"pbrMetallicRoughness": {}}
DIELECTRIC_F0 = 0.04


@dataclass
class Mapped:
    material: dict
    emission: list[float] | None = None
    emission_two_sided: bool = False
    base_texture: dict | None = None  # the glTF textureInfo whose uv transform is baked into the uvs
    warnings: list[str] = field(default_factory=list)


def _rgb(values, default: float) -> list[float]:
    if not isinstance(values, list) or len(values) < 3:
        return [default] * 3
    return [float(min(max(v, 0.0), 1.0e6)) for v in values[:3]]


def phong_exponent(roughness: float) -> float:
    """Blinn-Phong's exponent of a GGX roughness: 2/α² − 2 (α = roughness²), kept in clfarm's [1, 1e5]."""
    alpha = max(roughness * roughness, 1e-3)
    return float(min(max(2.0 / (alpha * alpha) - 2.0, 1.0), 1.0e5))


def map_material(mat: dict | None, label: str, texture_of: Callable[[dict, str], dict | None]) -> Mapped:
    """clfarm material (and emission) of glTF material ``mat`` (None: the default material).

    ``texture_of(textureInfo, where)`` is the clfarm texture of a glTF textureInfo (or None).
    """
    mat = DEFAULT_MATERIAL if mat is None else mat
    pbr = mat.get("pbrMetallicRoughness") or {}
    ext = mat.get("extensions") or {}
    out = Mapped(material={})
    warn = out.warnings.append
    factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
    base = [float(min(max(v, 0.0), 1.0)) for v in (factor[:3] if isinstance(factor, list) and len(factor) >= 3 else [1.0] * 3)]
    metallic = float(pbr.get("metallicFactor", 1.0))
    roughness = float(pbr.get("roughnessFactor", 1.0))
    texture = None
    info = pbr.get("baseColorTexture")
    if isinstance(info, dict):
        texture = texture_of(info, f"{label}.pbrMetallicRoughness.baseColorTexture")
        if texture is not None:
            out.base_texture = info
            if any(abs(c - 1.0) > 1e-6 for c in base):
                warn(f"{label}: baseColorFactor {base} dropped (clfarm cannot multiply a texture by a factor yet)")
    reflectance = texture if texture is not None else base

    transmission = float((ext.get("KHR_materials_transmission") or {}).get("transmissionFactor", 0.0))
    if transmission > 0.0:
        ior = float((ext.get("KHR_materials_ior") or {}).get("ior", 1.5))
        if ior <= 1.0:
            warn(f"{label}: KHR_materials_ior {ior} <= 1; rendered with ior 1.5")
            ior = 1.5
        out.material = {"type": "dielectric", "ior": min(ior, 10.0), "tint": [1.0, 1.0, 1.0]}
        warn(
            f"{label}: KHR_materials_transmission {transmission:g} rendered as a smooth dielectric "
            f"(ior {ior:g}); roughness {roughness:g}, the transmission factor and the base colour dropped"
        )
    elif metallic >= 0.5 and roughness < 0.5:
        out.material = {"type": "mirror", "reflectance": base}
        warn(f"{label}: metal (metallic {metallic:g}, roughness {roughness:g}) rendered as a mirror of the base colour; roughness dropped")
        if texture is not None:
            warn(f"{label}: baseColorTexture dropped on a metal (a mirror takes no texture)")
    elif metallic >= 0.5:
        out.material = {"type": "diffuse", "reflectance": reflectance}
        warn(f"{label}: rough metal (metallic {metallic:g}, roughness {roughness:g}) rendered as diffuse of the base colour")
    else:
        kd = reflectance if texture is not None else [c * (1.0 - DIELECTRIC_F0) for c in base]
        out.material = {"type": "blinn_phong", "kd": kd, "ks": [DIELECTRIC_F0] * 3, "exponent": phong_exponent(roughness)}
        warn(
            f"{label}: metallic-roughness (roughness {roughness:g}) approximated by blinn_phong (exponent {phong_exponent(roughness):.4g})"
        )

    emissive = _rgb(mat.get("emissiveFactor"), 0.0)
    strength = float((ext.get("KHR_materials_emissive_strength") or {}).get("emissiveStrength", 1.0))
    if max(emissive) > 0.0:
        out.emission = [c * strength for c in emissive]
        out.emission_two_sided = bool(mat.get("doubleSided", False))
    if isinstance(mat.get("emissiveTexture"), dict):
        warn(f"{label}.emissiveTexture: dropped (emission is the constant emissiveFactor)")
    for key in ("normalTexture", "occlusionTexture"):
        if isinstance(mat.get(key), dict):
            warn(f"{label}.{key}: dropped (not supported yet)")
    if isinstance(pbr.get("metallicRoughnessTexture"), dict):
        warn(f"{label}.pbrMetallicRoughness.metallicRoughnessTexture: dropped (the factors are used)")
    alpha_mode = mat.get("alphaMode", "OPAQUE")
    if alpha_mode in ("MASK", "BLEND"):
        warn(f"{label}.alphaMode {alpha_mode}: rendered opaque (alpha is not supported yet)")
    return out
