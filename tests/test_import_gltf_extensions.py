"""The glTF extensions that real files carry (Blender's, gltf-transform's, gltfpack's exports) are each
mapped (docs/import.md) or told, naming the extension and the material, texture or primitive that
uses it: never dropped in silence (service/importers/gltf_extensions.py)."""

from __future__ import annotations

import base64
import json

import pytest
from gltf_builder import png_bytes, quad_builder

from service.importers import FolderSource, Options, import_bytes
from service.importers.errors import ImportRefused
from service.scene import Limits, validate_scene


def _doc(material: dict, used: list[str], textures: list | None = None) -> dict:
    b = quad_builder()
    b.d["meshes"][0]["primitives"][0]["material"] = 0
    d = b.doc([b.node(mesh=0)])
    d["materials"] = [{"name": "Paint", "doubleSided": True, **material}]
    d["extensionsUsed"] = used
    if textures is not None:
        png = "data:image/png;base64," + base64.b64encode(png_bytes()).decode()
        d["images"] = [{"uri": png}]
        d["textures"] = textures
    return d


def _import(d: dict, tmp_path):
    result = import_bytes("gltf", json.dumps(d).encode(), "s.gltf", FolderSource(tmp_path), Limits(), Options())
    validate_scene(result.scene, Limits())
    return result


def _about(result, text: str) -> list[str]:
    return [w for w in result.warnings if text in w]


@pytest.mark.parametrize(
    "name, value, told",
    [
        ("KHR_materials_clearcoat", {"clearcoatFactor": 1.0}, "clear coat layer dropped"),
        ("KHR_materials_sheen", {"sheenColorFactor": [1, 1, 1]}, "sheen layer dropped"),
        ("KHR_materials_specular", {"specularFactor": 0.5}, "specular strength and colour dropped"),
        ("KHR_materials_ior", {"ior": 1.33}, "ior 1.33 dropped on an opaque material"),
        ("KHR_materials_iridescence", {"iridescenceFactor": 1.0}, "not supported; dropped"),
    ],
)
def test_an_unmapped_material_extension_warns_naming_it_and_the_material(tmp_path, name, value, told):
    result = _import(_doc({"extensions": {name: value}}, [name]), tmp_path)
    (warning,) = _about(result, name)
    assert warning.startswith(f"materials[0].extensions.{name}: ") and told in warning
    assert result.scene["materials"]["Paint"]["type"] == "two_sided"  # the base layer kept


def test_transmission_volume_and_ior_map_and_the_volumes_absorption_is_told(tmp_path):
    ext = {
        "KHR_materials_transmission": {"transmissionFactor": 1.0},
        "KHR_materials_ior": {"ior": 1.33},
        "KHR_materials_volume": {"thicknessFactor": 0.1, "attenuationColor": [0.9, 0.5, 0.5], "attenuationDistance": 0.2},
        "KHR_materials_emissive_strength": {"emissiveStrength": 3.0},
    }
    material = {"pbrMetallicRoughness": {"roughnessFactor": 0.3, "metallicFactor": 0.0}, "emissiveFactor": [1, 1, 1], "extensions": ext}
    result = _import(_doc(material, list(ext)), tmp_path)
    m = result.scene["materials"]["Paint"]
    assert m["type"] == "rough_dielectric" and m["ior"] == pytest.approx(1.33)
    assert result.scene["shapes"][0]["emission"] == [3.0, 3.0, 3.0]
    assert not _about(result, "extensionsUsed") and not _about(result, "KHR_materials_ior")
    (volume,) = _about(result, "KHR_materials_volume")
    assert volume.startswith("materials[0].extensions.KHR_materials_volume: attenuationColor [0.9, 0.5, 0.5]")
    # an opaque volume is not read by glTF either: nothing to tell
    ext.pop("KHR_materials_transmission")
    assert not _about(_import(_doc({"extensions": ext}, list(ext)), tmp_path), "KHR_materials_volume")


@pytest.mark.parametrize("name, kind", [("KHR_texture_basisu", "KTX2"), ("EXT_texture_webp", "WebP")])
def test_an_image_format_extension_uses_its_fallback_or_is_told_naming_the_material(tmp_path, name, kind):
    material = {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}
    with_fallback = _import(_doc(material, [name], [{"source": 0, "extensions": {name: {"source": 0}}}]), tmp_path)
    assert with_fallback.scene["materials"]["Paint"]["bsdf"]["base_color_texture"]["type"] == "image"
    assert not _about(with_fallback, name)
    only = _import(_doc(material, [name], [{"extensions": {name: {"source": 0}}}]), tmp_path)
    assert "base_color_texture" not in only.scene["materials"]["Paint"]["bsdf"]
    (warning,) = _about(only, name)
    assert warning.startswith("materials[0].pbrMetallicRoughness.baseColorTexture: textures[0] has only a " + kind)


def test_a_texture_on_texcoord_1_warns_naming_the_material(tmp_path):
    """Occlusion maps (Blender's baked AO) and lightmaps use TEXCOORD_1: the occlusion is dropped, another map reads TEXCOORD_0."""
    material = {"normalTexture": {"index": 0, "texCoord": 1}, "occlusionTexture": {"index": 0, "texCoord": 1}}
    result = _import(_doc(material, [], [{"source": 0}]), tmp_path)
    assert _about(result, "materials[0].normalTexture.texCoord: 1") and _about(result, "materials[0].occlusionTexture: dropped")


def test_compressed_meshes_are_refused_naming_the_extension_and_the_primitive(tmp_path):
    d = _doc({}, ["KHR_draco_mesh_compression"])
    d["meshes"][0]["primitives"][0]["extensions"] = {"KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}}
    with pytest.raises(ImportRefused, match=r"meshes\[0\]\.primitives\[0\]\.extensions\.KHR_draco_mesh_compression"):
        _import(d, tmp_path)
    d = _doc({}, ["EXT_meshopt_compression"])
    d["buffers"].append({"byteLength": d["buffers"][0]["byteLength"], "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
    view = d["bufferViews"][0]
    view["extensions"] = {"EXT_meshopt_compression": {"buffer": 0, "byteLength": 8, "byteStride": 12, "count": 4, "mode": "ATTRIBUTES"}}
    view["buffer"] = 1  # the fallback: no bytes
    with pytest.raises(ImportRefused, match=r"meshes\[0\]\.primitives\[0\]\.attributes\.POSITION: accessors\[0\].*EXT_meshopt_compression"):
        _import(d, tmp_path)
    d["buffers"][1]["uri"] = d["buffers"][0]["uri"]  # a fallback with the uncompressed bytes: read as they are
    assert _import(d, tmp_path).scene["shapes"][0]["vertices"][1] == [1.0, 0.0, 0.0]
