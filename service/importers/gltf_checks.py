"""glTF 2.0: the bounds checks, on the parsed JSON, before anything is decoded.

A glTF names its binary data in three levels: buffers (bytes: the GLB's BIN
chunk, a file, or a ``data:`` URI), buffer views (a byte range of a buffer,
with a stride) and accessors (``count`` elements of a type and component type
inside a view). `accessor_layout` checks one accessor's whole chain against
the declared lengths; `buffer_bytes` then checks that each buffer really holds
its declared ``byteLength``; only after both does `decode_accessor` read a
byte. Every refusal names the JSON path of what is wrong
(``accessors[3].count``). Sparse accessors are refused.
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass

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


def accessor_layout(doc: dict, index, where: str, types: tuple[str, ...], components: tuple[int, ...], max_count: int) -> Layout:
    """Check accessor ``index`` (named at ``where``) and its buffer view against the declared lengths."""
    acc = element(doc, "accessors", index, where)
    path = f"accessors[{index}]"
    if "sparse" in acc:
        raise ImportRefused(f"{path}.sparse ({where}): sparse accessors are not supported")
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
    if "bufferView" not in acc or acc["bufferView"] is None:
        return Layout(index, count, width, COMPONENTS[ctype], ctype, normalized, None, 0, width * size)
    bv_index = acc["bufferView"]
    view = element(doc, "bufferViews", bv_index, f"{path}.bufferView")
    bv_path = f"bufferViews[{bv_index}]"
    buffer_index = view.get("buffer")
    buffer = element(doc, "buffers", buffer_index, f"{bv_path}.buffer")
    buffer_length = integer(buffer.get("byteLength"), f"buffers[{buffer_index}].byteLength", 1)
    view_offset = integer(view.get("byteOffset", 0), f"{bv_path}.byteOffset")
    view_length = integer(view.get("byteLength"), f"{bv_path}.byteLength", 1)
    if view_offset + view_length > buffer_length:
        raise ImportRefused(
            f"{bv_path}: bytes [{view_offset}, {view_offset + view_length}) lie past the end of buffers[{buffer_index}] "
            f"({buffer_length} bytes)"
        )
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
    return Layout(index, count, width, COMPONENTS[ctype], ctype, normalized, buffer_index, view_offset + offset, stride)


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
    """(count, width) values, float64; normalized integers mapped to [0, 1] or [−1, 1]."""
    if layout.buffer is None:
        return np.zeros((layout.count, layout.width))
    dt = np.dtype(layout.dtype)
    raw = np.ndarray(
        shape=(layout.count, layout.width),
        dtype=dt,
        buffer=buffers[layout.buffer],
        offset=layout.start,
        strides=(layout.stride, dt.itemsize),
    )
    out = raw.astype(np.float64)
    if layout.normalized and layout.component_type in NORMALIZED_SCALE:
        out = np.maximum(out / NORMALIZED_SCALE[layout.component_type], -1.0)
    return out


def decode_indices(layout: Layout, buffers: dict[int, bytes]) -> np.ndarray:
    if layout.buffer is None:
        return np.zeros(layout.count, dtype=np.int64)
    dt = np.dtype(layout.dtype)
    raw = np.ndarray(shape=(layout.count,), dtype=dt, buffer=buffers[layout.buffer], offset=layout.start, strides=(layout.stride,))
    return raw.astype(np.int64)
