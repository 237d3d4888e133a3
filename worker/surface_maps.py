"""A material's surface maps for the device: the MATERIAL_MAPS record (kernels/layout/materials.py).

A material with a roughness, metallic-roughness, base-colour or normal map, or an
anisotropic roughness (whose frame follows the surface's uv tangent), gets one
maps record; its material record's flags carry MAT_FLAG_MAPS and the record's
index in the materials buffer (the scene's materials first, then the maps
records). Data textures (roughness, metallic-roughness, normal maps) are linear:
an ``auto`` colorspace reads them without sRGB decoding.
"""

from __future__ import annotations

import numpy as np

from kernels.layout import materials as layout
from service.scene.materials import GltfPbr, MicrofacetRoughness, TwoSided

from .assets import AssetSource
from .texture_atlas import TextureAtlas

MAT_FLAG_MAPS = layout.FLAGS["MAT_FLAG_MAPS"]
MAT_MAPS_SHIFT = layout.FLAGS["MAT_MAPS_SHIFT"]
MAPS_DTYPE = np.dtype(layout.MATERIAL_MAPS.numpy_dtype())


def surface_of(m):
    """The material whose maps shade a surface (a two_sided wrapper's bsdf)."""
    return m.bsdf if isinstance(m, TwoSided) else m


def uses_uv_frame(m) -> bool:
    """Whether the shading frame must follow the uv tangent: anisotropic roughness."""
    m = surface_of(m)
    return isinstance(m, MicrofacetRoughness) and m.is_anisotropic()


def needs_tangents(m) -> bool:
    """Whether the surfaces of material m need the tangent frame (a normal map, or the uv frame)."""
    return getattr(surface_of(m), "normal_map", None) is not None or uses_uv_frame(m)


def maps_record(m, atlas: TextureAtlas, assets: AssetSource | None, max_texels: int, where: str) -> np.ndarray | None:
    """The (4, 4) float32 MATERIAL_MAPS record of material m, or None where it has no maps."""
    if isinstance(m, TwoSided):  # the wrapped bsdf's fields, named as such in errors
        m, where = m.bsdf, f"{where}.bsdf"
    rec = np.zeros((), MAPS_DTYPE)
    any_map = False

    def texture(field: str, data: bool) -> float:
        nonlocal any_map
        t = getattr(m, field, None)
        if t is None:
            return 0.0
        any_map = True
        return float(1 + atlas.add(t, assets, max_texels, f"{where}.{field}", data=data))

    if isinstance(m, GltfPbr):
        rec["roughness"] = texture("metallic_roughness_texture", True)
        rec["base_color"] = texture("base_color_texture", False)
    elif isinstance(m, MicrofacetRoughness):
        rec["roughness"] = texture("roughness_texture", True)
    rec["normal"] = texture("normal_map", True)
    rec["normal_scale"] = getattr(m, "normal_scale", 1.0)
    if uses_uv_frame(m):
        rec["uv_frame"] = 1.0
        any_map = True
    if not any_map:
        return None
    return rec.reshape(1).view(np.float32).reshape(4, 4).copy()


def link_maps(records: list[np.ndarray], maps_of: list[int]) -> None:
    """Point each material record with maps (maps_of[i] >= 0: its maps record's number) at the
    maps record's index in the materials buffer: after the len(records) materials."""
    for i, k in enumerate(maps_of):
        if k >= 0:
            flags = int(records[i][0, 1])
            records[i][0, 1] = float(flags | MAT_FLAG_MAPS | ((len(records) + k) << MAT_MAPS_SHIFT))
