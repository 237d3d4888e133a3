"""A Wavefront OBJ with its MTL materials → a clfarm scene (``clfarm import model.obj``; REST format ``obj``).

The geometry is `service.scene.meshfile.load_obj_parts`' (the mesh reader's triangles, split by
``usemtl``): each material's faces become one mesh shape, written as a binary PLY beside the scene
(``obj-meshes/NAME.ply``: positions, normals and uvs exactly as read). The ``mtllib`` files are read
through the import's source (confined to the OBJ's folder; a name with spaces is one name when a file
of that name exists, else the names it lists); their materials map by `mtl.map_mtl`. A material the
MTL files do not define, a missing MTL file or a missing texture: warnings, and clfarm's default diffuse
(0.8, the MTL default ``Kd``) or the untextured material. The file holds no camera and no light: a
camera that frames the scene and a white environment are added, with warnings, as for glTF.
"""

from __future__ import annotations

import posixpath

from ..scene import Limits
from ..scene.meshfile import MeshFileError, load_obj_parts
from .errors import ImportRefused
from .mitsuba_uv import ply_bytes
from .mtl import MapSpec, MtlMaterial, map_mtl, parse_mtl
from .result import DEFAULT_FILM, Bounds, FileEntry, ImportResult, Options, apply_options, ensure_light, framing_camera
from .sources import Source, confine

IMAGE_EXTENSIONS = ("png", "jpg", "jpeg", "tif", "tiff", "exr")
DEFAULT_MATERIAL = {"type": "diffuse", "reflectance": [0.8, 0.8, 0.8]}


class _ObjImport:
    def __init__(self, data: bytes, label: str, source: Source, limits: Limits, options: Options):
        self.data, self.label, self.source, self.limits, self.options = data, label, source, limits, options
        self.warnings: list[str] = []
        self.files: dict[str, FileEntry] = {}

    def run(self) -> ImportResult:
        try:
            parts = load_obj_parts(self.data, self.limits.max_coordinate, self.limits.max_triangles)
        except MeshFileError as e:
            raise ImportRefused(f"{self.label}: {e}") from None
        self.warnings += [f"{self.label}: {w}" for w in parts.warnings]
        library = self._libraries(parts.mtllibs)
        materials: dict[str, dict] = {}
        shapes, bounds = [], Bounds()
        taken: set[str] = set()
        for name, mesh in parts.parts:
            key = name if name is not None else "default"
            shape: dict = {"type": "mesh", "format": "ply"}
            if name is None or name not in library:
                if name is not None:
                    self.warnings.append(f"{self.label}: usemtl {name!r}: no such material in the MTL files; a diffuse 0.8 used")
                materials.setdefault("default", dict(DEFAULT_MATERIAL))
                shape["material"] = "default"
            else:
                mapped = map_mtl(library[name], f"{self.label}: material {name!r}", self._texture)
                self.warnings += mapped.warnings
                materials[name] = mapped.material
                shape["material"] = name
                if mapped.emission is not None:
                    shape["emission"] = mapped.emission
                    shape["emission_two_sided"] = True  # (MTL has no sides; Cycles emits Blender's Ke from both)
                    if mapped.emission_texture is not None:
                        shape["emission_texture"] = mapped.emission_texture
            if mesh.colors is not None:  # (written into the PLY as linear floats)
                shape["vertex_colors"] = True
            file = _unique(f"obj-meshes/{_safe(key)}.ply", taken)
            self.files[file] = FileEntry(data=ply_bytes(mesh))
            shape["file"] = file
            shape["name"] = key
            bounds.add(mesh.vertices)
            shapes.append(shape)
        scene: dict = {"name": posixpath.splitext(self.label)[0], "materials": materials, "shapes": shapes, "lights": []}
        width, height = self.options.resolution or DEFAULT_FILM
        scene["camera"], scene["film"] = framing_camera(bounds, width, height), {"width": width, "height": height}
        self.warnings.append(f"{self.label} has no camera (OBJ holds none): added one that frames the whole scene")
        scene["integrator"] = {"type": "path", "spp": 64, "max_depth": 8}
        ensure_light(scene, self.warnings, self.label)
        apply_options(scene, self.options, self.warnings)
        return ImportResult(scene=scene, files=self.files, warnings=self.warnings)

    def _libraries(self, mtllibs: list[str]) -> dict[str, MtlMaterial]:
        """The materials of every ``mtllib`` file (later definitions replace earlier ones)."""
        out: dict[str, MtlMaterial] = {}
        for text in mtllibs:
            names = [text] if self._exists(text) else text.split()
            for name in names:
                uri = name.replace("\\", "/")
                if not self._exists(uri):
                    self.warnings.append(f"{self.label}: mtllib {name!r} not found: its materials are a diffuse 0.8")
                    continue
                data = self.source.read(uri, f"{self.label} mtllib")
                out.update(parse_mtl(data.decode("utf-8", "replace")))
        return out

    def _exists(self, uri: str) -> bool:
        try:
            return self.source.exists(uri.replace("\\", "/"), f"{self.label} mtllib")
        except ImportRefused:
            return False

    def _texture(self, spec: MapSpec, where: str, colour: bool) -> dict | None:
        """An image texture for a map statement, or None (a warning) where the file is missing or not an image."""
        uri = spec.file
        if not uri:
            self.warnings.append(f"{where} (line {spec.line}): no file name")
            return None
        ext = posixpath.splitext(uri)[1].lower().lstrip(".")
        if ext not in IMAGE_EXTENSIONS:
            self.warnings.append(f"{where} (line {spec.line}): '{uri}' is not a PNG, JPEG, TIFF or EXR image; dropped")
            return None
        try:
            name = confine(uri, where)
            if not self.source.exists(uri, where):
                self.warnings.append(f"{where} (line {spec.line}): '{uri}' not found; dropped")
                return None
        except ImportRefused as e:
            self.warnings.append(f"{e}; dropped")
            return None
        self.files[name] = FileEntry(source_uri=uri)
        tex: dict = {"type": "image", "file": name, "colorspace": "srgb" if colour else "linear"}
        if ext == "exr":
            tex["colorspace"] = "linear"
        o = spec.options
        scale = _numbers(o.get("-s"))
        offset = _numbers(o.get("-o"))
        if scale:
            su, sv = (scale + scale[-1:])[:2]
            if su > 0 and sv > 0:
                tex["scale"] = [su, sv]
        if offset:
            tex["offset"] = (offset + [0.0])[:2]
        if (o.get("-clamp") or ["off"])[0].lower() == "on":
            tex["wrap"] = "clamp"
        dropped = sorted(set(o) - {"-s", "-o", "-clamp", "-bm", "-type"})
        if dropped:
            self.warnings.append(f"{where} (line {spec.line}): options {' '.join(dropped)} ignored")
        return tex


def _numbers(words: list[str] | None) -> list[float]:
    out = []
    for w in words or []:
        try:
            out.append(float(w))
        except ValueError:
            break
    return out


def _safe(name: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip(".")
    return keep[:80] or "material"


def _unique(name: str, taken: set[str]) -> str:
    stem, ext = posixpath.splitext(name)
    out, k = name, 1
    while out in taken:
        k += 1
        out = f"{stem}-{k}{ext}"
    taken.add(out)
    return out


def import_obj(data: bytes, label: str, source: Source, limits: Limits, options: Options) -> ImportResult:
    return _ObjImport(data, label, source, limits, options).run()
