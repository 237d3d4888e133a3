"""Vertex colours: a mesh's ``colors`` (service/scene/shapes.py) and glTF's COLOR_0 (service/importers/gltf.py).

* A triangle that fills the view under a constant environment L = 1 returns ρ × its colour
  interpolated at each pixel (the barycentric blend of the vertices' colours, computed here in
  numpy), for a diffuse reflectance and for a textured one (texture × colour).
* COLOR_0 as float RGB, normalized unsigned byte RGBA and normalized unsigned short RGB decodes to
  the mesh's ``colors`` (n / 255, n / 65535); on a transmissive material it is dropped with a
  warning; a count that differs from POSITION's is refused naming the attribute.
* A glTF quad with COLOR_0, baseColorFactor and baseColorTexture renders bit for bit as the same
  scene written by hand in clfarm JSON (a gltf_pbr with the mesh's ``colors``), and differs from it
  without the colours.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from gltf_builder import GltfBuilder, png_bytes

from service.importers import FolderSource, ImportRefused, Options, import_bytes
from service.scene import SceneError, validate_scene
from tests.scenes import camera, scene
from worker.assets import AssetSource
from worker.render import render_frame

SIZE = 32
# The view of z = 3 with tan(fov/2) = 1/3 is the square [-1, 1]²; pixel (i, j) sees
# x = -1 + 2(i + 0.5)/SIZE, y = 1 - 2(j + 0.5)/SIZE.
CAM = camera((0, 0, 3), (0, 0, 0), fov=2 * math.degrees(math.atan(1 / 3)))
TRIANGLE = [[-1, -1, 0], [3, -1, 0], [-1, 3, 0]]  # covers the view: barycentrics b1 = (x+1)/4, b2 = (y+1)/4
COLORS = [[1.0, 0.2, 0.1], [0.1, 0.9, 0.3], [0.2, 0.3, 1.0]]


def _interpolated() -> np.ndarray:
    c = (np.arange(SIZE) + 0.5) / SIZE
    x, y = np.meshgrid(-1 + 2 * c, 1 - 2 * c)
    b1, b2 = (x + 1) / 4, (y + 1) / 4
    b = np.stack([1 - b1 - b2, b1, b2], -1)
    return b @ np.asarray(COLORS)


def _render(d, folder=None) -> np.ndarray:
    image, _ = render_frame(validate_scene(d), AssetSource(folder) if folder else None)
    return image.rgba[..., :3].astype(np.float64)


def _triangle_scene(reflectance, colors=COLORS):
    mesh = {"type": "mesh", "vertices": TRIANGLE, "indices": [[0, 1, 2]], "material": {"type": "diffuse", "reflectance": reflectance}}
    if colors is not None:
        mesh["colors"] = colors
    env = [{"type": "environment", "radiance": [1, 1, 1]}]
    return scene([mesh], lights=env, width=SIZE, height=SIZE, spp=16, max_depth=3, cam=CAM)


def test_vertex_colours_interpolate_and_multiply_the_reflectance(tmp_path):
    rho = np.array([0.9, 0.8, 0.7])
    img = _render(_triangle_scene(rho.tolist()))
    want = rho * _interpolated()
    err = np.abs(img - want)
    assert err.mean() < 0.005 and err.max() < 0.03, (err.mean(), err.max())
    np.testing.assert_allclose(img.mean(axis=(0, 1)), want.mean(axis=(0, 1)), rtol=0.01)
    # a texture (a uniform checkerboard: one reflectance) times the colours, the same product
    checker = {"type": "checkerboard", "color0": rho.tolist(), "color1": rho.tolist()}
    np.testing.assert_allclose(_render(_triangle_scene(checker)), img, atol=0.03)
    plain = _render(_triangle_scene(rho.tolist(), colors=None))  # no colours: ρ everywhere
    assert np.abs(plain - rho).mean() < 0.015 and np.abs(plain - img).mean() > 0.1


@pytest.mark.parametrize(
    ("colors", "where"),
    [([[1, 0, 0]] * 2, "shapes[0].colors: must have one entry per vertex"), ([[1, 0, 2]] * 3, "shapes[0].colors[0][2]")],
)
def test_bad_colours_name_the_field(colors, where):
    with pytest.raises(SceneError) as e:
        validate_scene(_triangle_scene([0.5] * 3, colors=colors))
    assert where in str(e.value), str(e.value)


def _quad_doc(color_values, ctype: int, kind: str, material: dict | None) -> dict:
    b = GltfBuilder()
    pos = b.accessor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "VEC3")
    nrm = b.accessor([[0, 0, 1]] * 4, "VEC3")
    uv = b.accessor([[0, 1], [1, 1], [1, 0], [0, 0]], "VEC2")
    col = b.accessor(color_values, kind, ctype, normalized=ctype != 5126)
    idx = b.accessor([0, 1, 2, 0, 2, 3], "SCALAR", 5123)
    prim = {"attributes": {"POSITION": pos, "NORMAL": nrm, "TEXCOORD_0": uv, "COLOR_0": col}, "indices": idx}
    if material is not None:
        prim["material"] = 0
    b.mesh([prim], "quad")
    d = b.doc([b.node(mesh=0)])
    if material is not None:
        d["materials"] = [material]
    return d


def _gltf(doc: dict, folder, **options):
    return import_bytes("gltf", json.dumps(doc).encode(), "m.gltf", FolderSource(folder), options=Options(**options))


@pytest.mark.parametrize(
    ("values", "ctype", "kind", "scale"),
    [
        ([[1.0, 0.5, 0.25], [0.0, 1.0, 0.0], [0.1, 0.2, 0.3], [0.75, 0.75, 0.75]], 5126, "VEC3", 1.0),
        ([[255, 128, 0, 255], [0, 255, 64, 10], [12, 34, 56, 255], [200, 100, 50, 0]], 5121, "VEC4", 255.0),
        ([[65535, 0, 32768], [1, 2, 3], [40000, 50000, 60000], [0, 0, 0]], 5123, "VEC3", 65535.0),
    ],
)
def test_color_0_accessors_decode_to_the_mesh_colours(tmp_path, values, ctype, kind, scale):
    r = _gltf(_quad_doc(values, ctype, kind, None), tmp_path)
    (shape,) = r.scene["shapes"]
    np.testing.assert_allclose(shape["colors"], np.asarray(values, np.float64)[:, :3] / scale, rtol=0, atol=1e-7)
    assert not any("COLOR_0" in w for w in r.warnings), r.warnings
    validate_scene(r.scene)


def test_color_0_on_a_transmissive_material_is_dropped_with_a_warning(tmp_path):
    glass = {"extensions": {"KHR_materials_transmission": {"transmissionFactor": 1.0}}}
    r = _gltf(_quad_doc([[1, 0, 0]] * 4, 5126, "VEC3", glass), tmp_path)
    assert "colors" not in r.scene["shapes"][0]
    assert any("COLOR_0" in w and "dropped" in w for w in r.warnings), r.warnings


def test_color_0_count_must_match_position(tmp_path):
    with pytest.raises(ImportRefused, match=r"attributes.COLOR_0: 3 elements, but POSITION has 4"):
        _gltf(_quad_doc([[1, 0, 0]] * 3, 5126, "VEC3", None), tmp_path)


def test_gltf_vertex_colours_render_as_the_hand_written_scene_bit_for_bit(tmp_path):
    """baseColorFactor × baseColorTexture × COLOR_0, as glTF says, is clfarm's gltf_pbr with the mesh's colors."""
    (tmp_path / "base.png").write_bytes(png_bytes(2, 2, (230, 200, 90)))
    material = {
        "name": "painted",
        "pbrMetallicRoughness": {
            "baseColorFactor": [0.9, 0.8, 1.0, 1.0],
            "baseColorTexture": {"index": 0},
            "metallicFactor": 0.0,
            "roughnessFactor": 0.7,
        },
    }
    colors8 = [[255, 40, 40, 255], [40, 255, 40, 255], [40, 40, 255, 255], [255, 255, 255, 255]]
    d = _quad_doc(colors8, 5121, "VEC4", material)
    d["images"], d["textures"] = [{"uri": "base.png"}], [{"source": 0}]
    d["cameras"] = [{"type": "orthographic", "orthographic": {"xmag": 0.5, "ymag": 0.5, "znear": 0.01, "zfar": 10}}]
    d["nodes"].append({"camera": 0, "translation": [0.5, 0.5, 1]})
    d["scenes"][0]["nodes"].append(1)
    r = _gltf(d, tmp_path, spp=4, resolution=(16, 16))
    assert not any("COLOR_0" in w for w in r.warnings), r.warnings
    quad = {
        "type": "mesh",
        "name": "nodes[0] meshes[0].primitives[0]",
        "material": "painted",
        "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
        "indices": [[0, 1, 2], [0, 2, 3]],
        "normals": [[0, 0, 1]] * 4,
        "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]],
        "colors": (np.asarray(colors8)[:, :3] / 255.0).tolist(),
    }
    pbr = {
        "type": "gltf_pbr",
        "base_color": [0.9, 0.8, 1.0],
        "base_color_texture": {"type": "image", "file": "base.png", "colorspace": "srgb"},
        "metallic": 0,
        "roughness": 0.7,
    }
    by_hand = {
        "name": "m.gltf",
        "camera": {"type": "orthographic", "eye": [0.5, 0.5, 1], "target": [0.5, 0.5, 0], "up": [0, 1, 0], "film_height": 1.0},
        "film": {"width": 16, "height": 16},
        "integrator": {"type": "path", "spp": 4, "max_depth": 8},
        "materials": {"painted": pbr},
        "shapes": [quad],
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }
    ours_scene = dict(r.scene, lights=by_hand["lights"])  # the import adds a white environment (no lights), warned
    ours_scene["camera"] = dict(ours_scene["camera"], near=0.01, far=10.0)
    by_hand["camera"].update(near=0.01, far=10.0)
    assert validate_scene(ours_scene).canonical_json() == validate_scene(by_hand).canonical_json()
    ours, theirs = _render(ours_scene, tmp_path), _render(by_hand, tmp_path)
    assert np.array_equal(ours, theirs)
    del quad["colors"]
    plain = _render(by_hand, tmp_path)
    # against the uncoloured quad: the red vertex's corner (0, 0) keeps its red and loses blue, the
    # blue vertex's corner (1, 1) the other way round (40/255 at the vertices, a little more a pixel in)
    red, blue = ours[-1, 0] / plain[-1, 0], ours[0, -1] / plain[0, -1]
    assert red[0] > 0.8 and red[2] < 0.4 and blue[2] > 0.8 and blue[0] < 0.4, (red, blue)
    assert np.abs(ours - plain).mean() > 0.02
