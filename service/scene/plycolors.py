"""A PLY file's vertex colours, read beside the mesh (service/scene/meshfile.py reads its geometry).

A mesh with ``vertex_colors: true`` (service/scene/shapes.py) takes its PLY file's per-vertex
``red``/``green``/``blue`` (or ``r``/``g``/``b``, or ``diffuse_red``/``diffuse_green``/``diffuse_blue``)
as its ``colors``. How the numbers are read (a decision: the PLY format says nothing of colour spaces):

* integer properties (``uchar`` 0-255, the common case, also ``ushort`` …) are display colours, as the
  tools that write them mean them (MeshLab, photogrammetry and scanner software, Blender's exporter by
  default): sRGB-encoded, so divided by the type's maximum, then decoded to linear RGB by the sRGB
  transfer function (IEC 61966-2-1);
* ``float``/``double`` properties are linear RGB already, clamped to [0, 1].

Mitsuba 3 (3.9.1) takes a PLY's colours as the numbers they are: floats as linear RGB, as here, and
integers raw (a uchar 255 is a reflectance of 255; it warns that it expects [0, 1]); the importer
says so when it maps such a file (service/importers/mitsuba.py). glTF's COLOR_0 is linear in its file
(service/importers/gltf.py). The colours are the file's vertices' in the file's order, which is the
order both mesh readers keep, so that ``colors[i]`` belongs to ``vertices[i]``. Binary PLY is read
with numpy in place (the vertex element's record, located from the header), ASCII PLY by one parse
of the vertex lines.
"""

from __future__ import annotations

import warnings

import numpy as np

from .meshfile import MeshFileError, _ply_header, _ply_type, _wedge_list

COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def srgb_decode(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function undone (IEC 61966-2-1), float64."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def ply_vertex_colors(data: bytes, n_vertices: int | None = None) -> np.ndarray:
    """(n, 3) float64 linear RGB in [0, 1] of the PLY file's vertices, or MeshFileError naming what is
    missing; ``n_vertices``: the count the mesh reader found (checked: a colour per vertex)."""
    fmt, elements, at = _ply_header(data)
    if fmt in ("binary_little_endian", "binary_big_endian"):
        rgb = _binary(data, fmt, elements, at)
    else:
        rgb = _ascii(data, elements, at)
    if n_vertices is not None and len(rgb) != n_vertices:
        wedges = any(name == "face" and _wedge_list(props) >= 0 for name, _, props in elements)
        why = " (its per-corner texcoord list splits the vertices a colour belongs to: use one or the other)" if wedges else ""
        raise MeshFileError(f"the PLY file has {len(rgb)} vertex colours for {n_vertices} vertices{why}")
    return rgb


def ply_colors_are_integers(data: bytes) -> bool:
    """Whether the PLY file's vertex colour properties are of an integer type (read as sRGB bytes)."""
    fmt, elements, _ = _ply_header(data)
    _, _, props = _vertex_element(elements)
    return any(np.issubdtype(_ply_type(props[c][0], "<"), np.integer) for c in _color_columns(props))


def _decoded(columns: list[np.ndarray]) -> np.ndarray:
    out = []
    for c in columns:
        if np.issubdtype(c.dtype, np.integer):
            top = float(np.iinfo(c.dtype).max)
            out.append(srgb_decode(np.clip(c.astype(np.float64), 0.0, top) / top))
        else:
            out.append(np.clip(np.nan_to_num(c.astype(np.float64), nan=0.0), 0.0, 1.0))
    return np.stack(out, 1)


def _vertex_element(elements: list) -> tuple[int, int, list]:
    """(records before the vertices (ASCII: lines), the vertex count, its properties); the elements before it
    must have no list properties (records of one size: MeshFileError otherwise, a layout no exporter writes)."""
    before = 0
    for name, count, props in elements:
        if name == "vertex":
            if any(p[0] == "list" for p in props):
                raise MeshFileError("cannot read the PLY file's vertex colours: its vertex element has a list property")
            return before, count, props
        if any(p[0] == "list" for p in props):
            raise MeshFileError("cannot read the PLY file's vertex colours: an element with a list property precedes its vertices")
        before += count
    raise MeshFileError("cannot parse PLY mesh: no vertex element")


def _color_columns(props: list) -> tuple[int, int, int]:
    names = [p[1] for p in props]
    for triple in COLOR_NAMES:
        if all(n in names for n in triple):
            return tuple(names.index(n) for n in triple)  # type: ignore[return-value]
    raise MeshFileError("the PLY file has no vertex colours (red, green, blue properties of its vertices)")


def _binary(data: bytes, fmt: str, elements: list, at: int) -> np.ndarray:
    order = "<" if fmt == "binary_little_endian" else ">"
    _, count, props = _vertex_element(elements)
    cols = _color_columns(props)
    for name, n, pr in elements:
        if name == "vertex":
            break
        at += n * np.dtype([(p[1], _ply_type(p[0], order)) for p in pr]).itemsize if pr else 0
    rec = np.dtype([(p[1], _ply_type(p[0], order)) for p in props])
    if at + count * rec.itemsize > len(data):
        raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} vertex records, the file ends first")
    vertex = np.frombuffer(data, rec, count, at)
    return _decoded([vertex[props[c][1]] for c in cols])


def _ascii(data: bytes, elements: list, at: int) -> np.ndarray:
    """ASCII PLY: one record per line; the vertex lines' numbers in one parse."""
    before, count, props = _vertex_element(elements)
    cols = _color_columns(props)
    lines = data[at:].split(b"\n", before + count)[before : before + count]
    if len(lines) < count:
        raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} vertex records, the file ends first")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            flat = np.fromstring(b" ".join(lines), dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError) as e:
            raise MeshFileError(f"cannot parse PLY mesh: a vertex number does not parse ({e})") from None
    if flat.size != count * len(props):
        raise MeshFileError("cannot parse PLY mesh: a vertex line has another number of values than its properties")
    table = flat.reshape(count, len(props))
    return _decoded([table[:, c].astype(_ply_type(props[c][0], "<")) for c in cols])
