"""glTF uvs: which TEXCOORD_n a material's textures sample, KHR_texture_transform's rotation, and an RGBA PNG's colour.

The references are the specification's words, computed here another way: the extension's rotation is counter-clockwise
*on the uv map*, whose v runs down (KhronosGroup/glTF#1624; the README's GLSL listing turns the other way, #1563), done
here with complex numbers in the v-up frame; a textureInfo's ``texCoord`` (or KHR_texture_transform's, which overrides
it) names the TEXCOORD_n it reads; a PNG's alpha is straight (glTF: the colour is the texel's RGB, the alpha separate),
so the colour is read back as written, byte for byte, from a PNG written here without OpenImageIO."""

from __future__ import annotations

import cmath
import json
import struct
import zlib

import numpy as np
import pytest
from gltf_builder import png_bytes, quad_builder

from service.importers import FolderSource, Options, import_bytes
from service.scene import validate_scene
from service.scene.texturefile import load_texture, srgb_to_linear

QUAD_UV = [[0, 1], [1, 1], [1, 0], [0, 0]]  # gltf_builder's quad


def _doc(tmp_path, base_info: dict, uv1=None, more: dict | None = None) -> dict:
    b = quad_builder()
    if uv1 is not None:
        b.d["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_1"] = b.accessor(uv1, "VEC2")
    d = b.doc([b.node(mesh=0)])
    (tmp_path / "t.png").write_bytes(png_bytes(2, 2, (200, 100, 50)))
    d["images"], d["textures"] = [{"uri": "t.png"}], [{"source": 0}]
    d["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0, **base_info}}, **(more or {})}]
    d["meshes"][0]["primitives"][0]["material"] = 0
    return d


def _import(d: dict, tmp_path):
    r = import_bytes("gltf", json.dumps(d).encode(), "m.gltf", FolderSource(tmp_path), options=Options())
    validate_scene(r.scene)
    return r


def _flip(uv) -> list[list[float]]:
    return [[u, 1.0 - v] for u, v in uv]  # glTF's v runs down the image, clfarm's up


def _spec_transform(uv, offset, rotation, scale):
    """KHR_texture_transform by its words: scale, then turn counter-clockwise by ``rotation`` on the v-down uv map
    (in the v-up frame (u, −v), a plain counter-clockwise turn: multiplying u − iv by e^{iθ}), then offset."""
    out = []
    for u, v in uv:
        z = complex(u * scale[0], -(v * scale[1])) * cmath.exp(1j * rotation)
        out.append([z.real + offset[0], -z.imag + offset[1]])
    return out


def test_a_quarter_turn_moves_the_uv_maps_right_to_its_top(tmp_path):
    """rotation π/2: on the v-down map, +u (right) turns to −v (up) and +v (down) to +u (right)."""
    t = {"KHR_texture_transform": {"rotation": np.pi / 2}}
    uvs = _import(_doc(tmp_path, {"extensions": t}), tmp_path).scene["shapes"][0]["uvs"]
    turned = {(0, 1): (1, 0), (1, 1): (1, -1), (1, 0): (0, -1), (0, 0): (0, 0)}
    assert np.allclose(uvs, _flip([turned[tuple(uv)] for uv in QUAD_UV]), atol=1e-12)


@pytest.mark.parametrize(
    "offset, rotation, scale", [([0.2, -0.1], 0.4, [1.5, 0.8]), ([0.0, 0.5], -1.1, [1.0, 2.0]), ([0.3, 0.3], 2.5, [0.5, 0.5])]
)
def test_offset_rotation_and_scale_compose_as_the_extension_says(tmp_path, offset, rotation, scale):
    t = {"KHR_texture_transform": {"offset": offset, "rotation": rotation, "scale": scale}}
    uvs = _import(_doc(tmp_path, {"extensions": t}), tmp_path).scene["shapes"][0]["uvs"]
    assert np.allclose(uvs, _flip(_spec_transform(QUAD_UV, offset, rotation, scale)), atol=1e-9)


def test_a_texture_on_texcoord_1_reads_texcoord_1(tmp_path):
    """three.js lightmap / Substance detail files: the base colour on TEXCOORD_1 (TEXCOORD_0 read before: another map)."""
    uv1 = [[0.25, 0.75], [0.75, 0.75], [0.75, 0.25], [0.25, 0.25]]
    r = _import(_doc(tmp_path, {"texCoord": 1}, uv1=uv1), tmp_path)
    assert np.allclose(r.scene["shapes"][0]["uvs"], _flip(uv1)) and not any("texCoord" in w for w in r.warnings)
    # KHR_texture_transform's texCoord overrides the textureInfo's, both ways
    t = {"KHR_texture_transform": {"texCoord": 1, "scale": [2.0, 2.0]}}
    r = _import(_doc(tmp_path, {"texCoord": 0, "extensions": t}, uv1=uv1), tmp_path)
    assert np.allclose(r.scene["shapes"][0]["uvs"], _flip(np.asarray(uv1) * 2))
    t = {"KHR_texture_transform": {"texCoord": 0}}
    r = _import(_doc(tmp_path, {"texCoord": 1, "extensions": t}, uv1=uv1), tmp_path)
    assert np.allclose(r.scene["shapes"][0]["uvs"], _flip(QUAD_UV))
    # TEXCOORD_0 alone: TEXCOORD_0, and a warning naming the texture and the primitive
    r = _import(_doc(tmp_path, {"texCoord": 1}), tmp_path)
    assert np.allclose(r.scene["shapes"][0]["uvs"], _flip(QUAD_UV))
    assert any(
        w.startswith("materials[0].pbrMetallicRoughness.baseColorTexture.texCoord: 1 — meshes[0].primitives[0] has no TEXCOORD_1")
        for w in r.warnings
    )


def test_textures_on_two_sets_read_the_first_textures_and_warn(tmp_path):
    uv1 = [[0.5, 0.5]] * 4
    mr = {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicRoughnessTexture": {"index": 0, "texCoord": 1}}}
    d = _doc(tmp_path, {}, uv1=uv1)
    d["materials"][0].update(mr)
    r = _import(d, tmp_path)
    assert np.allclose(r.scene["shapes"][0]["uvs"], _flip(QUAD_UV))
    assert any(
        "metallicRoughnessTexture.texCoord: 1 differs from materials[0].pbrMetallicRoughness.baseColorTexture's 0" in w for w in r.warnings
    )
    d["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = 3
    r = _import(d, tmp_path)
    assert any("baseColorTexture.texCoord: 3 — only TEXCOORD_0 and TEXCOORD_1 are read" in w for w in r.warnings)


def _png_rgba(texels: np.ndarray) -> bytes:
    """An 8-bit RGBA PNG written by hand (zlib, filter 0): straight alpha, as the PNG specification defines it."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    h, w, _ = texels.shape
    rows = b"".join(b"\0" + texels[y].astype(np.uint8).tobytes() for y in range(h))
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")


def test_an_rgba_pngs_colour_is_its_rgb_not_multiplied_by_its_alpha():
    """OpenImageIO's PNG reader premultiplies unless told: a texel (200, 100, 50) of alpha 64 was read as a quarter of it
    (a MASK material's kept texels, an OPAQUE one's whatever-alpha texels rendered dark; Cycles reads the RGB)."""
    texels = np.array([[[200, 100, 50, 64], [10, 250, 128, 0]], [[255, 255, 255, 255], [90, 30, 200, 200]]], np.uint8)
    rgb = load_texture(_png_rgba(texels), "png", colorspace="srgb")
    assert np.allclose(rgb, srgb_to_linear(texels[..., :3] / 255.0), atol=1e-6)
