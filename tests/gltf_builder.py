"""glTF documents made by code, for the importer's tests: buffers as data: URIs or beside the file."""

from __future__ import annotations

import base64
import json

import numpy as np


class GltfBuilder:
    """Accumulates one binary buffer and the accessors into it; ``doc()`` is the glTF JSON."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.d: dict = {"asset": {"version": "2.0"}, "buffers": [], "bufferViews": [], "accessors": [], "meshes": [], "nodes": []}

    def accessor(self, values, kind: str, ctype: int = 5126, normalized: bool = False) -> int:
        dtype = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5122: "<i2", 5121: "<u1", 5120: "<i1"}[ctype]
        arr = np.asarray(values, dtype=dtype)
        while len(self.blob) % 4:
            self.blob.append(0)
        self.d["bufferViews"].append({"buffer": 0, "byteOffset": len(self.blob), "byteLength": arr.nbytes})
        self.blob += arr.tobytes()
        acc = {"bufferView": len(self.d["bufferViews"]) - 1, "componentType": ctype, "count": len(arr), "type": kind}
        if normalized:
            acc["normalized"] = True
        if kind == "VEC3" and ctype == 5126:
            acc["min"], acc["max"] = arr.min(axis=0).tolist(), arr.max(axis=0).tolist()
        self.d["accessors"].append(acc)
        return len(self.d["accessors"]) - 1

    def mesh(self, primitives: list[dict], name: str = "") -> int:
        self.d["meshes"].append({"primitives": primitives, **({"name": name} if name else {})})
        return len(self.d["meshes"]) - 1

    def node(self, **fields) -> int:
        self.d["nodes"].append(fields)
        return len(self.d["nodes"]) - 1

    def doc(self, roots: list[int], inline: bool = True) -> dict:
        d = json.loads(json.dumps(self.d))
        buf = {"byteLength": len(self.blob)}
        if inline:
            buf["uri"] = "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()
        else:
            buf["uri"] = "scene.bin"
        d["buffers"] = [buf]
        d["scenes"] = [{"nodes": roots}]
        d["scene"] = 0
        return d


def quad_builder() -> GltfBuilder:
    """One unit quad (two triangles, indexed) with normals and uvs, in a builder."""
    b = GltfBuilder()
    pos = b.accessor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "VEC3")
    nrm = b.accessor([[0, 0, 1]] * 4, "VEC3")
    uv = b.accessor([[0, 1], [1, 1], [1, 0], [0, 0]], "VEC2")
    idx = b.accessor([0, 1, 2, 0, 2, 3], "SCALAR", 5123)
    b.mesh([{"attributes": {"POSITION": pos, "NORMAL": nrm, "TEXCOORD_0": uv}, "indices": idx}], "quad")
    return b


def png_bytes(width: int = 4, height: int = 4, rgb=(200, 10, 10)) -> bytes:
    """A small PNG of one colour (``rgb``: 3 channels, or 4 with alpha), or of ``rgb`` an array
    (height, width, channels) of 8-bit texels (OpenImageIO writes it: the test environment has no Pillow)."""
    import os
    import tempfile

    import OpenImageIO as oiio

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "t.png")
        out = oiio.ImageOutput.create(path)
        texels = np.asarray(rgb, dtype=np.uint8)
        if texels.ndim == 1:
            texels = np.tile(texels, (height, width, 1))
        height, width, channels = texels.shape
        spec = oiio.ImageSpec(width, height, channels, oiio.UINT8)
        spec.attribute("oiio:UnassociatedAlpha", 1)  # the texels as given (else OIIO divides RGB by alpha on write)
        out.open(path, spec)
        out.write_image(np.ascontiguousarray(texels))
        out.close()
        with open(path, "rb") as f:
            return f.read()
