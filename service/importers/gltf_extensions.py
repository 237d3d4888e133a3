"""The glTF extensions that real files carry and clfarm does not map: each is told, naming the
extension and the material, texture or mesh that uses it (never dropped in silence).

Mapped elsewhere (docs/import.md): KHR_materials_transmission, _ior (on a transmissive
material), _emissive_strength (gltf_materials.py), KHR_texture_transform, KHR_mesh_quantization,
KHR_lights_punctual (gltf.py). Here:

* `material_warnings`: KHR_materials_clearcoat, _sheen, _specular (layers and tints clfarm's
  ``gltf_pbr`` does not have: the base layer alone is rendered), _ior on an opaque material
  (gltf_pbr's F0 is glTF's default ior 1.5's 0.04), _volume's absorption (attenuationColor,
  attenuationDistance) and thickness, and any other material extension.
* `texture_warning`: KHR_texture_basisu (KTX2) and EXT_texture_webp images: their fallback
  ``source`` (PNG/JPEG) is used where there is one, else the texture is dropped (warning).
* `compressed_view`: EXT_meshopt_compression: a buffer view whose only bytes are compressed (its
  buffer is the extension's fallback, without data) is refused, naming the accessor and the
  primitive; a fallback with data is read as it is (exact). KHR_draco_mesh_compression is refused
  in gltf.py, naming the primitive.
"""

from __future__ import annotations

from .errors import ImportRefused

MAPPED_MATERIAL_EXTENSIONS = frozenset({"KHR_materials_transmission", "KHR_materials_emissive_strength"})
DROPPED_LAYERS = {
    "KHR_materials_clearcoat": "the clear coat layer dropped (clfarm's gltf_pbr has none): the base layer is rendered alone",
    "KHR_materials_sheen": "the sheen layer dropped (clfarm's gltf_pbr has none): the base layer is rendered alone",
    "KHR_materials_specular": "the specular strength and colour dropped: gltf_pbr's dielectric F0 stays 0.04, white",
}
IMAGE_EXTENSIONS = {"KHR_texture_basisu": "KTX2 (Basis Universal)", "EXT_texture_webp": "WebP"}
TOLD_PER_ELEMENT = frozenset(
    {
        *DROPPED_LAYERS,
        *IMAGE_EXTENSIONS,
        "KHR_materials_volume",
        "KHR_draco_mesh_compression",
        "EXT_meshopt_compression",
    }
)
"""extensionsUsed names that need no warning of their own: each use is told where it is."""
DEFAULT_IOR = 1.5


def material_extension_names(doc: dict) -> set[str]:
    """The extensions the document's materials carry (`material_warnings` names each where it is used)."""
    materials = doc.get("materials")
    return {
        name
        for mat in (materials if isinstance(materials, list) else [])
        if isinstance(mat, dict) and isinstance(mat.get("extensions"), dict)
        for name in mat["extensions"]
    }


def material_warnings(mat: dict, label: str, transmissive: bool) -> list[str]:
    """What ``mat``'s extensions hold that its clfarm material leaves out; ``transmissive``: it was
    mapped to a dielectric (KHR_materials_transmission > 0), which reads KHR_materials_ior."""
    ext = mat.get("extensions")
    if not isinstance(ext, dict):
        return []
    out = []
    for name, value in ext.items():
        where = f"{label}.extensions.{name}"
        if name in MAPPED_MATERIAL_EXTENSIONS:
            continue
        if name in DROPPED_LAYERS:
            out.append(f"{where}: {DROPPED_LAYERS[name]}")
        elif name == "KHR_materials_ior":
            ior = value.get("ior", DEFAULT_IOR) if isinstance(value, dict) else DEFAULT_IOR
            if not transmissive and ior != DEFAULT_IOR:
                out.append(f"{where}: ior {ior} dropped on an opaque material (gltf_pbr's F0 0.04 is ior 1.5's)")
        elif name == "KHR_materials_volume":
            out += _volume_warnings(value, where, transmissive)
        else:
            out.append(f"{where}: not supported; dropped (the material is rendered without it)")
    return out


def _volume_warnings(value, where: str, transmissive: bool) -> list[str]:
    """glTF's volume is only read on a transmissive material (the specification): there its
    interface is what clfarm renders (a solid dielectric); its absorption and thickness are not."""
    if not transmissive or not isinstance(value, dict):
        return []
    out = []
    colour = value.get("attenuationColor", [1.0, 1.0, 1.0])
    if "attenuationDistance" in value and colour != [1.0, 1.0, 1.0]:
        out.append(
            f"{where}: attenuationColor {colour} over attenuationDistance {value['attenuationDistance']} dropped (no absorption inside)"
        )
    if isinstance(value.get("thicknessTexture"), dict):
        out.append(f"{where}.thicknessTexture: dropped (clfarm traces the mesh's own thickness)")
    return out


def texture_warning(tex: dict, tex_index: object, where: str) -> str | None:
    """The warning for texture ``tex`` whose image is only in an image-format extension (no fallback
    ``source``), naming the extension and ``where`` (the material's textureInfo); None otherwise."""
    ext = tex.get("extensions")
    if tex.get("source") is not None or not isinstance(ext, dict):
        return None
    for name, kind in IMAGE_EXTENSIONS.items():
        if name in ext:
            return (
                f"{where}: textures[{tex_index}] has only a {kind} image ({name}) and no PNG/JPEG fallback source; "
                "texture dropped (convert it to PNG or JPEG)"
            )
    names = ", ".join(sorted(ext)) or "none"
    return f"{where}: textures[{tex_index}] has no source image (extensions: {names}); texture dropped"


def compressed_view(doc: dict, accessor_index: int, where: str, glb: bool) -> None:
    """Refuse the accessor when its buffer view's bytes exist only EXT_meshopt_compression-compressed
    (its buffer the extension's fallback without data: gltfpack -cc), naming the primitive's attribute."""
    accessors, views, buffers = (doc.get(k) or [] for k in ("accessors", "bufferViews", "buffers"))
    try:
        view_index = accessors[accessor_index].get("bufferView")
        view = views[view_index] if view_index is not None else None
        if not isinstance(view, dict) or "EXT_meshopt_compression" not in (view.get("extensions") or {}):
            return
        buffer_index: int = view["buffer"]
        buf = buffers[buffer_index]
    except (IndexError, KeyError, TypeError, AttributeError):
        return  # (malformed: the accessor's own checks name it)
    fallback = isinstance(buf, dict) and bool(((buf.get("extensions") or {}).get("EXT_meshopt_compression") or {}).get("fallback"))
    has_bytes = isinstance(buf, dict) and (buf.get("uri") is not None or (glb and buffer_index == 0 and not fallback))
    if not has_bytes:  # (a fallback with a uri holds the uncompressed bytes: read as they are)
        raise ImportRefused(
            f"{where}: accessors[{accessor_index}] reads bufferViews[{view_index}], compressed with EXT_meshopt_compression "
            f"(buffers[{buffer_index}] is its fallback, without data); not supported: decompress it first "
            "(gltf-transform copy, or gltfpack without -c)"
        )
