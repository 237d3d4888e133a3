"""Files Blender 5.0.1's own exporters wrote (tests/data/import/blender, made by bench/blender_exports.py), imported with
clfarm and checked against what Blender reported when it exported them (the ``.facts.json`` beside each file):
triangle counts of Blender's triangulation, world bounds and areas, the Principled BSDF values, the camera, the lights,
an animated cube's pose at a frame; and one render against a closed form. No bpy needed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.importers import import_path, write_imported
from service.scene.frame_document import frame_document
from service.scene.meshfile import load_mesh

DATA = Path(__file__).parent / "data" / "import" / "blender"
GEOMETRY = [
    "basic-gltf.gltf",
    "basic-glb-apply.glb",
    "basic-obj.obj",
    "basic-obj-pbr.obj",
    "structure-glb-apply.glb",
    "structure-obj-pbr.obj",
]


def facts(name: str) -> dict:
    return json.loads((DATA / f"{name}.facts.json").read_text())


def world_triangles(scene: dict, folder: Path) -> np.ndarray:
    """(n, 3, 3): every mesh shape's triangles in world space (inline glTF meshes or the OBJ parts' PLY files)."""
    out = []
    for shape in scene["shapes"]:
        assert shape["type"] == "mesh"
        if shape.get("file"):  # (a frame's still document lists every field, None where unset)
            mesh = load_mesh(folder / shape["file"], shape.get("format", "ply"))
            v, f = mesh.vertices, mesh.faces
        else:
            v, f = np.asarray(shape["vertices"], np.float64), np.asarray(shape["indices"], np.int64)
        m = np.eye(4)
        for step in shape.get("transform") or []:  # (the importers write one matrix where there is one)
            assert step.get("matrix") is not None and not any(step.get(k) for k in ("translate", "rotate", "scale"))
            m = np.asarray(step["matrix"], np.float64) @ m
        world = v @ m[:3, :3].T + m[:3, 3]
        out.append(world[f])
    return np.concatenate(out)


def imported(name: str, tmp_path: Path) -> tuple[dict, list[str], Path]:
    result, source = import_path(DATA / name)
    write_imported(result, source, tmp_path / "scene.json")
    return result.scene, list(result.warnings), tmp_path


@pytest.mark.parametrize("name", GEOMETRY)
def test_triangles_bounds_and_area_are_blenders(name, tmp_path):
    """Blender's own triangle count (its loop triangles of the exported, modifier-applied meshes), world bounds and
    area, turned into the file's axes (+Y up: (x, y, z) → (x, z, −y)); OBJ quads are fanned by clfarm where Blender
    triangulates its own way, so their area agrees to the bend of the subdivided and bevelled quads."""
    f = facts(name)
    scene, _, folder = imported(name, tmp_path)
    tris = world_triangles(scene, folder)
    assert len(tris) == f["triangles"]
    axes = np.asarray(f["file_axes"])
    corners = (
        np.array(
            [
                [x, y, z]
                for x in f["bounds"][0][:1] + f["bounds"][1][:1]
                for y in (f["bounds"][0][1], f["bounds"][1][1])
                for z in (f["bounds"][0][2], f["bounds"][1][2])
            ]
        )
        @ axes.T
    )
    pts = tris.reshape(-1, 3)
    np.testing.assert_allclose(pts.min(axis=0), corners.min(axis=0), atol=1e-5)
    np.testing.assert_allclose(pts.max(axis=0), corners.max(axis=0), atol=1e-5)
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum()
    assert area == pytest.approx(f["area"], rel=1e-5 if name.endswith((".gltf", ".glb")) else 2e-3)


def test_a_blender_ply_is_its_merged_mesh():
    """The PLY exporter merges every mesh into one: Blender's triangles (its n-gons fanned by clfarm), bounds, area."""
    f = facts("basic-ply.ply")
    mesh = load_mesh(DATA / "basic-ply.ply", "ply")
    assert len(mesh.faces) == f["triangles"]
    np.testing.assert_allclose(mesh.vertices.min(axis=0), f["bounds"][0], atol=1e-5)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), f["bounds"][1], atol=1e-5)
    t = mesh.vertices[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
    assert area == pytest.approx(f["area"], rel=2e-3)


def pixels(path: Path) -> np.ndarray:
    import OpenImageIO as oiio

    image = oiio.ImageInput.open(str(path))
    try:
        return np.asarray(image.read_image(format=oiio.UINT8))
    finally:
        image.close()


def _pbr(material: dict) -> dict:
    return material["bsdf"] if material["type"] == "two_sided" else material


@pytest.mark.parametrize("name", ["basic-gltf.gltf", "basic-glb-apply.glb", "basic-obj.obj", "basic-obj-pbr.obj", "structure-obj-pbr.obj"])
def test_materials_are_the_principled_values_set_in_blender(name, tmp_path):
    """Every Principled BSDF as gltf_pbr of Blender's base colour, metallic and roughness, the checker texture as the base
    colour texture times 1 (Blender writes no Kd for it): glTF's factors, the MTL's Pr/Pm, and Blender's default MTL
    (no PBR extension: Ns = (1 − roughness)²·1000, Ka = metallic under illum 3) read back as Blender's importer does."""
    f = facts(name)
    scene, warnings, folder = imported(name, tmp_path)
    assert set(scene["materials"]) == set(f["materials"])
    for key, want in f["materials"].items():
        got = _pbr(scene["materials"][key])
        assert got["type"] == "gltf_pbr", key
        assert got["metallic"] == pytest.approx(want["metallic"], abs=1e-6), key
        assert got["roughness"] == pytest.approx(want["roughness"], abs=1e-5), key
        if want["textured"]:
            assert got["base_color"] == pytest.approx([1.0, 1.0, 1.0]) and got["base_color_texture"]["colorspace"] == "srgb"
            np.testing.assert_array_equal(pixels(folder / got["base_color_texture"]["file"]), pixels(DATA / "checker.png"))
        else:
            assert got["base_color"] == pytest.approx(want["base_color"], abs=1e-6), key
            assert "base_color_texture" not in got
    assert not [w for w in warnings if "material" in w], warnings


def _camera_facts(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    f = facts(name)
    axes = np.asarray(f["file_axes"])
    c = f["camera"]
    return axes @ np.asarray(c["eye"]), axes @ np.asarray(c["forward"]), axes @ np.asarray(c["up"]), c["fov_deg"]


@pytest.mark.parametrize("name", ["basic-gltf.gltf", "lights-point-gltf.gltf", "animated-gltf.gltf"])
def test_the_camera_is_blenders(name, tmp_path):
    """Position, view direction, up and (square film: vertical = Blender's sensor-fit angle) field of view."""
    eye, forward, up, fov = _camera_facts(name)
    cam = imported(name, tmp_path)[0]["camera"]
    np.testing.assert_allclose(cam["eye"], eye, atol=1e-5)
    d = np.asarray(cam["target"]) - np.asarray(cam["eye"])
    np.testing.assert_allclose(d / np.linalg.norm(d), forward, atol=1e-5)
    np.testing.assert_allclose(np.asarray(cam["up"]) / np.linalg.norm(cam["up"]), up, atol=1e-5)
    assert cam["fov"] == pytest.approx(fov, abs=1e-4)


def test_lights_are_blenders_in_watts(tmp_path):
    """Blender's point light of P W → (exporter: P/4π·683 cd) → clfarm's colour·P/4π W/sr; its sun of E W/m² (exported as
    683·E lux) → colour·E W/m² along its −z; the spot at its position and axis, cut off at spot_size/2 and, from the
    exporter's innerConeAngle = (spot_size/2)(1 − blend), full inside that."""
    point = facts("lights-point-gltf.gltf")["lights"][0]
    axes = np.asarray(facts("lights-point-gltf.gltf")["file_axes"])
    (light,) = imported("lights-point-gltf.gltf", tmp_path / "p")[0]["lights"]
    assert light["type"] == "point"
    np.testing.assert_allclose(light["position"], axes @ np.asarray(point["position"]), atol=1e-5)
    np.testing.assert_allclose(light["intensity"], np.asarray(point["color"]) * point["energy"] / (4 * math.pi), rtol=1e-6)
    sun = facts("lights-sun-gltf.gltf")["lights"][0]
    (light,) = imported("lights-sun-gltf.gltf", tmp_path / "s")[0]["lights"]
    assert light["type"] == "directional"
    np.testing.assert_allclose(light["irradiance"], np.asarray(sun["color"]) * sun["energy"], rtol=1e-6)
    np.testing.assert_allclose(light["direction"], axes @ np.asarray(sun["direction"]), atol=1e-5)
    spot = facts("lights-spot-gltf.gltf")["lights"][0]
    (light,) = imported("lights-spot-gltf.gltf", tmp_path / "t")[0]["lights"]
    assert light["type"] == "spot"
    np.testing.assert_allclose(light["position"], axes @ np.asarray(spot["position"]), atol=1e-5)
    d = np.asarray(light["direction"], np.float64)
    np.testing.assert_allclose(d / np.linalg.norm(d), axes @ np.asarray(spot["direction"]), atol=1e-5)
    np.testing.assert_allclose(light["intensity"], np.asarray(spot["color"]) * spot["energy"] / (4 * math.pi), rtol=1e-6)
    half = math.degrees(spot["spot_size"]) / 2
    assert light["cutoff_angle"] == pytest.approx(half, abs=1e-4)
    assert light["beam_width"] == pytest.approx(half * (1 - spot["spot_blend"]), abs=1e-4)


def test_an_animated_cube_at_blenders_frame(tmp_path):
    """Blender's exporter writes key times t = frame/fps (its frame 0 at t = 0), clfarm's frame is 1 + t·fps: Blender's
    frame 12 (where the facts were taken) is clfarm's frame 13, and the animation runs from clfarm's frame 2 (Blender's 1)."""
    f = facts("animated-gltf.gltf")
    assert f["frame"] == 12
    scene, _, folder = imported("animated-gltf.gltf", tmp_path)
    assert scene["animation"]["start"] == 2 and scene["animation"]["end"] == 25
    still = frame_document(scene, f["frame"] + 1)
    tris = world_triangles(still, folder)
    axes = np.asarray(f["file_axes"])
    lo, hi = (axes @ np.asarray(b) for b in f["bounds"])
    pts = tris.reshape(-1, 3)
    np.testing.assert_allclose(pts.min(axis=0), np.minimum(lo, hi), atol=1e-4)
    np.testing.assert_allclose(pts.max(axis=0), np.maximum(lo, hi), atol=1e-4)
    before = world_triangles(frame_document(scene, f["frame"]), folder).reshape(-1, 3)
    assert np.abs(before.max(axis=0) - pts.max(axis=0)).max() > 1e-3  # (one frame earlier is elsewhere: the check can fail)


def test_a_diffuse_floor_under_blenders_sun_is_the_closed_form(tmp_path):
    """The exported floor under the exported sun, its material made Lambert of Blender's base colour ρ and the block
    removed: every pixel that sees the floor is ρ/π · E · cos θ (E the sun's W/m², θ its angle from the floor's normal)."""
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    f = facts("lights-sun-gltf.gltf")
    scene, _, folder = imported("lights-sun-gltf.gltf", tmp_path)
    rho = np.asarray(f["materials"]["floor"]["base_color"])
    scene["materials"]["floor"] = {"type": "diffuse", "reflectance": rho.tolist()}
    scene["shapes"] = [s for s in scene["shapes"] if s["material"] == "floor"]
    scene["film"], scene["integrator"] = {"width": 32, "height": 32}, {"type": "path", "spp": 4, "max_depth": 4}
    image, _ = render_frame(validate_scene(scene), AssetSource(base_dir=folder))
    sun = f["lights"][0]
    e = np.asarray(sun["color"]) * sun["energy"]
    cos = -float(np.asarray(sun["direction"])[2])  # the floor's normal is Blender's +z
    expected = rho / math.pi * e * cos
    rgb = image.rgba[..., :3].astype(np.float64)
    floor = rgb.mean(axis=-1) > 0.5 * expected.mean()
    assert floor.mean() > 0.3  # the floor fills much of the view
    inside = floor.copy()
    inside[1:-1, 1:-1] &= floor[:-2, 1:-1] & floor[2:, 1:-1] & floor[1:-1, :-2] & floor[1:-1, 2:]  # away from its edge
    np.testing.assert_allclose(np.median(rgb[inside], axis=0), expected, rtol=2e-3)


def test_a_blender_emitting_panel_seen_from_behind_is_its_ke(tmp_path):
    """Blender's Principled emission (colour × strength) is the MTL's Ke and clfarm's shape emission, from both sides as
    Cycles renders it: the panel (facing down) alone, seen from Blender's camera above it, is Ke at every pixel inside it
    (its base colour black, nothing else to reflect). One-sided, as the importer had it, those pixels were black."""
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    f = facts("emissive-obj.obj")
    scene, _, folder = imported("emissive-obj.obj", tmp_path)
    (glow,) = [s for s in scene["shapes"] if s["material"] == "glow"]
    ke = np.asarray(f["materials"]["glow"]["emission"])
    np.testing.assert_allclose(glow["emission"], ke, rtol=1e-6)
    assert glow["emission_two_sided"] is True and _pbr(scene["materials"]["glow"])["base_color"] == [0.0, 0.0, 0.0]
    eye, forward, up, fov = _camera_facts("emissive-obj.obj")
    assert eye[1] > 2.2  # (the camera is above the panel: it sees the back face)
    scene["shapes"] = [glow]
    scene["camera"] = {"eye": eye.tolist(), "target": (eye + forward).tolist(), "up": up.tolist(), "fov": fov}
    scene["film"], scene["integrator"] = {"width": 48, "height": 48}, {"type": "path", "spp": 4, "max_depth": 4}
    image, _ = render_frame(validate_scene(scene), AssetSource(base_dir=folder))
    rgb = image.rgba[..., :3].astype(np.float64)
    inside = rgb.mean(axis=-1) > 0.5 * ke.mean()
    for _ in range(3):  # three pixels in from its edge: past the pixel filter's reach
        inside[1:-1, 1:-1] &= inside[:-2, 1:-1] & inside[2:, 1:-1] & inside[1:-1, :-2] & inside[1:-1, 2:]
    assert inside.sum() >= 20
    np.testing.assert_allclose(np.median(rgb[inside], axis=0), ke, rtol=1e-3)
