"""The round trip: ``clfarm import x.glb`` then ``clfarm submit scene.json`` renders the same image as
``clfarm submit x.glb`` (which uploads the original and its files and has the farm import it)."""

from __future__ import annotations

import json

import numpy as np
from farm_fixtures import exr_channels, shared_farm  # noqa: F401
from gltf_builder import png_bytes, quad_builder
from test_cli import clean_env, clfarm


def _write_gltf(folder) -> None:
    """A .gltf with its buffer in a .bin file and a texture image beside it, vertex colours (COLOR_0,
    normalized bytes), a camera and a point light."""
    b = quad_builder()
    colours = b.accessor([[255, 60, 60, 255], [60, 255, 60, 255], [60, 60, 255, 255], [255, 255, 255, 255]], "VEC4", 5121, True)
    d = b.doc([], inline=False)
    d["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = colours
    (folder / "scene.bin").write_bytes(bytes(b.blob))
    (folder / "tex").mkdir()
    (folder / "tex" / "checks.png").write_bytes(png_bytes(4, 4, (30, 200, 90)))
    d["images"] = [{"uri": "tex/checks.png"}]
    d["textures"] = [{"source": 0}]
    d["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0, "roughnessFactor": 1}}]
    d["meshes"][0]["primitives"][0]["material"] = 0
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 0.9, "aspectRatio": 1.0}}]
    d["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 3000}]}}
    d["nodes"] = [
        {"mesh": 0},
        {"camera": 0, "translation": [0.5, 0.5, 2]},
        {"translation": [0.5, 1, 1], "extensions": {"KHR_lights_punctual": {"light": 0}}},
    ]
    d["scenes"] = [{"nodes": [0, 1, 2]}]
    (folder / "scene.gltf").write_text(json.dumps(d))


def test_import_then_submit_equals_submitting_the_original(shared_farm, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    _write_gltf(src)
    env = clean_env(CLFARM_URL=shared_farm.url)
    imported = tmp_path / "out" / "scene.json"
    r = clfarm("import", src / "scene.gltf", "-o", imported, "--spp", 4, "--resolution", "32x32", env=env)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "tex" / "checks.png").is_file()
    a = clfarm("submit", imported, "--wait", env=env)
    b = clfarm("submit", src / "scene.gltf", "--wait", "--spp", 4, "--resolution", "32x32", env=env)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ja, jb = a.stdout.strip(), b.stdout.strip()
    import hashlib

    scene_b = shared_farm.client.http.get(f"/v1/jobs/{jb}/scene").json()  # the farm's own import of the uploaded original
    material = scene_b["materials"]["material0"]
    texture = material.get("bsdf", material)["base_color_texture"]  # gltf_pbr (inside two_sided when doubleSided)
    np.testing.assert_allclose(scene_b["shapes"][0]["colors"][0], [1.0, 60 / 255, 60 / 255])
    assert texture["asset"] == hashlib.sha256((src / "tex" / "checks.png").read_bytes()).hexdigest()
    for jid in (ja, jb):
        assert clfarm("fetch", jid, "-o", tmp_path / f"{jid}.exr", env=env).returncode == 0
    ca, cb = exr_channels(tmp_path / f"{ja}.exr"), exr_channels(tmp_path / f"{jb}.exr")
    for ch in ("R", "G", "B"):
        assert np.array_equal(ca[ch], cb[ch]), ch
    assert ca["G"].mean() > 0.0
