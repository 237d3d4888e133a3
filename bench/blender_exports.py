"""Scenes as Blender writes them: built by code in ``bpy``, exported through Blender's own exporters, imported
with clfarm and rendered against Cycles rendering the original Blender scene.

    python -m bench.blender_exports --out /tmp/blender-exports            # every scene and export, the table
    python -m bench.blender_exports --only lights --spp 64 --seeds 2
    python -m bench.blender_exports --write-test-data tests/data/import/blender   # the committed files + facts JSON

Scenes (Blender's Z-up world; each a camera, square 128×128 film):

* ``basic``: a Principled-BSDF diffuse floor and cube, a metallic rough sphere (smooth shaded, subdivided), a
  plane textured by a small PNG written by code; a sun and a point light (radius 0).
* ``structure``: a parented hierarchy (a rotated, non-uniformly scaled empty holding two cubes), a cube with
  three materials on its faces, a bevelled cube with sharp edges and custom split normals, and a cube under a
  Subdivision Surface modifier (applied on export or not); a sun light.
* ``lights``: a diffuse floor under a point, a spot, a sun and an area light, one scene each (``lights-point`` …).
* ``animated``: a cube moved and turned by keyframes (glTF only), rendered at frame 12.
* ``emissive``: a floor and a block lit only by a panel of Principled emission (glTF, OBJ), seen from behind.

Blender's glTF key times are t = frame / fps, clfarm's frame is 1 + t·fps: the animated scene renders clfarm's frame 13.

Exports: glTF (``.gltf`` + ``.bin``, +Y up), GLB (+Y up, modifiers applied), glTF without +Y up, GLB without
materials, OBJ + MTL (Blender's defaults: no PBR extension), OBJ + MTL with ``export_pbr_extensions``, PLY (one
merged mesh, no materials: clfarm renders it in the floor's Principled values as gltf_pbr, Cycles with the floor's
material on every object, ``material_override``). OBJ and PLY hold no lights or
camera: their clfarm scene gets Blender's camera (turned into the file's axes) and the importer's white
environment, and Cycles renders the same Blender scene with its lamps hidden under a white world of strength 1.
glTF holds the camera and KHR_lights_punctual (``export_cameras``, ``export_lights``: both off by default).

Cycles: CPU, 2 fixed threads, no denoising, no adaptive sampling, no clamping, Gaussian filter of width 1.5 px
(clfarm's sigma 0.5), ``Standard`` view transform, 6 bounces (clfarm's max_depth 8). The comparison is
bench/scene_fuzz.py's: channel means of two seeds each, 8×8 block errors relative to the seed-to-seed noise.
A refused import, an exporter error or a render error is reported on its row and the run goes on.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .cycles_scene import black_world
from .scene_fuzz import compare

SIZE = 128
THREADS = 2
TEXTURE = "checker.png"
FRAME = 12  # the animated scene's frame

# rows where the two renders differ by what the file cannot hold or the models differ (docs/blender-comparisons.md)
EXPECTED = {
    **{(s, "glb-nomat"): "no materials: glTF's default one (white, metallic 1, roughness 1)" for s in ("basic", "structure", "animated")},
    ("structure", "gltf"): "modifiers not applied (export_apply off): the cubes unbevelled, unsubdivided",
    ("structure", "gltf-zup"): "modifiers not applied (export_apply off)",
    ("structure", "obj-zup"): "modifiers not applied (apply_modifiers off)",
    ("lights-spot", "gltf"): "spot falloff: Blender's smoothstep blend vs clfarm's linear ramp from the exporter's inner cone",
    ("lights-spot", "glb-apply"): "spot falloff (as above)",
    ("lights-area", "gltf"): "area lights are not exported (KHR_lights_punctual has none): clfarm's white environment",
    ("lights-area", "glb-apply"): "area light not exported (as above)",
}


# ---------------------------------------------------------------- scenes (bpy)


def _reset(bpy) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bs = bpy.context.scene
    bs.render.resolution_x = bs.render.resolution_y = SIZE
    bs.render.resolution_percentage = 100
    bs.world = black_world(bpy)


def _principled(bpy, name: str, color, metallic: float = 0.0, roughness: float = 0.5, texture: str | None = None):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    p = mat.node_tree.nodes["Principled BSDF"]
    p.inputs["Base Color"].default_value = (*color, 1.0)
    p.inputs["Metallic"].default_value = metallic
    p.inputs["Roughness"].default_value = roughness
    if texture is not None:
        img = bpy.data.images.load(texture)
        tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
        tex.image = img
        mat.node_tree.links.new(tex.outputs["Color"], p.inputs["Base Color"])
    return mat


def _mesh_object(bpy, name: str, verts, faces, material=None, smooth: bool = False):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in verts], [], [tuple(f) for f in faces])
    mesh.update()
    if smooth:
        mesh.shade_smooth()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if material is not None:
        mesh.materials.append(material)
    return obj


def _plane(bpy, name: str, size: float, material, z: float = 0.0, uv: bool = False):
    h = size / 2
    obj = _mesh_object(bpy, name, [(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)], [(0, 1, 2, 3)], material)
    if uv:
        layer = obj.data.uv_layers.new(name="UVMap")
        for loop, (u, v) in zip(layer.data, ((0, 0), (1, 0), (1, 1), (0, 1)), strict=True):
            loop.uv = (u, v)
    return obj


def _cube(bpy, name: str, material, location, size: float = 1.0, rotation=(0.0, 0.0, 0.0)):
    import bmesh

    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=size)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler = location, rotation
    if material is not None:
        mesh.materials.append(material)
    return obj


def _sphere(bpy, name: str, material, location, radius: float):
    import bmesh

    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=32, v_segments=16, radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    mesh.shade_smooth()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    mesh.materials.append(material)
    return obj


def _camera(bpy, eye, target, fov_deg: float = 40.0):
    from mathutils import Vector

    data = bpy.data.cameras.new("Camera")
    data.sensor_fit = "AUTO"
    data.angle = math.radians(fov_deg)
    data.clip_start, data.clip_end = 0.1, 100.0
    cam = bpy.data.objects.new("Camera", data)
    bpy.context.scene.collection.objects.link(cam)
    cam.location = eye
    direction = Vector(target) - Vector(eye)
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    bpy.context.scene.camera = cam
    return cam


def _light(bpy, kind: str, name: str, energy: float, location, target=(0.0, 0.0, 0.0), color=(1.0, 1.0, 1.0), **extra):
    from mathutils import Vector

    data = bpy.data.lights.new(name, kind)
    data.energy, data.color = energy, color
    if kind in ("POINT", "SPOT"):
        data.shadow_soft_size = 0.0  # a point: glTF's punctual lights have no radius
    if kind == "SUN":
        data.angle = 0.0
    for k, v in extra.items():
        setattr(data, k, v)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    obj.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    return obj


def write_texture(path: Path) -> None:
    """An 8×8 checker of two colours with a red corner marker, 64×64 pixels (sRGB PNG)."""
    import OpenImageIO as oiio

    y, x = np.mgrid[0:64, 0:64]
    check = ((x // 8 + y // 8) % 2).astype(bool)
    img = np.where(check[..., None], [0.9, 0.85, 0.2], [0.1, 0.3, 0.7]).astype(np.float32)
    img[:16, :16] = [0.8, 0.1, 0.1]  # top-left: shows a flipped v
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(64, 64, 3, oiio.UINT8))
    out.write_image((img * 255 + 0.5).astype(np.uint8))
    out.close()


def scene_basic(bpy, folder: Path) -> None:
    _reset(bpy)
    write_texture(folder / TEXTURE)
    floor = _principled(bpy, "floor", (0.8, 0.8, 0.8), roughness=1.0)
    _plane(bpy, "Floor", 6.0, floor)
    _cube(bpy, "DiffuseCube", _principled(bpy, "clay", (0.7, 0.3, 0.2), roughness=1.0), (-1.1, 0.6, 0.5))
    _sphere(bpy, "MetalSphere", _principled(bpy, "gold", (0.9, 0.6, 0.3), metallic=1.0, roughness=0.35), (0.9, 0.5, 0.7), 0.7)
    tex = _plane(bpy, "TexturedPlane", 1.2, _principled(bpy, "checker", (1, 1, 1), roughness=1.0, texture=str(folder / TEXTURE)), uv=True)
    tex.location, tex.rotation_euler = (0.0, -1.2, 0.6), (math.radians(70), 0.0, 0.0)
    _camera(bpy, (0.0, -6.0, 3.2), (0.0, 0.0, 0.5))
    _light(bpy, "SUN", "Sun", 2.0, (3.0, -2.0, 6.0))
    _light(bpy, "POINT", "Point", 150.0, (-2.0, -2.0, 3.0))


def scene_structure(bpy, folder: Path) -> None:
    _reset(bpy)
    floor = _principled(bpy, "floor", (0.8, 0.8, 0.8), roughness=1.0)
    _plane(bpy, "Floor", 8.0, floor)
    parent = bpy.data.objects.new("Rig", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location, parent.rotation_euler, parent.scale = (-1.3, 0.5, 0.5), (0.0, 0.0, math.radians(30)), (1.0, 0.6, 1.0)
    blue = _principled(bpy, "blue", (0.2, 0.3, 0.8), roughness=1.0)
    for k, x in enumerate((-0.5, 0.6)):
        child = _cube(bpy, f"Child{k}", blue, (x, 0.0, 0.0), size=0.8, rotation=(0.0, 0.0, math.radians(20 * k)))
        child.parent = parent
    multi = _cube(bpy, "MultiMaterial", None, (1.3, 0.6, 0.5))
    for name, c in (("red", (0.8, 0.15, 0.1)), ("green", (0.15, 0.7, 0.2)), ("white", (0.9, 0.9, 0.9))):
        multi.data.materials.append(_principled(bpy, name, c, roughness=1.0))
    for i, poly in enumerate(multi.data.polygons):
        poly.material_index = i % 3
    # a bevelled, smooth-shaded cube whose flat faces keep sharp normals: sharp edges + custom split normals
    bev = _cube(bpy, "Bevelled", _principled(bpy, "grey", (0.6, 0.6, 0.6), roughness=0.6), (0.1, -1.3, 0.45), size=0.9)
    bev.modifiers.new("bevel", "BEVEL").width = 0.15
    bev.data.shade_smooth()
    bev.modifiers.new("smooth", "WEIGHTED_NORMAL").keep_sharp = True  # custom split normals, written by the modifier
    sub = _cube(bpy, "Subdivided", _principled(bpy, "orange", (0.9, 0.5, 0.1), roughness=1.0), (1.6, -1.2, 0.5), size=0.9)
    sub.modifiers.new("subsurf", "SUBSURF").levels = 2
    sub.data.shade_smooth()
    _camera(bpy, (0.0, -6.5, 4.0), (0.0, 0.0, 0.3))
    _light(bpy, "SUN", "Sun", 3.0, (2.0, -3.0, 6.0))


def scene_lights(kind: str):
    def build(bpy, folder: Path) -> None:
        _reset(bpy)
        floor = _principled(bpy, "floor", (0.8, 0.8, 0.8), roughness=1.0)
        _plane(bpy, "Floor", 6.0, floor)
        _cube(bpy, "Block", _principled(bpy, "clay", (0.7, 0.3, 0.2), roughness=1.0), (0.6, 0.4, 0.5))
        _camera(bpy, (0.0, -5.0, 4.0), (0.0, 0.0, 0.0))
        if kind == "point":
            _light(bpy, "POINT", "Point", 300.0, (-1.0, -1.0, 2.5), color=(1.0, 0.9, 0.7))
        elif kind == "spot":
            _light(bpy, "SPOT", "Spot", 400.0, (-1.0, -1.0, 3.0), target=(0.0, 0.0, 0.0), spot_size=math.radians(60), spot_blend=0.2)
        elif kind == "sun":
            _light(bpy, "SUN", "Sun", 3.0, (2.0, -1.0, 4.0), color=(0.9, 0.95, 1.0))
        else:
            _light(bpy, "AREA", "Area", 200.0, (-1.0, -1.0, 2.5), size=1.0)

    return build


def scene_emissive(bpy, folder: Path) -> None:
    """A floor and a block lit only by an emitting Principled panel (Emission Color × Strength) above them."""
    _reset(bpy)
    _plane(bpy, "Floor", 6.0, _principled(bpy, "floor", (0.8, 0.8, 0.8), roughness=1.0))
    _cube(bpy, "Block", _principled(bpy, "clay", (0.7, 0.3, 0.2), roughness=1.0), (0.6, 0.4, 0.5))
    glow = _principled(bpy, "glow", (0.0, 0.0, 0.0), roughness=1.0)
    p = glow.node_tree.nodes["Principled BSDF"]
    p.inputs["Emission Color"].default_value = (1.0, 0.9, 0.8, 1.0)
    p.inputs["Emission Strength"].default_value = 4.0
    panel = _plane(bpy, "Panel", 1.5, glow)
    panel.location, panel.rotation_euler = (-0.8, -0.5, 2.2), (math.radians(180), 0.0, 0.0)  # facing down
    _camera(bpy, (0.0, -5.0, 4.0), (0.0, 0.0, 0.5))


def scene_animated(bpy, folder: Path) -> None:
    _reset(bpy)
    floor = _principled(bpy, "floor", (0.8, 0.8, 0.8), roughness=1.0)
    _plane(bpy, "Floor", 6.0, floor)
    cube = _cube(bpy, "Mover", _principled(bpy, "clay", (0.7, 0.3, 0.2), roughness=1.0), (-1.5, 0.0, 0.5))
    bs = bpy.context.scene
    bs.frame_start, bs.frame_end = 1, 24
    cube.keyframe_insert("location", frame=1)
    cube.keyframe_insert("rotation_euler", frame=1)
    cube.location, cube.rotation_euler = (1.5, 0.5, 0.8), (0.0, 0.0, math.radians(90))
    cube.keyframe_insert("location", frame=24)
    cube.keyframe_insert("rotation_euler", frame=24)
    _camera(bpy, (0.0, -6.0, 3.5), (0.0, 0.0, 0.3))
    _light(bpy, "SUN", "Sun", 3.0, (2.0, -3.0, 6.0))
    bs.frame_set(FRAME)


SCENES = {
    "basic": scene_basic,
    "structure": scene_structure,
    "lights-point": scene_lights("point"),
    "lights-spot": scene_lights("spot"),
    "lights-sun": scene_lights("sun"),
    "lights-area": scene_lights("area"),
    "animated": scene_animated,
    "emissive": scene_emissive,
}

# (name, format, exporter options)
EXPORTS = [
    ("gltf", "gltf", {"export_format": "GLTF_SEPARATE", "export_yup": True}),
    ("glb-apply", "gltf", {"export_format": "GLB", "export_yup": True, "export_apply": True}),
    ("gltf-zup", "gltf", {"export_format": "GLTF_SEPARATE", "export_yup": False}),
    ("glb-nomat", "gltf", {"export_format": "GLB", "export_materials": "NONE", "export_apply": True}),
    ("obj", "obj", {}),
    ("obj-pbr", "obj", {"export_pbr_extensions": True}),
    ("obj-zup", "obj", {"export_pbr_extensions": True, "forward_axis": "Y", "up_axis": "Z", "apply_modifiers": False}),
    ("ply", "ply", {}),
]


def export(bpy, name: str, fmt: str, options: dict, folder: Path) -> Path:
    """Export the whole scene with Blender's exporter: the file written."""
    folder.mkdir(parents=True, exist_ok=True)
    if fmt == "gltf":
        ext = ".glb" if options.get("export_format") == "GLB" else ".gltf"
        path = folder / f"{name}{ext}"
        opts = {"export_cameras": True, "export_lights": True, "export_animations": True, **options}
        bpy.ops.export_scene.gltf(filepath=str(path), **opts)
    elif fmt == "obj":
        path = folder / f"{name}.obj"
        bpy.ops.wm.obj_export(filepath=str(path), path_mode="COPY", **options)
    else:
        path = folder / f"{name}.ply"
        bpy.ops.wm.ply_export(filepath=str(path), ascii_format=False, **options)
    return path


# ---------------------------------------------------------------- what Blender says about its scene


def _axes(options: dict, fmt: str) -> np.ndarray:
    """The exporter's axis change as a 3×3 matrix (Blender's Z-up world → the file's)."""
    if fmt == "gltf":
        yup = options.get("export_yup", True)
    else:
        forward = options.get("forward_axis", "NEGATIVE_Z" if fmt == "obj" else "Y")
        up = options.get("up_axis", "Y" if fmt == "obj" else "Z")
        if (forward, up) == ("Y", "Z"):
            return np.eye(3)
        if (forward, up) != ("NEGATIVE_Z", "Y"):
            raise ValueError(f"axes {forward}/{up}: the bench knows -Z/Y and Y/Z")
        yup = True
    # +Y up: (x, y, z) → (x, z, −y)
    return np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]) if yup else np.eye(3)


def facts(bpy, apply_modifiers: bool) -> dict:
    """Triangle count, world bounds and area of every mesh (Blender's own triangulation), the camera and lights,
    the materials' Principled values: what the tests compare the imported files against."""
    bs = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()
    tris, area, lo, hi = 0, 0.0, np.full(3, np.inf), np.full(3, -np.inf)
    objects = {}
    for obj in bs.objects:
        if obj.type != "MESH":
            continue
        source = obj.evaluated_get(depsgraph) if apply_modifiers else obj
        mesh = source.to_mesh() if apply_modifiers else obj.data
        mesh.calc_loop_triangles()
        m = np.array(obj.matrix_world)
        co = np.array([v.co for v in mesh.vertices], np.float64)
        world = co @ m[:3, :3].T + m[:3, 3]
        t = np.array([lt.vertices[:] for lt in mesh.loop_triangles], np.int64)
        a = 0.5 * np.linalg.norm(np.cross(world[t[:, 1]] - world[t[:, 0]], world[t[:, 2]] - world[t[:, 0]]), axis=1).sum()
        slots = [s.material.name for s in obj.material_slots if s.material]
        objects[obj.name] = {"triangles": len(t), "area": float(a), "materials": slots}
        tris += len(t)
        area += float(a)
        lo, hi = np.minimum(lo, world.min(axis=0)), np.maximum(hi, world.max(axis=0))
        if apply_modifiers:
            source.to_mesh_clear()
    materials = {}
    for mat in bpy.data.materials:
        p = mat.node_tree.nodes.get("Principled BSDF") if mat.node_tree else None
        if p is None:
            continue
        materials[mat.name] = {
            "base_color": list(p.inputs["Base Color"].default_value)[:3],
            "metallic": p.inputs["Metallic"].default_value,
            "roughness": p.inputs["Roughness"].default_value,
            "textured": bool(p.inputs["Base Color"].is_linked),
            "emission": [c * p.inputs["Emission Strength"].default_value for c in list(p.inputs["Emission Color"].default_value)[:3]],
        }
    cam = bs.camera
    camera = None
    if cam is not None:
        m = np.array(cam.matrix_world)
        camera = {
            "eye": m[:3, 3].tolist(),
            "forward": (-m[:3, 2]).tolist(),
            "up": m[:3, 1].tolist(),
            "fov_deg": math.degrees(cam.data.angle),
        }
    lights = []
    for obj in bs.objects:
        if obj.type == "LIGHT":
            m = np.array(obj.matrix_world)
            d = obj.data
            lights.append(
                {
                    "name": obj.name,
                    "type": d.type,
                    "energy": d.energy,
                    "color": list(d.color),
                    "position": m[:3, 3].tolist(),
                    "direction": (-m[:3, 2]).tolist(),
                    **({"spot_size": d.spot_size, "spot_blend": d.spot_blend} if d.type == "SPOT" else {}),
                }
            )
    return {
        "blender": bpy.app.version_string,
        "frame": bs.frame_current,
        "triangles": tris,
        "area": area,
        "bounds": [lo.tolist(), hi.tolist()],
        "objects": objects,
        "materials": materials,
        "camera": camera,
        "lights": lights,
    }


# ---------------------------------------------------------------- renders


def render_cycles(bpy, out: Path, spp: int, seed: int, environment: bool, override: str | None = None) -> np.ndarray:
    """Cycles renders the bpy session's scene (lamps hidden under a white world where ``environment``; every object
    in material ``override`` where given: a PLY holds no materials)."""
    import OpenImageIO as oiio

    bs = bpy.context.scene
    r = bs.render
    r.engine = "CYCLES"
    r.threads_mode, r.threads = "FIXED", THREADS
    r.film_transparent = False
    c = bs.cycles
    c.device = "CPU"
    c.samples, c.seed = int(spp), int(seed)
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    c.caustics_reflective = c.caustics_refractive = True
    c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = c.transparent_max_bounces = 6
    c.pixel_filter_type = "GAUSSIAN"
    c.filter_width = 1.5
    bs.view_settings.view_transform = "Standard"
    bs.view_settings.look = "None"
    bs.view_settings.exposure, bs.view_settings.gamma = 0.0, 1.0
    bg = next(n for n in bs.world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0) if environment else (0.0, 0.0, 0.0, 1.0)
    bg.inputs["Strength"].default_value = 1.0 if environment else 0.0
    for obj in bs.objects:
        if obj.type == "LIGHT":
            obj.hide_render = environment
    bpy.context.view_layer.material_override = bpy.data.materials[override] if override else None
    settings = r.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGB"
    r.filepath = str(out)
    bpy.ops.render.render(write_still=True)
    img = oiio.ImageInput.open(str(out))
    pixels = img.read_image(format=oiio.FLOAT)
    img.close()
    return np.asarray(pixels, np.float64)[..., :3]


def clfarm_scene(path: Path, fmt: str, axes: np.ndarray, blender: dict, spp: int, folder: Path) -> tuple[dict, list[str]]:
    """Import an exported file with clfarm into ``folder`` (a PLY: a one-shape scene beside it, the floor's colour as
    its diffuse); OBJ and PLY get Blender's camera turned into the file's axes."""
    from service.importers import Options, import_path, write_imported

    folder.mkdir(parents=True, exist_ok=True)
    if fmt == "ply":
        shutil.copy(path, folder / path.name)
        floor = blender["materials"]["floor"]
        scene: dict = {
            "name": path.stem,
            "materials": {
                "floor": {
                    "type": "two_sided",
                    "bsdf": {"type": "gltf_pbr", "base_color": floor["base_color"], "metallic": 0, "roughness": 1},
                }
            },
            "shapes": [{"type": "mesh", "file": path.name, "material": "floor"}],
            "lights": [{"type": "environment", "radiance": [1.0, 1.0, 1.0]}],
            "film": {"width": SIZE, "height": SIZE},
            "integrator": {"type": "path", "spp": spp, "max_depth": 8},
        }
        warnings: list[str] = []
    else:
        result, source = import_path(path, options=Options(spp=spp, resolution=(SIZE, SIZE)))
        write_imported(result, source, folder / "scene.json")
        scene, warnings = result.scene, list(result.warnings)
    if fmt != "gltf":
        cam = blender["camera"]
        eye, fwd, up = (axes @ np.asarray(cam[k]) for k in ("eye", "forward", "up"))
        scene["camera"] = {"eye": eye.tolist(), "target": (eye + fwd).tolist(), "up": up.tolist(), "fov": cam["fov_deg"]}
        scene["camera"].update(near=0.1, far=100.0)
    (folder / "scene.json").write_text(json.dumps(scene, indent=1))
    return scene, warnings


def render_clfarm(scene: dict, folder: Path, seed: int, frame: int | None) -> np.ndarray:
    from service.scene import validate_scene
    from service.scene.frame_document import frame_document
    from worker.assets import AssetSource
    from worker.render import render_frame

    data = json.loads(json.dumps(scene))
    data["integrator"]["seed"] = seed
    if data.get("animation") is not None:
        data = frame_document(data, frame)
    image, _ = render_frame(validate_scene(json.dumps(data)), AssetSource(base_dir=folder))
    return image.rgba[..., :3].astype(np.float64)


def _write_exr(path: Path, img: np.ndarray) -> None:
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT))
    out.write_image(img.astype(np.float32))
    out.close()


# ---------------------------------------------------------------- the run


def _exports_for(scene: str) -> list[tuple[str, str, dict]]:
    if scene == "animated":
        return [e for e in EXPORTS if e[1] == "gltf"]
    if scene == "emissive":
        return [e for e in EXPORTS if e[0] in ("gltf", "obj", "obj-pbr")]
    if scene.startswith("lights-"):
        return [e for e in EXPORTS if e[0] in ("gltf", "glb-apply")]
    return EXPORTS


def run_scene(bpy, name: str, args) -> list[dict]:
    folder = Path(args.out) / name
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    SCENES[name](bpy, folder)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / f"{name}.blend"))
    # Blender's exporter writes key times t = frame / fps (its frame 0 at t = 0); clfarm's frame is 1 + t·fps
    frame = FRAME + 1 if name == "animated" else None
    refs: dict[str, list[np.ndarray]] = {}
    rows = []
    seeds = list(range(args.seeds))
    for label, fmt, options in _exports_for(name):
        row: dict = {"scene": name, "export": label}
        t0 = time.perf_counter()
        try:
            path = export(bpy, f"{name}-{label}", fmt, options, folder / "files")
            apply = options.get("export_apply", False) if fmt == "gltf" else options.get("apply_modifiers", True)
            blender = facts(bpy, apply)
            blender.update(export=label, exporter_options=options, file_axes=_axes(options, fmt).tolist())
            (path.parent / f"{path.name}.facts.json").write_text(json.dumps(blender, indent=1))
            scene, warnings = clfarm_scene(path, fmt, _axes(options, fmt), blender, args.spp, folder / f"clfarm-{label}")
            # OBJ and PLY hold no lights: Cycles hides its lamps under the white world clfarm's importer adds (an OBJ
            # whose MTL emits gets none: then both render the emitters alone)
            added = any(light["type"] == "environment" for light in scene["lights"])
            env, override = fmt != "gltf" and added, ("floor" if fmt == "ply" else None)
            ref = ("env" if env else "lit") + ("-floor" if override else "")
            if ref not in refs:
                refs[ref] = [render_cycles(bpy, folder / f"cycles-{ref}-{s}.exr", args.spp, s, env, override) for s in seeds]
                _write_exr(folder / f"cycles-{ref}.exr", sum(refs[ref]) / len(seeds))
            ours = [render_clfarm(scene, folder / f"clfarm-{label}", s, frame) for s in seeds]
            _write_exr(folder / f"clfarm-{label}.exr", sum(ours) / len(seeds))
            c = compare(ours, refs[ref]) if len(seeds) >= 2 else compare(ours * 2, refs[ref] * 2)
            row.update(c, warnings=warnings, triangles=blender["triangles"])
        except Exception as e:  # a refusal or a crash is a finding: report it, go on
            row["error"] = f"{type(e).__name__}: {e}"
        row["seconds"] = time.perf_counter() - t0
        print(line(row), flush=True)
        rows.append(row)
    return rows


def line(c: dict) -> str:
    if "error" in c:
        return f"ERR  {c['scene']:13s} {c['export']:10s} {c['error']}"
    ratio = "/".join(f"{r:.3f}" for r in c["means_ratio"])
    return (
        f"     {c['scene']:13s} {c['export']:10s} means {ratio}, blocks {c['blocks_rel_rms']:.4f} vs noise {c['blocks_noise_rms']:.4f} "
        f"(x{c['blocks_ratio']:.2f}), worst {c['worst_block']:.3f}; {len(c['warnings'])} warnings"
    )


def table(rows: list[dict]) -> str:
    out = [
        "| scene | export | clfarm / Cycles means (R/G/B) | blocks rms / noise | worst block | warnings | expected difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in rows:
        if "error" in c:
            out.append(f"| {c['scene']} | {c['export']} | {c['error'][:120]} | | | | |")
            continue
        ratio = " / ".join(f"{r:.3f}" for r in c["means_ratio"])
        out.append(
            f"| {c['scene']} | {c['export']} | {ratio} | {c['blocks_rel_rms']:.3f} / {c['blocks_noise_rms']:.3f} | "
            f"{c['worst_block']:.3f} | {len(c['warnings'])} | {EXPECTED.get((c['scene'], c['export']), '')} |"
        )
    return "\n".join(out)


def lambert_lights(bpy, args) -> None:
    """The lights alone: each lights-* scene (the area light left out: glTF drops it) with every material a Lambert
    Diffuse BSDF in Cycles and clfarm's ``diffuse`` of the same colour (read from Blender: a Diffuse BSDF exports no
    colour to glTF), through the glTF export: what is left is the lights' conversion, not the materials'."""
    for kind in ("point", "spot", "sun"):
        folder = Path(args.out) / f"lambert-{kind}"
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        SCENES[f"lights-{kind}"](bpy, folder)
        colours = {}
        for mat in bpy.data.materials:
            nt = mat.node_tree
            colours[mat.name] = list(nt.nodes["Principled BSDF"].inputs["Base Color"].default_value)[:3]
            d = nt.nodes.new("ShaderNodeBsdfDiffuse")
            d.inputs["Color"].default_value = (*colours[mat.name], 1.0)
            d.inputs["Roughness"].default_value = 0.0
            nt.links.new(d.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
        path = export(bpy, f"lambert-{kind}", "gltf", {"export_format": "GLTF_SEPARATE"}, folder / "files")
        seeds = list(range(max(args.seeds, 2)))
        refs = [render_cycles(bpy, folder / f"cycles-{s}.exr", args.spp, s, False) for s in seeds]
        scene, _ = clfarm_scene(path, "gltf", np.eye(3), {}, args.spp, folder / "clfarm")
        scene["materials"] = {name: {"type": "diffuse", "reflectance": c, "two_sided": True} for name, c in colours.items()}
        ours = [render_clfarm(scene, folder / "clfarm", s, None) for s in seeds]
        _write_exr(folder / "clfarm.exr", sum(ours) / len(seeds))
        _write_exr(folder / "cycles.exr", sum(refs) / len(seeds))
        c = compare(ours, refs)
        ratio = "/".join(f"{r:.4f}" for r in c["means_ratio"])
        print(f"lambert lights-{kind}: means {ratio}, blocks {c['blocks_rel_rms']:.4f} vs noise {c['blocks_noise_rms']:.4f}", flush=True)


def principled_probe(bpy, args) -> None:
    """The material model alone: the lights-sun scene's glTF export rendered by clfarm as imported (gltf_pbr) and with
    every material a Lambert ``diffuse`` of its base colour, against Cycles' Principled BSDF at Specular IOR Level 0
    (no specular layer) and 0.5 (Blender's default)."""
    folder = Path(args.out) / "principled"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    SCENES["lights-sun"](bpy, folder)
    seeds = list(range(max(args.seeds, 2)))
    for level in (0.0, 0.5):
        for mat in bpy.data.materials:
            mat.node_tree.nodes["Principled BSDF"].inputs["Specular IOR Level"].default_value = level
        path = export(bpy, f"principled-{level}", "gltf", {"export_format": "GLTF_SEPARATE"}, folder / "files")
        refs = [render_cycles(bpy, folder / f"cycles-{level}-{s}.exr", args.spp, s, False) for s in seeds]
        scene, _ = clfarm_scene(path, "gltf", np.eye(3), {}, args.spp, folder / f"clfarm-{level}")
        for model in ("gltf_pbr", "diffuse"):
            if model == "diffuse":
                scene["materials"] = {
                    name: {"type": "diffuse", "reflectance": _pbr_of(m)["base_color"]} for name, m in scene["materials"].items()
                }
            ours = [render_clfarm(scene, folder / f"clfarm-{level}", s, None) for s in seeds]
            c = compare(ours, refs)
            ratio = "/".join(f"{r:.4f}" for r in c["means_ratio"])
            print(f"principled level {level}: clfarm {model} / Cycles means {ratio}", flush=True)


def _pbr_of(material: dict) -> dict:
    return material["bsdf"] if material["type"] == "two_sided" else material


TEST_FILES = {
    "basic": [
        "basic-gltf.gltf",
        "basic-gltf.bin",
        "basic-glb-apply.glb",
        "basic-obj.obj",
        "basic-obj.mtl",
        "basic-obj-pbr.obj",
        "basic-obj-pbr.mtl",
        "basic-ply.ply",
        TEXTURE,
    ],
    "structure": ["structure-glb-apply.glb", "structure-obj-pbr.obj", "structure-obj-pbr.mtl"],
    "lights-point": ["lights-point-gltf.gltf", "lights-point-gltf.bin"],
    "lights-sun": ["lights-sun-gltf.gltf", "lights-sun-gltf.bin"],
    "lights-spot": ["lights-spot-gltf.gltf", "lights-spot-gltf.bin"],
    "animated": ["animated-gltf.gltf", "animated-gltf.bin"],
    "emissive": ["emissive-obj.obj", "emissive-obj.mtl"],
}


def write_test_data(out: Path, target: Path) -> None:
    """Copy the exported files the tests read, and the facts JSON Blender reported beside each, into ``target``."""
    target.mkdir(parents=True, exist_ok=True)
    for scene, names in TEST_FILES.items():
        for name in names:
            src = out / scene / "files" / name
            shutil.copy(src, target / name)
            facts_file = src.parent / f"{name}.facts.json"
            if facts_file.exists():
                shutil.copy(facts_file, target / facts_file.name)
    print(f"wrote {target}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/blender-exports")
    ap.add_argument("--only", default=None, help="scenes, comma separated (" + ", ".join(SCENES) + ")")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--lambert", action="store_true", help="only the lights' check under Lambert materials (lambert_lights)")
    ap.add_argument("--principled", action="store_true", help="only the material model's probe (principled_probe)")
    ap.add_argument("--write-test-data", default=None, help="copy the files tests/test_import_blender_files.py reads here")
    args = ap.parse_args()
    import bpy

    if args.lambert:
        lambert_lights(bpy, args)
        return
    if args.principled:
        principled_probe(bpy, args)
        return
    names = args.only.split(",") if args.only else list(SCENES)
    rows = []
    for name in names:
        rows += run_scene(bpy, name, args)
    (Path(args.out) / "results.json").write_text(json.dumps(rows, indent=1))
    print(table(rows))
    if args.write_test_data:
        write_test_data(Path(args.out), Path(args.write_test_data))
    load = os.getloadavg()[0]
    print(f"Blender {bpy.app.version_string}; {args.spp} spp, {args.seeds} seeds, {SIZE}x{SIZE}; load {load:.1f}", file=sys.stderr)


if __name__ == "__main__":
    main()
