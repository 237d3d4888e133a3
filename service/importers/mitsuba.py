"""Mitsuba 3 XML → a clfarm scene.

`mitsuba_xml` reads the file (defusedxml, line numbers, ``<include>``,
``<default>`` / ``$name`` / ``-D``); `mitsuba_objects` turns elements into
plugin objects; `mitsuba_plugins` maps BSDFs, textures, filters and the
integrator. This module places the rest:

* sensors ``perspective``, ``thinlens`` (aperture_radius, focus_distance →
  ``thin_lens``) and ``orthographic`` (to_world's scale → ``scale``): the
  camera is the sensor's ``to_world`` applied to Mitsuba's camera frame
  (looking along +z, +y up); ``fov`` and ``fov_axis`` (x by default, also y,
  diagonal, smaller, larger) carry over as they are; ``near_clip``/``far_clip`` → near/far.
  A perspective's ``principal_point_offset_x/_y`` (ox, oy) → ``shift`` (ox, −oy)
  (`principal_point_shift`).
  The first sensor is used, or ``--camera NAME`` (its id). None: a framing camera.
* ``hdrfilm`` width, height (768×576 by default), crop, rfilter,
  ``component_format`` float16 → half; sampler ``sample_count`` (default 4)
  → spp and ``seed``; ``independent`` stays independent, others are Sobol'.
* shapes ``obj``/``ply`` (the file copied beside the scene; a ply with a bitmap: rewritten with v turned,
  `mitsuba_uv.turned_ply`; one without normals or with triangles wound against them: rewritten as Mitsuba
  reads it, smoothed or rewound, `mitsuba_normals.rewritten`), ``rectangle``
  (the same [−1, 1]² in z = 0 as clfarm's; a textured one becomes a two-triangle
  mesh with Mitsuba's (u, v) for its bitmap), ``cube`` (box [−1, 1]³),
  ``sphere`` (center, radius), ``disk`` (clfarm's exact disk: the same unit disk and polar (u, v); with a
  bitmap mirrored in its own y, v → 1 − v, for the bitmap's turned rows; `mitsuba_uv` says which shapes
  hold a turned v, and their checkerboards read a turned copy of the material), each
  with ``to_world`` as a matrix step and ``flip_normals``; the shape's BSDF
  (a shape without one gets Mitsuba's default: one-sided diffuse 0.5, black on an emitter) and an
  ``area`` emitter as the shape's one-sided ``emission`` (a bitmap or checkerboard ``radiance``:
  ``emission_texture``; a checkerboard's colours over 1 held by a grey emission, `emission_checkerboard`).
* emitters ``point``, ``constant``, ``spot`` (Mitsuba's falloff is clfarm's),
  ``directional``, ``envmap`` (an EXR/HDR image with ``scale`` and to_world's
  rotation; another format: its mean radiance, warning), ``sunsky`` (its sun
  only, warning). No emitter at all: a white constant environment (warning).
"""

from __future__ import annotations

import hashlib
import math
import posixpath

import numpy as np

from ..scene import Limits
from ..scene.interpolation import polar_decomposition, quaternion_matrix
from ..scene.lights import ENVMAP_FORMATS
from ..scene.meshfile import MeshFileError, load_mesh
from ..scene.plycolors import ply_colors_are_integers, ply_vertex_colors
from . import mitsuba_uv
from .errors import ImportRefused
from .mitsuba_maps import image_row_bands
from .mitsuba_normals import rewritten, smoothing_depends_on, wound_against_normals
from .mitsuba_objects import Obj, build
from .mitsuba_plugins import VERTEX_COLOR, Context, bsdf, emission_checkerboard, integrator, rfilter, rgb, texture
from .mitsuba_xml import read_scene
from .result import Bounds, FileEntry, ImportResult, Options, apply_options, ensure_light, framing_camera
from .sources import Source, confine

TOP_LEVEL = ("shape", "bsdf", "texture", "emitter", "sensor", "integrator", "medium")


def _rows(m: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in m]


class _MitsubaImport:
    def __init__(self, source: Source, limits: Limits, options: Options, label: str):
        self.source, self.limits, self.options, self.label = source, limits, options, label
        self.warnings: list[str] = []
        self.files: dict[str, FileEntry] = {}
        self.bounds = Bounds()
        self.pending_meshes: list[tuple[str, str, np.ndarray, str]] = []  # (filename, obj/ply, to_world, the shape's label)
        self.turned_materials: dict[str, str] = {}  # a named material -> its copy for turned-v shapes (mitsuba_uv)
        self.ctx = Context(self.warnings, self.add_file, self.derive_file, self.limits.max_texture_texels)

    def add_file(self, uri: str, where: str) -> str:
        name = confine(uri, where)
        if not self.source.exists(uri, where):
            raise ImportRefused(f"{where}: '{uri}' does not exist beside the scene")
        self.files[name] = FileEntry(source_uri=uri)
        return name

    def derive_file(self, uri: str, where: str, suffix: str, make) -> str:
        """A file made from a referenced one (a √α roughness image, a ply with v turned): stored beside the
        scene as bytes; ``make`` raises ValueError or RuntimeError for a file it cannot convert."""
        source = confine(uri, where)
        name = f"mitsuba-derived/{posixpath.splitext(source)[0]}-{suffix}"
        if name not in self.files:
            data = self.source.read(uri, where)
            try:
                self.files[name] = FileEntry(data=make(data))
            except (ValueError, RuntimeError) as e:
                what = "a mesh" if suffix.endswith(".ply") else "an image"
                raise ImportRefused(f"{where}: '{uri}' could not be read as {what} ({e})") from None
        return name

    def run(self, root) -> ImportResult:
        ids: dict[str, Obj] = {}
        objects: list[Obj] = []
        for node in root.children:
            if node.tag not in TOP_LEVEL:
                raise ImportRefused(f"{node.label()}: <{node.tag}> is not supported at the top of a scene")
            if node.tag == "medium":
                raise ImportRefused(f"{node.label()}: participating media are not supported")
            objects.append(build(node, ids))
        materials: dict[str, dict] = {}
        for obj in objects:
            if obj.tag == "bsdf" and obj.id is not None:
                materials[obj.id] = bsdf(obj, self.ctx)
        shapes, lights = [], []
        for obj in objects:
            if obj.tag == "shape":
                shapes.append(self._shape(obj, materials))
            elif obj.tag == "emitter":
                lights.append(self._emitter(obj, len(shapes)))
        if len(shapes) > self.limits.max_shapes:
            raise ImportRefused(f"{self.label}: {len(shapes)} shapes exceed the limit max_shapes={self.limits.max_shapes}")
        self._mesh_bounds()  # every mesh file read once here: its reader's warnings (ignored OBJ lines, concave polygons)
        for m in materials.values():  # a vertex-colour material's shapes hold their own copies (_vertex_colors)
            for face in [m] + [m[k] for k in ("bsdf", "back") if m.get("type") == "two_sided" and isinstance(m.get(k), dict)]:
                if face.get("reflectance") == VERTEX_COLOR:
                    face["reflectance"] = [1.0, 1.0, 1.0]
        scene: dict = {"name": posixpath.basename(self.label)[:200], "materials": materials, "shapes": shapes, "lights": lights}
        sensors = [o for o in objects if o.tag == "sensor"]
        integ = [o for o in objects if o.tag == "integrator"]
        delta = tuple(o.type for o in objects if o.tag == "emitter" and o.type in ("point", "spot", "directional"))
        scene["integrator"] = integrator(integ[0] if integ else None, self.ctx, self.limits.max_depth, delta)
        if scene["integrator"].get("hide_emitters"):
            self._warn_spheres_behind_hidden_emitters(integ[0], [o for o in objects if o.tag == "shape"], shapes)
        camera, film, sampler = self._sensor(sensors)
        scene["film"] = film
        scene["integrator"]["spp"] = int(sampler.number("sample_count", 4)) if sampler else 4
        scene["integrator"]["seed"] = int(sampler.number("seed", 0)) % (2**32) if sampler else 0
        scene["integrator"]["sampler"] = "independent" if sampler is None or sampler.type == "independent" else "sobol"
        if camera is None:
            self._mesh_bounds()
            camera = framing_camera(self.bounds, film["width"], film["height"])
            self.warnings.append(f"{self.label} has no sensor: added a camera that frames the whole scene")
        scene["camera"] = camera
        ensure_light(scene, self.warnings, self.label)
        apply_options(scene, self.options, self.warnings)
        unread_properties(objects, self.ctx)
        return ImportResult(scene=scene, files=self.files, warnings=self.warnings)

    def _warn_spheres_behind_hidden_emitters(self, integ: Obj, shape_objs: list[Obj], shapes: list[dict]) -> None:
        """hide_emitters with an emitting shape and a sphere that does not emit: Mitsuba 3.9.1 may place that
        sphere's hits short (bench/scene_fuzz.py round 7, scene 7002; docs/fuzz-references.md). Whether a camera
        ray passes an emitter on its way to the sphere is not worked out: any such pair warns."""
        emitting = [o for o, s in zip(shape_objs, shapes, strict=True) if max(s.get("emission") or [0.0]) > 0.0]
        spheres = [o for o, s in zip(shape_objs, shapes, strict=True) if o.type == "sphere" and not max(s.get("emission") or [0.0]) > 0.0]
        if not emitting or not spheres:
            return
        self.ctx.warn(
            integ,
            f"hide_emitters with an emitting shape ({emitting[0].label()}) and a sphere ({spheres[0].label()}): where a "
            "camera ray passes a hidden emitter and then meets an analytic sphere, Mitsuba 3.9.1 places the hit short of "
            "the sphere (at the camera ray's origin plus the distance measured from the emitter; meshes and rectangles "
            "are placed right), clfarm where the ray meets it: such pixels differ (docs/fuzz-references.md, scene 7002)",
        )

    def _warn_anisotropic_sphere(self, obj: Obj, to_world: np.ndarray) -> None:
        """An anisotropic material on a sphere: Mitsuba 3.9.1's alpha_u runs along its sphere's dp/du, around the
        sphere's to_world z axis (its (u, v) pole), clfarm's along its own u, around world y (kernels/scene/surface_maps.cl
        `surface_uv_tangent`). Equal, up to the tangent's sign (which the roughness does not see), only where to_world
        sends z to ±y; elsewhere the highlight's stretch turns (bench/scene_fuzz.py round 8, 8045: a gold sphere of
        alphas 0.15 and 0.54 by center and radius, the pole on z, 1.5 % of the image's red, 55× the noise; with
        the pole on y 1.0001, 1.2×). Not emulated: clfarm's sphere keeps no rotation to carry a pole in."""
        pole = to_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
        pole = pole / np.linalg.norm(pole)
        if abs(pole[1]) > 1.0 - 1e-6:
            return
        axis = ", ".join(f"{c:.3g}" for c in np.round(pole, 3) + 0.0)  # + 0.0: no "-0"
        self.ctx.warn(
            obj,
            f"anisotropic on a sphere: Mitsuba's alpha_u runs along its dp/du, around the sphere's to_world z axis (here "
            f"({axis})), clfarm's around world y: the highlight's stretch turns (exact only where to_world sends z to ±y, "
            'e.g. <rotate x="1" angle="-90"/>)',
        )

    # -- shapes ----------------------------------------------------------------------------
    def _shape(self, obj: Obj, materials: dict) -> dict:
        m = obj.get("to_world", np.eye(4), ("transform",))
        if abs(np.linalg.det(m[:3, :3])) < 1e-12:
            raise ImportRefused(f"{obj.label()}: to_world is singular")
        t = obj.type
        out: dict
        mirrored_flat = False  # a face_normals mesh without normals, or a sphere, under a mirroring to_world: turned
        smooth_under: np.ndarray | None = None  # the to_world a smoothed copy's normals were computed under
        if t in ("obj", "ply"):
            uri = obj.get("filename", None, ("string",))
            if uri is None:
                raise ImportRefused(f"{obj.label()}: needs filename")
            name = self.add_file(uri, obj.label())
            if not name.lower().endswith(f".{t}"):
                raise ImportRefused(f"{obj.label()}: '{uri}' does not end in .{t}")
            out = {"type": "mesh", "file": name, "transform": [{"matrix": _rows(m)}]}
            self.pending_meshes.append((uri, t, m, obj.label()))
            if obj.get("face_normals", False, ("boolean",)):
                if _has_normals(self.source.read(uri, obj.label()), t):  # without them clfarm shades flat: exact
                    self.ctx.warn(obj, "face_normals dropped (the file's vertex normals are used)")
                elif np.linalg.det(m[:3, :3]) < 0.0:
                    # Mitsuba's flat normals follow the world-space winding, which a mirror turns: its outside is the
                    # file's inside, where clfarm keeps the front where to_world sends it (round 8 of scene_fuzz)
                    mirrored_flat = True
            elif not _has_normals(self.source.read(uri, obj.label()), t):  # Mitsuba smooths it: a copy with its normals
                # smoothed in world space, as Mitsuba does, where to_world changes them (a mirror turns them inward:
                # bench/scene_fuzz.py round 8, 8014 at 1.08 of Mitsuba's mean): one copy per such transform
                smooth_under = m if smoothing_depends_on(m) else None
                suffix = "smoothed.ply" if smooth_under is None else f"smoothed-{_digest(m)}.ply"
                out["file"] = self.derive_file(uri, obj.label(), suffix, lambda data, fmt=t: rewritten(data, fmt, to_world=smooth_under))
            else:
                against, _ = wound_against_normals(self.source.read(uri, obj.label()), t)
                if against:  # Mitsuba's outside follows the normals, clfarm's the winding: a copy wound by the normals
                    out["file"] = self.derive_file(uri, obj.label(), "rewound.ply", lambda data, fmt=t: rewritten(data, fmt))
        elif t == "rectangle":
            out = {"type": "rectangle", "transform": [{"matrix": _rows(m)}]}
            self.bounds.add(_apply(m, [[-1, -1, 0], [1, 1, 0], [-1, 1, 0], [1, -1, 0]]))
        elif t == "cube":
            out = {"type": "box", "transform": [{"matrix": _rows(m)}]}
            self.bounds.add(_apply(m, [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]))
        elif t == "sphere":
            centre = obj.get("center", [0.0, 0.0, 0.0], ("point",))
            radius = obj.number("radius", 1.0)
            s = np.linalg.svd(m[:3, :3], compute_uv=False)
            if s.max() - s.min() > 1e-6 * s.max():
                raise ImportRefused(f"{obj.label()}: to_world scales unevenly; clfarm's sphere takes only a uniform scale")
            out = {"type": "sphere", "center": list(centre), "radius": radius, "transform": [{"matrix": _rows(m)}]}
            # Mitsuba's sphere under a mirroring to_world (a negative uniform scale) faces inward: its normals turn with
            # the mirror (probed: si.n points into the sphere; a one-sided diffuse one is black from outside), where
            # clfarm's front stays where to_world sends it, outside (bench/scene_fuzz.py round 8: 1.10 of Mitsuba's mean)
            mirrored_flat = bool(np.linalg.det(m[:3, :3]) < 0.0)
            c = _apply(m, [centre])[0]
            r = radius * s.max()
            self.bounds.add([c - r, c + r])
        elif t == "disk":
            out = {"type": "disk", "transform": [{"matrix": _rows(m)}]}  # Mitsuba's unit disk under to_world, exact
            a = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
            self.bounds.add(_apply(m, np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1) / math.cos(math.pi / 16)))
        else:
            raise ImportRefused(f"{obj.label()}: the shape plugin '{t}' is not supported (obj, ply, rectangle, cube, sphere, disk)")
        if obj.get("flip_normals", False, ("boolean",)) != mirrored_flat:
            out["flip_normals"] = True
        if obj.id is not None:
            out["name"] = obj.id[:200]
        bsdfs = obj.children_of("bsdf")
        if len(bsdfs) > 1:
            raise ImportRefused(f"{obj.label()}: has {len(bsdfs)} BSDFs; a shape has one")
        if bsdfs:
            b = bsdfs[0]
            out["material"] = b.id if b.id is not None and b.id in materials else bsdf(b, self.ctx)
        for e in obj.children_of("emitter"):
            if e.type != "area":
                raise ImportRefused(f"{e.label()}: only an area emitter can be attached to a shape")
            glow = e.child("texture", "radiance")
            if glow is not None and glow.type == "bitmap":
                # clfarm's emission_texture multiplies emission per (u, v): 1 × the bitmap is Mitsuba's textured
                # radiance, its rows placed as a bitmap reflectance's (the shape's v turned below)
                out["emission"] = [1.0, 1.0, 1.0]
                out["emission_texture"] = texture(glow, self.ctx)
            elif glow is not None and glow.type == "checkerboard":
                # bench/scene_fuzz.py round 7: refused before; a grey emission times colours in [0, 1] is Mitsuba's
                # radiance, placed for Mitsuba's v (turned below on a shape whose v clfarm turns)
                out["emission"], checker = emission_checkerboard(glow, self.ctx)
                if checker:
                    out["emission_texture"] = checker
                if t == "sphere":
                    self.ctx.warn(
                        e,
                        "a checkerboard radiance: clfarm's sphere parameterises (u, v) differently from Mitsuba's; "
                        "the checks lie differently",
                    )
            else:
                out["emission"] = rgb(e, "radiance", 1.0, self.ctx)
            if "emission_texture" in out and self._uv_charts_overlap(obj):
                # bench/scene_fuzz.py round 9 (9061): Mitsuba's cube under a checkerboard radiance lit the floor 0.91 of
                # what its own RGB radiance of the same colour did; clfarm's textured and plain cubes agree
                self.ctx.warn(
                    e,
                    "a textured radiance on a shape whose (u, v) cover the texture more than once (a cube's six faces, "
                    "a mesh's overlapping charts): Mitsuba 3.9.1 samples a textured area emitter in (u, v) and finds one "
                    "point per (u, v) (eval_parameterization), so its light on the scene comes short (a cube: about 0.9 "
                    "of the same radiance untextured); clfarm lights the scene with all of it",
                )
            if t in ("obj", "ply") and not obj.get("face_normals", False, ("boolean",)):
                # bench/scene_fuzz.py: a smooth emitting ellipsoid's image 0.8 % brighter than Mitsuba's, equal to
                # Mitsuba's own render of it with face_normals (docs/fuzz-references.md)
                self.ctx.warn(
                    e,
                    "an area emitter on a mesh with smooth normals: Mitsuba emits only where the interpolated vertex "
                    "normal faces the viewer, clfarm wherever the triangle does (the silhouette's light differs; exact "
                    "on flat-shaded meshes)",
                )
            if bsdfs and _surface_of(out["material"], materials).get("type") == "thin_dielectric":
                # bench/scene_fuzz.py round 5 (5053): Mitsuba's thindielectric transmits as a Null lobe, and its path
                # integrator then loses much of the surface's own emission past max_depth 1 (docs/fuzz-references.md)
                self.ctx.warn(
                    e,
                    "an area emitter on a thindielectric: Mitsuba 3.9.1 loses much of its emission past max_depth 1 "
                    "(its pane transmits as a Null lobe); clfarm emits it at every depth",
                )
        if bsdfs and "opacity" in _surface_of(out["material"], materials):
            if t == "disk":
                raise ImportRefused(
                    f"{bsdfs[0].label()}: a mask (opacity) on a disk is not supported (clfarm's disk takes no opacity); "
                    "use a rectangle or a mesh"
                )
            if "emission" in out:
                # bench/scene_fuzz.py round 6 (6019): Mitsuba's area emitter ignores the mask
                self.ctx.warn(
                    bsdfs[0],
                    "a mask on an emitting shape: Mitsuba 3.9.1 emits over the whole shape, its cut-out holes too; "
                    "clfarm's holes emit nothing",
                )
        if not bsdfs:
            # Mitsuba's default BSDF: one-sided diffuse 0.5, or black on an emitter (src/render/shape.cpp)
            grey = 0.0 if "emission" in out else 0.5
            out["material"] = {"type": "diffuse", "reflectance": [grey] * 3, "two_sided": False}
        self._vertex_colors(obj, out, materials)
        bitmap = _bitmap_textured(out["material"], materials) or out.get("emission_texture", {}).get("type") == "image"
        procedural_glow = out.get("emission_texture", {}).get("type") == "checkerboard"
        if t == "cube" and (bitmap or procedural_glow or _anisotropic(out["material"], materials)):
            # clfarm's box parameterises its faces otherwise: as Mitsuba's own cube mesh, its (u, v) (v turned for a
            # bitmap's rows, as a rectangle's) carry the picture and the anisotropy's tangent where Mitsuba puts them
            out.update(type="mesh", **mitsuba_cube_mesh(turn_v=bitmap))
        if t == "sphere" and _anisotropic(out["material"], materials):
            self._warn_anisotropic_sphere(obj, m)
        if t == "sphere" and not bitmap and _bitmap_textured(out["material"], materials, ("checkerboard",)):
            # a checkerboard lies on clfarm's sphere (u, v) too, which is not Mitsuba's (bench/scene_fuzz.py round 8,
            # 8045: a checkered two-sided sphere under a point light, 0.981 of Mitsuba's green at 160 σ; uniform, 0.9996)
            self.ctx.warn(obj, "a checkerboard: clfarm's sphere parameterises (u, v) differently from Mitsuba's; the checks lie otherwise")
        if bitmap:
            if t == "rectangle":
                # Mitsuba's rectangle has v = (y + 1)/2 with image row 0 at v = 0; clfarm's row 0 is at v = 1.
                # As a mesh with Mitsuba's uvs (v turned) the picture lands where Mitsuba puts it.
                out.update(type="mesh", vertices=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], indices=[[0, 1, 2], [0, 2, 3]])
                out.update(normals=[[0, 0, 1]] * 4, uvs=[[0, 1], [1, 1], [1, 0], [0, 0]])
                if "normal_map" in _surface_of(out["material"], materials):
                    # Mitsuba's normal map y runs along N × dp/du = +y; the turned v runs along −y, so
                    # clfarm's derived bitangent would too: the tangents say Mitsuba's frame (w = +1)
                    out["tangents"] = [[1, 0, 0, 1]] * 4
            elif t == "sphere":
                self.ctx.warn(obj, f"textured: clfarm's {t} parameterises (u, v) differently from Mitsuba's; the texture lies differently")
            elif t == "disk":
                # The same (u, v) = (r, phi / 2 pi), but Mitsuba's image row 0 lies at v = 0, clfarm's at v = 1. The
                # disk mirrored in its own y (the same disk, the same front: the mirror keeps +z) holds v' = 1 - v, which
                # the bitmap's offset turns back, as for a rectangle's or an OBJ's turned v (mitsuba_plugins.texture).
                out["transform"] = [{"matrix": _rows(m @ np.diag([1.0, -1.0, 1.0, 1.0]))}]
            elif t == "ply":
                # Mitsuba reads a PLY's (u, v) as clfarm does; the bitmap's rows are placed for a turned v: the
                # same mesh with v turned (written beside the scene) carries it
                uri = obj.get("filename", None, ("string",))
                # both: as Mitsuba reads it and v turned
                if out["file"].endswith(("-rewound.ply", "-smoothed.ply")) or smooth_under is not None:
                    out["file"] = self.derive_file(
                        uri,
                        obj.label(),
                        "rewritten-v-turned.ply" if smooth_under is None else f"rewritten-{_digest(smooth_under)}-v-turned.ply",
                        lambda data: rewritten(data, "ply", turn_v=True, to_world=smooth_under),
                    )
                else:
                    out["file"] = self.derive_file(uri, obj.label(), "v-turned.ply", mitsuba_uv.turned_ply)
        if mitsuba_uv.turns_v(t, bitmap):
            # clfarm's v here is 1 - Mitsuba's: the checkerboards read the turned copy of the material
            out["material"] = mitsuba_uv.material_for_turned_shape(out["material"], materials, self.turned_materials)
            if procedural_glow:
                out["emission_texture"] = mitsuba_uv.turned_checkerboard(out["emission_texture"])
            if mitsuba_uv.inexact_mask(_surface_of(out["material"], materials)):
                self.ctx.warn(
                    obj,
                    "a checkerboard mask on a shape whose v clfarm turns: exact only for a whole-number to_uv v scale "
                    "(clfarm's alpha masks take no offset); the mask's checks are shifted in v",
                )
        for tag in ("medium", "sensor"):
            if obj.children_of(tag):
                raise ImportRefused(f"{obj.children_of(tag)[0].label()}: a <{tag}> inside a shape is not supported")
        return out

    def _uv_charts_overlap(self, obj: Obj) -> bool:
        """Whether the shape's (u, v) map reaches some (u, v) twice: a cube's faces all span the unit square; an OBJ's or a
        PLY's triangles whose (u, v) areas add up to more than their (u, v) bounding box (so some point is covered twice)."""
        if obj.type == "cube":
            return True
        if obj.type not in ("obj", "ply"):
            return False  # rectangle, disk, sphere: one point per (u, v)
        uri = obj.get("filename", None, ("string",))
        try:
            mesh = load_mesh(self.source.read(uri, obj.label()), obj.type, max_coordinate=self.limits.max_coordinate)
        except MeshFileError:
            return False  # told where the mesh is read for its bounds
        if mesh.uvs is None or not len(mesh.faces):
            return False
        a, b, c = (mesh.uvs[mesh.faces[:, k]] for k in range(3))
        area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])).sum()
        box = float(np.prod(mesh.uvs.max(axis=0) - mesh.uvs.min(axis=0)))
        return bool(area > box * (1.0 + 1e-6))

    def _vertex_colors(self, obj: Obj, out: dict, materials: dict) -> None:
        """A diffuse reflectance of the mesh_attribute vertex_color (VERTEX_COLOR): the PLY's vertex colours
        (service/scene/plycolors.py: floats linear, as Mitsuba takes them; integers as sRGB bytes, where Mitsuba
        takes them raw: a warning) times a white reflectance, inlined for this shape. Inside Mitsuba's twosided with two
        BSDFs (clfarm's ``two_sided`` with ``back``) on either face: clfarm's vertex colours multiply every diffuse face
        of the shape, so a plain diffuse (blinn_phong, gltf_pbr) on the other face warns (Mitsuba colours only the face
        whose reflectance is the mesh_attribute); round 8 of bench/scene_fuzz.py (8035, 8075) met it as a SceneError
        naming the converted scene's `material.bsdf.reflectance`, not the XML."""
        m = materials.get(out["material"]) if isinstance(out["material"], str) else out["material"]
        if not isinstance(m, dict):
            return
        faces = [k for k in ("bsdf", "back") if isinstance(m.get(k), dict)] if m.get("type") == "two_sided" else []
        coloured = [k for k in faces if m[k].get("type") == "diffuse" and m[k].get("reflectance") == VERTEX_COLOR]
        if not (m.get("type") == "diffuse" and m.get("reflectance") == VERTEX_COLOR) and not coloured:
            return
        if obj.type != "ply":
            raise ImportRefused(f"{obj.label()}: a mesh_attribute vertex_color reflectance needs a ply shape with vertex colours")
        uri = obj.get("filename", None, ("string",))
        data = self.source.read(uri, obj.label())
        try:
            ply_vertex_colors(data)
            integers = ply_colors_are_integers(data)
        except MeshFileError as e:
            raise ImportRefused(f"{obj.label()}: mesh_attribute vertex_color: {e}") from None
        if integers:
            self.ctx.warn(
                obj,
                f"'{uri}' has integer vertex colours: clfarm decodes them as sRGB bytes (0-255 to [0, 1]); Mitsuba 3 takes "
                "them raw (255: a reflectance of 255)",
            )
        if coloured:
            out["material"] = {**m, **{k: {**m[k], "reflectance": [1.0, 1.0, 1.0]} for k in coloured}}
            other = [k for k in faces if k not in coloured and m[k].get("type") in ("diffuse", "blinn_phong", "gltf_pbr")]
            if other:
                self.ctx.warn(
                    obj,
                    "a twosided whose one face's reflectance is the mesh_attribute vertex_color and whose other face is a "
                    f"{m[other[0]]['type']}: clfarm's vertex colours multiply both faces' colour, Mitsuba's only the first's",
                )
        else:
            out["material"] = {**m, "reflectance": [1.0, 1.0, 1.0]}
        out["vertex_colors"] = True

    def _reaches_past(self, eye: np.ndarray, distance: float) -> bool:
        """Whether a corner of the scene's box lies farther than ``distance`` from ``eye`` (a far plane may cut it)."""
        self._mesh_bounds()
        if self.bounds.empty():
            return False
        corners = np.array(
            [
                [x, y, z]
                for x in self.bounds.lo[:1].tolist() + self.bounds.hi[:1].tolist()
                for y in (self.bounds.lo[1], self.bounds.hi[1])
                for z in (self.bounds.lo[2], self.bounds.hi[2])
            ]
        )
        return bool(np.linalg.norm(corners - eye, axis=1).max() > distance)

    def _mesh_bounds(self) -> None:
        """The shapes' mesh files read (each once): their bounds, and what their readers leave out as
        warnings naming the first shape that references the file (a derived copy, smoothed or
        rewound, holds only what was kept: the original's lines are told here)."""
        loaded: dict[tuple[str, str], np.ndarray] = {}
        for uri, fmt, m, where in self.pending_meshes:
            if (uri, fmt) not in loaded:
                try:
                    mesh = load_mesh(self.source.read(uri, f"shape '{uri}'"), fmt, max_coordinate=self.limits.max_coordinate)
                except MeshFileError as e:
                    raise ImportRefused(f"shape '{uri}': {e}") from None
                loaded[(uri, fmt)] = np.asarray(mesh.vertices)
                self.warnings.extend(f"{where}: '{uri}': {note}" for note in mesh.warnings)
            self.bounds.add(_apply(m, loaded[(uri, fmt)]))
        self.pending_meshes = []

    # -- emitters -------------------------------------------------------------------------
    def _emitter(self, obj: Obj, _shapes_before: int):
        t = obj.type
        m = obj.get("to_world", None, ("transform",))
        ctx = self.ctx
        if t == "point":
            pos = obj.get("position", None, ("point",))
            if pos is None:
                pos = list(m[:3, 3]) if m is not None else [0.0, 0.0, 0.0]
            return {"type": "point", "position": [float(v) for v in pos], "intensity": rgb(obj, "intensity", 1.0, ctx)}
        if t == "spot":
            return self._spot(obj, np.eye(4) if m is None else m)
        if t == "constant":
            return {"type": "environment", "radiance": rgb(obj, "radiance", 1.0, ctx)}
        if t == "envmap":
            return self._envmap(obj, m)
        if t == "directional":
            d = obj.get("direction", None, ("vector",))
            direction = np.asarray(d, np.float64) if d is not None else (m[:3, :3] @ [0, 0, 1] if m is not None else np.array([0, 0, 1.0]))
            if not float(np.linalg.norm(direction)) > 1e-12:
                raise ImportRefused(f"{obj.label()}: the direction is zero")
            return {
                "type": "directional",
                "direction": (direction / np.linalg.norm(direction)).tolist(),
                "irradiance": rgb(obj, "irradiance", 1.0, ctx),
            }
        if t == "sunsky":
            return self._sunsky(obj)
        if t == "area":
            raise ImportRefused(f"{obj.label()}: an area emitter must be inside a <shape>")
        raise ImportRefused(
            f"{obj.label()}: the emitter plugin '{t}' is not supported (area, point, spot, directional, constant, envmap, sunsky)"
        )

    def _spot(self, obj: Obj, m: np.ndarray) -> dict:
        """Mitsuba's spot: at to_world's origin, along its +z; clfarm's spot has Mitsuba's falloff (exact)."""
        if obj.child("texture") is not None:
            raise ImportRefused(f"{obj.child('texture').label()}: a projected spot texture is not supported")  # type: ignore[union-attr]
        cutoff = obj.number("cutoff_angle", 20.0)
        beam = obj.number("beam_width", cutoff * 0.75)
        if not 0.0 < cutoff <= 90.0:
            raise ImportRefused(f"{obj.label()}: cutoff_angle {cutoff:g} must lie in (0, 90] degrees")
        if not 0.0 < beam:
            raise ImportRefused(f"{obj.label()}: beam_width {beam:g} must be > 0")
        if beam > cutoff:
            self.ctx.warn(obj, f"beam_width {beam:g} > cutoff_angle {cutoff:g}: clamped to the cutoff (Mitsuba does the same)")
            beam = cutoff
        axis = m[:3, :3] @ np.array([0.0, 0.0, 1.0])
        if not float(np.linalg.norm(axis)) > 1e-12:
            raise ImportRefused(f"{obj.label()}: to_world is singular")
        return {
            "type": "spot",
            "position": m[:3, 3].tolist(),
            "direction": (axis / np.linalg.norm(axis)).tolist(),
            "intensity": rgb(obj, "intensity", 1.0, self.ctx),
            "cutoff_angle": cutoff,
            "beam_width": beam,
        }

    def _envmap(self, obj: Obj, m: np.ndarray | None) -> dict:
        """An equirectangular EXR/HDR envmap: clfarm's environment image has Mitsuba's mapping, so to_world's
        rotation and ``scale`` carry over exactly; another image format: its mean radiance (warning)."""
        scale = obj.number("scale", 1.0)
        uri = obj.get("filename", None, ("string",))
        if uri is None:
            raise ImportRefused(f"{obj.label()}: an envmap needs filename")
        if not scale > 0.0:
            raise ImportRefused(f"{obj.label()}: scale {scale:g} must be > 0")
        ext = posixpath.splitext(uri)[1].lower().lstrip(".")
        if ext not in ENVMAP_FORMATS:
            mean = self._envmap_mean(uri, obj.label())
            radiance = [float(scale * c) for c in mean]
            self.ctx.warn(
                obj,
                f"'{uri}' is not EXR or HDR: rendered as a constant environment of the map's mean radiance "
                f"{[round(c, 4) for c in radiance]}",
            )
            return {"type": "environment", "radiance": radiance}
        out: dict = {"type": "environment", "file": self.add_file(uri, obj.label()), "scale": scale}
        if m is not None:
            r = m[:3, :3]
            if not (np.allclose(r @ r.T, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0.0):
                _, q, _ = polar_decomposition(m)
                r = quaternion_matrix(q)
                self.ctx.warn(obj, "to_world is not a rotation: its scale or shear dropped (the rotation of its polar decomposition kept)")
            if not np.allclose(r, np.eye(3), atol=1e-12):
                rot = np.eye(4)
                rot[:3, :3] = r
                out["rotation"] = [{"matrix": _rows(rot)}]  # a translation turns no direction: dropped, as Mitsuba ignores it
        return out

    def _sunsky(self, obj: Obj) -> dict:
        """Mitsuba's sunsky (Hosek-Wilkie sky and sun): only the sun's direction is kept, as a directional light."""
        d = obj.get("sun_direction", None, ("vector",))
        if d is None or not float(np.linalg.norm(d)) > 1e-12:
            raise ImportRefused(f"{obj.label()}: sunsky without a sun_direction (its latitude/longitude/time form) is not supported")
        to_sun = np.asarray(d, np.float64) / np.linalg.norm(d)
        sun_scale = obj.number("sun_scale", 1.0)
        self.ctx.warn(
            obj,
            "approximated: a directional sun from sun_direction (angular radius 0.2667°) of irradiance sun_scale W/m²; "
            "the Hosek-Wilkie sky and the sun's spectral brightness are not modelled",
        )
        return {"type": "directional", "direction": (-to_sun).tolist(), "irradiance": [sun_scale] * 3, "angular_radius": 0.2667}

    def _envmap_mean(self, uri: str, where: str) -> list[float]:
        """The solid-angle mean RGB of a latitude-longitude map (rows weighted by sin θ)."""
        import tempfile

        import OpenImageIO as oiio

        data = self.source.read(uri, where)
        suffix = posixpath.splitext(uri)[1].lower() or ".exr"
        with tempfile.NamedTemporaryFile(suffix=suffix) as f:
            f.write(data)
            f.flush()
            inp = oiio.ImageInput.open(f.name)
            if inp is None:
                raise ImportRefused(f"{where}: '{uri}' is not an image OpenImageIO reads ({oiio.geterror()})")
            try:
                spec = inp.spec()
                if spec.width * spec.height > self.limits.max_texture_texels:
                    raise ImportRefused(
                        f"{where}: '{uri}' has more texels than the limit max_texture_texels={self.limits.max_texture_texels}"
                    )
                # decoded and summed a band of rows at a time: the whole float32 decode was 768 MB at
                # max_texture_texels (and, before, a float64 copy and its weighted product 4x that)
                weight = np.sin((np.arange(spec.height) + 0.5) / spec.height * math.pi)
                total = np.zeros(3 if spec.nchannels == 1 else min(spec.nchannels, 3))
                try:
                    for y, band in image_row_bands(inp, spec, min(spec.nchannels, 3), oiio.FLOAT):
                        total += (band.astype(np.float64) * weight[y : y + band.shape[0], None, None]).sum(axis=(0, 1))
                except ValueError:
                    raise ImportRefused(f"{where}: '{uri}' could not be decoded") from None
            finally:
                inp.close()
        mean = total / (weight.sum() * spec.width)
        if not np.all(np.isfinite(mean)):
            raise ImportRefused(f"{where}: '{uri}' has non-finite texels")
        return [max(float(c), 0.0) for c in mean]

    # -- sensor, film, sampler ---------------------------------------------------------------
    def _sensor(self, sensors: list[Obj]):
        sensor = None
        if self.options.camera is not None:
            for s in sensors:
                if s.id == self.options.camera:
                    sensor = s
            if sensor is None:
                known = ", ".join(s.id for s in sensors if s.id) or "no sensor has an id"
                raise ImportRefused(f"--camera {self.options.camera}: no sensor with that id ({known})")
        elif sensors:
            sensor = sensors[0]
        film_obj = sensor.child("film") if sensor else None
        sampler = sensor.child("sampler") if sensor else None
        film = self._film(film_obj)
        if sensor is None:
            return None, film, sampler
        width, height = film["width"], film["height"]
        m = sensor.get("to_world", np.eye(4), ("transform",))
        eye = m[:3, 3]
        forward = m[:3, :3] @ np.array([0.0, 0.0, 1.0])
        up = m[:3, :3] @ np.array([0.0, 1.0, 0.0])
        if np.linalg.det(m[:3, :3]) < 0:
            self.ctx.warn(sensor, "to_world mirrors the image (negative determinant); clfarm renders it unmirrored")
        forward = forward / max(float(np.linalg.norm(forward)), 1e-30)
        near, far = sensor.number("near_clip", 0.01), sensor.number("far_clip", 10000.0)
        if far < 10000.0 and self._reaches_past(eye, far):
            self.ctx.warn(sensor, f"far_clip {far:g}: clfarm does not cut camera rays at the far plane (near_clip it does)")
        t = sensor.type
        base = {"eye": eye.tolist(), "target": (eye + forward).tolist(), "up": (up / np.linalg.norm(up)).tolist()}
        base.update(near=near, far=max(far, near * 2))
        if t in ("perspective", "thinlens"):
            if "fov" in sensor.props:
                fov = sensor.number("fov", 0.0)
                axis = sensor.get("fov_axis", "x", ("string",))
            else:  # Mitsuba's focal_length (default 50mm) on a 36×24 mm film: a field of view along the diagonal
                fov, axis = focal_length_fov(sensor), "diagonal"
            vertical_fov(fov, axis, width, height, sensor)  # checks the fov and its axis, naming the sensor
            camera = {**base, "fov": fov, "fov_axis": axis}
            if t == "perspective":  # Mitsuba's thinlens has no principal point offset (it refuses the property)
                camera["shift"] = principal_point_shift(sensor)
            if t == "thinlens":
                if "aperture_radius" not in sensor.props:
                    raise ImportRefused(f"{sensor.label()}: a thinlens needs aperture_radius (Mitsuba has no default)")
                radius = sensor.number("aperture_radius", 0.0)
                focus = sensor.number("focus_distance", 0.0)
                if radius < 0.0:
                    raise ImportRefused(f"{sensor.label()}: aperture_radius {radius:g} must be >= 0")
                if not focus > 0.0:
                    raise ImportRefused(f"{sensor.label()}: a thinlens needs focus_distance > 0")
                camera.update(type="thin_lens", aperture_radius=radius, focus_distance=focus)
            return camera, film, sampler
        if t == "orthographic":
            # Mitsuba's orthographic film is [-1, 1] wide along x, scaled by to_world (clfarm's `scale`).
            sx, sy = (float(np.linalg.norm(m[:3, i])) for i in (0, 1))
            if abs(sx - sy) > 1e-6 * max(sx, sy):
                self.ctx.warn(sensor, f"to_world scales x by {sx:g} and y by {sy:g}: the film keeps x's width, y follows from the aspect")
            return {**base, "type": "orthographic", "scale": sx}, film, sampler
        raise ImportRefused(f"{sensor.label()}: the sensor plugin '{t}' is not supported (perspective, thinlens, orthographic)")

    def _film(self, obj: Obj | None) -> dict:
        if obj is None:
            return {"width": 768, "height": 576, "filter": rfilter(None, self.ctx)}
        if obj.type != "hdrfilm":
            self.ctx.warn(obj, f"the '{obj.type}' film rendered as hdrfilm")
        width, height = int(obj.number("width", 768)), int(obj.number("height", 576))
        if width < 1 or height < 1:
            raise ImportRefused(f"{obj.label()}: width and height must be >= 1")
        film: dict = {"width": width, "height": height, "filter": rfilter(obj.child("rfilter"), self.ctx)}
        if any(k in obj.props for k in ("crop_width", "crop_height", "crop_offset_x", "crop_offset_y")):
            x0, y0 = int(obj.number("crop_offset_x", 0)), int(obj.number("crop_offset_y", 0))
            cw, ch = int(obj.number("crop_width", width)), int(obj.number("crop_height", height))
            film["crop"] = {"x0": x0, "y0": y0, "x1": x0 + cw, "y1": y0 + ch}
        if obj.get("component_format", "float32", ("string",)) == "float16":
            film["half"] = True
        return film


def _digest(to_world: np.ndarray) -> str:
    """A short name for a to_world (the copies of a mesh smoothed under it: `mitsuba_normals.smoothing_depends_on`)."""
    return hashlib.sha256(np.ascontiguousarray(to_world, np.float64).tobytes()).hexdigest()[:12]


def principal_point_shift(sensor: Obj) -> list[float]:
    """clfarm's ``camera.shift`` of Mitsuba's ``principal_point_offset_x`` / ``_y``: Mitsuba's (ox, oy) moves the
    view right and down by those fractions of the whole film's width and height (x right, y down), so a point's pixel
    moves by (-ox W, -oy H), a crop window's too (checked with Mitsuba 3.9 on a small emitter, 64x48 and a 32x32
    crop of it); clfarm's shift is (ox, -oy) (+y up)."""
    ox, oy = sensor.number("principal_point_offset_x", 0.0), sensor.number("principal_point_offset_y", 0.0)
    if not all(math.isfinite(v) and abs(v) <= 4.0 for v in (ox, oy)):
        raise ImportRefused(f"{sensor.label()}: principal_point_offset ({ox:g}, {oy:g}) must lie within [-4, 4] (of the film)")
    return [ox, -oy]


def focal_length_fov(sensor: Obj) -> float:
    """Mitsuba's diagonal fov of a ``focal_length`` such as ``"50mm"``: 2·atan(d / 2f), d = 43.27 mm (36×24 mm film)."""
    text = str(sensor.get("focal_length", "50mm", ("string", "float")))
    try:
        f = float(text[:-2] if text.endswith("mm") else text)
    except ValueError:
        raise ImportRefused(f"{sensor.label()}: focal_length '{text}' is not a length like 50mm") from None
    if not f > 0:
        raise ImportRefused(f"{sensor.label()}: focal_length must be > 0")
    return math.degrees(2.0 * math.atan(math.hypot(36.0, 24.0) / (2.0 * f)))


def vertical_fov(fov: float, axis: str, width: int, height: int, sensor: Obj) -> float:
    """clfarm's vertical field of view (degrees) of Mitsuba's ``fov`` along ``fov_axis``."""
    if not 0.0 < fov < 180.0:
        raise ImportRefused(f"{sensor.label()}: fov {fov:g} must lie in (0, 180)")
    if axis == "smaller":
        axis = "x" if width <= height else "y"
    elif axis == "larger":
        axis = "x" if width >= height else "y"
    t = math.tan(math.radians(fov) / 2.0)
    if axis == "y":
        return fov
    if axis == "x":
        return math.degrees(2.0 * math.atan(t * height / width))
    if axis == "diagonal":
        return math.degrees(2.0 * math.atan(t * height / math.hypot(width, height)))
    raise ImportRefused(f"{sensor.label()}: fov_axis '{axis}' is not x, y, diagonal, smaller or larger")


def _bitmap_textured(material, materials: dict, kinds: tuple[str, ...] = ("image",)) -> bool:
    """Whether the material has a texture of one of these kinds, on either face (by default an image: a checkerboard
    reads Mitsuba's (u, v) as clfarm does on every shape but the sphere)."""
    m = _surface_of(material, materials)
    whole = materials.get(material, {}) if isinstance(material, str) else material
    faces = [m, whole["back"]] if whole.get("type") == "two_sided" and "back" in whole else [m]  # a back face's too
    return any(isinstance(f.get(k), dict) and f[k].get("type") in kinds for f in faces for k in IMAGE_FIELDS)


IMAGE_FIELDS = ("reflectance", "kd", "diffuse_reflectance", "normal_map", "opacity", "roughness_texture")


def _anisotropic(material, materials: dict) -> bool:
    """Whether the material's roughness is anisotropic (its tangent follows the surface's (u, v)), on either face of a
    two_sided with a back (bench/scene_fuzz.py round 8, 8181: a flipped cube's anisotropic back face, seen from
    outside, rendered on clfarm's box: blocks 14.8× the noise)."""
    m = materials.get(material, {}) if isinstance(material, str) else material
    back = m.get("back") if m.get("type") == "two_sided" else None
    return "alpha_u" in _surface_of(material, materials) or (isinstance(back, dict) and "alpha_u" in back)


# Mitsuba 3.9.1's `cube` mesh (mi.traverse of the plugin): per face (its outward normal) its four corners, whose
# (u, v) are (0, 1), (1, 1), (1, 0), (0, 0), and the triangles (0, 1, 2), (3, 0, 2) of them
MITSUBA_CUBE_FACES = (
    ((0, -1, 0), ((1, -1, -1), (1, -1, 1), (-1, -1, 1), (-1, -1, -1))),
    ((0, 1, 0), ((1, 1, -1), (-1, 1, -1), (-1, 1, 1), (1, 1, 1))),
    ((1, 0, 0), ((1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1))),
    ((0, 0, 1), ((1, -1, 1), (1, 1, 1), (-1, 1, 1), (-1, -1, 1))),
    ((-1, 0, 0), ((-1, -1, 1), (-1, 1, 1), (-1, 1, -1), (-1, -1, -1))),
    ((0, 0, -1), ((1, 1, -1), (1, -1, -1), (-1, -1, -1), (-1, 1, -1))),
)


def mitsuba_cube_mesh(turn_v: bool) -> dict:
    """Mitsuba's cube as clfarm mesh fields (vertices, indices, normals, uvs); turn_v: the uvs (u, 1 − v), for a bitmap."""
    corner_uvs = [[0, 1], [1, 1], [1, 0], [0, 0]]
    vertices: list[list[int]] = []
    normals: list[list[int]] = []
    uvs: list[list[int]] = []
    indices: list[list[int]] = []
    for n, corners in MITSUBA_CUBE_FACES:
        base = len(vertices)
        vertices += [list(c) for c in corners]
        normals += [list(n)] * 4
        uvs += [[u, 1 - v] if turn_v else [u, v] for u, v in corner_uvs]
        indices += [[base, base + 1, base + 2], [base + 3, base, base + 2]]
    return {"vertices": vertices, "indices": indices, "normals": normals, "uvs": uvs}


# Properties the importer leaves unread on purpose: they change no pixel of the image clfarm writes (the sampler's
# jitter and the film's output format, banner and border handling are Mitsuba's noise and file choices).
HARMLESS = {
    "sampler": {"jitter", "scramble_seed"},
    "film": {"pixel_format", "file_format", "banner", "sample_border", "compensate", "high_quality_edges"},
    "bsdf": {"sample_visible"},
}


def unread_properties(objects: list[Obj], ctx) -> None:
    """A warning for each property of each plugin (nested ones too, each object once) that the importer never read:
    Mitsuba refuses a property it does not know, and uses one it knows; either way clfarm's image drops it, and the
    warning names the plugin and the field (bench/scene_fuzz.py round 6: principal_point_offset_x was dropped silently)."""
    seen: set[int] = set()
    referenced = {id(child) for obj in _all_objects(objects) for _, child in obj.children}
    for obj in objects:
        if obj.tag == "texture" and id(obj) not in referenced:
            # a top-level texture no <ref> names: nothing reads it, in Mitsuba either; one note, not one per property
            # (bench/scene_fuzz.py round 9 warned "'color0' is not read ... the image is rendered without it")
            seen.add(id(obj))
            ctx.warn(obj, "no <ref> names this texture: unused (Mitsuba ignores it too)")
    todo = list(objects)
    while todo:
        obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        todo.extend(child for _, child in obj.children)
        for name in obj.props:
            if name not in obj.used and name not in HARMLESS.get(obj.tag, ()):
                ctx.warn(obj, f"'{name}' is not read by the importer: dropped (the image is rendered without it)")


def _all_objects(objects: list[Obj]) -> list[Obj]:
    """Every object of the scene's tree (the top-level ones and all they hold, each once)."""
    out: dict[int, Obj] = {}
    todo = list(objects)
    while todo:
        obj = todo.pop()
        if id(obj) not in out:
            out[id(obj)] = obj
            todo.extend(child for _, child in obj.children)
    return list(out.values())


def _surface_of(material, materials: dict) -> dict:
    m = materials.get(material, {}) if isinstance(material, str) else material
    return m.get("bsdf", m) if m.get("type") == "two_sided" else m


def _has_normals(data: bytes, fmt: str) -> bool:
    """Whether an OBJ has ``vn`` lines, a PLY header vertex normals (nx)."""
    if fmt == "obj":
        return b"\nvn " in data or data.startswith(b"vn ")
    header = data[: data.find(b"end_header")] if b"end_header" in data else data[:4096]
    return b" nx" in header


def _apply(m: np.ndarray, points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p @ m[:3, :3].T + m[:3, 3]


def import_mitsuba(data: bytes, label: str, source: Source, limits: Limits, options: Options, key: str | None = None) -> ImportResult:
    """Convert a Mitsuba 3 XML scene's bytes; refusals name the element, its file and line, and the plugin."""
    root = read_scene(data, label, source, options.defines, key)
    return _MitsubaImport(source, limits, options, label).run(root)
