"""glTF 2.0 (``.gltf`` with its files, or ``.glb``) → a clfarm scene.

`parse` cuts a GLB's chunks and reads the JSON with `json.loads`; everything after
works on the parsed JSON document. In order:

1. ``asset.version`` must be 2.x; every name in ``extensionsRequired`` must be
   one of `SUPPORTED_EXTENSIONS` (others are refused, named).
2. The scene's node tree is walked (the ``scene``, else the first): indices
   checked, a node with two parents or a cycle refused, depth bounded. Local
   matrices are T·R·S or the column-major ``matrix`` (both on one node: refused).
3. Every accessor a drawn primitive uses is checked against its buffer view
   and buffer and the counts against the limits (``max_triangles`` over all
   instances, ``max_inline_vertices`` per primitive, ``max_shapes``) —
   `gltf_checks` — before any buffer is read or any accessor decoded; its
   component type against what glTF allows the attribute (KHR_mesh_quantization's
   integer positions, normals and uvs where the file uses it) — `_attributes`.
4. Each primitive instance becomes an inline ``mesh`` in world space:
   positions, normals (the inverse transpose), uvs (TEXCOORD_0, or TEXCOORD_1
   where the material's first texture samples it: `uv_set`; v flipped to
   clfarm's v-up convention, the material's KHR_texture_transform baked in);
   triangle strips and fans triangulated; a node whose matrix mirrors (negative determinant) has its winding reversed, as glTF says.
   Points and lines are skipped with a warning; COLOR_0 (RGB or RGBA, float or
   normalized unsigned byte / short) becomes the mesh's ``colors``, which multiply
   the base colour as glTF says (its alpha is not used); TANGENT becomes the mesh's ``tangents`` where
   the material has a normal map (glTF's layout is clfarm's). A node that an
   animation moves keeps its vertices in object space, placed by its rest world matrix as the
   shape's ``transform`` (`gltf_animation` makes the track).
5. Materials: `gltf_materials` (the mapping table). Images become files
   beside the scene (a ``.glb``'s or a data: URI's bytes extracted).
6. The camera: ``--camera NAME`` (a camera's or its node's name), else the
   first in the tree; perspective (yfov along y) and orthographic (film
   height 2·ymag) map exactly; none: a camera framing the whole scene.
7. KHR_lights_punctual, photometric → radiometric at 683 lm/W: a point or
   spot light of intensity I cd has radiant intensity ``color·I/683`` W/sr; a
   directional light of E lux is a ``directional`` light of irradiance
   ``color·E/683`` W/m² along the node's −z. A spot keeps its cone edges; its
   falloff's shape differs (warning). ``range`` is dropped (warning). No light
   at all: a white constant environment (warning).
8. Animations: `gltf_animation` (the first animation → the scene's
   ``animation`` tracks; ``--fps``).
"""

from __future__ import annotations

import json
import math
import posixpath
import re
import struct

import numpy as np

from ..scene import Limits
from .errors import ImportRefused
from .gltf_animation import AnimationImport
from .gltf_checks import Layout, accessor_layout, buffer_bytes, data_uri_bytes, decode_accessor, decode_indices, element, integer
from .gltf_extensions import TOLD_PER_ELEMENT, compressed_view, material_extension_names, texture_warning
from .gltf_materials import map_material
from .result import DEFAULT_FILM, Bounds, FileEntry, ImportResult, Options, apply_options, ensure_light, framing_camera
from .sources import Source, confine

SUPPORTED_EXTENSIONS = frozenset(
    {
        "KHR_lights_punctual",
        "KHR_materials_emissive_strength",
        "KHR_materials_ior",
        "KHR_materials_transmission",
        "KHR_mesh_quantization",
        "KHR_texture_transform",
    }
)
LUMENS_PER_WATT = 683.0
MAX_NODE_DEPTH = 128
FLOAT = (5126,)
UNORM = (5126, 5121, 5123)
INDEX = (5121, 5123, 5125)
# KHR_mesh_quantization's attribute component types (gltf-transform's `quantize`, meshoptimizer's gltfpack):
# positions and uvs as (signed) bytes or shorts, normalized or not (the node's scale and offset, or the
# texture transform, undo the quantization); normals and tangents as normalized signed bytes or shorts.
# Without the extension: core glTF's float positions, normals, tangents and float/unorm uvs and colours.
QUANTIZED_POSITION = (5126, 5120, 5121, 5122, 5123)
QUANTIZED_DIRECTION = (5126, 5120, 5122)
QUANTIZED_TEXCOORD = (5126, 5120, 5121, 5122, 5123)
MODES = {0: "points", 1: "lines", 2: "line loop", 3: "line strip", 4: "triangles", 5: "triangle strip", 6: "triangle fan"}
IMAGE_TYPES = {"image/png": "png", "image/jpeg": "jpg"}
WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
"""glTF's sampler wrap modes (REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT) → clfarm's texture ``wrap``."""


# -- parsing -----------------------------------------------------------------------------
def parse(data: bytes, label: str) -> tuple[dict, bytes | None]:
    """(the JSON document, the GLB's BIN chunk or None).

    The JSON is read by `json.loads` alone: pygltflib's decoding into dataclasses took ~2 ms per
    element (a 1 MB .gltf of 10^4 nodes held an API thread 26 s, 10^5 of them minutes), and
    everything after works on the plain document, checking each value where it is read.
    A GLB's chunks are cut here: the JSON chunk, then at most one BIN chunk (others are skipped).
    """
    try:
        if data[:4] == b"glTF":
            text, blob = _glb_chunks(data, label)
        else:
            text, blob = data.decode("utf-8"), None
        doc = json.loads(text)
    except RecursionError:
        raise ImportRefused(f"{label}: the glTF JSON is nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as e:
        raise ImportRefused(f"{label}: not a valid glTF 2.0 file ({type(e).__name__}: {e})") from None
    if not isinstance(doc, dict):
        raise ImportRefused(f"{label}: the glTF JSON is not an object")
    return doc, blob


_GLB_JSON, _GLB_BIN = 0x4E4F534A, 0x004E4942


def _glb_chunks(data: bytes, label: str) -> tuple[str, bytes | None]:
    """The JSON text and the BIN chunk (or None) of a GLB container (glTF 2.0 spec, section 4.4)."""
    if len(data) < 20:
        raise ImportRefused(f"{label}: not a valid glTF 2.0 file (a GLB shorter than its headers)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise ImportRefused(f"{label}: GLB container version {version}; only 2 is glTF 2.0")
    end = min(length, len(data))
    text, blob, at = None, None, 12
    while at + 8 <= end:
        size, kind = struct.unpack_from("<II", data, at)
        body = data[at + 8 : at + 8 + size]
        if len(body) < size:
            raise ImportRefused(f"{label}: not a valid glTF 2.0 file (a GLB chunk of {size} bytes runs past the file's end)")
        if text is None:
            if kind != _GLB_JSON:
                raise ImportRefused(f"{label}: not a valid glTF 2.0 file (the GLB's first chunk is not JSON)")
            text = body.decode("utf-8")
        elif kind == _GLB_BIN and blob is None:
            blob = body
        at += 8 + size
    if text is None:
        raise ImportRefused(f"{label}: not a valid glTF 2.0 file (the GLB has no JSON chunk)")
    return text, blob


def _check_header(doc: dict) -> None:
    version = str((doc.get("asset") or {}).get("version", ""))
    if not version.startswith("2"):
        raise ImportRefused(f"asset.version: '{version}' is not glTF 2.x")
    if not isinstance(doc.get("extensionsRequired") or [], list):
        raise ImportRefused("extensionsRequired: must be a list of extension names")
    for field in ("extensionsUsed", "extensionsRequired"):
        names = doc.get(field) or []
        for i, name in enumerate(names if isinstance(names, list) else []):  # (extensionsUsed not a list: ignored, as optional)
            if not isinstance(name, str):  # (a dict here was "a malformed value (TypeError: unhashable type)", no field named)
                raise ImportRefused(f"{field}[{i}]: must be an extension name (a string), not {type(name).__name__}")
    for i, name in enumerate(doc.get("extensionsRequired") or []):
        if name not in SUPPORTED_EXTENSIONS:
            raise ImportRefused(
                f"extensionsRequired[{i}]: the extension '{name}' is not supported (supported: {', '.join(sorted(SUPPORTED_EXTENSIONS))})"
            )


# -- the node tree -------------------------------------------------------------------------
def _floats(value, n: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ImportRefused(f"{where}: must be {n} numbers")
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ImportRefused(f"{where}: must be finite numbers")
    return arr


def local_matrix(node: dict, where: str) -> np.ndarray:
    """The node's local matrix: its column-major ``matrix``, or T·R·S. Both on one node is invalid glTF
    (the specification: a node has either a matrix or TRS properties) and refused, naming them: which of
    the two an exporter meant cannot be known (they were read as the matrix alone, without a word)."""
    if "matrix" in node:
        trs = [key for key in ("translation", "rotation", "scale") if key in node]
        if trs:
            raise ImportRefused(f"{where}: has both matrix and {'/'.join(trs)} (glTF allows one or the other)")
        return _floats(node["matrix"], 16, f"{where}.matrix").reshape(4, 4).T
    t = _floats(node.get("translation", [0, 0, 0]), 3, f"{where}.translation")
    x, y, z, w = _floats(node.get("rotation", [0, 0, 0, 1]), 4, f"{where}.rotation")
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n < 1e-12:
        raise ImportRefused(f"{where}.rotation: the quaternion is zero")
    x, y, z, w = x / n, y / n, z / n, w / n
    s = _floats(node.get("scale", [1, 1, 1]), 3, f"{where}.scale")
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s
    m[:3, 3] = t
    return m


def drawn_primitives(doc: dict, stop_after: int) -> int:
    """Primitives the drawn scene's nodes instance, counted (up to ``stop_after + 1``) without a matrix
    or a check: `walk_nodes` and `_plan` cost ~0.2 ms a node, so a scene of 2×10^5 instances of one
    mesh (4 MB) took 35 s to reach the ``max_shapes`` refusal; malformed values are left to them."""
    nodes, meshes = doc.get("nodes") or [], doc.get("meshes") or []
    if not isinstance(nodes, list) or not isinstance(meshes, list):
        return 0
    stack, seen, count = [r for r in _roots(doc)[0] if type(r) is int], set(), 0
    while stack and count <= stop_after:
        index = stack.pop()
        if index in seen or not 0 <= index < len(nodes) or not isinstance(nodes[index], dict):
            continue
        seen.add(index)
        node = nodes[index]
        mesh = node.get("mesh")
        if type(mesh) is int and 0 <= mesh < len(meshes) and isinstance(meshes[mesh], dict):
            prims = meshes[mesh].get("primitives")
            count += len(prims) if isinstance(prims, list) else 0
        kids = node.get("children")
        stack += [k for k in kids if type(k) is int] if isinstance(kids, list) else []
    return count


def _roots(doc: dict) -> tuple[list, str]:
    """The drawn scene's root nodes and where they are listed."""
    scenes = doc.get("scenes") or []
    if not scenes:
        roots = list(range(len(doc.get("nodes") or [])))  # no scene: every node is a root (glTF allows it)
        children = {c for n in doc.get("nodes") or [] if isinstance(n, dict) for c in (n.get("children") or [])}
        return [r for r in roots if r not in children], "nodes"
    s = doc.get("scene", 0)
    scene = element(doc, "scenes", s, "scene")
    return scene.get("nodes") or [], f"scenes[{s}].nodes"


def walk_nodes(doc: dict) -> list[tuple[int, np.ndarray]]:
    """(node index, world matrix) of every node of the drawn scene, parents before children."""
    roots, where = _roots(doc)
    out: list[tuple[int, np.ndarray]] = []
    seen: set[int] = set()
    stack = [(r, np.eye(4), f"{where}[{k}]", 0) for k, r in reversed(list(enumerate(roots)))]
    while stack:
        index, parent, ref, depth = stack.pop()
        node = element(doc, "nodes", index, ref)
        if index in seen:
            raise ImportRefused(f"{ref}: node {index} is reached twice (a cycle, or a node with two parents)")
        if depth > MAX_NODE_DEPTH:
            raise ImportRefused(f"nodes[{index}]: the node tree is deeper than {MAX_NODE_DEPTH} levels")
        seen.add(index)
        world = parent @ local_matrix(node, f"nodes[{index}]")
        out.append((index, world))
        kids = node.get("children") or []
        if not isinstance(kids, list):
            raise ImportRefused(f"nodes[{index}].children: must be a list of node indices")
        for k in reversed(range(len(kids))):
            stack.append((kids[k], world, f"nodes[{index}].children[{k}]", depth + 1))
    return out


# -- the importer -----------------------------------------------------------------------------
class _GltfImport:
    def __init__(self, doc: dict, blob: bytes | None, source: Source, limits: Limits, options: Options, label: str):
        self.doc, self.blob, self.source, self.limits, self.options, self.label = doc, blob, source, limits, options, label
        self.warnings: list[str] = []
        self.files: dict[str, FileEntry] = {}
        self.bounds = Bounds()
        self.buffers: dict[int, bytes] = {}
        self.images: dict[int, str] = {}
        self.moving: set[int] = set()  # nodes whose world matrix is animated
        self.quantized = False  # KHR_mesh_quantization used: integer positions, normals, uvs (run sets it)
        self.camera_node: int | None = None
        self.light_nodes: dict[int, int] = {}  # node -> its light's index in the scene's lights

    def run(self) -> ImportResult:
        _check_header(self.doc)
        used = self.doc.get("extensionsUsed") or []
        required = self.doc.get("extensionsRequired") or []
        self.quantized = "KHR_mesh_quantization" in (used if isinstance(used, list) else []) + required
        told = TOLD_PER_ELEMENT | material_extension_names(self.doc)  # (those: named where each is used)
        for i, name in enumerate(used if isinstance(used, list) else []):
            if name not in SUPPORTED_EXTENSIONS and name not in told:
                self.warnings.append(f"extensionsUsed[{i}]: the optional extension '{name}' is not supported; ignored")
        if drawn_primitives(self.doc, self.limits.max_shapes) > self.limits.max_shapes:
            raise ImportRefused(f"nodes: the scene's primitives (all instances) exceed the limit max_shapes={self.limits.max_shapes}")
        nodes = walk_nodes(self.doc)
        parents = parent_map(self.doc, nodes)
        rest = dict(nodes)
        plan = self._plan(nodes)  # every check before any decoding
        animation = AnimationImport(self.doc, self.limits, self.options.fps, self.warnings, lambda lay: decode_accessor(lay, self.buffers))
        animation.check(set(rest))
        used = {b for item in plan for lay in item[3].values() if lay is not None for b in lay.buffers()} | animation.buffers()
        for layout in used - {None}:
            self.buffers[layout] = buffer_bytes(self.doc, layout, self.blob, self.source.read)
        animation.read()
        self.moving = animation.moving(parents)
        # a moving mesh's rest world matrix where a scale of 0 makes it singular: its first key's (the track replaces it)
        self.first_pose = lambda node: animation.world_at(node, parents, animation.t_min, rest)
        materials: dict[str, dict] = {}
        mapped_cache: dict = {}
        shapes = []
        shape_nodes = []
        for node_index, world, where, layouts, prim in plan:
            shape = self._shape(node_index, world, where, layouts, prim, materials, mapped_cache)
            if shape is not None:
                shapes.append(shape)
                shape_nodes.append(node_index)
        scene: dict = {"name": self._name(), "materials": materials, "shapes": shapes, "lights": []}
        camera, film = self._camera(nodes)
        scene["camera"], scene["film"] = camera, film
        scene["lights"] = self._lights(nodes)
        scene["integrator"] = {"type": "path", "spp": 64, "max_depth": 8}
        tracks = [
            animation.transform_track(node, parents, rest, f"shapes[{i}].transform")
            for i, node in enumerate(shape_nodes)
            if node in self.moving
        ]
        if self.camera_node is not None and self.camera_node in self.moving:
            tracks += animation.camera_tracks(self.camera_node, parents, rest)
        for node, i in sorted(self.light_nodes.items()):
            if node in self.moving:
                tracks += animation.light_tracks(node, parents, rest, i, scene["lights"][i]["type"])
        keys = sum(len(t["keys"]) for t in tracks)
        if keys > self.limits.max_animation_keys:
            raise ImportRefused(
                f"animations[0]: its tracks ({len(tracks)}, resampled ones with a key per frame) hold {keys} keys, beyond the limit "
                f"max_animation_keys={self.limits.max_animation_keys} (a lower --fps?)"
            )
        if tracks:
            scene["animation"] = animation.animation_block(tracks)
        ensure_light(scene, self.warnings, self.label)
        apply_options(scene, self.options, self.warnings)
        return ImportResult(scene=scene, files=self.files, warnings=self.warnings)

    def _name(self) -> str:
        scenes = self.doc.get("scenes") or []
        s = self.doc.get("scene", 0)
        if isinstance(s, int) and 0 <= s < len(scenes) and isinstance(scenes[s], dict) and isinstance(scenes[s].get("name"), str):
            return scenes[s]["name"][:200] or self.label
        return self.label[:200]

    # -- checks ------------------------------------------------------------------------------
    def _plan(self, nodes) -> list:
        """(node, world, where, accessor layouts, primitive) of every drawn primitive, all checked."""
        limits = self.limits
        plan, triangles = [], 0
        for node_index, world in nodes:
            node = self.doc["nodes"][node_index]
            if node.get("skin") is not None:
                self.warnings.append(f"nodes[{node_index}].skin: skinning dropped (the bind pose is rendered)")
            if node.get("mesh") is None:
                continue
            mesh_index = node["mesh"]
            mesh = element(self.doc, "meshes", mesh_index, f"nodes[{node_index}].mesh")
            prims = mesh.get("primitives")
            if not isinstance(prims, list) or not prims:
                raise ImportRefused(f"meshes[{mesh_index}].primitives: must be a non-empty list")
            for p, prim in enumerate(prims):
                where = f"meshes[{mesh_index}].primitives[{p}]"
                if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
                    raise ImportRefused(f"{where}.attributes: must be an object")
                mode = prim.get("mode", 4)
                if mode not in MODES:
                    raise ImportRefused(f"{where}.mode: {mode!r} is not a glTF primitive mode")
                if mode < 4:
                    self.warnings.append(f"{where} ({MODES[mode]}): skipped (only triangles are rendered)")
                    continue
                if prim.get("targets"):
                    self.warnings.append(f"{where}.targets: morph targets dropped")
                if "extensions" in prim and "KHR_draco_mesh_compression" in (prim.get("extensions") or {}):
                    raise ImportRefused(f"{where}.extensions.KHR_draco_mesh_compression: Draco compression is not supported")
                attrs = prim["attributes"]
                if "POSITION" not in attrs:
                    raise ImportRefused(f"{where}.attributes.POSITION: a primitive needs positions")
                layouts = self._attributes(attrs, where)
                for name, lay in layouts.items():
                    compressed_view(self.doc, lay.index, f"{where}.attributes.{name}", self.blob is not None)
                nv = layouts["POSITION"].count
                for name, lay in layouts.items():
                    if lay.count != nv:
                        raise ImportRefused(f"{where}.attributes.{name}: {lay.count} elements, but POSITION has {nv}")
                if prim.get("indices") is not None:
                    layouts["indices"] = accessor_layout(
                        self.doc, prim["indices"], f"{where}.indices", ("SCALAR",), INDEX, 3 * limits.max_triangles
                    )
                    compressed_view(self.doc, layouts["indices"].index, f"{where}.indices", self.blob is not None)
                    n = layouts["indices"].count
                else:
                    n = nv
                tris = n // 3 if mode == 4 else max(n - 2, 0)
                if tris == 0:
                    self.warnings.append(f"{where}: no triangles; skipped")
                    continue
                triangles += tris
                if triangles > limits.max_triangles:
                    raise ImportRefused(
                        f"{where}: the scene's triangles (all instances) exceed the limit max_triangles={limits.max_triangles}"
                    )
                plan.append((node_index, world, where, layouts, prim))
                if len(plan) > limits.max_shapes:
                    raise ImportRefused(f"{where}: the scene's primitives (all instances) exceed the limit max_shapes={limits.max_shapes}")
        return plan

    def _attributes(self, attrs: dict, where: str) -> dict[str, Layout]:
        """The layouts of the attributes clfarm reads, each checked against the component types glTF allows
        it (KHR_mesh_quantization's too where the file uses the extension); an integer type that glTF
        requires normalized and the accessor does not say so is refused (a uv of 255 was read as 255)."""
        q = self.quantized
        nv_max = self.limits.max_inline_vertices
        # name: (types, component types, integers must be normalized)
        table = {
            "POSITION": (("VEC3",), QUANTIZED_POSITION if q else FLOAT, False),
            "NORMAL": (("VEC3",), QUANTIZED_DIRECTION if q else FLOAT, True),
            "TEXCOORD_0": (("VEC2",), QUANTIZED_TEXCOORD if q else UNORM, not q),
            "TEXCOORD_1": (("VEC2",), QUANTIZED_TEXCOORD if q else UNORM, not q),  # a texture's texCoord 1 (uv_set)
            "TANGENT": (("VEC4",), QUANTIZED_DIRECTION if q else FLOAT, True),
            "COLOR_0": (("VEC3", "VEC4"), UNORM, True),  # RGB or RGBA: float, or normalized unsigned byte / short
        }
        layouts: dict[str, Layout] = {}
        for name, (types, components, normalized) in table.items():
            if name not in attrs or name == "TANGENT" and "NORMAL" not in attrs:  # glTF: tangents without normals are ignored
                continue
            lay = accessor_layout(self.doc, attrs[name], f"{where}.attributes.{name}", types, components, nv_max)
            if normalized and lay.component_type != 5126 and not lay.normalized:
                raise ImportRefused(
                    f"accessors[{lay.index}].normalized ({where}.attributes.{name}): integer components must be normalized here"
                    + ("" if q else " (raw integers need KHR_mesh_quantization)")
                )
            layouts[name] = lay
        return layouts

    # -- geometry --------------------------------------------------------------------------
    def _shape(self, node_index, world, where, layouts, prim, materials, cache) -> dict | None:
        mode = prim.get("mode", 4)
        pos = decode_accessor(layouts["POSITION"], self.buffers)
        nv = len(pos)
        if "indices" in layouts:
            idx = decode_indices(layouts["indices"], self.buffers)
            bad = np.nonzero(idx >= nv)[0]
            if bad.size:
                raise ImportRefused(f"{where}.indices: index {int(idx[bad[0]])} at [{int(bad[0])}] is past the {nv} vertices")
        else:
            idx = np.arange(nv, dtype=np.int64)
        tris = triangulate(idx, mode)
        flip = np.linalg.det(world[:3, :3]) < 0.0
        if flip:
            tris = tris[:, [0, 2, 1]]
        p_world = pos @ world[:3, :3].T + world[:3, 3]
        bound = self.limits.max_coordinate
        if not np.all(np.isfinite(p_world)) or np.abs(p_world).max() > bound:
            raise ImportRefused(f"{where}.attributes.POSITION: world-space positions are beyond the limit max_coordinate={bound}")
        self.bounds.add(p_world)
        moving = node_index in self.moving  # object space, placed by a transform that its track animates
        shape: dict = {"type": "mesh", "name": f"nodes[{node_index}] {where}", "vertices": (pos if moving else p_world).tolist()}
        shape["indices"] = tris.tolist()
        if moving:
            placed = world if abs(np.linalg.det(world[:3, :3])) >= 1e-12 else self.first_pose(node_index)
            shape["transform"] = [{"matrix": placed.tolist()}]
        if "NORMAL" in layouts:
            n = decode_accessor(layouts["NORMAL"], self.buffers)
            if not moving:
                n = n @ _normal_matrix(world[:3, :3])
            length = np.linalg.norm(n, axis=1, keepdims=True)
            shape["normals"] = np.where(length > 1e-20, n / np.maximum(length, 1e-30), [0.0, 0.0, 1.0]).tolist()
        mat_index = prim.get("material")
        label = "the default material" if mat_index is None else f"materials[{mat_index}]"
        if mat_index is not None:
            element(self.doc, "materials", mat_index, f"{where}.material")
        key = mat_index if mat_index is not None else "default"
        if key not in cache:
            gl_mat = None if mat_index is None else self.doc["materials"][mat_index]
            mapped = map_material(gl_mat, label, self._texture)
            self.warnings.extend(mapped.warnings)
            name = _material_name(gl_mat, mat_index, materials)
            materials[name] = mapped.material
            transform = baked_transform(mapped.textures, label, self.warnings)  # warned once per material
            cache[key] = (name, mapped, transform, uv_set(mapped.textures, label, self.warnings))
        name, mapped, transform, (uv_index, uv_where) = cache[key]
        shape["material"] = name
        if mapped.emission is not None:
            shape["emission"] = mapped.emission
            if mapped.emission_two_sided:
                shape["emission_two_sided"] = True
            if mapped.emission_texture is not None:
                shape["emission_texture"] = mapped.emission_texture
        if "COLOR_0" in layouts:
            self._vertex_colors(shape, layouts["COLOR_0"], mapped.material, where, label)
        uv_name = f"TEXCOORD_{uv_index}"
        if uv_name not in layouts and "TEXCOORD_0" in layouts:
            self.warnings.append(f"{uv_where}.texCoord: {uv_index} — {where} has no {uv_name}; its TEXCOORD_0 is used")
            uv_name = "TEXCOORD_0"
        if uv_name in layouts:
            uv = decode_accessor(layouts[uv_name], self.buffers)
            uv = texture_transform(uv, transform)
            uv[:, 1] = 1.0 - uv[:, 1]  # glTF's v runs down the image; clfarm's (OBJ's) up
            shape["uvs"] = uv.tolist()
            if "TANGENT" in layouts and _has_normal_map(mapped.material):
                shape["tangents"] = self._tangents(layouts["TANGENT"], world, moving, flip)
        return shape

    def _vertex_colors(self, shape: dict, layout: Layout, material: dict, where: str, label: str) -> None:
        """COLOR_0 as the mesh's ``colors``: glTF's base colour is baseColorFactor × baseColorTexture ×
        COLOR_0, and clfarm multiplies a vertex-coloured mesh's base colour by the interpolated colour."""
        rgba = decode_accessor(layout, self.buffers)
        if not np.all(np.isfinite(rgba)):
            raise ImportRefused(f"{where}.attributes.COLOR_0: must be finite numbers")
        surface = material.get("bsdf", material) if material.get("type") == "two_sided" else material
        if surface.get("type") != "gltf_pbr":  # a transmissive material became a dielectric
            self.warnings.append(f"{where}.attributes.COLOR_0: vertex colours dropped on {label} ({surface.get('type')} takes none)")
            return
        if rgba.shape[1] == 4 and np.any(rgba[:, 3] < 1.0) and "opacity" in surface:
            self.warnings.append(f"{where}.attributes.COLOR_0: its alpha dropped (the mask reads the texture's alpha alone)")
        shape["colors"] = np.clip(rgba[:, :3], 0.0, 1.0).tolist()

    def _tangents(self, layout: Layout, world: np.ndarray, moving: bool, flip: bool) -> list:
        """glTF's TANGENT for clfarm's ``tangents``, unchanged in object space.

        glTF's xyz runs along +u and its bitangent w·(N × T) along the image's up (normalTexture's +Y),
        which after the v flip is clfarm's +v: glTF's layout is clfarm's. Baked into world space, xyz
        turns with the node's matrix, and w flips where the matrix mirrors (N × T turns the other way),
        as clfarm does itself for a shape's transform."""
        t = decode_accessor(layout, self.buffers)
        xyz, w = t[:, :3], np.where(t[:, 3] < 0.0, -1.0, 1.0)
        if not moving:
            xyz = xyz @ world[:3, :3].T
            if flip:
                w = -w
        length = np.linalg.norm(xyz, axis=1, keepdims=True)
        xyz = np.where(length > 1e-20, xyz / np.maximum(length, 1e-30), [1.0, 0.0, 0.0])
        return np.concatenate([xyz, w[:, None]], axis=1).tolist()

    # -- textures --------------------------------------------------------------------------
    def _texture(self, info: dict, where: str, colour: bool) -> dict | None:
        tex_index = info.get("index")
        tex = element(self.doc, "textures", tex_index, f"{where}.index")
        source = tex.get("source")
        if source is None:  # (a KTX2 or WebP image only: gltf_extensions.py)
            self.warnings.append(texture_warning(tex, tex_index, where) or f"textures[{tex_index}]: no source image; texture dropped")
            return None
        file = self._image(source, f"textures[{tex_index}].source")
        out: dict = {"type": "image", "file": file, "colorspace": "srgb" if colour else "linear"}
        if tex.get("sampler") is not None:
            sampler = element(self.doc, "samplers", tex["sampler"], f"textures[{tex_index}].sampler")
            # glTF's v runs down the image, clfarm's up (v' = 1 − v); each mode is symmetric about
            # v = 1/2 (clamp to [0, 1], mirror with period 2), so the mode carries over unchanged.
            modes = []
            for axis in ("wrapS", "wrapT"):
                mode = sampler.get(axis, 10497)
                if mode not in WRAP:
                    raise ImportRefused(f"samplers[{tex['sampler']}].{axis}: {mode!r} is not a wrap mode (10497, 33071, 33648)")
                modes.append(WRAP[mode])
            if modes != ["repeat", "repeat"]:
                out["wrap"] = modes[0] if modes[0] == modes[1] else modes
            if sampler.get("magFilter") == 9728:
                out["filter"] = "nearest"
        return out

    def _image(self, index, where: str) -> str:
        if index in self.images:
            return self.images[index]
        image = element(self.doc, "images", index, where)
        uri = image.get("uri")
        if isinstance(uri, str) and not uri.startswith("data:"):
            name = confine(uri, f"images[{index}].uri")
            ext = posixpath.splitext(name)[1].lower().lstrip(".")
            if ext not in ("png", "jpg", "jpeg"):
                raise ImportRefused(f"images[{index}].uri: '{uri}' is not a PNG or JPEG image")
            self.source.read(uri, f"images[{index}].uri")  # it exists and is confined (checked now, not at render)
            self.files[name] = FileEntry(source_uri=uri)
            self.images[index] = name
            return name
        mime = image.get("mimeType")
        if isinstance(uri, str):
            mime = uri[5:].split(";")[0] or mime
            data = data_uri_bytes(uri, f"images[{index}].uri", 256 << 20)
        elif image.get("bufferView") is not None:
            bv_index = image["bufferView"]
            view = element(self.doc, "bufferViews", bv_index, f"images[{index}].bufferView")
            buf = integer(view.get("buffer"), f"bufferViews[{bv_index}].buffer")
            if buf not in self.buffers:
                self.buffers[buf] = buffer_bytes(self.doc, buf, self.blob, self.source.read)
            start = integer(view.get("byteOffset", 0), f"bufferViews[{bv_index}].byteOffset")
            length = integer(view.get("byteLength"), f"bufferViews[{bv_index}].byteLength", 1)
            if start + length > len(self.buffers[buf]):
                raise ImportRefused(f"bufferViews[{bv_index}] (images[{index}]): its bytes lie past the end of buffers[{buf}]")
            data = self.buffers[buf][start : start + length]
        else:
            raise ImportRefused(f"images[{index}]: has neither uri nor bufferView")
        if mime not in IMAGE_TYPES:
            raise ImportRefused(f"images[{index}].mimeType: {mime!r} is not image/png or image/jpeg")
        name = f"gltf-images/image{index}.{IMAGE_TYPES[mime]}"
        self.files[name] = FileEntry(data=bytes(data))
        self.images[index] = name
        return name

    # -- camera and film ---------------------------------------------------------------------
    def _camera(self, nodes) -> tuple[dict, dict]:
        found = []
        for node_index, world in nodes:
            node = self.doc["nodes"][node_index]
            if node.get("camera") is not None:
                cam = element(self.doc, "cameras", node["camera"], f"nodes[{node_index}].camera")
                found.append((node_index, world, node["camera"], cam, {cam.get("name"), node.get("name")} - {None}))
        chosen = None
        if self.options.camera is not None:
            for item in found:
                if self.options.camera in item[4]:
                    chosen = item
                    break
            if chosen is None:
                known = ", ".join(sorted(n for item in found for n in item[4])) or "none"
                raise ImportRefused(f"--camera {self.options.camera}: no camera of that name (cameras: {known})")
        elif found:
            chosen = found[0]
        width, height = self.options.resolution or DEFAULT_FILM
        film = {"width": width, "height": height}
        if chosen is None:
            self.warnings.append(f"{self.label} has no camera: added one that frames the whole scene")
            return framing_camera(self.bounds, width, height), film
        node_index, world, cam_index, cam, _ = chosen
        self.camera_node = node_index
        where = f"cameras[{cam_index}]"
        kind = cam.get("type")
        eye = world[:3, 3]
        forward = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
        up = world[:3, :3] @ np.array([0.0, 1.0, 0.0])
        forward /= max(float(np.linalg.norm(forward)), 1e-30)
        if kind == "perspective":
            p = cam.get("perspective") or {}
            yfov = float(p.get("yfov", 0.8))
            if not 0.0 < yfov < math.pi:
                raise ImportRefused(f"{where}.perspective.yfov: {yfov} must lie in (0, π)")
            aspect = p.get("aspectRatio")
            if self.options.resolution is None and isinstance(aspect, (int, float)) and aspect > 0:
                film["width"] = max(1, round(height * float(aspect)))
            camera = {"eye": eye.tolist(), "target": (eye + forward).tolist(), "up": up.tolist(), "fov": math.degrees(yfov)}
            near, far = p.get("znear"), p.get("zfar")
            if isinstance(near, (int, float)) and near > 0:
                camera["near"] = float(near)
                camera["far"] = float(far) if isinstance(far, (int, float)) and far > near else max(1e4, float(near) * 10)
            return camera, film
        if kind == "orthographic":
            o = cam.get("orthographic") or {}
            xmag, ymag = float(o.get("xmag", 1.0)), float(o.get("ymag", 1.0))
            if ymag <= 0 or xmag <= 0:
                raise ImportRefused(f"{where}.orthographic: xmag and ymag must be > 0")
            if self.options.resolution is None:
                film["width"] = max(1, round(height * xmag / ymag))
            if abs(film["width"] - film["height"] * xmag / ymag) > 0.5 + 1e-9:  # more than the rounding to whole pixels
                self.warnings.append(
                    f"{where} (orthographic): the film's aspect {film['width']}x{film['height']} is not xmag/ymag = {xmag:g}/{ymag:g}; "
                    "the height 2·ymag is kept and the width follows from the film"
                )
            camera = {"type": "orthographic", "eye": eye.tolist(), "target": (eye + forward).tolist(), "up": up.tolist()}
            camera["film_height"] = 2.0 * ymag
            near, far = o.get("znear"), o.get("zfar")
            if isinstance(near, (int, float)) and near > 0:
                camera["near"] = float(near)
                camera["far"] = float(far) if isinstance(far, (int, float)) and far > near else max(1e4, float(near) * 10)
            return camera, film
        raise ImportRefused(f"{where}.type: {kind!r} is neither perspective nor orthographic")

    # -- lights ----------------------------------------------------------------------------
    def _lights(self, nodes) -> list[dict]:
        table = ((self.doc.get("extensions") or {}).get("KHR_lights_punctual") or {}).get("lights") or []
        out: list[dict] = []
        for node_index, world in nodes:
            node = self.doc["nodes"][node_index]
            ref = (node.get("extensions") or {}).get("KHR_lights_punctual")
            if not isinstance(ref, dict):
                continue
            index = ref.get("light")
            where = f"extensions.KHR_lights_punctual.lights[{index}]"
            if not isinstance(index, int) or not 0 <= index < len(table) or not isinstance(table[index], dict):
                raise ImportRefused(f"nodes[{node_index}].extensions.KHR_lights_punctual.light: {index!r} is not a light's index")
            light = table[index]
            self.light_nodes[node_index] = len(out)
            color = np.asarray(light.get("color", [1.0, 1.0, 1.0]), dtype=np.float64)[:3]
            intensity = float(light.get("intensity", 1.0))
            radiometric = (np.clip(color, 0.0, None) * max(intensity, 0.0) / LUMENS_PER_WATT).tolist()
            kind = light.get("type")
            position = world[:3, 3]
            if light.get("range") is not None:
                self.warnings.append(f"{where}.range: dropped (lights reach everywhere)")
            axis = world[:3, :3] @ np.array([0.0, 0.0, -1.0])  # spot and directional lights shine along the node's -z
            axis /= max(float(np.linalg.norm(axis)), 1e-30)
            if kind == "point":
                out.append({"type": "point", "position": position.tolist(), "intensity": radiometric})
            elif kind == "spot":
                out.append(self._spot(light, where, position, axis, radiometric))
            elif kind == "directional":
                out.append({"type": "directional", "direction": axis.tolist(), "irradiance": radiometric})
            else:
                raise ImportRefused(f"{where}.type: {kind!r} is not point, spot or directional")
        return out

    def _spot(self, light: dict, where: str, position: np.ndarray, axis: np.ndarray, intensity: list[float]) -> dict:
        """A glTF spot → clfarm's spot: the same axis, intensity and cone edges; the falloff's shape differs (warned)."""
        spot = light.get("spot") or {}
        inner = float(spot.get("innerConeAngle", 0.0))
        outer = float(spot.get("outerConeAngle", math.pi / 4.0))
        if not 0.0 < outer <= math.pi / 2.0 + 1e-9:
            raise ImportRefused(f"{where}.spot.outerConeAngle: {outer:g} must lie in (0, π/2]")
        if not 0.0 <= inner < outer:
            raise ImportRefused(f"{where}.spot.innerConeAngle: {inner:g} must lie in [0, outerConeAngle)")
        cutoff = min(math.degrees(outer), 90.0)
        beam = max(math.degrees(inner), 1e-3)
        self.warnings.append(
            f"{where} (spot): glTF's falloff ((cos θ − cos outer)/(cos inner − cos outer))² from innerConeAngle "
            f"{math.degrees(inner):.4g}° to outerConeAngle {cutoff:.4g}° rendered as clfarm's ramp linear in θ "
            "between the same angles (full inside the inner cone, 0 outside the outer in both)"
        )
        return {
            "type": "spot",
            "position": position.tolist(),
            "direction": axis.tolist(),
            "intensity": intensity,
            "cutoff_angle": cutoff,
            "beam_width": beam,
        }


def parent_map(doc: dict, nodes: list[tuple[int, np.ndarray]]) -> dict[int, int | None]:
    """Each drawn node's parent (None for a root); `walk_nodes` has refused cycles and second parents."""
    drawn = {index for index, _ in nodes}
    parents: dict[int, int | None] = dict.fromkeys(drawn)
    for index in drawn:
        for child in doc["nodes"][index].get("children") or []:
            if child in drawn:
                parents[child] = index
    return parents


def _normal_matrix(m: np.ndarray) -> np.ndarray:
    """What a row of normals is multiplied by under the linear part ``m`` (the inverse, transposed
    for row vectors). A singular ``m`` (a node scaled by 0 on an axis: valid glTF, it flattens the
    mesh) has no inverse: its cofactor matrix still gives the flattened surface's normal (one of a
    mesh flattened to nothing is zero: the caller's fallback), where the inverse raised LinAlgError."""
    det = np.linalg.det(m)
    if det != 0.0 and np.isfinite(det):
        return np.linalg.inv(m)
    cofactor = np.array([np.cross(m[1], m[2]), np.cross(m[2], m[0]), np.cross(m[0], m[1])])
    return cofactor.T


def triangulate(idx: np.ndarray, mode: int) -> np.ndarray:
    """(n, 3) triangles of an index list drawn as triangles (4), a strip (5) or a fan (6)."""
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    i = np.arange(len(idx) - 2)
    if mode == 5:  # every other triangle of a strip winds the other way
        even = i % 2 == 0
        a = np.where(even, idx[i], idx[i + 1])
        b = np.where(even, idx[i + 1], idx[i])
        return np.stack([a, b, idx[i + 2]], axis=1)
    return np.stack([np.full(len(i), idx[0]), idx[i + 1], idx[i + 2]], axis=1)


Transform = tuple[tuple[float, float], float, tuple[float, float]]
IDENTITY: Transform = ((0.0, 0.0), 0.0, (1.0, 1.0))


def uv_transform(info: dict, where: str) -> Transform:
    """(offset, rotation, scale) of a textureInfo's KHR_texture_transform (the identity without one)."""
    t = (info.get("extensions") or {}).get("KHR_texture_transform")
    if not isinstance(t, dict):
        return IDENTITY
    offset, scale, rotation = t.get("offset", [0.0, 0.0]), t.get("scale", [1.0, 1.0]), t.get("rotation", 0.0)
    numbers = [*offset, rotation, *scale] if isinstance(offset, list) and isinstance(scale, list) else []
    if len(numbers) != 5 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in numbers):
        raise ImportRefused(f"{where}.extensions.KHR_texture_transform: offset and scale must be two finite numbers each, rotation one")
    return (float(offset[0]), float(offset[1])), float(rotation), (float(scale[0]), float(scale[1]))


def baked_transform(textures: list[tuple[str, dict]], label: str, warnings: list[str]) -> Transform:
    """The one uv transform a mesh's uvs can carry: the first texture's (the base colour's when it has
    one); exact when every texture of the material has the same, else the others are warned."""
    if not textures:
        return IDENTITY
    chosen = uv_transform(textures[0][1], textures[0][0])
    for where, info in textures:
        if uv_transform(info, where) != chosen:
            warnings.append(
                f"{where}: KHR_texture_transform {uv_transform(info, where)} differs from {textures[0][0]}'s {chosen}; "
                f"{label}'s textures all use the latter (a mesh carries one set of uvs)"
            )
    return chosen


def texture_coordinate_set(info: dict) -> int:
    """The TEXCOORD_n a textureInfo samples: KHR_texture_transform's ``texCoord`` where it has one (the extension
    says it overrides the textureInfo's), else the textureInfo's ``texCoord``, else 0; anything but 0 or 1 is 0."""
    t = (info.get("extensions") or {}).get("KHR_texture_transform")
    index = t.get("texCoord") if isinstance(t, dict) and "texCoord" in t else info.get("texCoord", 0)
    return index if index in (0, 1) and type(index) is int else 0


def uv_set(textures: list[tuple[str, dict]], label: str, warnings: list[str]) -> tuple[int, str]:
    """(n, where) of the one TEXCOORD_n a mesh's uvs are read from: the first texture's (the base colour's when
    it has one: three.js's lightmap and Substance's detail files put it on TEXCOORD_1); a texture on another set
    reads it too (warned). ``where`` names the texture the set comes from, for the importer's warnings."""
    if not textures:
        return 0, label
    where0, info0 = textures[0]
    chosen = texture_coordinate_set(info0)
    for where, info in textures:
        raw = ((info.get("extensions") or {}).get("KHR_texture_transform") or {}).get("texCoord", info.get("texCoord", 0))
        if raw not in (0, 1):
            warnings.append(f"{where}.texCoord: {raw!r} — only TEXCOORD_0 and TEXCOORD_1 are read; TEXCOORD_0 is used")
        elif texture_coordinate_set(info) != chosen:
            warnings.append(
                f"{where}.texCoord: {texture_coordinate_set(info)} differs from {where0}'s {chosen}; "
                f"{label}'s textures all read TEXCOORD_{chosen} (a mesh carries one set of uvs)"
            )
    return chosen, where0


def texture_transform(uv: np.ndarray, transform: Transform) -> np.ndarray:
    """KHR_texture_transform baked into the (glTF-convention) uvs: uv' = T · R · S · uv.

    R turns the uvs by ``rotation`` counter-clockwise in glTF's uv space, u right and v *down*: (1, 0) goes
    to (cos θ, −sin θ), as the extension's text says (clarified by KhronosGroup/glTF#1624) and its sample model
    TextureTransformTest checks, and as Blender's importer, Babylon and three.js do. The README's GLSL listing,
    mat3(cos, sin, 0, −sin, cos, 0, …), column-major, is the counter-clockwise turn of a v-*up* space, the
    other way (KhronosGroup/glTF#1563, open): read literally it turned clfarm's textures the wrong way."""
    if transform == IDENTITY:
        return uv
    offset, rotation, scale = transform
    c, s = math.cos(rotation), math.sin(rotation)
    rot = np.array([[c, s], [-s, c]])
    return (uv * np.asarray(scale)) @ rot.T + np.asarray(offset)


def _has_normal_map(material: dict) -> bool:
    return "normal_map" in material or "normal_map" in (material.get("bsdf") or {})


def _material_name(mat: dict | None, index, taken: dict) -> str:
    if mat is None:
        base = "gltf-default"
    else:
        raw = str(mat.get("name")) if isinstance(mat.get("name"), str) else ""
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", raw)[:60] or f"material{index}"
    name = base
    k = 1
    while name in taken or name == "default":
        name = f"{base}-{k}"
        k += 1
    return name


def import_gltf(data: bytes, label: str, source: Source, limits: Limits, options: Options) -> ImportResult:
    """Convert a .gltf (JSON) or .glb (binary) file's bytes; refusals name the element."""
    doc, blob = parse(data, label)
    return _GltfImport(doc, blob, source, limits, options, label).run()
