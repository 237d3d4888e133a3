"""glTF 2.0: the bounds checks, on the parsed JSON, before anything is decoded.

A glTF names its binary data in three levels: buffers (bytes: the GLB's BIN
chunk, a file, or a ``data:`` URI), buffer views (a byte range of a buffer,
with a stride) and accessors (``count`` elements of a type and component type
inside a view). `accessor_layout` checks one accessor's whole chain against
the declared lengths; `buffer_bytes` then checks that each buffer really holds
its declared ``byteLength``; only after both does `decode_accessor` read a
byte. Every refusal names the JSON path of what is wrong
(``accessors[3].count``). A sparse accessor (gltf-transform's `sparse`, Blender's
shape keys) is checked the same way: its ``sparse.indices`` and ``sparse.values``
views against their buffers, and at decoding each index against the count.
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass
from typing import cast

import numpy as np

from .errors import ImportRefused

COMPONENTS = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
NORMALIZED_SCALE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
MAX_BUFFER_BYTES = 1 << 30


def integer(value, where: str, minimum: int = 0) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ImportRefused(f"{where}: must be an integer >= {minimum}")
    return value


def element(doc: dict, key: str, index, where: str) -> dict:
    """``doc[key][index]`` as an object, or a refusal naming ``where``."""
    items = doc.get(key)
    if not isinstance(index, int) or isinstance(index, bool) or not isinstance(items, list) or not 0 <= index < len(items):
        n = len(items) if isinstance(items, list) else 0
        raise ImportRefused(f"{where}: {index!r} is not an index of {key} (the file has {n})")
    item = items[index]
    if not isinstance(item, dict):
        raise ImportRefused(f"{key}[{index}]: must be an object")
    return item


@dataclass(frozen=True)
class Layout:
    index: int
    count: int
    width: int
    dtype: str
    component_type: int
    normalized: bool
    buffer: int | None  # None: no buffer view (all zeros)
    start: int  # byte offset in the buffer
    stride: int
    sparse: Sparse | None = None  # values that replace some elements (glTF's sparse accessor)

    def buffers(self) -> set[int]:
        """The buffers decoding reads."""
        used = set() if self.buffer is None else {self.buffer}
        return used | ({self.sparse.index_buffer, self.sparse.value_buffer} if self.sparse else set())


@dataclass(frozen=True)
class Sparse:
    count: int
    index_dtype: str
    index_buffer: int
    index_start: int
    value_buffer: int
    value_start: int


def accessor_layout(doc: dict, index, where: str, types: tuple[str, ...], components: tuple[int, ...], max_count: int) -> Layout:
    """Check accessor ``index`` (named at ``where``) and its buffer view against the declared lengths."""
    acc = element(doc, "accessors", index, where)
    path = f"accessors[{index}]"
    kind = acc.get("type")
    if kind not in types:
        raise ImportRefused(f"{path}.type ({where}): {kind!r} where {' or '.join(types)} is expected")
    ctype = acc.get("componentType")
    if ctype not in components:
        raise ImportRefused(f"{path}.componentType ({where}): {ctype!r} is not one of {', '.join(map(str, components))} here")
    count = integer(acc.get("count"), f"{path}.count", 1)
    if count > max_count:
        raise ImportRefused(f"{path}.count ({where}): {count} exceeds the limit of {max_count}")
    width = WIDTH[kind]
    size = np.dtype(COMPONENTS[ctype]).itemsize
    normalized = bool(acc.get("normalized", False))
    sparse = _sparse(doc, acc, path, count, width * size) if "sparse" in acc else None
    if "bufferView" not in acc or acc["bufferView"] is None:
        return Layout(index, count, width, COMPONENTS[ctype], ctype, normalized, None, 0, width * size, sparse)
    bv_index = acc["bufferView"]
    buffer_index, view_offset, view_length = _view(doc, bv_index, f"{path}.bufferView")
    bv_path = f"bufferViews[{bv_index}]"
    view = doc["bufferViews"][bv_index]
    elem = width * size
    stride = view.get("byteStride")
    stride = elem if stride is None else integer(stride, f"{bv_path}.byteStride", 1)
    if stride < elem or stride % size or stride > 252 and stride != elem:
        raise ImportRefused(f"{bv_path}.byteStride: {stride} does not fit {path}'s {elem}-byte elements")
    offset = integer(acc.get("byteOffset", 0), f"{path}.byteOffset")
    if offset % size:
        raise ImportRefused(f"{path}.byteOffset: {offset} is not a multiple of its component size {size}")
    end = offset + stride * (count - 1) + elem
    if end > view_length:
        raise ImportRefused(
            f"{path} ({where}): {count} elements of {elem} bytes (stride {stride}) from byte {offset} end at byte {end}, "
            f"past the end of {bv_path} ({view_length} bytes)"
        )
    return Layout(index, count, width, COMPONENTS[ctype], ctype, normalized, buffer_index, view_offset + offset, stride, sparse)


def _view(doc: dict, bv_index, where: str) -> tuple[int, int, int]:
    """(buffer, byte offset, byte length) of buffer view ``bv_index``, checked to lie inside its buffer."""
    view = element(doc, "bufferViews", bv_index, where)
    bv_path = f"bufferViews[{bv_index}]"
    buffer_index = view.get("buffer")
    buffer = element(doc, "buffers", buffer_index, f"{bv_path}.buffer")  # (an int index, or refused)
    buffer_length = integer(buffer.get("byteLength"), f"buffers[{buffer_index}].byteLength", 1)
    view_offset = integer(view.get("byteOffset", 0), f"{bv_path}.byteOffset")
    view_length = integer(view.get("byteLength"), f"{bv_path}.byteLength", 1)
    if view_offset + view_length > buffer_length:
        raise ImportRefused(
            f"{bv_path}: bytes [{view_offset}, {view_offset + view_length}) lie past the end of buffers[{buffer_index}] "
            f"({buffer_length} bytes)"
        )
    return cast(int, buffer_index), view_offset, view_length


def _sparse(doc: dict, acc: dict, path: str, count: int, elem: int) -> Sparse:
    """An accessor's ``sparse`` block checked: at most ``count`` substitutions, its indices (unsigned byte,
    short or int) and values (``elem`` bytes each, tightly packed as glTF says) inside their buffer views."""
    sp = acc["sparse"]
    where = f"{path}.sparse"
    if not isinstance(sp, dict) or not isinstance(sp.get("indices"), dict) or not isinstance(sp.get("values"), dict):
        raise ImportRefused(f"{where}: must be an object with count, indices and values")
    n = integer(sp.get("count"), f"{where}.count", 1)
    if n > count:
        raise ImportRefused(f"{where}.count: {n} substitutions for {count} elements")
    ind, val = sp["indices"], sp["values"]
    itype = ind.get("componentType")
    if itype not in (5121, 5123, 5125):
        raise ImportRefused(f"{where}.indices.componentType: {itype!r} is not 5121, 5123 or 5125")
    places = []
    for part, size in ((ind, np.dtype(COMPONENTS[itype]).itemsize), (val, elem)):
        name = "indices" if part is ind else "values"
        buffer_index, view_offset, view_length = _view(doc, part.get("bufferView"), f"{where}.{name}.bufferView")
        offset = integer(part.get("byteOffset", 0), f"{where}.{name}.byteOffset")
        if offset + n * size > view_length:
            raise ImportRefused(
                f"{where}.{name}: {n} elements of {size} bytes from byte {offset} run past its buffer view ({view_length} bytes)"
            )
        places.append((buffer_index, view_offset + offset))
    return Sparse(n, COMPONENTS[itype], places[0][0], places[0][1], places[1][0], places[1][1])


def buffer_bytes(doc: dict, index: int, glb_blob: bytes | None, read_uri) -> bytes:
    """The bytes of buffer ``index``: the GLB's BIN chunk, a ``data:`` URI (size checked before decoding) or a file."""
    buf = element(doc, "buffers", index, f"buffers[{index}]")
    where = f"buffers[{index}]"
    length = integer(buf.get("byteLength"), f"{where}.byteLength", 1)
    if length > MAX_BUFFER_BYTES:
        raise ImportRefused(f"{where}.byteLength: {length} exceeds the limit of {MAX_BUFFER_BYTES} bytes")
    uri = buf.get("uri")
    if uri is None:
        if glb_blob is None or index != 0:
            raise ImportRefused(f"{where}: has no uri and is not the binary chunk of a .glb")
        data = glb_blob
    elif isinstance(uri, str) and uri.startswith("data:"):
        data = data_uri_bytes(uri, f"{where}.uri", length)
    else:
        data = read_uri(uri, f"{where}.uri")
    if len(data) < length:
        raise ImportRefused(f"{where}: holds {len(data)} bytes, fewer than its byteLength {length}")
    return data


def data_uri_bytes(uri: str, where: str, max_bytes: int) -> bytes:
    """Decode a base64 ``data:`` URI, its decoded size checked against ``max_bytes`` first."""
    head, sep, payload = uri.partition(",")
    if not sep or not head.endswith(";base64"):
        raise ImportRefused(f"{where}: only base64 data: URIs are supported")
    decoded = len(payload) * 3 // 4
    if decoded > max_bytes + 3:
        raise ImportRefused(f"{where}: the data: URI holds about {decoded} bytes, more than the {max_bytes} declared")
    try:
        return base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError) as e:
        raise ImportRefused(f"{where}: the data: URI is not valid base64 ({e})") from None


def decode_accessor(layout: Layout, buffers: dict[int, bytes]) -> np.ndarray:
    """(count, width) values, float64; normalized integers mapped to [0, 1] or [−1, 1]; a sparse
    accessor's substitutions applied (over zeros where it has no buffer view)."""
    dt = np.dtype(layout.dtype)
    if layout.buffer is None:
        out = np.zeros((layout.count, layout.width))
    else:
        raw = np.ndarray(
            shape=(layout.count, layout.width),
            dtype=dt,
            buffer=buffers[layout.buffer],
            offset=layout.start,
            strides=(layout.stride, dt.itemsize),
        )
        out = raw.astype(np.float64)
    sp = layout.sparse
    if sp is not None:
        at = np.frombuffer(buffers[sp.index_buffer], sp.index_dtype, sp.count, sp.index_start).astype(np.int64)
        bad = np.flatnonzero(at >= layout.count)
        if len(bad):
            raise ImportRefused(
                f"accessors[{layout.index}].sparse.indices: [{int(bad[0])}] = {int(at[bad[0]])} "
                f"is past the accessor's {layout.count} elements"
            )
        out[at] = np.frombuffer(buffers[sp.value_buffer], dt, sp.count * layout.width, sp.value_start).reshape(-1, layout.width)
    if layout.normalized and layout.component_type in NORMALIZED_SCALE:
        out = np.maximum(out / NORMALIZED_SCALE[layout.component_type], -1.0)
    return out


def decode_indices(layout: Layout, buffers: dict[int, bytes]) -> np.ndarray:
    if layout.sparse is not None:
        return decode_accessor(layout, buffers)[:, 0].astype(np.int64)
    if layout.buffer is None:
        return np.zeros(layout.count, dtype=np.int64)
    dt = np.dtype(layout.dtype)
    raw = np.ndarray(shape=(layout.count,), dtype=dt, buffer=buffers[layout.buffer], offset=layout.start, strides=(layout.stride,))
    return raw.astype(np.int64)
