"""glTF materials → clfarm materials: the one place the mapping lives.

glTF has one material model (metallic-roughness, with extensions); clfarm has
it too, as ``gltf_pbr`` (the specification's appendix B BRDF). `map_material`
maps each glTF material, naming it in every warning (``materials[2] "Paint"``):

=============================================  ==========================================================
glTF                                           clfarm
=============================================  ==========================================================
pbrMetallicRoughness (factors)                 ``gltf_pbr`` base_color / metallic / roughness: exact
                                               (roughness below 0.01 is raised to 0.01: warning)
doubleSided true                               ``two_sided`` around the ``gltf_pbr``: exact
doubleSided false (the default)                the one-sided ``gltf_pbr``: its back face is black where a
                                               rasteriser culls it (warning; a closed mesh looks the same)
baseColorTexture                               ``gltf_pbr`` with the texture as base_color once gltf_pbr
                                               takes textures (`pbr_takes_textures`); until then the
                                               textured approximation below, with a warning
  (no texture support) metallic < 0.5          ``blinn_phong``: kd = the texture, ks = 0.04, exponent
                                               2/α² − 2 (α = roughness²)
  (no texture support) metallic >= 0.5         ``diffuse`` of the texture
KHR_materials_transmission > 0                 ``rough_dielectric`` (roughness, ior from KHR_materials_ior,
                                               default 1.5, specular_transmittance = base colour); roughness
                                               below 0.01: the smooth ``dielectric``. glTF without
                                               KHR_materials_volume is thin-walled, a factor < 1 mixes in the
                                               opaque base: both are warned
emissiveFactor × KHR_materials_emissive_       the shape's ``emission`` (two-sided when doubleSided): exact;
strength                                       emissiveTexture dropped (warning)
normalTexture, occlusionTexture,               dropped (warning)
metallicRoughnessTexture, alphaMode MASK/BLEND
=============================================  ==========================================================

A primitive with no material gets glTF's default (baseColor 1, metallic 1,
roughness 1), which the table maps like any other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

from pydantic import ValidationError

DEFAULT_MATERIAL: dict = {"pbrMetallicRoughness": {}}
DIELECTRIC_F0 = 0.04
ROUGHNESS_MIN = 0.01  # gltf_pbr's and the rough materials' lower bound (GGX alpha >= 1e-4)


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


@lru_cache(maxsize=1)
def pbr_takes_textures() -> bool:
    """Whether clfarm's ``gltf_pbr`` accepts a texture as ``base_color`` (asked of the scene model itself,
    so that the importer follows the renderer the day it does)."""
    from ..scene.materials import GltfPbr

    try:
        GltfPbr.model_validate({"base_color": {"type": "checkerboard"}})
    except ValidationError:
        return False
    return True


def _number(value, default: float, lo: float, hi: float) -> float:
    v = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else default
    return min(max(v, lo), hi)


def _transmission(out: Mapped, label: str, base: list[float], metallic: float, roughness: float, transmission: float, ext: dict) -> None:
    warn = out.warnings.append
    ior = _number((ext.get("KHR_materials_ior") or {}).get("ior", 1.5), 1.5, 0.0, 10.0)
    if ior <= 1.0:
        warn(f"{label}: KHR_materials_ior {ior:g} <= 1; rendered with ior 1.5")
        ior = 1.5
    if roughness < ROUGHNESS_MIN:
        out.material = {"type": "dielectric", "ior": ior, "tint": base}
        if base != [1.0, 1.0, 1.0]:
            warn(f"{label}: smooth transmission: the base colour {base} tints the reflection too (clfarm's dielectric has one tint)")
    else:
        out.material = {"type": "rough_dielectric", "roughness": roughness, "ior": ior, "specular_transmittance": base}
    if "KHR_materials_volume" not in ext:
        warn(
            f"{label}: KHR_materials_transmission without KHR_materials_volume is thin-walled in glTF; "
            "rendered as a solid (refracting) dielectric interface"
        )
    if transmission < 1.0 or metallic > 0.0:
        warn(
            f"{label}: transmissionFactor {transmission:g}, metallic {metallic:g}: rendered fully transmissive "
            "(the mix with the opaque metallic-roughness base dropped)"
        )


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
    metallic = _number(pbr.get("metallicFactor", 1.0), 1.0, 0.0, 1.0)
    roughness = _number(pbr.get("roughnessFactor", 1.0), 1.0, 0.0, 1.0)
    double = bool(mat.get("doubleSided", False))
    texture = None
    info = pbr.get("baseColorTexture")
    if isinstance(info, dict):
        texture = texture_of(info, f"{label}.pbrMetallicRoughness.baseColorTexture")
        if texture is not None:
            out.base_texture = info
            if any(abs(c - 1.0) > 1e-6 for c in base):
                warn(f"{label}: baseColorFactor {base} dropped (clfarm cannot multiply a texture by a factor yet)")

    transmission = _number((ext.get("KHR_materials_transmission") or {}).get("transmissionFactor", 0.0), 0.0, 0.0, 1.0)
    if transmission > 0.0:
        _transmission(out, label, base, metallic, roughness, transmission, ext)
        if texture is not None:
            warn(f"{label}: baseColorTexture dropped on a transmissive material (the dielectric takes no texture)")
    elif texture is not None and not pbr_takes_textures():
        if metallic >= 0.5:
            out.material = {"type": "diffuse", "reflectance": texture, "two_sided": double}
            warn(
                f"{label}: textured metal (metallic {metallic:g}, roughness {roughness:g}) rendered as diffuse of its texture "
                "(gltf_pbr takes no texture yet)"
            )
        else:
            out.material = {
                "type": "blinn_phong",
                "kd": texture,
                "ks": [DIELECTRIC_F0] * 3,
                "exponent": phong_exponent(roughness),
                "two_sided": double,
            }
            warn(
                f"{label}: textured metallic-roughness (roughness {roughness:g}) approximated by blinn_phong "
                f"(exponent {phong_exponent(roughness):.4g}; gltf_pbr takes no texture yet)"
            )
    else:
        if roughness < ROUGHNESS_MIN:
            warn(f"{label}: roughnessFactor {roughness:g} raised to {ROUGHNESS_MIN} (gltf_pbr's smoothest; a mirror-smooth glTF surface)")
            roughness = ROUGHNESS_MIN
        pbr_mat = {"type": "gltf_pbr", "base_color": texture if texture is not None else base, "metallic": metallic, "roughness": roughness}
        if double:
            out.material = {"type": "two_sided", "bsdf": pbr_mat}
        else:
            out.material = pbr_mat
            warn(
                f"{label}: doubleSided false: back faces render black (clfarm's one-sided gltf_pbr), "
                "where a rasteriser culls them; a closed mesh looks the same"
            )

    emissive = _rgb(mat.get("emissiveFactor"), 0.0)
    strength = _number((ext.get("KHR_materials_emissive_strength") or {}).get("emissiveStrength", 1.0), 1.0, 0.0, 1.0e6)
    if max(emissive) > 0.0 and strength > 0.0:
        out.emission = [c * strength for c in emissive]
        out.emission_two_sided = double
    if isinstance(mat.get("emissiveTexture"), dict):
        warn(f"{label}.emissiveTexture: dropped (emission is the constant emissiveFactor)")
    for key in ("normalTexture", "occlusionTexture"):
        if isinstance(mat.get(key), dict):
            warn(f"{label}.{key}: dropped (not supported yet)")
    if isinstance(pbr.get("metallicRoughnessTexture"), dict):
        warn(f"{label}.pbrMetallicRoughness.metallicRoughnessTexture: dropped (the factors are used)")
    alpha_mode = mat.get("alphaMode", "OPAQUE")
    if alpha_mode in ("MASK", "BLEND"):
        cutoff = f" (alphaCutoff {mat.get('alphaCutoff', 0.5)})" if alpha_mode == "MASK" else ""
        warn(f"{label}.alphaMode {alpha_mode}{cutoff}: rendered opaque (alpha is not supported yet)")
    return out
