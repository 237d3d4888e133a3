"""The Scene: the one document a job is made of.

A scene is JSON (see ``examples/``). `Scene.model_validate(data, context={"limits": limits})`
checks it completely: the schema, finite numbers, index ranges, material
references and the size limits; `validate_scene` does the same and raises
`SceneError` whose messages name the wrong field, e.g.
``shapes[3].material.ior: must be > 1``.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from pydantic import Field, ValidationError, ValidationInfo, model_validator

from .animation import Animation
from .bdpt_support import BDPT_REFUSED_MATERIALS, bdpt_problems
from .camera import Camera
from .errors import SceneError, format_validation_error
from .film import Film
from .integrator import Integrator, PathIntegrator
from .json_limits import count_problems, depth_message, json_depth_problem
from .lights import DirectionalLight, EnvironmentLight, Light, PointLight, SpotLight
from .limits import DEFAULT_LIMITS, Limits, limits_of
from .materials import MAP_FIELDS, NEW_TYPES, Diffuse, Material, material_textures
from .shapes import TESSELLATED, Mesh, Shape, Sphere, Terrain, View
from .textures import ImageTexture, Texture
from .timeline import check_animation
from .types import ContractModel
from .volume import Volume

DEFAULT_MATERIAL = "default"
KNOWN_SHOWN = 20  # material names an unknown-material error lists


class Scene(ContractModel):
    name: str = Field(
        default="untitled", max_length=200, description="a label for people: the job's `name` and the EXR's `clfarm:scene_name`"
    )
    camera: Camera = Field(
        description="the camera: its position, where it looks, and its projection (perspective, thin_lens or orthographic)"
    )
    film: Film = Field(description="the image: its size in pixels, its tiles, the reconstruction filter, a crop, the EXR precision")
    integrator: Integrator = Field(
        default_factory=PathIntegrator,
        description="how the image is computed: `path` (path tracing), `photon` (photon mapping), "
        "`bdpt` (bidirectional path tracing) or `volume` (the density grid)",
    )
    materials: dict[str, Material] = Field(
        default_factory=dict,
        description="named materials that shapes refer to by name; `default`, unless defined here, is a diffuse of reflectance 0.5",
    )
    shapes: list[Shape] = Field(default_factory=list, description="the geometry; a shape with `emission` is also an area light")
    lights: list[Light] = Field(
        default_factory=list,
        description="lights that are not shapes: point, spot and directional lights and at most one environment light",
    )
    volume: Volume | None = Field(default=None, description="a density grid (drawn by the volume integrator)")
    animation: Animation | None = Field(
        default=None,
        description="a frame range and keyframe tracks (docs/animation.md); none: a still, the same at every frame",
    )

    @model_validator(mode="after")
    def _cross_checks(self, info: ValidationInfo) -> Scene:
        limits = limits_of(info)
        errors: list[tuple[tuple, str]] = []
        for i, shape in enumerate(self.shapes):
            if isinstance(shape.material, str):
                if shape.material not in self.materials and shape.material != DEFAULT_MATERIAL:
                    names = sorted(self.materials)  # a few: the message is not the whole dictionary
                    known = ", ".join(names[:KNOWN_SHOWN]) + (f", ... ({len(names)} in all)" if len(names) > KNOWN_SHOWN else "")
                    known = known or "none defined"
                    errors.append(((f"shapes[{i}].material",), f"unknown material '{shape.material}' (known: {known})"))
        if len(self.materials) > limits.max_materials:
            errors.append((("materials",), f"{len(self.materials)} materials exceed the limit max_materials={limits.max_materials}"))
        if len(self.shapes) > limits.max_shapes:
            errors.append((("shapes",), f"{len(self.shapes)} shapes exceed the limit max_shapes={limits.max_shapes}"))
        n_spheres = sum(isinstance(s, Sphere) for s in self.shapes)
        if n_spheres > limits.max_spheres:
            errors.append((("shapes",), f"{n_spheres} spheres exceed the limit max_spheres={limits.max_spheres}"))
        for i, shape in enumerate(self.shapes):
            if isinstance(shape, TESSELLATED):  # before any geometry: the count from the inputs
                n = shape.triangle_count(self.view())
                if n > limits.max_triangles:
                    field = "points" if shape.type == "terrain" else "tolerance"
                    errors.append(
                        ((f"shapes[{i}].{field}",), f"makes {n} triangles, beyond the limit max_triangles={limits.max_triangles}")
                    )
        n_tris = self.inline_triangle_count()
        if n_tris > limits.max_triangles:
            errors.append((("shapes",), f"{n_tris} triangles exceed the limit max_triangles={limits.max_triangles}"))
        n_env = sum(isinstance(light, EnvironmentLight) for light in self.lights)
        if n_env > 1:
            errors.append((("lights",), "at most one environment light"))
        if len(self.lights) > limits.max_lights:
            errors.append((("lights",), f"{len(self.lights)} lights exceed the limit max_lights={limits.max_lights}"))
        if self.integrator.type == "volume" and self.volume is None:
            errors.append((("volume",), "is required with integrator.type volume"))
        if self.volume is not None and self.integrator.type != "volume":
            errors.append((("volume",), f"the {self.integrator.type} integrator does not draw volumes; set integrator.type to volume"))
        errors += self._disk_problems()
        errors += unsupported_lights(self)
        errors += bdpt_problems(self)
        errors += self._unsupported_materials()
        if not self.shapes and not self.lights and self.volume is None:
            errors.append(((), "the scene has no shapes and no lights"))
        if errors:
            raise SceneError([f"{loc[0]}: {msg}" if loc else msg for loc, msg in errors])
        return self

    @model_validator(mode="after")
    def _task_count(self, info: ValidationInfo) -> Scene:
        # Before the animation's checks (they evaluate every frame): a job is frames × tiles tasks, each ~730 bytes of
        # Redis once done, so a 8192² film of 4-px tiles (4.2M tasks) or 10000 frames of 1000 tiles is refused.
        limits = limits_of(info)
        x0, y0, x1, y1 = self.film.window()
        size = self.film.tile_size
        tiles = -(-(x1 - x0) // size) * -(-(y1 - y0) // size)
        frames = self.animation.frame_count() if self.animation is not None else 1
        if tiles * frames > limits.max_tasks:
            raise SceneError(
                [
                    f"film.tile_size: {tiles} tiles of {size} px a frame × {frames} frame(s) = {tiles * frames} tasks exceed "
                    f"the limit max_tasks={limits.max_tasks} (larger tiles, or fewer frames a job)"
                ]
            )
        integ = self.integrator
        if integ.type == "photon":  # and each frame's photon tasks (passes × photon_tasks: service/protocol/photons.py)
            photon = integ.passes * integ.photon_tasks
            if (tiles + photon) * frames > limits.max_tasks:
                raise SceneError(
                    [
                        f"integrator.photon_tasks: {frames} frame(s) × ({tiles} tiles + {integ.passes} passes × {integ.photon_tasks} "
                        f"photon tasks) = {(tiles + photon) * frames} tasks exceed the limit max_tasks={limits.max_tasks} "
                        "(fewer photon tasks or passes, or fewer frames a job)"
                    ]
                )
        return self

    @model_validator(mode="after")
    def _animation_checks(self, info: ValidationInfo) -> Scene:
        # Runs after the cross-checks: the tracks' targets are resolved against a scene that is otherwise valid.
        problems = check_animation(self, limits_of(info))
        if problems:
            raise SceneError(problems)
        return self

    def _disk_problems(self) -> list[tuple[tuple, str]]:
        """A disk's hit has no tangent frame and the geometry core's cut-outs read triangle (u, v)s: a disk's material
        takes no normal map or opacity (yet)."""
        out: list[tuple[tuple, str]] = []
        for i, s in enumerate(self.shapes):
            if s.type != "disk":
                continue
            m = self.material_of(i)
            faces = [getattr(m, "bsdf", m), getattr(m, "back", None)]  # a two_sided wrapper's materials
            for name in ("normal_map", "opacity"):
                if any(getattr(f, name, None) is not None for f in faces) or getattr(m, name, None) is not None:
                    out.append(((f"shapes[{i}].material",), f"a disk's material takes no {name} (yet)"))
        return out

    def _unsupported_materials(self) -> list[tuple[tuple, str]]:
        """The photon mapper and the volume compositor shade the five classic materials only:
        a microfacet-era material (materials.NEW_TYPES) in their scene is refused, by its field;
        bdpt refuses the ones that transmit without being delta (bdpt_support)."""
        if self.integrator.type == "path":
            return []
        refused = BDPT_REFUSED_MATERIALS if self.integrator.type == "bdpt" else NEW_TYPES
        where = [(f"materials.{name}", m) for name, m in self.materials.items()]
        where += [(f"shapes[{i}].material", s.material) for i, s in enumerate(self.shapes) if not isinstance(s.material, str)]
        out = [
            ((loc,), f"integrator.type {self.integrator.type}: {m.type} is not supported (use integrator.type path)")
            for loc, m in where
            if m.type in refused
        ]
        # a two_sided wrapper (refused whole where NEW_TYPES are) of a type bdpt refuses: named by its bsdf
        out += [
            ((f"{loc}.{face}",), f"integrator.type {self.integrator.type}: {inner.type} is not supported (use integrator.type path)")
            for loc, m in where
            if m.type == "two_sided" and m.type not in refused
            for face, inner in (("bsdf", m.bsdf), ("back", m.back))
            if inner is not None and inner.type in refused
        ]
        out += [
            (
                (f"shapes[{i}].emission_texture",),
                f"integrator.type {self.integrator.type}: emission_texture is not supported (use integrator.type path)",
            )
            for i, s in enumerate(self.shapes)
            if s.emission_texture is not None
        ]
        # the surface maps but opacity (which the geometry core applies to every ray) need the path tracer's shading
        for loc, m in where:
            if m.type in NEW_TYPES:
                continue
            for name in MAP_FIELDS:
                if name != "opacity" and getattr(m, name, None) is not None:
                    out.append(
                        ((f"{loc}.{name}",), f"integrator.type {self.integrator.type}: {name} is not supported (use integrator.type path)")
                    )
        return out

    # -- derived facts -------------------------------------------------------------
    def material_of(self, shape_index: int):
        m = self.shapes[shape_index].material
        if isinstance(m, str):
            return self.materials.get(m, Diffuse())
        return m

    def view(self) -> View:
        """The camera and film facts a pixel tolerance needs."""
        return View(self.camera.eye, *self.camera.pixel_span(self.film.width, self.film.height))

    def inline_triangle_count(self) -> int:
        """Triangles known from the scene alone: inline meshes (after subdivision), the fixed shapes and what
        the smooth shapes and terrains will be cut into (mesh files and assets are counted once read)."""
        n = 0
        view = self.view()
        for s in self.shapes:
            if isinstance(s, Mesh):
                n += s.triangle_count() or 0
            elif isinstance(s, TESSELLATED):
                n += s.triangle_count(view)
            elif s.type in ("rectangle", "quad", "disk"):  # a disk: its bounding square's two (worker/bvh/disks.py)
                n += 2
            elif s.type == "box":
                n += 12
        return n

    def environment(self) -> EnvironmentLight | None:
        for light in self.lights:
            if isinstance(light, EnvironmentLight):
                return light
        return None

    def point_lights(self) -> list[PointLight]:
        return [light for light in self.lights if isinstance(light, PointLight)]

    def spot_lights(self) -> list[SpotLight]:
        return [light for light in self.lights if isinstance(light, SpotLight)]

    def directional_lights(self) -> list[DirectionalLight]:
        return [light for light in self.lights if isinstance(light, DirectionalLight)]

    def environment_images(self) -> list[tuple[str, tuple, EnvironmentLight]]:
        """(path in the scene, key path in its JSON, light) of the environment light with an image."""
        return [(f"lights[{i}]", ("lights", i), x) for i, x in enumerate(self.lights) if isinstance(x, EnvironmentLight) and x.has_image]

    def asset_refs(self) -> list[tuple[str, str]]:
        """(path in the scene, sha256) of every asset the scene references (meshes, terrain points, the volume, textures)."""
        refs = [(f"shapes[{i}].asset", s.asset) for i, s in enumerate(self.shapes) if isinstance(s, (Mesh, Terrain)) and s.asset]
        if self.volume is not None and self.volume.asset:
            refs.append(("volume.asset", self.volume.asset))
        refs += [(f"{where}.asset", t.asset) for where, _, t in self.textures() if isinstance(t, ImageTexture) and t.asset]
        refs += [(f"{where}.asset", x.asset) for where, _, x in self.environment_images() if x.asset]
        return refs

    def textures(self) -> list[tuple[str, tuple, Texture]]:
        """(path in the scene, key path in its JSON, texture) of every texture: named
        materials' first, then inline ones of shapes, in order."""
        out: list[tuple[str, tuple, Texture]] = []
        for name, m in self.materials.items():
            for key, t in material_textures(m):
                out.append((".".join(("materials", name, *key)), ("materials", name, *key), t))
        for i, s in enumerate(self.shapes):
            if not isinstance(s.material, str):
                for key, t in material_textures(s.material):
                    out.append((".".join((f"shapes[{i}].material", *key)), ("shapes", i, "material", *key), t))
        for i, s in enumerate(self.shapes):
            if s.emission_texture is not None:
                out.append((f"shapes[{i}].emission_texture", ("shapes", i, "emission_texture"), s.emission_texture))
        return out

    def texture_file_refs(self) -> list[tuple[str, tuple, str]]:
        """(path in the scene, key path in its JSON, file) of every image texture named by file, and of the
        environment map's image (its `format` beside `file` as a texture's)."""
        out = [(w, k, t.file) for w, k, t in self.textures() if isinstance(t, ImageTexture) and t.file]
        return out + [(w, k, x.file) for w, k, x in self.environment_images() if x.file]

    def file_refs(self) -> list[tuple[int, str]]:
        """(shape index, path) of every mesh and terrain's points the scene names by file (the volume's:
        `volume_file_ref`)."""
        return [(i, s.file) for i, s in enumerate(self.shapes) if isinstance(s, (Mesh, Terrain)) and s.file]

    def volume_file_ref(self) -> str | None:
        """The path of the volume's grid file, if the volume names one."""
        return self.volume.file if self.volume is not None else None

    def canonical_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))

    def sha256(self) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()


# What each integrator does not draw: (light type, what the message calls it) per integrator.
_UNSUPPORTED_LIGHTS = {
    "volume": ((SpotLight, "spot lights"), (DirectionalLight, "directional lights")),
}
_ENVMAP_INTEGRATORS = ("path",)  # the integrators that look an environment image up


def unsupported_lights(scene: Scene) -> list[tuple[tuple, str]]:
    """The lights the scene's integrator cannot draw, each named with the integrator (every
    camera type is drawn by every integrator: kernels/camera/camera.cl)."""
    kind = scene.integrator.type
    out = []
    for i, light in enumerate(scene.lights):
        for cls, what in _UNSUPPORTED_LIGHTS.get(kind, ()):
            if isinstance(light, cls):
                out.append(((f"lights[{i}]",), f"integrator.type {kind}: {what} are not supported"))
        if isinstance(light, EnvironmentLight) and light.has_image and kind not in _ENVMAP_INTEGRATORS:
            out.append(((f"lights[{i}]",), f"integrator.type {kind}: environment map lights are not supported"))
    return out


def validate_scene(data: Any, limits: Limits = DEFAULT_LIMITS) -> Scene:
    """Parse and check a scene; raise `SceneError` whose messages name the wrong field.

    ``data`` is the JSON text (str or UTF-8 bytes) or the document ``json.loads``
    made of it. The nesting depth and the counts the limits bound are checked on
    the plain document first (`json_limits`), so an oversized scene is refused
    before any model is built; then the models validate it in pydantic's strict
    JSON mode (no "16" for 16, no true for 1).
    """
    if isinstance(data, (bytes, bytearray)):
        try:
            data = bytes(data).decode("utf-8")
        except UnicodeDecodeError as e:
            raise SceneError([f"scene is not UTF-8 text (byte {e.start}: {e.reason})"]) from None
    if isinstance(data, str):
        text = data
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise SceneError([f"scene is not valid JSON: {e.msg} at line {e.lineno} column {e.colno}"]) from None
        except RecursionError:
            raise SceneError([depth_message(limits.max_json_depth)]) from None
        except ValueError as e:  # an integer of more than 4300 digits (Python's int_max_str_digits): was a 500
            raise SceneError([f"scene is not valid JSON: {e}"]) from None
    else:
        try:
            text = json.dumps(data)
        except RecursionError:
            raise SceneError([depth_message(limits.max_json_depth)]) from None
        except (TypeError, ValueError) as e:
            raise SceneError([f"scene is not a JSON document: {e}"]) from None
    problem = json_depth_problem(text, limits.max_json_depth)
    if problem is not None:
        raise SceneError([problem])
    if not isinstance(data, dict):
        raise SceneError([f"input should be a valid dictionary (a JSON object, not {type(data).__name__})"])
    too_many = count_problems(data, limits)
    if too_many:
        raise SceneError(too_many)
    try:
        return Scene.model_validate_json(text, strict=True, context={"limits": limits})
    except ValidationError as e:
        raise SceneError(format_validation_error(e, data)) from None
