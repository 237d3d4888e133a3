"""glTF files written by code (as three.js, Sketchfab, Substance, Maya's exporters and the Khronos sample models write
them), imported by Blender's glTF importer (io_scene_gltf2) and rendered by Cycles, and imported and rendered by clfarm.

    python -m bench.gltf_against_blender --out /tmp/gltf-vs-blender              # every case, the table
    python -m bench.gltf_against_blender --only mirror,strip --seed 3 --spp 64

Every case is one small file (seeded: the colours and placements), a floor and one subject under a directional and a
point light (KHR_lights_punctual; the emissive case has none), its camera a node with a ``matrix``. Each case draws one
thing a non-Blender exporter writes (`CASES`): node hierarchies with TRS and ``matrix``, non-uniform and negative
scales, meshes without normals (glTF: flat normals), TEXCOORD_1, COLOR_0 in float / normalized ubyte / ushort, RGB and
RGBA, normalized integer TEXCOORD_0, sparse accessors, interleaved buffers (byteStride), primitive modes 4/5/6, ubyte /
ushort / uint indices, KHR_texture_transform, KHR_materials_emissive_strength, doubleSided, alphaMode MASK,
metallicRoughness textures, the default material, several scenes with ``scene`` set, perspective cameras with and
without aspectRatio, orthographic.

Blender: ``bpy.ops.import_scene.gltf`` with its defaults, then the imported lamps' radius / angle set to 0 (glTF's
punctual lights are points; Blender's importer leaves its own default radius), the drawn scene's camera made active,
Cycles as bench/blender_exports.py renders (CPU, 2 threads, 64 spp, no denoising, Gaussian 1.5 px, Standard view).
clfarm: `import_path` and its render, 2 seeds each. Errors are bench/scene_fuzz.py's (means of the two-seed averages,
8×8 blocks against the seed-to-seed noise). Every case renders clfarm's gltf_pbr against Cycles' Principled, which at
roughness 1 is 2.4 % brighter (docs/blender-comparisons.md): `ratio_to_base` divides each case's means by the
``base`` case's, so the material model's share cancels.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import os
import shutil
import struct
import sys
import time
from pathlib import Path

import numpy as np

from .scene_fuzz import compare

SIZE = 64
F32, U8, U16, U32 = 5126, 5121, 5123, 5125
_NP = {F32: np.float32, U8: np.uint8, U16: np.uint16, U32: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


# ---------------------------------------------------------------- the writer


class Gltf:
    """A glTF document and its one buffer, written by code."""

    def __init__(self) -> None:
        self.doc: dict = {"asset": {"version": "2.0", "generator": "clfarm bench/gltf_against_blender.py"}, "scene": 0}
        self.doc.update(scenes=[{"nodes": []}], nodes=[], meshes=[], accessors=[], bufferViews=[], materials=[])
        self.blob = bytearray()
        self.used: set[str] = set()

    def _view(self, data: bytes, stride: int | None = None, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        view: dict = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if stride is not None:
            view["byteStride"] = stride
        if target is not None:
            view["target"] = target
        self.blob += data
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, values, ctype: int = F32, normalized: bool = False, target: int | None = 34962) -> int:
        """An accessor of ``values`` ((n,) or (n, k)) in component type ``ctype``; normalized integers scaled from [0, 1]."""
        arr = np.asarray(values, np.float64)
        kind = "SCALAR" if arr.ndim == 1 else f"VEC{arr.shape[1]}"
        if normalized:
            arr = np.round(np.clip(arr, 0, 1) * np.iinfo(_NP[ctype]).max)
        raw = arr.astype(_NP[ctype])
        view = self._view(raw.tobytes(), target=target)
        acc: dict = {"bufferView": view, "componentType": ctype, "count": len(raw), "type": kind}
        if normalized:
            acc["normalized"] = True
        if kind == "VEC3" and ctype == F32 and target == 34962:
            acc["min"], acc["max"] = raw.min(axis=0).tolist(), raw.max(axis=0).tolist()
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def interleaved(self, arrays: list[np.ndarray]) -> list[int]:
        """Float arrays of one count in one bufferView, interleaved (byteStride = the sum of their widths)."""
        arrays = [np.asarray(a, np.float32) for a in arrays]
        n = len(arrays[0])
        stride = sum(a.shape[1] * 4 for a in arrays)
        data = np.concatenate(arrays, axis=1).astype(np.float32)
        view = self._view(data.tobytes(), stride=stride, target=34962)
        out, offset = [], 0
        for a in arrays:
            acc = {"bufferView": view, "byteOffset": offset, "componentType": F32, "count": n, "type": f"VEC{a.shape[1]}"}
            if a.shape[1] == 3:
                acc["min"], acc["max"] = a.min(axis=0).tolist(), a.max(axis=0).tolist()
            self.doc["accessors"].append(acc)
            out.append(len(self.doc["accessors"]) - 1)
            offset += a.shape[1] * 4
        return out

    def sparse_positions(self, base: np.ndarray, at: np.ndarray, values: np.ndarray) -> int:
        """A POSITION accessor of ``base`` with the rows ``at`` replaced by ``values`` through ``sparse``."""
        acc = self.doc["accessors"][self.accessor(base)]
        full = np.asarray(base, np.float64).copy()
        full[at] = values
        acc["min"], acc["max"] = full.min(axis=0).tolist(), full.max(axis=0).tolist()
        acc["sparse"] = {
            "count": len(at),
            "indices": {"bufferView": self._view(np.asarray(at, np.uint16).tobytes()), "componentType": U16},
            "values": {"bufferView": self._view(np.asarray(values, np.float32).tobytes())},
        }
        return len(self.doc["accessors"]) - 1

    def material(self, color, metallic: float = 0.0, roughness: float = 1.0, **extra) -> int:
        pbr = {"baseColorFactor": [*map(float, color), 1.0], "metallicFactor": metallic, "roughnessFactor": roughness}
        pbr.update(extra.pop("pbr", {}))
        self.doc["materials"].append({"pbrMetallicRoughness": pbr, **extra})
        return len(self.doc["materials"]) - 1

    def texture(self, name: str, pixels: np.ndarray, folder: Path, sampler: dict | None = None) -> int:
        """A PNG file beside the .gltf (RGB or RGBA, 8 bit) and its texture."""
        import OpenImageIO as oiio

        out = oiio.ImageOutput.create(str(folder / name))
        spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], oiio.UINT8)
        spec.attribute("oiio:UnassociatedAlpha", 1)  # straight alpha, as glTF's PNGs are (else OIIO divides RGB by alpha)
        out.open(str(folder / name), spec)
        out.write_image((np.clip(pixels, 0, 1) * 255 + 0.5).astype(np.uint8))
        out.close()
        self.doc.setdefault("images", []).append({"uri": name})
        tex: dict = {"source": len(self.doc["images"]) - 1}
        if sampler is not None:
            self.doc.setdefault("samplers", []).append(sampler)
            tex["sampler"] = len(self.doc["samplers"]) - 1
        self.doc.setdefault("textures", []).append(tex)
        return len(self.doc["textures"]) - 1

    def mesh(self, attributes: dict, indices: int | None, material: int | None, mode: int = 4) -> int:
        prim: dict = {"attributes": attributes}
        if indices is not None:
            prim["indices"] = indices
        if material is not None:
            prim["material"] = material
        if mode != 4:
            prim["mode"] = mode
        self.doc["meshes"].append({"primitives": [prim]})
        return len(self.doc["meshes"]) - 1

    def node(self, root: bool = True, scene: int = 0, **node) -> int:
        self.doc["nodes"].append(node)
        index = len(self.doc["nodes"]) - 1
        if root:
            self.doc["scenes"][scene]["nodes"].append(index)
        return index

    def light(self, light: dict, **node) -> int:
        self.used.add("KHR_lights_punctual")
        table = self.doc.setdefault("extensions", {}).setdefault("KHR_lights_punctual", {"lights": []})["lights"]
        table.append(light)
        return self.node(extensions={"KHR_lights_punctual": {"light": len(table) - 1}}, **node)

    def write(self, path: Path) -> Path:
        """A .gltf with its buffer as a data: URI, or a .glb."""
        if self.used:
            self.doc["extensionsUsed"] = sorted(self.used)
        doc = {k: v for k, v in self.doc.items() if v != []}
        doc.setdefault("nodes", [])
        if path.suffix == ".glb":
            doc["buffers"] = [{"byteLength": len(self.blob)}]
            text = json.dumps(doc).encode()
            text += b" " * (-len(text) % 4)
            blob = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
            body = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
            path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
        else:
            uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()
            doc["buffers"] = [{"byteLength": len(self.blob), "uri": uri}]
            path.write_text(json.dumps(doc, indent=1))
        return path


# ---------------------------------------------------------------- geometry and placement


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """A node's 4×4 world matrix whose −z looks from ``eye`` at ``target`` (glTF cameras and lights)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(back, right), back, eye
    return m


def column_major(m: np.ndarray) -> list[float]:
    return m.T.reshape(-1).tolist()


def quaternion(m: np.ndarray) -> list[float]:
    """(x, y, z, w) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return [x, y, z, w]


def box(size=(1.0, 1.0, 1.0)):
    """(positions, normals, uvs, triangle indices) of a box centred at 0, counter-clockwise seen from outside."""
    pos, nrm, uv, idx = [], [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            base = len(pos)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                pos.append((n + a * u + b * v) * np.asarray(size) / 2)
                nrm.append(n)
                uv.append(((a + 1) / 2, (1 - b) / 2))
            idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return np.array(pos), np.array(nrm), np.array(uv), np.array(idx)


def quad(size: float, y: float = 0.0):
    """A square in the xz plane facing +y (glTF's up), uvs over [0, 1]²."""
    h = size / 2
    pos = np.array([(-h, y, h), (h, y, h), (h, y, -h), (-h, y, -h)])
    return pos, np.tile([0.0, 1.0, 0.0], (4, 1)), np.array([(0, 1), (1, 1), (1, 0), (0, 0)], float), np.array([0, 1, 2, 0, 2, 3])


def sphere(radius: float, rings: int = 12, segments: int = 24):
    th, ph = np.meshgrid(np.linspace(0, math.pi, rings + 1), np.linspace(0, 2 * math.pi, segments + 1), indexing="ij")
    n = np.stack([np.sin(th) * np.cos(ph), np.cos(th), -np.sin(th) * np.sin(ph)], axis=-1).reshape(-1, 3)
    uv = np.stack([ph / (2 * math.pi), th / math.pi], axis=-1).reshape(-1, 2)
    idx = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * (segments + 1) + j, (i + 1) * (segments + 1) + j
            idx += [a, b, a + 1, a + 1, b, b + 1]
    return n * radius, n, uv, np.array(idx)


def checker(n: int = 64, alpha: bool = False, rng=None) -> np.ndarray:
    y, x = np.mgrid[0:n, 0:n]
    c = ((x // 8 + y // 8) % 2).astype(bool)[..., None]
    img = np.where(c, [0.9, 0.8, 0.2], [0.1, 0.3, 0.7])
    img[: n // 4, : n // 4] = [0.8, 0.1, 0.1]  # top-left: a v flip shows
    if alpha:
        a = np.linspace(0, 1, n)[None, :, None].repeat(n, axis=0)  # alpha ramps left to right
        img = np.concatenate([img, a], axis=-1)
    return img


# ---------------------------------------------------------------- the cases


def base_scene(g: Gltf, rng, lights: bool = True, camera: dict | None = None) -> None:
    """The floor (double-sided, diffuse grey), the camera (a ``matrix`` node) and a directional and a point light."""
    floor = g.material([0.7, 0.7, 0.7], doubleSided=True)
    p, n, uv, idx = quad(6.0)
    g.node(mesh=g.mesh({"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}, g.accessor(idx, U16, target=34963), floor))
    cam = camera or {"type": "perspective", "perspective": {"yfov": 0.75, "znear": 0.05, "zfar": 100.0}}
    g.doc.setdefault("cameras", []).append(cam)
    eye = (rng.uniform(-0.8, 0.8), 2.6, 4.8)
    g.node(camera=len(g.doc["cameras"]) - 1, matrix=column_major(look_at(eye, (0.0, 0.5, 0.0))), name="Camera")
    if lights:
        sun = look_at((2.0, 4.0, 1.5), (0.0, 0.0, 0.0))
        g.light({"type": "directional", "intensity": 683.0 * 1.5, "color": [1.0, 0.97, 0.9]}, rotation=quaternion(sun[:3, :3]))
        g.light({"type": "point", "intensity": 683.0 * 6.0, "color": [0.9, 0.95, 1.0]}, translation=[-2.0, 3.0, 2.0])


def _color(rng):
    return rng.uniform(0.2, 0.9, 3).round(3).tolist()


def _cube_mesh(g: Gltf, mat, normals: bool = True, size=(1.0, 1.0, 1.0), index_type: int = U16) -> int:
    p, n, uv, idx = box(size)
    attrs = {"POSITION": g.accessor(p)}
    if normals:
        attrs["NORMAL"] = g.accessor(n)
    return g.mesh(attrs, g.accessor(idx, index_type, target=34963), mat)


def case_base(g, rng, folder):
    """A cube on the floor: the reference every other case is divided by."""
    g.node(mesh=_cube_mesh(g, g.material(_color(rng))), translation=[0.0, 0.5, 0.0], rotation=quaternion(_rot_y(rng.uniform(0, 1))))


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def case_hierarchy(g, rng, folder):
    """A parent with TRS (rotation, non-uniform scale) holding a child with a ``matrix`` and a grandchild in TRS."""
    mat = g.material(_color(rng))
    child_m = np.eye(4)
    child_m[:3, :3] = _rot_y(0.6) * [0.8, 1.0, 0.5]
    child_m[:3, 3] = [0.8, 0.0, 0.0]
    grand = g.node(root=False, mesh=_cube_mesh(g, mat), translation=[0.0, 0.0, 1.2], scale=[0.6, 0.8, 0.6])
    child = g.node(root=False, mesh=_cube_mesh(g, mat), matrix=column_major(child_m), children=[grand])
    g.node(translation=[-0.5, 0.45, -0.3], rotation=quaternion(_rot_y(rng.uniform(-0.5, 0.5))), scale=[1.0, 0.9, 1.3], children=[child])


def case_mirror(g, rng, folder):
    """Negative scales: a node scaled (−1, 1, 1) and one by a mirroring ``matrix``; one-sided materials (glTF: a mirrored
    node's winding reverses, so the outside stays the front)."""
    mat = g.material(_color(rng), doubleSided=False)
    g.node(mesh=_cube_mesh(g, mat, size=(1.0, 0.8, 0.6)), translation=[-0.8, 0.4, 0.0], scale=[-1.0, 1.0, 1.0])
    m = np.diag([1.0, 1.0, -1.0, 1.0])
    m[:3, :3] = m[:3, :3] @ _rot_y(0.5)
    m[:3, 3] = [0.9, 0.5, 0.0]
    g.node(mesh=_cube_mesh(g, g.material(_color(rng), doubleSided=False)), matrix=column_major(m))


def case_no_normals(g, rng, folder):
    """A sphere without NORMAL (glTF: flat normals, whatever the vertex sharing) beside one with them."""
    p, n, uv, idx = sphere(0.6, 6, 10)
    g.node(
        mesh=g.mesh({"POSITION": g.accessor(p)}, g.accessor(idx, U16, target=34963), g.material(_color(rng))), translation=[-0.8, 0.6, 0]
    )
    g.node(
        mesh=g.mesh({"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}, g.accessor(idx, U16, target=34963), g.material(_color(rng))),
        translation=[0.8, 0.6, 0],
    )


def _textured_quad(g, folder, mat_extra: dict, uv_attrs: dict | None = None, name="checker.png", alpha=False, sampler=None):
    tex = g.texture(name, checker(alpha=alpha), folder, sampler)
    p, n, uv, idx = quad(1.6)
    attrs = {"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}
    attrs.update(uv_attrs if uv_attrs is not None else {"TEXCOORD_0": g.accessor(uv)})
    info = {"index": tex, **mat_extra.pop("info", {})}
    mat = g.material([1.0, 1.0, 1.0], doubleSided=True, pbr={"baseColorTexture": info}, **mat_extra)
    upright = np.eye(4)
    upright[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]) @ np.eye(3)  # the quad stood up, facing +z
    upright[:3, 3] = [0.0, 0.9, 0.5]
    g.node(mesh=g.mesh(attrs, g.accessor(idx, U16, target=34963), mat), matrix=column_major(upright))
    return attrs


def case_texture_flat(g, rng, folder):
    """A texture of one colour (the checker's red, yellow and blue in three bands, 16 texels each, no checker
    edges): the textured cases' colour decoding without their filtering."""
    img = np.zeros((48, 48, 3))
    img[:16], img[16:32], img[32:] = [0.8, 0.1, 0.1], [0.9, 0.8, 0.2], [0.1, 0.3, 0.7]
    tex = g.texture("bands.png", img, folder, {"magFilter": 9728, "wrapS": 33071, "wrapT": 33071})
    p, n, uv, idx = quad(1.6)
    mat = g.material([1.0, 1.0, 1.0], doubleSided=True, pbr={"baseColorTexture": {"index": tex}})
    upright = np.eye(4)
    upright[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    upright[:3, 3] = [0.0, 0.9, 0.5]
    attrs = {"POSITION": g.accessor(p), "NORMAL": g.accessor(n), "TEXCOORD_0": g.accessor(uv)}
    g.node(mesh=g.mesh(attrs, g.accessor(idx, U16, target=34963), mat), matrix=column_major(upright))


def case_texcoord1(g, rng, folder):
    """TEXCOORD_0 and TEXCOORD_1, the base colour texture on texCoord 1 (three.js's aoMap / lightmap files)."""
    p, n, uv, idx = quad(1.6)
    _textured_quad(g, folder, {"info": {"texCoord": 1}}, {"TEXCOORD_0": g.accessor(uv * 0.25), "TEXCOORD_1": g.accessor(uv)})


def case_texcoord1_unused(g, rng, folder):
    """TEXCOORD_1 present (a lightmap's uvs) and the texture on TEXCOORD_0."""
    p, n, uv, idx = quad(1.6)
    _textured_quad(g, folder, {}, {"TEXCOORD_0": g.accessor(uv), "TEXCOORD_1": g.accessor(uv[:, ::-1] * 0.3)})


def case_uv_normalized(g, rng, folder):
    """TEXCOORD_0 as normalized unsigned bytes (glTF allows 5121 / 5123 normalized)."""
    p, n, uv, idx = quad(1.6)
    _textured_quad(g, folder, {}, {"TEXCOORD_0": g.accessor(uv, U8, normalized=True)})


def case_uv_ushort(g, rng, folder):
    p, n, uv, idx = quad(1.6)
    _textured_quad(g, folder, {}, {"TEXCOORD_0": g.accessor(uv * 0.5 + 0.25, U16, normalized=True)})


def case_texture_transform(g, rng, folder):
    """KHR_texture_transform: offset, rotation, scale on the base colour texture."""
    g.used.add("KHR_texture_transform")
    t = {"offset": [0.2, -0.1], "rotation": 0.4, "scale": [1.5, 0.8]}
    _textured_quad(g, folder, {"info": {"extensions": {"KHR_texture_transform": t}}}, sampler={"wrapS": 10497, "wrapT": 10497})


def _colored_cube(g, rng, colors, ctype, normalized):
    p, n, uv, idx = box()
    attrs = {"POSITION": g.accessor(p), "NORMAL": g.accessor(n), "COLOR_0": g.accessor(colors, ctype, normalized=normalized)}
    g.node(
        mesh=g.mesh(attrs, g.accessor(idx, U16, target=34963), g.material([0.9, 0.9, 0.9])),
        translation=[0, 0.5, 0],
        rotation=quaternion(_rot_y(0.6)),
    )


def _vertex_colors(rng, n=24, k=3):
    return rng.uniform(0.05, 1.0, (n, k)).round(3)


def case_color_float_rgb(g, rng, folder):
    _colored_cube(g, rng, _vertex_colors(rng), F32, False)


def case_color_ubyte_rgba(g, rng, folder):
    c = _vertex_colors(rng, k=4)
    _colored_cube(g, rng, c, U8, True)


def case_color_ushort_rgb(g, rng, folder):
    _colored_cube(g, rng, _vertex_colors(rng), U16, True)


def case_sparse(g, rng, folder):
    """A POSITION accessor with a sparse substitution (the top face's 4 vertices raised: a taller box)."""
    p, n, uv, idx = box()
    top = np.nonzero(np.isclose(p[:, 1], 0.5))[0]
    raised = p[top] + [0.0, 0.8, 0.0]
    normals = g.accessor(n)
    attrs = {"POSITION": g.sparse_positions(p, top, raised), "NORMAL": normals}
    g.node(
        mesh=g.mesh(attrs, g.accessor(idx, U16, target=34963), g.material(_color(rng))),
        translation=[0, 0.5, 0],
        rotation=quaternion(_rot_y(0.5)),
    )


def case_interleaved(g, rng, folder):
    """POSITION, NORMAL and TEXCOORD_0 interleaved in one bufferView (byteStride 32), textured."""
    p, n, uv, idx = sphere(0.7)
    pa, na, ta = g.interleaved([p, n, uv])
    tex = g.texture("checker.png", checker(), folder)
    mat = g.material([1, 1, 1], pbr={"baseColorTexture": {"index": tex}})
    g.node(mesh=g.mesh({"POSITION": pa, "NORMAL": na, "TEXCOORD_0": ta}, g.accessor(idx, U32, target=34963), mat), translation=[0, 0.7, 0])


def case_strip(g, rng, folder):
    """Mode 5 (triangle strip) of a one-sided ribbon, non-indexed, and a mode 6 fan (a disc) indexed by ubytes."""
    xs = np.linspace(-1.2, 1.2, 9)
    strip = np.array([(x, 0.15 + 0.9 * h, 0.3 * math.sin(3 * x)) for x in xs for h in (0.0, 1.0)])[:, [0, 1, 2]]
    # counter-clockwise seen from +z: the first triangle (v0, v1, v2) = bottom-left, top-left, bottom-right is clockwise
    strip = strip.reshape(-1, 2, 3)[:, ::-1].reshape(-1, 3)
    g.node(mesh=g.mesh({"POSITION": g.accessor(strip)}, None, g.material(_color(rng), doubleSided=False), mode=5))
    k = 16
    ring = [(0.0, 0.0, 0.0)] + [(0.5 * math.cos(a), 0.5 * math.sin(a), 0.0) for a in np.linspace(0, 2 * math.pi, k + 1)]
    fan = g.mesh({"POSITION": g.accessor(ring)}, g.accessor(np.arange(k + 2), U8, target=34963), g.material(_color(rng)), mode=6)
    g.node(mesh=fan, translation=[0.0, 1.4, -0.5])


def case_indices(g, rng, folder):
    """Three cubes indexed by ubyte, ushort and uint."""
    for x, t in ((-1.1, U8), (0.0, U16), (1.1, U32)):
        g.node(mesh=_cube_mesh(g, g.material(_color(rng)), size=(0.8, 0.8, 0.8), index_type=t), translation=[x, 0.4, 0])


def case_emissive(g, rng, folder):
    """An emitting panel (emissiveFactor × KHR_materials_emissive_strength 6) and no lights: the panel lights the scene."""
    g.used.add("KHR_materials_emissive_strength")
    mat = g.material(
        [0.0, 0.0, 0.0],
        emissiveFactor=[1.0, 0.8, 0.5],
        extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 6.0}},
        doubleSided=True,
    )
    p, n, uv, idx = quad(1.0)
    m = np.eye(4)
    m[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    m[:3, 3] = [0.0, 0.8, -0.8]
    g.node(
        mesh=g.mesh({"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}, g.accessor(idx, U16, target=34963), mat), matrix=column_major(m)
    )
    g.node(mesh=_cube_mesh(g, g.material(_color(rng)), size=(0.6, 0.6, 0.6)), translation=[0.5, 0.3, 0.2])


def _open_plane(g, mat, x):
    p, n, uv, idx = quad(1.2)
    m = np.eye(4)
    m[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])  # stood up facing −z: the camera sees its back
    m[:3, 3] = [x, 0.8, 0.3]
    g.node(
        mesh=g.mesh({"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}, g.accessor(idx, U16, target=34963), mat), matrix=column_major(m)
    )


def case_double_sided(g, rng, folder):
    """Two open planes seen from behind: doubleSided true (left) and false (right: glTF culls that back face)."""
    _open_plane(g, g.material(_color(rng), doubleSided=True), -0.8)
    _open_plane(g, g.material(_color(rng), doubleSided=False), 0.8)


def case_mask(g, rng, folder):
    """alphaMode MASK, alphaCutoff 0.4, a texture whose alpha ramps 0 → 1 across it: its left 40 % cut out."""
    _textured_quad(g, folder, {"alphaMode": "MASK", "alphaCutoff": 0.4}, alpha=True, name="checker-alpha.png")


def case_metal_rough_texture(g, rng, folder):
    """A metallicRoughness texture (B metal, G rough: quadrants of metal 0/1 × roughness 0.3/0.9) on a sphere."""
    n = 64
    y, x = np.mgrid[0:n, 0:n]
    img = np.zeros((n, n, 3))
    img[..., 1] = np.where(y < n // 2, 0.3, 0.9)
    img[..., 2] = np.where(x < n // 2, 0.0, 1.0)
    img[..., 0] = 1.0  # R: occlusion, unused
    tex = g.texture("metal-rough.png", img, folder)
    p, nn, uv, idx = sphere(0.7)
    mat = g.material([0.9, 0.6, 0.3], metallic=1.0, roughness=1.0, pbr={"metallicRoughnessTexture": {"index": tex}})
    g.node(
        mesh=g.mesh(
            {"POSITION": g.accessor(p), "NORMAL": g.accessor(nn), "TEXCOORD_0": g.accessor(uv)}, g.accessor(idx, U16, target=34963), mat
        ),
        translation=[0, 0.7, 0],
    )


def case_metal(g, rng, folder):
    """The metal-rough-texture case's sphere in its factors alone (metallic 1, roughness 0.9): what the material
    model differs by, without the texture."""
    p, nn, uv, idx = sphere(0.7)
    mat = g.material([0.9, 0.6, 0.3], metallic=1.0, roughness=0.9)
    g.node(
        mesh=g.mesh({"POSITION": g.accessor(p), "NORMAL": g.accessor(nn)}, g.accessor(idx, U16, target=34963), mat), translation=[0, 0.7, 0]
    )


def case_default_material(g, rng, folder):
    """A primitive without a material: glTF's default (white, metallic 1, roughness 1)."""
    g.node(mesh=_cube_mesh(g, None), translation=[0.0, 0.5, 0.0], rotation=quaternion(_rot_y(0.4)))


def case_scenes(g, rng, folder):
    """Two scenes, ``scene`` 1: scene 0 holds a red cube, scene 1 the floor, camera, lights and a green sphere."""
    red = g.material([0.9, 0.1, 0.1])
    g.node(scene=0, mesh=_cube_mesh(g, red, size=(3.0, 3.0, 3.0)), translation=[0.0, 0.5, 1.0])
    p, n, uv, idx = sphere(0.6)
    mesh = g.mesh({"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}, g.accessor(idx, U16, target=34963), g.material([0.1, 0.8, 0.2]))
    g.node(scene=1, mesh=mesh, translation=[0, 0.6, 0])


def _camera_case(camera: dict, film: tuple[int, int]):
    def case(g, rng, folder):
        case_base(g, rng, folder)
        g.node(mesh=_cube_mesh(g, g.material(_color(rng)), size=(0.5, 0.5, 0.5)), translation=[1.6, 0.25, 0.6])
        g.node(mesh=_cube_mesh(g, g.material(_color(rng)), size=(0.5, 0.5, 0.5)), translation=[-1.6, 0.25, 0.6])

    case.camera, case.film = camera, film  # type: ignore[attr-defined]
    return case


CASES = {
    "base": case_base,
    "hierarchy": case_hierarchy,
    "mirror": case_mirror,
    "no-normals": case_no_normals,
    "texture-flat": case_texture_flat,
    "texcoord1": case_texcoord1,
    "texcoord1-unused": case_texcoord1_unused,
    "uv-ubyte": case_uv_normalized,
    "uv-ushort": case_uv_ushort,
    "texture-transform": case_texture_transform,
    "color-float-rgb": case_color_float_rgb,
    "color-ubyte-rgba": case_color_ubyte_rgba,
    "color-ushort-rgb": case_color_ushort_rgb,
    "sparse": case_sparse,
    "interleaved": case_interleaved,
    "strip-fan": case_strip,
    "indices": case_indices,
    "emissive": case_emissive,
    "double-sided": case_double_sided,
    "mask": case_mask,
    "metal-rough-texture": case_metal_rough_texture,
    "metal": case_metal,
    "default-material": case_default_material,
    "scenes": case_scenes,
    "camera-aspect": _camera_case({"type": "perspective", "perspective": {"yfov": 0.7, "aspectRatio": 1.5, "znear": 0.05}}, (96, 64)),
    "camera-no-aspect": _camera_case({"type": "perspective", "perspective": {"yfov": 0.7, "znear": 0.05, "zfar": 50.0}}, (96, 64)),
    "camera-ortho": _camera_case(
        {"type": "orthographic", "orthographic": {"xmag": 2.7, "ymag": 1.8, "znear": 0.05, "zfar": 50.0}}, (96, 64)
    ),
}
GLB = {"hierarchy", "sparse", "indices", "scenes", "camera-ortho"}  # written as .glb (the others .gltf, the buffer a data: URI)


def write_case(name: str, seed: int, folder: Path) -> tuple[Path, tuple[int, int]]:
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    folder.mkdir(parents=True, exist_ok=True)
    g = Gltf()
    fn = CASES[name]
    camera = getattr(fn, "camera", None)
    if name == "scenes":
        g.doc["scenes"] = [{"nodes": [], "name": "not drawn"}, {"nodes": [], "name": "drawn"}]
        g.doc["scene"] = 1
        saved = g.node
        g.node = lambda root=True, scene=1, **kw: saved(root=root, scene=scene, **kw)  # type: ignore[method-assign]
        base_scene(g, rng)  # the floor, camera and lights: scene 1
        fn(g, rng, folder)
    else:
        base_scene(g, rng, lights=name != "emissive", camera=camera)
        fn(g, rng, folder)
    path = g.write(folder / f"{name}.{'glb' if name in GLB else 'gltf'}")
    return path, getattr(fn, "film", (SIZE, SIZE))


# ---------------------------------------------------------------- the renders


def render_blender(
    bpy, path: Path, film: tuple[int, int], out: Path, spp: int, seeds: list[int], single_scatter: bool = False
) -> list[np.ndarray]:
    from .blender_exports import render_cycles

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bs = bpy.context.scene
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    bs.world = world
    bpy.ops.import_scene.gltf(filepath=str(path))
    bs = bpy.context.scene
    bs.render.resolution_x, bs.render.resolution_y = film
    bs.render.resolution_percentage = 100
    cams = [o for o in bs.objects if o.type == "CAMERA"]
    bs.camera = cams[0]
    for obj in bs.objects:
        if obj.type == "LIGHT":
            if obj.data.type in ("POINT", "SPOT"):
                obj.data.shadow_soft_size = 0.0
            if obj.data.type == "SUN":
                obj.data.angle = 0.0
    if single_scatter:  # Principled's GGX without its multiple-scattering term: glTF's BRDF is single-scattering
        for mat in bpy.data.materials:
            for node in mat.node_tree.nodes if mat.node_tree else []:
                if node.type == "BSDF_PRINCIPLED":
                    node.distribution = "GGX"
    return [render_cycles(bpy, out.with_name(f"{out.stem}-{s}.exr"), spp, s, False, None) for s in seeds]


def clfarm_import(path: Path, film: tuple[int, int], spp: int, folder: Path) -> tuple[dict, list[str]]:
    from service.importers import Options, import_path, write_imported

    result, source = import_path(path, options=Options(spp=spp, resolution=film))
    write_imported(result, source, folder / "scene.json")
    return result.scene, list(result.warnings)


def run_case(bpy, name: str, args) -> dict:
    from .blender_exports import _write_exr, render_clfarm

    folder = Path(args.out) / name
    if folder.exists():
        shutil.rmtree(folder)
    row: dict = {"case": name}
    t0 = time.perf_counter()
    try:
        path, film = write_case(name, args.seed, folder)
        seeds = [0, 1]
        scene, warnings = clfarm_import(path, film, args.spp, folder / "clfarm")
        ours = [render_clfarm(scene, folder / "clfarm", s, None) for s in seeds]
        theirs = render_blender(bpy, path, film, folder / "cycles.exr", args.spp, seeds, args.single_scatter)
        _write_exr(folder / "clfarm.exr", sum(ours) / 2)
        _write_exr(folder / "cycles.exr", sum(theirs) / 2)
        row.update(compare(ours, theirs), warnings=warnings)
    except Exception as e:  # a refusal or a crash is a finding: report it, go on
        row["error"] = f"{type(e).__name__}: {e}"
    row["seconds"] = time.perf_counter() - t0
    return row


def line(c: dict, base: dict | None) -> str:
    if "error" in c:
        return f"ERR  {c['case']:20s} {c['error']}"
    ratio = "/".join(f"{r:.3f}" for r in c["means_ratio"])
    rel = ""
    if base is not None and "means_ratio" in base:
        rel = " (to base " + "/".join(f"{r / b:.3f}" for r, b in zip(c["means_ratio"], base["means_ratio"], strict=True)) + ")"
    return (
        f"     {c['case']:20s} means {ratio}{rel}, blocks {c['blocks_rel_rms']:.4f} vs noise {c['blocks_noise_rms']:.4f} "
        f"(x{c['blocks_ratio']:.1f}), worst {c['worst_block']:.3f}; {len(c['warnings'])} warnings"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/gltf-vs-blender")
    ap.add_argument("--only", default=None, help="cases, comma separated (" + ", ".join(CASES) + ")")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--seed", type=int, default=1, help="the generator's seed (colours, placements)")
    ap.add_argument("--single-scatter", action="store_true", help="Cycles' Principled BSDFs set to GGX (not multiscatter GGX)")
    ap.add_argument("--write-only", action="store_true", help="write the files, render nothing")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else list(CASES)
    if args.write_only:
        for name in names:
            print(write_case(name, args.seed, Path(args.out) / name)[0])
        return
    import bpy

    rows, base = [], None
    for name in (["base"] if "base" not in names else []) + names:
        row = run_case(bpy, name, args)
        if name == "base":
            base = row
        print(line(row, base), flush=True)
        rows.append(row)
    (Path(args.out) / "results.json").write_text(json.dumps(rows, indent=1))
    print(f"Blender {bpy.app.version_string}; {args.spp} spp, 2 seeds; load {os.getloadavg()[0]:.1f}", file=sys.stderr)


if __name__ == "__main__":
    main()
