"""glTF materials → clfarm materials: the one place the mapping lives.

glTF has one material model (metallic-roughness, with extensions); clfarm has
it too, as ``gltf_pbr`` (the specification's appendix B BRDF), with glTF's maps
(docs/surface-maps.md). `map_material` maps each glTF material, naming it in
every warning (``materials[2] "Paint"``):

=============================================  ==========================================================
glTF                                           clfarm
=============================================  ==========================================================
pbrMetallicRoughness (factors)                 ``gltf_pbr`` base_color / metallic / roughness: exact
                                               (roughness below 0.01 is raised to 0.01: warning)
baseColorTexture                               ``gltf_pbr.base_color_texture`` (sRGB), × base_color: exact
metallicRoughnessTexture                       ``gltf_pbr.metallic_roughness_texture`` (linear; G × roughness,
                                               B × metallic): exact
normalTexture (scale)                          ``normal_map`` (linear), ``normal_scale``: exact (a negative
                                               scale is refused by clfarm: the map is dropped, warning)
alphaMode MASK, alphaCutoff c                  ``opacity`` = the baseColorTexture (its alpha), ``alpha_cutoff``
                                               c / baseColorFactor.a (α_tex·f ≥ c ⇔ α_tex ≥ c/f): exact; no
                                               texture: the constant f ≥ c decides (opaque, or a zero
                                               checkerboard opacity: cut out everywhere)
alphaMode BLEND                                as MASK with cutoff 0.5 (warning: no partial transparency)
doubleSided true                               ``two_sided`` around the ``gltf_pbr``: exact
doubleSided false (the default)                the one-sided ``gltf_pbr``: its back face is black where a
                                               rasteriser culls it (warning; a closed mesh looks the same)
KHR_materials_transmission > 0                 ``rough_dielectric`` (roughness, ior from KHR_materials_ior,
                                               default 1.5, specular_transmittance = base colour); roughness
                                               below 0.01: the smooth ``dielectric``. glTF without
                                               KHR_materials_volume is thin-walled, a factor < 1 mixes in the
                                               opaque base: both are warned; its base colour and
                                               metallic-roughness textures are dropped (warning), its normal
                                               map and mask kept
emissiveFactor × KHR_materials_emissive_       the shape's ``emission`` (two-sided when doubleSided): exact
strength
emissiveTexture                                the shape's ``emission_texture`` (sRGB) × emission: exact
occlusionTexture                               dropped (warning: the path tracer computes the occlusion)
KHR_materials_clearcoat, _sheen, _specular,    dropped, each named (warning: gltf_extensions.py)
_volume's absorption, _ior when opaque, others
=============================================  ==========================================================

Every texture keeps its glTF textureInfo in `Mapped.textures`: the importer
bakes their KHR_texture_transform into the mesh's uvs (`gltf.texture_transform`).
A primitive with no material gets glTF's default (baseColor 1, metallic 1,
roughness 1), which the table maps like any other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from .gltf_extensions import material_warnings

DEFAULT_MATERIAL: dict = {"pbrMetallicRoughness": {}}
ROUGHNESS_MIN = 0.01  # gltf_pbr's and the rough materials' lower bound (GGX alpha >= 1e-4)
BLEND_CUTOFF = 0.5  # glTF's default alphaCutoff: what BLEND is cut at
CUT_OUT = {"type": "checkerboard", "color0": [0.0, 0.0, 0.0], "color1": [0.0, 0.0, 0.0], "checks": [1, 1]}
"""An opacity that is 0 everywhere: a MASK material whose constant alpha is below its cutoff."""

TextureOf = Callable[[dict, str, bool], "dict | None"]
"""``texture_of(textureInfo, where, colour)``: the clfarm texture of a glTF textureInfo (sRGB when colour,
linear data otherwise), or None."""


@dataclass
class Mapped:
    material: dict
    emission: list[float] | None = None
    emission_two_sided: bool = False
    emission_texture: dict | None = None
    textures: list[tuple[str, dict]] = field(default_factory=list)  # (where, glTF textureInfo) of every texture used
    warnings: list[str] = field(default_factory=list)


def _rgb(values, default: float) -> list[float]:
    if not isinstance(values, list) or len(values) < 3:
        return [default] * 3
    return [float(min(max(v, 0.0), 1.0e6)) for v in values[:3]]


def _number(value, default: float, lo: float, hi: float) -> float:
    """A material factor clamped to [lo, hi]; absent (or null): ``default``. Anything but a number is
    refused (a ValueError: the importer's malformed value), as glTF's schema says."""
    if value is None:
        return default
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ValueError(f"a material factor {value!r} is not a number")
    return min(max(float(value), lo), hi)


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


def map_material(mat: dict | None, label: str, texture_of: TextureOf) -> Mapped:
    """clfarm material (and emission) of glTF material ``mat`` (None: the default material)."""
    mat = DEFAULT_MATERIAL if mat is None else mat
    pbr = mat.get("pbrMetallicRoughness") or {}
    ext = mat.get("extensions") or {}
    out = Mapped(material={})
    warn = out.warnings.append

    def texture(info, where: str, colour: bool) -> dict | None:
        if not isinstance(info, dict):
            return None
        tex = texture_of(info, where, colour)
        if tex is not None:
            out.textures.append((where, info))
        return tex

    factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
    factor = factor if isinstance(factor, list) and len(factor) >= 3 else [1.0] * 4
    base = [float(min(max(v, 0.0), 1.0)) for v in factor[:3]]
    base_alpha = _number(factor[3] if len(factor) > 3 else 1.0, 1.0, 0.0, 1.0)
    metallic = _number(pbr.get("metallicFactor", 1.0), 1.0, 0.0, 1.0)
    roughness = _number(pbr.get("roughnessFactor", 1.0), 1.0, 0.0, 1.0)
    double = bool(mat.get("doubleSided", False))
    pbr_where = f"{label}.pbrMetallicRoughness"
    base_tex = texture(pbr.get("baseColorTexture"), f"{pbr_where}.baseColorTexture", True)
    mr_tex = texture(pbr.get("metallicRoughnessTexture"), f"{pbr_where}.metallicRoughnessTexture", False)

    transmission = _number((ext.get("KHR_materials_transmission") or {}).get("transmissionFactor", 0.0), 0.0, 0.0, 1.0)
    if transmission > 0.0:
        _transmission(out, label, base, metallic, roughness, transmission, ext)
        if base_tex is not None:
            warn(f"{pbr_where}.baseColorTexture: dropped on a transmissive material (the dielectric takes no colour texture)")
        if mr_tex is not None:
            warn(f"{pbr_where}.metallicRoughnessTexture: dropped on a transmissive material (the roughnessFactor is used)")
        if isinstance((ext.get("KHR_materials_transmission") or {}).get("transmissionTexture"), dict):
            warn(f"{label}.extensions.KHR_materials_transmission.transmissionTexture: dropped (the factor is used)")
        surface = out.material
    else:
        if roughness < ROUGHNESS_MIN:
            warn(f"{label}: roughnessFactor {roughness:g} raised to {ROUGHNESS_MIN} (gltf_pbr's smoothest; a mirror-smooth glTF surface)")
            roughness = ROUGHNESS_MIN
        surface = {"type": "gltf_pbr", "base_color": base, "metallic": metallic, "roughness": roughness}
        if base_tex is not None:
            surface["base_color_texture"] = base_tex
        if mr_tex is not None:
            surface["metallic_roughness_texture"] = mr_tex
        if double:
            out.material = {"type": "two_sided", "bsdf": surface}
        else:
            out.material = surface
            warn(
                f"{label}: doubleSided false: back faces render black (clfarm's one-sided gltf_pbr), "
                "where a rasteriser culls them; a closed mesh looks the same"
            )
    _normal_map(mat, label, surface, texture, warn)
    _alpha(mat, label, surface, base_tex, base_alpha, warn)

    emissive = _rgb(mat.get("emissiveFactor"), 0.0)
    strength = _number((ext.get("KHR_materials_emissive_strength") or {}).get("emissiveStrength", 1.0), 1.0, 0.0, 1.0e6)
    if max(emissive) > 0.0 and strength > 0.0:
        out.emission = [c * strength for c in emissive]
        out.emission_two_sided = double
        out.emission_texture = texture(mat.get("emissiveTexture"), f"{label}.emissiveTexture", True)
    if isinstance(mat.get("occlusionTexture"), dict):
        warn(f"{label}.occlusionTexture: dropped (the path tracer computes the occlusion itself)")
    out.warnings += material_warnings(mat, label, transmissive=transmission > 0.0)  # clearcoat, sheen, specular...
    return out


def _normal_map(mat: dict, label: str, surface: dict, texture, warn) -> None:
    """glTF's normalTexture (with its scale) → the material's ``normal_map`` / ``normal_scale``."""
    info = mat.get("normalTexture")
    if not isinstance(info, dict):
        return
    scale = _number(info.get("scale", 1.0), 1.0, -1.0e6, 1.0e6)
    if not 0.0 <= scale <= 100.0:
        warn(f"{label}.normalTexture.scale: {scale:g} outside clfarm's [0, 100]; the normal map is dropped")
        return
    tex = texture(info, f"{label}.normalTexture", False)
    if tex is None:
        return
    surface["normal_map"] = tex
    if scale != 1.0:
        surface["normal_scale"] = scale


def _alpha(mat: dict, label: str, surface: dict, base_tex: dict | None, base_alpha: float, warn) -> None:
    """alphaMode MASK (and BLEND, as a mask) → ``opacity`` and ``alpha_cutoff``.

    glTF's alpha is baseColorFactor.a × the base colour texture's alpha, opaque where it is ≥ alphaCutoff;
    clfarm's opacity is the texture's alpha alone, so the factor moves into the cutoff."""
    mode = mat.get("alphaMode", "OPAQUE")
    if mode not in ("MASK", "BLEND"):
        return
    if mode == "BLEND":
        cutoff = BLEND_CUTOFF
        warn(f"{label}.alphaMode BLEND: rendered as MASK with alphaCutoff {BLEND_CUTOFF} (clfarm has no partial transparency)")
    else:
        cutoff = _number(mat.get("alphaCutoff", 0.5), 0.5, 0.0, 1.0)
    if cutoff <= 0.0:
        return  # alpha >= 0 everywhere: opaque
    if base_tex is None:
        if base_alpha < cutoff:
            surface["opacity"] = dict(CUT_OUT)  # the constant alpha is below the cutoff: cut out everywhere
        return
    if base_alpha < cutoff:  # the texture's alpha would have to exceed 1: cut out everywhere
        surface["opacity"] = dict(CUT_OUT)
        return
    opacity = dict(base_tex, colorspace="linear")  # an alpha channel is never sRGB-encoded
    if opacity.pop("wrap", "repeat") != "repeat":
        warn(f"{label}.alphaMode MASK: the mask repeats outside [0, 1] (clfarm's alpha masks take no sampler wrap mode)")
    surface["opacity"] = opacity
    surface["alpha_cutoff"] = cutoff / base_alpha
