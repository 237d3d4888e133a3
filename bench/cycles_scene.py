"""A Blender Cycles scene (through ``bpy``) from a clfarm scene file, for the subset the bench scenes use.

``build_cycles(scene_path, spp)`` reads the clfarm JSON (validated by clfarm first, so the
values are the ones our renderer sees) and builds it in the current ``bpy`` session,
converting what bench/mitsuba_scene.py converts for Mitsuba:

* shapes: ``mesh`` files through Blender's own PLY / OBJ importers (axes as in the file,
  flat shading, as ours without vertex normals), ``rectangle`` as the [-1, 1]^2 square in
  z = 0 (a one-face mesh), ``sphere`` as a UV sphere of 64 x 32 faces (smooth shaded);
  each shape's world transform becomes its ``matrix_world``; a shape with ``emission``
  gets an Emission shader of that radiance on its front side only (as ours and Mitsuba's
  area lights: a Backfacing mix), added to its BSDF;
* materials: ``diffuse`` (Diffuse BSDF, roughness 0: Lambert), ``conductor`` (Metallic
  BSDF, physical conductor with eta and k per RGB channel, roughness 0), ``mirror``
  (Glossy BSDF, roughness 0, white), ``dielectric`` (Glass BSDF, roughness 0, the ior);
* the camera (its vertical angle from our fov and ``fov_axis``: ``sensor_fit`` VERTICAL), the film size,
  a Gaussian pixel filter, and Cycles' path tracer on the CPU with 2 fixed threads, no
  denoising, no adaptive sampling, no clamping, no glossy blur, and ``max_depth - 2``
  bounces of every kind (our max depth counts the camera segment and the emitter hit;
  Cycles' bounces count the scatterings after the first hit).

What differs and stays so: Cycles' Russian roulette, light tree and sample pattern are
its own (none can be set to ours), and its Gaussian filter is truncated at its width. The
comparison is of throughput at the same sample count; the bench prints each image's
RMSE against Mitsuba's so that a conversion error shows.

Anything else raises `Unsupported` naming the field (bench/mitsuba_scene.py's class).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .mitsuba_scene import Unsupported, _matrix

THREADS = 2


def black_world(bpy):
    """A new world that emits nothing (Blender's default world is a 0.05 grey)."""
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    background = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    background.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    background.inputs["Strength"].default_value = 0.0
    return world


def _rgb(value) -> tuple[float, float, float, float]:
    v = list(value) if isinstance(value, (list, tuple)) else [float(value)] * 3
    return (float(v[0]), float(v[1]), float(v[2]), 1.0)


def _bsdf(nodes, m, where: str):
    """The BSDF node of clfarm material ``m`` in a node tree."""
    t = m.type
    if t == "diffuse":
        if getattr(m, "reflectance_texture", None) is not None or not isinstance(m.reflectance, (list, tuple, float, int)):
            raise Unsupported(f"{where}.reflectance: only constant reflectances convert")
        node = nodes.new("ShaderNodeBsdfDiffuse")
        node.inputs["Color"].default_value = _rgb(m.reflectance)
        node.inputs["Roughness"].default_value = 0.0
    elif t == "conductor":
        if any(abs(float(x) - 1.0) > 1e-6 for x in m.tint):
            raise Unsupported(f"{where}.tint: the Metallic BSDF has no tint in its physical mode")
        node = nodes.new("ShaderNodeBsdfMetallic")
        node.fresnel_type = "PHYSICAL_CONDUCTOR"
        node.inputs["IOR"].default_value = [float(x) for x in m.eta]
        node.inputs["Extinction"].default_value = [float(x) for x in m.k]
        node.inputs["Roughness"].default_value = 0.0
    elif t == "mirror":
        node = nodes.new("ShaderNodeBsdfGlossy")
        node.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        node.inputs["Roughness"].default_value = 0.0
    elif t == "dielectric":
        node = nodes.new("ShaderNodeBsdfGlass")
        node.inputs["IOR"].default_value = float(m.ior)
        node.inputs["Roughness"].default_value = 0.0
    else:
        raise Unsupported(f"{where}.type: {t!r} has no Cycles counterpart here")
    return node


def _material(bpy, name: str, m, emission, where: str):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    shader = _bsdf(nodes, m, where).outputs[0]
    if emission is not None:
        # front side only: emission on the face the winding points to (ours, Mitsuba's area lights)
        emit = nodes.new("ShaderNodeEmission")
        emit.inputs["Color"].default_value = _rgb(emission)
        emit.inputs["Strength"].default_value = 1.0
        add = nodes.new("ShaderNodeAddShader")
        links.new(emit.outputs[0], add.inputs[0])
        links.new(shader, add.inputs[1])
        geometry = nodes.new("ShaderNodeNewGeometry")
        mix = nodes.new("ShaderNodeMixShader")
        links.new(geometry.outputs["Backfacing"], mix.inputs["Fac"])
        links.new(add.outputs[0], mix.inputs[1])
        links.new(shader, mix.inputs[2])
        shader = mix.outputs[0]
    links.new(shader, out.inputs["Surface"])
    return mat


def _flat(mesh) -> None:
    mesh.polygons.foreach_set("use_smooth", np.zeros(len(mesh.polygons), bool))


def _import_mesh(bpy, path: Path, fmt: str):
    """Blender's importer, the file's axes kept (no Y-up conversion): the new object."""
    before = set(bpy.data.objects)
    if fmt == "ply":
        bpy.ops.wm.ply_import(filepath=str(path), forward_axis="Y", up_axis="Z")
    elif fmt == "obj":
        bpy.ops.wm.obj_import(filepath=str(path), forward_axis="Y", up_axis="Z")
    else:
        raise Unsupported(f"mesh format {fmt!r}: the bench converts ply and obj")
    new = [o for o in bpy.data.objects if o not in before]
    if len(new) != 1:
        raise Unsupported(f"{path.name}: {len(new)} objects imported (the bench converts one mesh per file)")
    return new[0]


def _look_at(eye, target, up) -> list[list[float]]:
    """A Blender camera's matrix_world (it looks down its -Z, up its +Y)."""
    e, t, u = (np.asarray(x, np.float64) for x in (eye, target, up))
    f = t - e
    f /= np.linalg.norm(f)
    r = np.cross(f, u)
    r /= np.linalg.norm(r)
    v = np.cross(r, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, v, -f, e
    return m.tolist()


def build_cycles(scene_path: str | Path, spp: int) -> None:
    """Replace the bpy session's scene with the clfarm scene at ``scene_path`` (``spp`` samples)."""
    import bpy
    from mathutils import Matrix

    from service.scene import validate_scene

    path = Path(scene_path)
    scene = validate_scene(path.read_text())
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bs = bpy.context.scene
    if scene.film.filter.type != "gaussian":
        raise Unsupported(f"film.filter.type: {scene.film.filter.type!r} (the bench converts gaussian)")
    integ = scene.integrator
    if integ.type != "path":
        raise Unsupported(f"integrator.type: {integ.type!r} (the bench converts path)")
    if scene.lights:
        raise Unsupported("lights: the bench converts emissive shapes only")
    r = bs.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = scene.film.width, scene.film.height, 100
    r.threads_mode, r.threads = "FIXED", THREADS
    r.film_transparent = False
    c = bs.cycles
    c.device = "CPU"
    c.samples = int(spp)
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    c.caustics_reflective = c.caustics_refractive = True
    bounces = max(0, int(integ.max_depth) - 2)
    c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = c.transparent_max_bounces = bounces
    c.pixel_filter_type = "GAUSSIAN"
    # Cycles' Gaussian is set by its width: 3 sigma is its default 1.5 px for our default sigma 0.5
    # (wider ones blur a 16x16 test emitter's inside at a few samples, as a sigma of 0.5 does not)
    c.filter_width = 3.0 * float(scene.film.filter.sigma)
    bs.view_settings.view_transform = "Standard"
    # a black world: Blender's default world is a 0.05 grey, which lights the open box
    bs.world = black_world(bpy)

    cam_data = bpy.data.cameras.new("camera")
    cam_data.type = "PERSP"
    # the vertical angle, whichever axis our fov spans (fov_axis, by default y: until bench/blender_exports.py the angle
    # was given to Cycles' AUTO fit, its larger side, so a landscape film saw wider in Cycles than in ours)
    cam_data.sensor_fit = "VERTICAL"
    aspect = scene.film.width / scene.film.height
    cam_data.angle = 2.0 * math.atan(scene.camera.tan_half_fov(aspect))  # (perspective: fov validated present)
    cam_data.clip_start, cam_data.clip_end = float(scene.camera.near), float(scene.camera.far)
    cam = bpy.data.objects.new("camera", cam_data)
    bs.collection.objects.link(cam)
    cam.matrix_world = Matrix(_look_at(scene.camera.eye, scene.camera.target, scene.camera.up))
    bs.camera = cam

    shapes: list[Any] = list(scene.shapes)  # (the union of shape models: each branch reads its own fields)
    for i, shape in enumerate(shapes):
        where = f"shapes[{i}]"
        m = shape.material
        model = scene.materials[m] if isinstance(m, str) else m
        if model is None:
            raise Unsupported(f"{where}.material: {m!r}")
        emission = getattr(shape, "emission", None)
        if shape.type == "mesh":
            if shape.file is None:
                raise Unsupported(f"{where}: only mesh files convert")
            fmt = shape.format or Path(shape.file).suffix.lstrip(".")
            obj = _import_mesh(bpy, (path.parent / shape.file).resolve(), fmt)
        elif shape.type in ("rectangle", "sphere"):
            mesh = bpy.data.meshes.new(f"shape{i}")
            if shape.type == "rectangle":
                mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
            else:
                import bmesh

                bm = bmesh.new()
                bmesh.ops.create_uvsphere(bm, u_segments=64, v_segments=32, radius=float(shape.radius))
                bmesh.ops.translate(bm, verts=bm.verts, vec=[float(x) for x in shape.center])
                bm.to_mesh(mesh)
                bm.free()
            obj = bpy.data.objects.new(f"shape{i}", mesh)
            bs.collection.objects.link(obj)
        else:
            raise Unsupported(f"{where}.type: {shape.type!r} (the bench converts mesh, rectangle, sphere)")
        if shape.type == "sphere":
            obj.data.polygons.foreach_set("use_smooth", np.ones(len(obj.data.polygons), bool))
        else:
            _flat(obj.data)
        obj.matrix_world = Matrix(_matrix(shape).tolist())
        obj.data.materials.clear()
        obj.data.materials.append(_material(bpy, f"material{i}", model, emission, f"{where}.material"))


def render_cycles(out_exr: str | Path) -> None:
    """Render the bpy session's scene and write it as a float EXR."""
    import bpy

    bs = bpy.context.scene
    settings = bs.render.image_settings
    settings.file_format = "OPEN_EXR"
    settings.color_depth = "32"
    settings.color_mode = "RGB"
    bs.render.filepath = str(out_exr)
    bpy.ops.render.render(write_still=True)
