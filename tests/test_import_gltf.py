"""glTF 2.0 import: world-space geometry against trimesh's own scene graph, primitives, materials, cameras, lights."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from farm_fixtures import api_farm  # noqa: F401
from gltf_builder import GltfBuilder, png_bytes, quad_builder

from service.importers import FolderSource, Options, import_bytes, import_path
from service.scene import validate_scene


def _import(doc: dict, tmp_path, **options):
    return import_bytes("gltf", json.dumps(doc).encode(), "test.gltf", FolderSource(tmp_path), options=Options(**options))


def _textured_trimesh_scene(tmp_path):
    """A trimesh scene with a hierarchy: a box under a rotated, scaled parent, and a sphere moved by a matrix."""
    box = trimesh.creation.box(extents=[1, 2, 3])
    sphere = trimesh.creation.icosphere(subdivisions=1)
    scene = trimesh.Scene()
    parent = trimesh.transformations.compose_matrix(scale=[2, 2, 2], angles=[0.3, 0.5, 0.1], translate=[1, 2, 3])
    scene.graph.update(frame_to="parent", frame_from=scene.graph.base_frame, matrix=parent)
    scene.add_geometry(box, node_name="box", parent_node_name="parent", transform=trimesh.transformations.translation_matrix([0, 1, 0]))
    scene.add_geometry(sphere, node_name="ball", transform=trimesh.transformations.rotation_matrix(0.7, [0, 1, 1]))
    path = tmp_path / "scene.glb"
    path.write_bytes(scene.export(file_type="glb"))
    return path


def test_world_space_vertices_normals_uvs_match_trimesh(tmp_path):
    path = _textured_trimesh_scene(tmp_path)
    result, _ = import_path(path)
    validate_scene(result.scene)
    ours = result.scene["shapes"]
    theirs = trimesh.load(path, force="scene").dump()  # trimesh's own evaluation of the node graph, in world space
    assert len(ours) == len(theirs) == 2
    for mesh in theirs:
        match = [s for s in ours if len(s["vertices"]) == len(mesh.vertices)]
        assert len(match) == 1
        s = match[0]
        np.testing.assert_allclose(np.asarray(s["vertices"]), mesh.vertices, atol=1e-5)
        if "normals" in s:
            np.testing.assert_allclose(np.asarray(s["normals"]), mesh.vertex_normals, atol=1e-4)
        if getattr(mesh.visual, "uv", None) is not None:
            uv = np.asarray(s["uvs"])
            # trimesh flips glTF's v on load, as clfarm does: the same (u, v)
            np.testing.assert_allclose(uv, mesh.visual.uv, atol=1e-6)
            tex = result.scene["materials"][s["material"]]
            tex = tex.get("bsdf", tex)
            assert tex["base_color_texture"]["type"] == "image" and tex["base_color_texture"]["file"] in result.files


def test_strips_fans_non_indexed_and_the_default_material(tmp_path):
    b = GltfBuilder()
    strip = b.accessor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 2, 0]], "VEC3")
    fan = b.accessor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "VEC3")
    b.mesh([{"attributes": {"POSITION": strip}, "mode": 5}, {"attributes": {"POSITION": fan}, "mode": 6}])
    result = _import(b.doc([b.node(mesh=0)]), tmp_path)
    strip_shape, fan_shape = result.scene["shapes"]
    assert strip_shape["indices"] == [[0, 1, 2], [2, 1, 3], [2, 3, 4]]  # every other triangle turned to keep the winding
    assert fan_shape["indices"] == [[0, 1, 2], [0, 2, 3]]
    assert strip_shape["material"] == fan_shape["material"] == "gltf-default"
    assert result.scene["materials"]["gltf-default"] == {
        "type": "gltf_pbr",
        "base_color": [1.0, 1.0, 1.0],
        "metallic": 1.0,
        "roughness": 1.0,
    }
    assert any("the default material" in w and "doubleSided false" in w for w in result.warnings)
    assert any("no lights" in w for w in result.warnings) and result.scene["lights"][0]["type"] == "environment"
    validate_scene(result.scene)


def test_trs_matrix_hierarchy_and_mirrored_winding(tmp_path):
    b = quad_builder()
    child = b.node(mesh=0, matrix=[-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 0, 0, 1])  # column-major: mirror x, then +5 x
    root = b.node(children=[child], translation=[0, 0, -2], rotation=[0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4)], scale=[2, 2, 2])
    result = _import(b.doc([root]), tmp_path)
    (shape,) = result.scene["shapes"]
    r = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # 90 degrees about y
    local = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]) * [-1, 1, 1] + [5, 0, 0]
    expect = (local * 2) @ r.T + [0, 0, -2]
    np.testing.assert_allclose(shape["vertices"], expect, atol=1e-6)
    assert shape["indices"] == [[0, 2, 1], [0, 3, 2]]  # a mirroring matrix reverses the winding
    np.testing.assert_allclose(shape["normals"][0], r @ [0, 0, 1] * np.array([1, 1, 1]), atol=1e-6)  # x mirror leaves +z alone


def test_cameras_perspective_orthographic_and_choice_by_name(tmp_path):
    b = quad_builder()
    d = b.doc([])
    d["cameras"] = [
        {"type": "perspective", "name": "persp", "perspective": {"yfov": 0.5, "aspectRatio": 2.0, "znear": 0.1, "zfar": 50}},
        {"type": "orthographic", "name": "ortho", "orthographic": {"xmag": 2, "ymag": 1, "znear": 0.1, "zfar": 10}},
    ]
    d["nodes"] = [{"mesh": 0}, {"camera": 0, "translation": [0, 1, 5]}, {"camera": 1, "translation": [0, 0, 3]}]
    d["scenes"] = [{"nodes": [0, 1, 2]}]
    result = _import(d, tmp_path)
    cam = result.scene["camera"]
    assert cam["eye"] == [0.0, 1.0, 5.0] and cam["target"] == [0.0, 1.0, 4.0] and cam["up"] == [0.0, 1.0, 0.0]
    assert cam["fov"] == pytest.approx(math.degrees(0.5)) and (cam["near"], cam["far"]) == (0.1, 50.0)
    assert (result.scene["film"]["width"], result.scene["film"]["height"]) == (960, 480)
    ortho = _import(d, tmp_path, camera="ortho")
    c = ortho.scene["camera"]
    assert c == {
        "type": "orthographic",
        "eye": [0.0, 0.0, 3.0],
        "target": [0.0, 0.0, 2.0],
        "up": [0.0, 1.0, 0.0],
        "film_height": 2.0,
        "near": 0.1,
        "far": 10.0,
    }  # ymag is half the film's height
    assert (ortho.scene["film"]["width"], ortho.scene["film"]["height"]) == (960, 480)  # xmag/ymag = 2
    assert not any("orthographic" in w for w in ortho.warnings)
    squeezed = _import(d, tmp_path, camera="ortho", resolution=(16, 16))
    assert any("orthographic" in w and "xmag/ymag" in w for w in squeezed.warnings)
    validate_scene(ortho.scene)
    with pytest.raises(Exception, match="no camera of that name"):
        _import(d, tmp_path, camera="nope")


def test_lights_punctual_photometric_conversion(tmp_path):
    b = quad_builder()
    d = b.doc([])
    d["extensionsUsed"] = ["KHR_lights_punctual"]
    d["extensions"] = {
        "KHR_lights_punctual": {
            "lights": [
                {"type": "point", "color": [1, 0.5, 0], "intensity": 683},
                {"type": "spot", "intensity": 1366, "spot": {"outerConeAngle": 0.5}},
                {"type": "directional", "intensity": 6.83},
            ]
        }
    }
    d["nodes"] = [
        {"mesh": 0},
        {"translation": [1, 2, 3], "extensions": {"KHR_lights_punctual": {"light": 0}}},
        {"translation": [0, 4, 0], "extensions": {"KHR_lights_punctual": {"light": 1}}},
        {"rotation": [-math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)], "extensions": {"KHR_lights_punctual": {"light": 2}}},
    ]
    d["scenes"] = [{"nodes": [0, 1, 2, 3]}]
    result = _import(d, tmp_path)
    point, spot, sun = result.scene["lights"]
    assert point == {"type": "point", "position": [1.0, 2.0, 3.0], "intensity": [1.0, 0.5, 0.0]}  # 683 cd = 1 W/sr
    assert spot == {
        "type": "spot",
        "position": [0.0, 4.0, 0.0],
        "direction": [0.0, 0.0, -1.0],  # the node's -z
        "intensity": [2.0, 2.0, 2.0],
        "cutoff_angle": pytest.approx(math.degrees(0.5)),
        "beam_width": 1e-3,  # innerConeAngle 0 (clfarm's beam is > 0)
    }
    assert any("spot" in w and "falloff" in w for w in result.warnings)
    # the sun shines along the node's -z, turned to -y: 6.83 lux = 0.01 W/m²
    assert sun["type"] == "directional" and sun["irradiance"] == [0.01, 0.01, 0.01]
    np.testing.assert_allclose(sun["direction"], [0, -1, 0], atol=1e-12)
    validate_scene(result.scene)


def test_materials_textures_transform_emission(tmp_path):
    (tmp_path / "base.png").write_bytes(png_bytes())
    b = quad_builder()
    d = b.doc([b.node(mesh=0)])
    d["images"] = [{"uri": "base.png"}]
    d["samplers"] = [{"magFilter": 9728, "wrapS": 33071, "wrapT": 33648}]
    d["textures"] = [{"source": 0, "sampler": 0}]
    d["materials"] = [
        {
            "name": "paint",
            "pbrMetallicRoughness": {
                "metallicFactor": 0.0,
                "roughnessFactor": 0.5,
                "baseColorTexture": {"index": 0, "extensions": {"KHR_texture_transform": {"offset": [0.5, 0], "scale": [2, 2]}}},
            },
            "emissiveFactor": [1, 1, 1],
            "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 3}},
            "normalTexture": {"index": 0},
        },
    ]
    d["meshes"][0]["primitives"][0]["material"] = 0
    result = _import(d, tmp_path)
    (shape,) = result.scene["shapes"]
    mat = result.scene["materials"]["paint"]
    texture = {"type": "image", "file": "base.png", "colorspace": "srgb", "wrap": ["clamp", "mirror"], "filter": "nearest"}
    normal = dict(texture, colorspace="linear")  # a data texture: never sRGB-decoded
    assert mat == {
        "type": "gltf_pbr",
        "base_color": [1.0, 1.0, 1.0],
        "base_color_texture": texture,
        "metallic": 0.0,
        "roughness": 0.5,
        "normal_map": normal,
    }
    assert shape["emission"] == [3.0, 3.0, 3.0]
    # glTF uv (0, 1) -> transform (0.5, 2) -> clfarm v-up (0.5, -1)
    assert shape["uvs"][0] == [0.5, -1.0]
    assert not any("wrap" in w for w in result.warnings)  # CLAMP_TO_EDGE, MIRRORED_REPEAT carried over exactly
    assert result.files["base.png"].source_uri == "base.png"


def test_transmission_is_a_dielectric_and_glb_images_are_extracted(tmp_path):
    png = png_bytes(2, 2, (0, 255, 0))
    b = quad_builder()
    while len(b.blob) % 4:
        b.blob.append(0)
    b.d["bufferViews"].append({"buffer": 0, "byteOffset": len(b.blob), "byteLength": len(png)})
    b.blob += png
    d = b.doc([b.node(mesh=0)])
    d["images"] = [{"bufferView": len(d["bufferViews"]) - 1, "mimeType": "image/png"}]
    d["textures"] = [{"source": 0}]
    d["materials"] = [
        {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0}},
        {"extensions": {"KHR_materials_transmission": {"transmissionFactor": 1}, "KHR_materials_ior": {"ior": 1.33}}},
    ]
    d["meshes"][0]["primitives"].append(dict(d["meshes"][0]["primitives"][0], material=1))
    d["meshes"][0]["primitives"][0]["material"] = 0
    result = _import(d, tmp_path)
    assert result.files["gltf-images/image0.png"].data == png
    glass = result.scene["materials"][result.scene["shapes"][1]["material"]]
    assert glass == {"type": "rough_dielectric", "roughness": 1.0, "ior": 1.33, "specular_transmittance": [1.0, 1.0, 1.0]}
    assert any("thin-walled" in w for w in result.warnings)


def test_import_equals_the_same_scene_written_as_clfarm_json(tmp_path):
    """The imported scene is the clfarm scene a user would write by hand for it (so its render is bit-identical)."""
    b = quad_builder()
    d = b.doc([b.node(mesh=0, translation=[0, 0, -1])])
    pbr = {"baseColorFactor": [1, 0.5, 0, 1], "metallicFactor": 0.25, "roughnessFactor": 0.5}
    d["materials"] = [{"name": "red", "doubleSided": True, "pbrMetallicRoughness": pbr}]
    d["meshes"][0]["primitives"][0]["material"] = 0
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 1.0, "znear": 0.01}}]
    d["nodes"].append({"camera": 0, "translation": [0.5, 0.5, 1]})
    d["scenes"][0]["nodes"].append(1)
    result = _import(d, tmp_path, spp=4, resolution=(16, 16))
    by_hand = {
        "name": "test.gltf",
        "camera": {"eye": [0.5, 0.5, 1], "target": [0.5, 0.5, 0], "up": [0, 1, 0], "fov": math.degrees(1.0), "near": 0.01, "far": 1e4},
        "film": {"width": 16, "height": 16},
        "integrator": {"type": "path", "spp": 4, "max_depth": 8},
        "materials": {
            "red": {"type": "two_sided", "bsdf": {"type": "gltf_pbr", "base_color": [1, 0.5, 0], "metallic": 0.25, "roughness": 0.5}}
        },
        "shapes": [
            {
                "type": "mesh",
                "name": "nodes[0] meshes[0].primitives[0]",
                "material": "red",
                "vertices": [[0, 0, -1], [1, 0, -1], [1, 1, -1], [0, 1, -1]],
                "indices": [[0, 1, 2], [0, 2, 3]],
                "normals": [[0, 0, 1]] * 4,
                "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]],
            }
        ],
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }
    assert validate_scene(result.scene).canonical_json() == validate_scene(by_hand).canonical_json()
    from farm_fixtures import render_in_process

    ours, theirs = render_in_process(result.scene), render_in_process(by_hand)
    assert np.array_equal(ours.rgba, theirs.rgba) and ours.rgba[..., 0].max() > 0  # bit-identical, and not black


def test_rest_import_of_a_glb_stores_its_embedded_image_as_an_asset(api_farm, tmp_path):
    import hashlib

    import pygltflib

    png = png_bytes(2, 2, (0, 255, 0))
    b = quad_builder()
    while len(b.blob) % 4:
        b.blob.append(0)
    b.d["bufferViews"].append({"buffer": 0, "byteOffset": len(b.blob), "byteLength": len(png)})
    b.blob += png
    d = b.doc([b.node(mesh=0)])
    del d["buffers"][0]["uri"]  # the GLB's binary chunk
    d["images"] = [{"bufferView": len(d["bufferViews"]) - 1, "mimeType": "image/png"}]
    d["textures"] = [{"source": 0}]
    d["materials"] = [{"name": "green", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0}}]
    d["meshes"][0]["primitives"][0]["material"] = 0
    gltf = pygltflib.GLTF2.from_json(json.dumps(d))
    gltf.set_binary_blob(bytes(b.blob))
    glb = b"".join(gltf.save_to_bytes())
    c = api_farm.client
    sha = c.upload_asset(glb)
    resp = c.http.post("/v1/jobs", json={"import": {"format": "gltf", "asset": sha, "name": "q.glb"}, "overrides": {"spp": 1}})
    assert resp.status_code == 201, resp.text
    scene = c.http.get(f"/v1/jobs/{resp.json()['id']}/scene").json()
    kd = scene["materials"]["green"]["base_color_texture"]
    assert kd["asset"] == hashlib.sha256(png).hexdigest() and kd["format"] == "png"
    assert scene["name"] == "q.glb" and any("no lights" in w for w in resp.json()["warnings"])
    # hostile: a file name leaving the folder, an accessor past its buffer -> 422 naming them
    bad = c.http.post("/v1/jobs", json={"import": {"format": "gltf", "asset": sha, "files": {"../x.bin": sha}}})
    assert bad.status_code == 422 and "import.files['../x.bin']" in bad.text
    d["accessors"][0]["count"] = 10_000
    gltf = pygltflib.GLTF2.from_json(json.dumps(d))
    gltf.set_binary_blob(bytes(b.blob))
    sha2 = c.upload_asset(b"".join(gltf.save_to_bytes()))
    bad = c.http.post("/v1/jobs", json={"import": {"format": "gltf", "asset": sha2}})
    assert bad.status_code == 422 and "meshes[0].primitives[0].attributes.POSITION" in bad.text
