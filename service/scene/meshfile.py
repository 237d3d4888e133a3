"""Reading triangle meshes from Wavefront OBJ and PLY files.

The common layouts are read over the whole file, with no Python loop per
vertex or face (a 1.3M-triangle binary PLY in well under a second): binary
PLY through `np.frombuffer` with the header parsed (the sizes it declares are
checked against the bytes there are before anything is read), OBJ by a C
scanner (service/scene/_objscan.c: the ``v``/``vt``/``vn``/``f`` lines' numbers in
one pass without the GIL, ~0.3 s for a 1.3M-triangle OBJ) or, where it is not
built or the file is not in the plain layout, by numpy splitting out those
lines once and parsing their numbers in one go (the same arrays, bit for bit;
``f`` corners as ``v``, ``v/t``, ``v//n`` or ``v/t/n``, negative indices
relative to the elements defined so far, polygons fan-triangulated). A binary PLY
with polygons of several sizes or other list properties is walked record by
record (each list at its own length; its corners gathered at once), and so is
an ASCII PLY, as the stream of numbers it is, once its face lines have been
checked to hold the corners they claim. An OBJ's byte order mark is dropped, and
``#`` comments after data, indented lines and ``\\`` continuations are made plain
(`_obj_plain`, line numbers kept) before the scanners read it; faces mixing corner
layouts (v, v/t, v//n, v/t/n) are read by the numpy reader's slower pass (`_mixed_corners`). An OBJ error names the line (``line 12
('f 1 2 9'): a corner's vertex index is out of range``).

Polygons are triangulated by the loader; vertex normals are kept when the
file has them (smooth shading) and dropped otherwise (flat shading from the
geometric normal); so are texture coordinates (OBJ ``vt``, PLY's). A file that does not parse, or holds no triangles, raises
`MeshFileError` with the reason; so does a vertex beyond ``max_coordinate``
when the caller gives that bound (the API does: a vertex at 1e308 is finite,
but no kernel can intersect it). Mesh files are read as they are, never
decompressed: a gzip'd OBJ or PLY does not parse, so it cannot inflate.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:  # the C OBJ scanner (setup.py builds it); without it the numpy reader reads every file
    from . import _objscan  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - a tree where the extension is not built
    _objscan = None


class MeshFileError(ValueError):
    pass


@dataclass
class MeshData:
    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64
    normals: np.ndarray | None  # (n, 3) float64 or None
    uvs: np.ndarray | None = None  # (n, 2) float64 or None
    warnings: tuple[str, ...] = ()  # what the file holds that the mesh leaves out (OBJ lines, concave polygons)
    colors: np.ndarray | None = None  # (n, 3) linear RGB: an OBJ's ``v x y z r g b`` (`load_obj_parts` only)


def _triangulate(faces) -> np.ndarray:
    """Fan-triangulate polygons (convex polygons, as OBJ and PLY files hold)."""
    arr = np.asarray(faces, dtype=object) if not isinstance(faces, np.ndarray) else faces
    if isinstance(arr, np.ndarray) and arr.dtype != object and arr.ndim == 2:
        k = arr.shape[1]
        if k < 3:
            raise MeshFileError("the mesh file has faces with fewer than 3 vertices")
        arr = arr.astype(np.int64)
        return np.concatenate([arr[:, [0, i, i + 1]] for i in range(1, k - 1)]) if k > 3 else arr
    tris: list[tuple[int, int, int]] = []
    for poly in faces:
        poly = [int(i) for i in poly]
        if len(poly) < 3:
            raise MeshFileError("the mesh file has faces with fewer than 3 vertices")
        tris.extend((poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1))
    return np.asarray(tris, np.int64).reshape(-1, 3)


def _parts(data: bytes, fmt: str) -> list[dict]:
    """trimesh's keyword dictionaries, one per object in the file."""
    from trimesh.exchange.obj import load_obj
    from trimesh.exchange.ply import load_ply

    stream = io.BytesIO(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if fmt == "ply":
            return [load_ply(stream)]
        loaded = load_obj(io.TextIOWrapper(stream, encoding="utf-8", errors="replace"))
        return list(loaded.get("geometry", {}).values()) if "geometry" in loaded else [loaded]


def _read(source: str | Path | bytes) -> bytes:
    if isinstance(source, (bytes, bytearray)):
        return bytes(source)
    path = Path(source)
    if not path.is_file():
        raise MeshFileError(f"mesh file not found: {path}")
    return path.read_bytes()


def load_mesh(source: str | Path | bytes, format: str, max_coordinate: float | None = None, max_triangles: int | None = None) -> MeshData:
    """Load an OBJ or PLY mesh from a path or from the file's bytes. With ``max_triangles``, an OBJ
    whose faces make more triangles is refused from the scanner's count, before any array is made."""
    fmt = format.lower()
    if fmt not in ("obj", "ply"):
        raise MeshFileError(f"unsupported mesh format {format!r} (obj or ply)")
    data = _read(source)
    named = "" if isinstance(source, (bytes, bytearray)) else f"{source}: "  # bytes: the caller names the file
    try:
        try:
            mesh = _obj_fast(data, max_triangles) if fmt == "obj" else _ply_fast(data)
        except _Unsupported:
            mesh = _load_general(data, fmt)
    except MeshFileError as e:
        raise MeshFileError(f"{named}{e}") from None
    except Exception as e:  # the loaders raise many kinds on malformed input
        raise MeshFileError(f"{named}cannot parse {fmt.upper()} mesh: {e}") from None
    return _checked(mesh, max_coordinate)


def _load_general(data: bytes, fmt: str) -> MeshData:
    """Any layout trimesh reads (the fast readers' fallback)."""
    parts = _parts(data, fmt)
    vertices, faces, normals, uvs = [], [], [], []
    offset = 0
    keep_normals = keep_uvs = True
    for part in parts:
        v = np.asarray(part.get("vertices", np.zeros((0, 3))), np.float64).reshape(-1, 3)
        f = part.get("faces")
        if f is None or len(f) == 0:
            continue
        f = _triangulate(f)
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshFileError("the mesh file has faces that are not triangles and could not be triangulated")
        if f.min() < 0 or f.max() >= len(v):
            raise MeshFileError("the mesh file has face indices out of range")
        n = part.get("vertex_normals")
        if n is None or np.asarray(n).shape != v.shape:
            keep_normals = False
        else:
            normals.append(np.asarray(n, np.float64))
        uv = getattr(part.get("visual"), "uv", None)
        if uv is None or np.asarray(uv).shape != (len(v), 2):
            keep_uvs = False
        else:
            uvs.append(np.asarray(uv, np.float64))
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    if not faces:
        raise MeshFileError("the mesh file holds no triangles")
    return MeshData(
        vertices=np.concatenate(vertices),
        faces=np.concatenate(faces),
        normals=np.concatenate(normals) if keep_normals and normals else None,
        uvs=np.concatenate(uvs) if keep_uvs and uvs else None,
    )


def _checked(mesh: MeshData, max_coordinate: float | None) -> MeshData:
    """The checks every mesh passes, whichever reader read it."""
    v, f = mesh.vertices, mesh.faces
    if len(f) == 0:
        raise MeshFileError("the mesh file holds no triangles")
    if not np.all(np.isfinite(v)):
        raise MeshFileError("the mesh file has non-finite vertex coordinates")
    if max_coordinate is not None and v.size and float(np.abs(v).max()) > max_coordinate:
        raise MeshFileError(
            f"the mesh file has a vertex coordinate of {float(np.abs(v).max()):g}, beyond the limit max_coordinate={max_coordinate}"
        )
    n = mesh.normals
    if n is not None and (n.shape != v.shape or not np.all(np.isfinite(n))):
        n = None
    uv = mesh.uvs
    if uv is not None and (uv.shape != (len(v), 2) or not np.all(np.isfinite(uv))):
        uv = None
    return MeshData(vertices=v, faces=np.asarray(f, np.int64), normals=n, uvs=uv, warnings=mesh.warnings, colors=mesh.colors)


# ---- fast paths: numpy over the whole file, no Python loop per vertex or face ----------


class _Unsupported(Exception):
    """A layout the fast readers leave to a slower one (rare: mixed OBJ corner layouts to
    trimesh, binary PLY with polygons of several sizes or extra list properties to
    `_ply_binary_walk`)."""


_WS = np.zeros(256, bool)
_WS[[9, 10, 11, 12, 13, 32]] = True


def _numbers(body: bytes) -> np.ndarray:
    """Every whitespace-separated number of ``body`` (float64), or MeshFileError."""
    if not body.strip():
        return np.zeros(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a token that is no number: "could not be read to its end"
        try:
            return np.fromstring(body, dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError) as e:
            raise MeshFileError(f"cannot parse OBJ mesh: a number does not parse ({e})") from None


def _integers(body: bytes) -> np.ndarray:
    """Every whitespace-separated integer of ``body`` (int64), by digit arithmetic in numpy
    (strtod per token is most of an OBJ's parse time), or MeshFileError."""
    arr = np.frombuffer(body, np.uint8)
    ws = _WS[arr]
    starts = _token_starts(arr)
    if len(starts) == 0:
        return np.zeros(0, np.int64)
    end = ws.copy()
    end[:-1] = ~ws[:-1] & ws[1:]
    end[-1] = not ws[-1]
    ends = np.flatnonzero(end) + 1  # one past each token's last byte
    sign = arr[starts] == ord("-")
    first = starts + (sign | (arr[starts] == ord("+")))
    if (ends - first > 15).any() or (ends <= first).any():
        raise MeshFileError("cannot parse OBJ mesh: a face index is not an integer")
    # right-aligned digit columns, one pass per digit position (a token is <= 15 digits)
    width = int((ends - first).max())
    value = np.zeros(len(starts), np.int64)
    bad = np.zeros(len(starts), bool)
    for j in range(width):
        pos = ends - width + j
        ok = pos >= first
        digit = arr[np.where(ok, pos, 0)].astype(np.int64) - ord("0")
        bad |= ok & ((digit < 0) | (digit > 9))
        value = np.where(ok, value * 10 + digit, value)
    if bad.any():
        raise MeshFileError("cannot parse OBJ mesh: a face index is not an integer")
    return np.where(sign, -value, value)


def _token_starts(arr: np.ndarray) -> np.ndarray:
    """Byte positions where a whitespace-separated token starts."""
    ws = _WS[arr]
    start = ~ws
    start[1:] &= ws[:-1]
    return np.flatnonzero(start)


def _obj_lines(data: bytes):
    """Line starts, ends and kinds ('v', 'vt', 'vn', 'f', other) of an OBJ file."""
    buf = np.frombuffer(data if data.endswith(b"\n") else data + b"\n", np.uint8)
    nl = np.flatnonzero(buf == 10)
    starts = np.concatenate([[0], nl + 1])
    ends = np.concatenate([nl, [len(buf)]])
    pad = np.concatenate([buf, np.zeros(3, np.uint8)])
    c0, c1, c2 = pad[starts], pad[starts + 1], pad[starts + 2]
    sp1, sp2 = _WS[c1], _WS[c2]
    kinds = {
        "v": (c0 == ord("v")) & sp1,
        "vt": (c0 == ord("v")) & (c1 == ord("t")) & sp2,
        "vn": (c0 == ord("v")) & (c1 == ord("n")) & sp2,
        "f": (c0 == ord("f")) & sp1,
    }
    blank_crlf = (c0 == 13) & (ends == starts + 1)  # a CRLF file's empty line (3ds Max writes them): not indented
    if (_WS[c0] & (ends > starts) & ~blank_crlf).any() or (buf == ord("\\")).any():
        raise _Unsupported  # indented lines or line continuations: the general reader
    return buf, starts, ends, kinds


def _body(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, mask: np.ndarray, skip: int) -> tuple[bytes, int]:
    """The lines of ``mask`` without their first ``skip`` bytes, each ending in a newline
    (``buf`` ends in one: `_obj_lines` sees to it)."""
    n = int(mask.sum())
    if n == 0:
        return b"", 0
    keep = np.repeat(mask, ends - starts + 1)[: len(buf)]  # every byte of the lines, newlines included
    first = starts[mask]
    for j in range(skip):
        keep[first + j] = False
    return buf[keep].tobytes(), n


def _per_line_tokens(body: bytes, n_lines: int) -> tuple[np.ndarray, np.ndarray]:
    """(token starts, tokens per line) of a newline-terminated body."""
    arr = np.frombuffer(body, np.uint8)
    ts = _token_starts(arr)
    line_of_byte_nl = np.flatnonzero(arr == 10)
    line = np.searchsorted(line_of_byte_nl, ts)
    return ts, np.bincount(line, minlength=n_lines)


def _obj_vectors(buf, starts, ends, mask, skip: int, width: int, what: str) -> np.ndarray:
    """(n, width) leading components of each line of ``mask`` (extra components ignored)."""
    body, n = _body(buf, starts, ends, mask, skip)
    if n == 0:
        return np.zeros((0, width))
    _, counts = _per_line_tokens(body, n)
    rows = np.flatnonzero(mask)
    if (counts < width).any():
        row = int(rows[np.flatnonzero(counts < width)[0]])
        raise MeshFileError(f"{_row_text(buf, starts, ends, row)}: cannot parse OBJ mesh: a '{what}' line has fewer than {width} numbers")
    try:
        flat = _numbers(body)
    except MeshFileError:
        flat = np.zeros(0)
    if len(flat) != counts.sum():
        line = _row_text(buf, starts, ends, _first_unparsed(buf, starts, ends, rows, skip))
        raise MeshFileError(f"{line}: cannot parse OBJ mesh: a '{what}' line does not parse")
    first = np.cumsum(counts) - counts
    return flat[first[:, None] + np.arange(width)[None, :]]


def _obj_fast(data: bytes, max_triangles: int | None = None) -> MeshData:
    data, v, vt, vn, idx, corners = _obj_scanned(data, max_triangles)
    mesh = _obj_mesh_named(data, v, vt, vn, idx, corners)
    notes = _obj_ignored(data) + _concave_note(data, v, idx, corners)
    return MeshData(mesh.vertices, mesh.faces, mesh.normals, mesh.uvs, notes)


def _obj_scanned(data: bytes, max_triangles: int | None):
    """(the plain file, v, vt, vn, corner rows, corners per face): `_obj_scan_numpy`'s arrays, read by the
    C scanner where it takes the file, the coordinates checked finite (the line named)."""
    if data.startswith(_BOM):  # (Windows tools write one; it hid the first line's ``v``)
        data = data[3:]
    scanned = _obj_scan_c(data, max_triangles=max_triangles)
    if scanned is None:  # not the plain layout (or no scanner): made plain where it can be, then read
        plain = _obj_plain(data)
        if plain is not data:
            data, scanned = plain, _obj_scan_c(plain, max_triangles=max_triangles)
    v, vt, vn, idx, corners = scanned if scanned is not None else _obj_scan_numpy(data)
    if not np.all(np.isfinite(v)):
        line = _obj_line(data, "v", int(np.flatnonzero(~np.isfinite(v).all(1))[0]))
        raise MeshFileError(f"{line}: a vertex coordinate is non-finite (nan or inf)")
    return data, v, vt, vn, idx, corners


def _obj_mesh_named(data: bytes, v, vt, vn, idx, corners) -> MeshData:
    """`_obj_mesh`, an out-of-range corner named by its line."""
    try:
        return _obj_mesh(v, vt, vn, idx, corners)
    except _BadCorner as e:
        raise MeshFileError(
            f"{_obj_line(data, 'f', e.face)}: a corner's {e.what} index is out of range (the file has {e.have}; "
            "OBJ indices count from 1, negative ones back from the last defined)"
        ) from None


@dataclass
class ObjParts:
    """An OBJ file's faces grouped by the material ``usemtl`` names before them (None: none named yet),
    in the order the materials first appear; each part's vertices are the ones its faces use."""

    parts: list[tuple[str | None, MeshData]]
    mtllibs: list[str]  # the ``mtllib`` lines' text, in order (a name may hold spaces: Blender's)
    warnings: tuple[str, ...]


def load_obj_parts(source: str | Path | bytes, max_coordinate: float | None = None, max_triangles: int | None = None) -> ObjParts:
    """The OBJ scene importer's reader (service/importers/obj.py): `load_mesh`'s triangles, split by
    material. A file of mixed corner layouts (trimesh's) is one part under its first material (warning)."""
    data = _read(source)
    named = "" if isinstance(source, (bytes, bytearray)) else f"{source}: "
    try:
        try:
            data, v, vt, vn, idx, corners = _obj_scanned(data, max_triangles)
        except _Unsupported:
            data = _obj_plain(data[3:] if data.startswith(_BOM) else data)
            materials, mtllibs = _obj_statements(data)
            whole = _checked(_load_general(data, "obj"), max_coordinate)
            note = "faces of several corner layouts (v, v/t, v//n, v/t/n) mixed: one part, one material"
            return ObjParts([(materials[0][1] if materials else None, whole)], mtllibs, (note,))
        _obj_mesh_named(data, v, vt, vn, idx, corners)  # (every corner checked, the line named)
        materials, mtllibs = _obj_statements(data)
        _, _, _, kinds = _obj_lines(data)
        names: list[str | None] = [None] + [name for _, name in materials]
        # each face's usemtl: 0 before any, k after the k-th
        which = np.searchsorted(np.asarray([row for row, _ in materials], np.int64), np.flatnonzero(kinds["f"]))
        order: list[str | None] = []
        ks, first = np.unique(which, return_index=True)
        for k in ks[np.argsort(first)]:
            if names[int(k)] not in order:
                order.append(names[int(k)])
        colors = _obj_colors(data, len(v))
        vc = v if colors is None else np.concatenate([v, colors], 1)  # (the colours ride along as columns)
        # Each face's part, then the faces and corners sorted by part once (stable: file order within a part). A mask
        # per part was parts x faces: 10^5 usemtl names over 10^5 faces (a 1.7 MB file) took minutes.
        part_index = {name: i for i, name in enumerate(order)}
        face_part = np.asarray([part_index.get(name, -1) for name in names], np.int64)[which]  # (-1: a usemtl no face follows)
        corner_part = np.repeat(face_part, corners)
        faces_by_part, corners_by_part = np.argsort(face_part, kind="stable"), np.argsort(corner_part, kind="stable")
        face_bounds = np.searchsorted(face_part[faces_by_part], np.arange(len(order) + 1))
        corner_bounds = np.searchsorted(corner_part[corners_by_part], np.arange(len(order) + 1))
        parts = []
        for p, label in enumerate(order):
            faces = faces_by_part[face_bounds[p] : face_bounds[p + 1]]
            rows = corners_by_part[corner_bounds[p] : corner_bounds[p + 1]]
            mesh = _compact(_obj_mesh(vc, vt, vn, idx[rows], corners[faces]))
            if colors is not None:
                mesh.colors, mesh.vertices = mesh.vertices[:, 3:], np.ascontiguousarray(mesh.vertices[:, :3])
            parts.append((label, _checked(mesh, max_coordinate)))
    except MeshFileError as e:
        raise MeshFileError(f"{named}{e}") from None
    notes = _obj_ignored(data) + _concave_note(data, v, idx, corners)
    return ObjParts(parts, mtllibs, notes)


def _obj_statements(data: bytes) -> tuple[list[tuple[int, str]], list[str]]:
    """((row, name) of each ``usemtl`` line, the text of each ``mtllib`` line) of a plain OBJ file."""
    buf, starts, ends, _ = _obj_lines(data)
    pad = np.frombuffer(data + b"\n" * 8, np.uint8)
    found: dict[str, list] = {"usemtl": [], "mtllib": []}
    for key in found:
        hit = _WS[pad[starts + len(key)]]
        for j, byte in enumerate(key.encode()):
            hit &= pad[starts + j] == byte
        for row in np.flatnonzero(hit):
            text = bytes(buf[starts[row] + len(key) : ends[row]]).decode("utf-8", "replace").strip()
            found[key].append((int(row), text))
    return found["usemtl"], [text for _, text in found["mtllib"] if text]


def _obj_colors(data: bytes, n_vertices: int) -> np.ndarray | None:
    """(n, 3) linear RGB of ``v x y z r g b`` lines (MeshLab, ZBrush exports, photogrammetry tools), or None
    where not every ``v`` line has them (6 or 7 numbers). The numbers are display colours in [0, 1], as the
    tools that write them mean them (MeshLab writes its sRGB bytes / 255; Blender's importer reads them as
    sRGB): clamped, then decoded by the sRGB transfer function, as PLY's integer colours are."""
    buf, starts, ends, kinds = _obj_lines(data)
    first = np.flatnonzero(kinds["v"])[:1]
    if not len(first) or len(bytes(buf[starts[first[0]] : ends[first[0]]]).split()) < 7:
        return None
    body, n = _body(buf, starts, ends, kinds["v"], 1)
    _, counts = _per_line_tokens(body, n)
    if n != n_vertices or not np.isin(counts, (6, 7)).all():
        return None
    flat = _numbers(body)
    at = np.cumsum(counts) - counts
    rgb = np.clip(flat[at[:, None] + np.arange(3, 6)], 0.0, 1.0)
    return np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)


def _compact(mesh: MeshData) -> MeshData:
    """The mesh with only the vertices its faces use."""
    used, faces = np.unique(mesh.faces, return_inverse=True)
    pick = lambda a: None if a is None else a[used]  # noqa: E731
    return MeshData(mesh.vertices[used], faces.reshape(-1, 3), pick(mesh.normals), pick(mesh.uvs))


_BOM = b"\xef\xbb\xbf"


def _obj_plain(data: bytes) -> bytes:
    """The file in the plain layout the scanners read, each line where it was (errors name the file's
    lines), or ``data`` itself where it is plain already: ``#`` comments after data dropped, indented
    lines unindented and ``\\`` line continuations joined (a continued line onto its last physical
    line, the lines it came from left empty). Mitsuba 3 reads trailing comments and indentation too;
    it does not join continuations. (Only files the C scanner leaves come here: a Python pass.)"""
    indented = data[:1] in (b" ", b"\t") or b"\n " in data or b"\n\t" in data
    trailing_comment = any(data.find(ws + b"#") >= 0 for ws in (b" ", b"\t")) or (data.find(b"#", 1) >= 0 and _comment_after_data(data))
    if not (indented or trailing_comment or b"\\" in data):
        return data
    out, pending, held = [], b"", 0
    for line in data.split(b"\n"):
        core = line.split(b"#", 1)[0].strip()
        if core.endswith(b"\\"):
            pending += core[:-1] + b" "
            held += 1
            continue
        out += [b""] * held + [pending + core]
        pending, held = b"", 0
    if held:
        out += [b""] * (held - 1) + [pending]
    return b"\n".join(out)


def _comment_after_data(data: bytes) -> bool:
    """Whether a ``#`` stands after other bytes on its line (``v 1 2 3#c``), not only at line starts."""
    at = data.find(b"#", 1)
    while at >= 0:
        if data[at - 1 : at] != b"\n":
            return True
        at = data.find(b"#", at + 1)
    return False


def _row_text(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, row: int) -> str:
    """'line L (`text`)' of line ``row`` (0-based) of a file split by `_obj_lines`."""
    text = bytes(buf[starts[row] : ends[row]]).decode("utf-8", "replace").strip()
    return f"line {row + 1} ({text[:60]!r})"


def _first_unparsed(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray, skip: int, kind=float) -> int:
    """The first of ``rows`` whose numbers (after ``skip`` bytes; ``int``: face corners' v/t/n fields) do
    not all parse (an error's line; a Python pass, on the error path only)."""
    for row in rows:
        words = bytes(buf[starts[row] + skip : ends[row]]).split()
        try:
            [kind(f) for w in words for f in (w.split(b"/") if kind is int else [w]) if f or kind is float]
        except ValueError:
            return int(row)
    return int(rows[0])


def _obj_line(data: bytes, kind: str, n: int) -> str:
    """'line L (`text`)' of the ``n``-th (0-based) line of ``kind`` ('v', 'f', …) of a plain OBJ file."""
    buf, starts, ends, kinds = _obj_lines(data)
    return _row_text(buf, starts, ends, int(np.flatnonzero(kinds[kind])[n]))


# element lines OBJ defines that a triangle mesh has no use for, with what they hold
_OBJ_IGNORED = {"l": "polylines", "p": "points", "curv": "curves", "curv2": "curves", "surf": "free-form surfaces"}


def _obj_ignored(data: bytes) -> tuple[str, ...]:
    """A warning per kind of OBJ element line that is not a face (``l``, ``p``, free-form), naming its
    first line (the C scanner counts them in one pass; numpy over the line starts without it)."""
    if _objscan is not None and hasattr(_objscan, "ignored"):
        found = [(k, n, first) for k, n, first in _objscan.ignored(data) if n]
    else:
        _, starts, _, _ = _obj_lines(data)
        pad = np.frombuffer(data + b"\n" * 8, np.uint8)
        found = []
        for key in _OBJ_IGNORED:
            hit = _WS[pad[starts + len(key)]]
            for j, byte in enumerate(key.encode()):
                hit &= pad[starts + j] == byte
            rows = np.flatnonzero(hit)
            if len(rows):
                found.append((key, len(rows), int(rows[0]) + 1))
    return tuple(f"line {first}: {n} '{k}' line(s) ({_OBJ_IGNORED[k]}) ignored: only faces are rendered" for k, n, first in found)


def _concave_note(data: bytes, v: np.ndarray, idx: np.ndarray, corners: np.ndarray) -> tuple[str, ...]:
    """A warning naming the first polygon whose fan from its first corner folds over (a concave polygon
    whose first corner does not see all the others). Polygons are fan-triangulated as Mitsuba 3's OBJ
    reader does (so an imported Mitsuba scene has its triangles); such a fan covers part of the plane
    twice. A fan triangle folds when its normal points against the polygon's (the sum of the fan's cross
    products is twice the polygon's vector area, whatever the triangulation), so a bent quad of a curved
    surface does not count. ``idx``: the corner rows (first column: the vertex, checked in range)."""
    if not len(corners) or int(corners.max()) <= 3:
        return ()
    if _objscan is not None and hasattr(_objscan, "folded"):
        n, first = _objscan.folded(np.ascontiguousarray(v, np.float64), np.ascontiguousarray(idx, np.int64), idx.shape[1], corners)
    else:
        n, first = _folded_numpy(v, idx[:, 0], corners)
    if not n:
        return ()
    return (
        f"{_obj_line(data, 'f', int(first))}: {n} concave polygon(s) fan-triangulated from their first corner, "
        "as Mitsuba 3 triangulates them: the fan folds over part of the polygon (triangulate them in the exporter)",
    )


def _folded_numpy(v: np.ndarray, vi: np.ndarray, corners: np.ndarray) -> tuple[int, int]:
    """`_objscan.folded` in numpy: (polygons whose fan folds, the first one or -1)."""
    first_corner = np.cumsum(corners) - corners
    n_tri = corners - 2
    face = np.repeat(np.arange(len(corners)), n_tri)
    i = np.arange(int(n_tri.sum())) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
    a = first_corner[face]
    p0, p1, p2 = v[vi[a]], v[vi[a + i]], v[vi[a + i + 1]]
    c = np.cross(p1 - p0, p2 - p0)
    area = np.zeros((len(corners), 3))
    np.add.at(area, face, c)
    d = np.einsum("ij,ij->i", c, area[face])
    bad = (d < 0) & (d * d > 1e-18 * np.einsum("ij,ij->i", c, c) * np.einsum("ij,ij->i", area[face], area[face]))
    faces = np.unique(face[bad & (corners[face] > 3)])
    return len(faces), int(faces[0]) if len(faces) else -1


class _BadCorner(Exception):
    """A face corner that refers past the file's v, vt or vn lines (`_obj_fast` names its line)."""

    def __init__(self, face: int, what: str, have: str):
        super().__init__(what)
        self.face, self.what, self.have = face, what, have


# Files from this size on are scanned as two parts at once (cut at a line start), each on a
# thread of its own: the scanner runs without the GIL, so a 1.3M-triangle OBJ (56 MB) reads in
# about half the wall time on two cores. The arrays are the one-part scan's, bit for bit.
_OBJ_SPLIT_BYTES = 4 << 20
# (an extension built before fill took `base` scans in one part)
_OBJSCAN_TAKES_PARTS = _objscan is not None and "base=" in (_objscan.fill.__doc__ or "")


def _obj_scan_c(data: bytes, split_bytes: int = _OBJ_SPLIT_BYTES, max_triangles: int | None = None):
    """`_obj_scan_numpy`'s arrays from the C scanner (service/scene/_objscan.c: one pass,
    without the GIL, ~8x faster), or None where it is not built or leaves the file to numpy
    (anything but the plain layout: numpy then names the reason, or hands it to trimesh).
    A file of ``split_bytes`` or more is scanned as two parts on two threads."""
    if _objscan is None:
        return None
    view = memoryview(data).cast("B")
    cut = data.find(b"\n", len(data) // 2) + 1 if len(data) >= split_bytes and _OBJSCAN_TAKES_PARTS else 0
    parts = [view[:cut], view[cut:]] if 0 < cut < len(data) else [view]
    with _scan_threads(len(parts)) as run:
        counted = run(_objscan.count, [(p,) for p in parts])
        if any(c is None for c in counted):
            return None
        layouts = {c[5] for c in counted if c[5]}  # (0: a part without faces)
        if len(layouts) != 1:
            return None  # no faces, or two corner layouts: the numpy reader says which
        k = layouts.pop()
        n_v, n_vt, n_vn, n_f, n_corners = (sum(c[i] for c in counted) for i in range(5))
        # Fan triangulation makes corners - 2 triangles of a face. Refused here, a 60 MB line of
        # 3e7 corners costs one scan, not the 2.4 GiB of arrays its parse held before the count.
        if max_triangles is not None and n_corners - 2 * n_f > max_triangles:
            raise MeshFileError(f"the faces make {n_corners - 2 * n_f} triangles, more than the limit max_triangles={max_triangles}")
        v, vt, vn = np.empty((n_v, 3)), np.empty((n_vt, 2)), np.empty((n_vn, 3))
        idx, sizes = np.empty((n_corners, k), np.int64), np.empty(n_f, np.int64)
        jobs, at = [], [0, 0, 0, 0, 0]  # each part fills its own rows; relative indices count back over the parts before
        for part, c in zip(parts, counted, strict=True):
            rows = (v[at[0] : at[0] + c[0]], vt[at[1] : at[1] + c[1]], vn[at[2] : at[2] + c[2]])
            out = (*rows, idx[at[4] : at[4] + c[4]], sizes[at[3] : at[3] + c[3]])
            base = (tuple(at[:3]),) if len(parts) > 1 else ()  # (one part: the call an older extension takes)
            jobs.append((part, (*c[:5], k), *out, *base))
            at = [a + n for a, n in zip(at, c[:5], strict=True)]
        if not all(run(_objscan.fill, jobs)):
            return None
    return v, vt, vn, idx, sizes


@contextlib.contextmanager
def _scan_threads(n: int):
    """``run(fn, argument tuples)``: the calls' results, on ``n`` threads (n > 1) or this one."""
    if n == 1:
        yield lambda fn, calls: [fn(*a) for a in calls]
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n, thread_name_prefix="clfarm-objscan") as pool:
        yield lambda fn, calls: list(pool.map(lambda a: fn(*a), calls))


def _obj_scan_numpy(data: bytes):
    """(v, vt, vn, corner indices (0-based, -1 absent; one row of k per corner), corners per face)."""
    buf, starts, ends, kinds = _obj_lines(data)
    v = _obj_vectors(buf, starts, ends, kinds["v"], 1, 3, "v")
    vt = _obj_vectors(buf, starts, ends, kinds["vt"], 2, 2, "vt")
    vn = _obj_vectors(buf, starts, ends, kinds["vn"], 2, 3, "vn")
    fmask = kinds["f"]
    body, n_f = _body(buf, starts, ends, fmask, 1)
    if n_f == 0:
        raise MeshFileError("the mesh file holds no triangles")
    arr = np.frombuffer(body, np.uint8)
    ts, corners = _per_line_tokens(body, n_f)
    if (corners < 3).any():
        raise MeshFileError(f"{_obj_line(data, 'f', int(np.flatnonzero(corners < 3)[0]))}: a face with fewer than 3 vertices")
    slash = np.flatnonzero(arr == ord("/"))
    per_token = np.bincount(np.searchsorted(ts, slash, side="right") - 1, minlength=len(ts))
    k = int(per_token[0]) + 1 if len(ts) else 1
    if (per_token > 2).any():
        raise MeshFileError("cannot parse OBJ mesh: a face corner has more than three fields (v/t/n)")
    try:
        if (per_token != k - 1).any():
            idx = _mixed_corners(body, len(ts))
            k = 3
        else:
            flat = _integers(body.replace(b"//", b"/0/").replace(b"/", b" "))
            if len(flat) != len(ts) * k:
                raise MeshFileError("cannot parse OBJ mesh: a face index is not an integer")
            idx = flat.reshape(-1, k)  # one row per corner: v [t [n]], 1-based, 0: absent
    except MeshFileError:
        row = _first_unparsed(buf, starts, ends, np.flatnonzero(fmask), 1, int)
        raise MeshFileError(f"{_row_text(buf, starts, ends, row)}: cannot parse OBJ mesh: a face index is not an integer") from None
    # negative indices count back from the last element defined before the face's line
    line_f = np.repeat(np.arange(n_f), corners)
    before = [np.cumsum(kinds[name])[fmask][line_f] for name in ("v", "vt", "vn")[:k]]
    for j in range(k):
        col = idx[:, j]
        idx[:, j] = np.where(col < 0, before[j] + col, col - 1)
    return v, vt, vn, idx, corners


def _mixed_corners(body: bytes, n_corners: int) -> np.ndarray:
    """(corners, 3) v/t/n fields of faces whose corners mix layouts (Blender writes a UV-mapped object's
    ``f 1/1/1`` and an unmapped one's ``f 5//1`` into one file), 0 where a field is absent. A Python pass
    over the corners (rare files; trimesh read them before, and triangulated and dropped attributes its way)."""
    rows = np.zeros((n_corners, 3), np.int64)
    try:
        for i, token in enumerate(body.split()):
            for j, field in enumerate(token.split(b"/")):
                if field:
                    rows[i, j] = int(field)
    except ValueError:
        raise MeshFileError("cannot parse OBJ mesh: a face index is not an integer") from None
    return rows


def _obj_mesh(v, vt, vn, idx, corners) -> MeshData:
    """The mesh of scanned OBJ arrays: indices checked, polygons fan-triangulated."""
    n_f, k = len(corners), idx.shape[1]
    vi = idx[:, 0]
    face_of = np.cumsum(corners)  # (a corner's face: searchsorted of its row, side right)
    for j, (name, have) in enumerate((("vertex", len(v)), ("texture coordinate", len(vt)), ("normal", len(vn)))[:k]):
        col = idx[:, j]
        # -1: a field left empty or 0 (v//n's middle one: absent; a vertex's 0 is refused)
        bad = np.flatnonzero((col >= have) | (col < (0 if j == 0 else -1)))
        if len(bad):
            raise _BadCorner(int(np.searchsorted(face_of, bad[0], side="right")), name, f"{have} {('v', 'vt', 'vn')[j]} lines")
    # fan-triangulate each polygon: (c0, ci, ci+1)
    first = np.cumsum(corners) - corners
    n_tri = corners - 2
    tri_line = np.repeat(np.arange(n_f), n_tri)
    i = np.arange(int(n_tri.sum())) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
    a = first[tri_line]
    corner_of = np.stack([a, a + i, a + i + 1], 1)  # (m, 3) corner rows
    cols = [vi]
    uv_ok = k >= 2 and len(vt) > 0 and (idx[:, 1] >= 0).all() and idx[:, 1].max() < len(vt)
    n_ok = k == 3 and len(vn) > 0 and (idx[:, 2] >= 0).all() and idx[:, 2].max() < len(vn)
    if uv_ok:
        cols.append(idx[:, 1])
    if n_ok:
        cols.append(idx[:, 2])
    same = all(np.array_equal(c, vi) for c in cols[1:]) and (not uv_ok or len(vt) == len(v)) and (not n_ok or len(vn) == len(v))
    if same:
        faces = vi[corner_of]
        return MeshData(vertices=v, faces=faces, normals=vn if n_ok else None, uvs=vt if uv_ok else None)
    # corners whose attributes differ: one vertex per distinct (v, vt, vn) combination
    keys = np.stack(cols, 1)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    j = 1
    uvs = normals = None
    if uv_ok:
        uvs = vt[uniq[:, j]]
        j += 1
    if n_ok:
        normals = vn[uniq[:, j]]
    return MeshData(vertices=v[uniq[:, 0]], faces=inverse[corner_of], normals=normals, uvs=uvs)


_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_PLY_HEADER_MAX = 1 << 16


def _ply_header(data: bytes):
    end = data.find(b"end_header", 0, _PLY_HEADER_MAX)
    if not data.startswith(b"ply") or end < 0:
        raise MeshFileError("cannot parse PLY mesh: no 'ply ... end_header' header")
    body_at = data.index(b"\n", end) + 1 if b"\n" in data[end : end + 16] else len(data)
    fmt = None
    elements: list[tuple[str, int, list]] = []
    for raw in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise MeshFileError(f"cannot parse PLY mesh: bad element count {words[2]!r}") from None
            if count < 0:
                raise MeshFileError("cannot parse PLY mesh: negative element count")
            elements.append((words[1], count, []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        else:
            raise MeshFileError(f"cannot parse PLY mesh: header line {raw.strip()[:60]!r}")
    return fmt, elements, body_at


def _ply_type(name: str, order: str) -> np.dtype:
    if name not in _PLY_TYPES:
        raise MeshFileError(f"cannot parse PLY mesh: unknown property type {name!r}")
    return np.dtype(order + _PLY_TYPES[name])


def _ply_ascii_faces_check(data: bytes, elements: list, at: int) -> None:
    """MeshFileError naming the first ASCII PLY face whose line does not hold the corners its count claims
    (trimesh reads such a line as what it does hold: ``255 0 1 2`` became a triangle). Records are one per
    line (the PLY layout); where an element before the faces has a list property, or the face element has
    more than one, the lines cannot be told apart by counting and the check is left out."""
    lines = iter(line for line in data[at:].split(b"\n") if line.strip())
    for name, count, props in elements:
        lists = [i for i, p in enumerate(props) if p[0] == "list"]
        if name != "face":
            if lists:
                return
            for _ in range(count):
                if next(lines, None) is None:
                    return  # truncation: the general reader names it
            continue
        if len(lists) != 1:
            return
        head, tail = lists[0], len(props) - lists[0] - 1
        for k in range(count):
            line = next(lines, None)
            if line is None:
                raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} faces, the file ends at face {k}")
            words = line.split()
            try:
                corners = int(words[head])
            except (IndexError, ValueError):
                raise MeshFileError(f"cannot parse PLY mesh: face {k} has no corner count") from None
            if len(words) != head + 1 + corners + tail:
                raise MeshFileError(
                    f"cannot parse PLY mesh: face {k} claims {corners} corners but its line gives {len(words) - head - 1 - tail}"
                )
        return


def _ply_fast(data: bytes) -> MeshData:
    fmt, elements, at = _ply_header(data)
    for name, _, props in elements:
        for p in props:
            # a float index was cast: 2.5 read as vertex 2, a silent wrong face (the PLY spec allows the type)
            if name == "face" and len(p) == 4 and p[0] == "list" and p[3] in ("vertex_indices", "vertex_index"):
                if p[2] in _PLY_TYPES and _PLY_TYPES[p[2]][0] == "f":
                    raise MeshFileError(f"cannot parse PLY mesh: the face element's {p[3]} are of type {p[2]}; indices must be integers")
    if fmt == "ascii":
        _ply_ascii_faces_check(data, elements, at)  # (line by line: names the face whose line is short)
        return _ply_ascii_walk(data, elements, at)
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise _Unsupported
    order = "<" if fmt == "binary_little_endian" else ">"
    try:
        return _ply_binary_uniform(data, elements, at, order)
    except _Unsupported:
        # trimesh reads every list at its first record's length: polygons of several sizes were
        # "PLY is unexpected length!", and a count that overran the file could pass as a triangle
        return _ply_binary_walk(data, elements, at, order)


def _ply_binary_uniform(data: bytes, elements: list, at: int, order: str) -> MeshData:
    """A binary PLY whose faces all have the first face's corner count, with no other list property
    (the common layout), over the whole file at once; `_Unsupported` for any other."""
    vertex = face = None
    for name, count, props in elements:
        lists = [i for i, p in enumerate(props) if p[0] == "list"]
        if lists:
            li = lists[0]
            if name != "face" or len(lists) != 1 or len(props[li]) != 4 or props[li][3] not in ("vertex_indices", "vertex_index"):
                raise _Unsupported
            ctype, itype = _ply_type(props[li][1], order), _ply_type(props[li][2], order)
            before = [(p[1], _ply_type(p[0], order)) for p in props[:li]]
            after = [(p[1], _ply_type(p[0], order)) for p in props[li + 1 :]]
            if count == 0:
                face = np.zeros((0, 3), np.int64)
                continue
            head = int(sum(t.itemsize for _, t in before))
            if at + head + ctype.itemsize > len(data):
                raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} faces, the file ends first")
            c = int(np.frombuffer(data, ctype, 1, at + head)[0])
            if c < 3:
                raise MeshFileError("the mesh file has faces with fewer than 3 vertices")
            try:
                rec = np.dtype(before + [("__n", ctype), ("__i", itype, (c,))] + after)
            except ValueError:
                raise MeshFileError("cannot parse PLY mesh: bad properties of element 'face'") from None
            fit = min(count, (len(data) - at) // rec.itemsize)
            block = np.frombuffer(data, rec, fit, at)
            if (block["__n"] != c).any():
                raise _Unsupported  # polygons of several sizes: records of several lengths
            tail = at + fit * rec.itemsize + head  # the count of the first record that does not fit
            if fit < count and tail + ctype.itemsize <= len(data) and int(np.frombuffer(data, ctype, 1, tail)[0]) != c:
                raise _Unsupported
            if fit < count:
                raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} faces, the file ends first")
            face = _triangulate(block["__i"].astype(np.int64))
            at += count * rec.itemsize
        else:
            records, at = _ply_fixed_records(data, name, count, props, at, order)
            if name == "vertex":
                vertex = records
    return _ply_mesh(vertex, face)


def _ply_fixed_records(data: bytes, name: str, count: int, props: list, at: int, order: str) -> tuple[np.ndarray, int]:
    """The records of an element without list properties (a view of ``data``), and the offset after them."""
    fields = [(p[1], _ply_type(p[0], order)) for p in props if len(p) == 2]
    if len(fields) != len(props) or len({f[0] for f in fields}) != len(fields):
        raise MeshFileError(f"cannot parse PLY mesh: bad properties of element {name!r}")
    rec = np.dtype(fields) if fields else np.dtype([])
    if at + count * rec.itemsize > len(data):
        raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} {name} records, the file ends first")
    return np.frombuffer(data, rec, count, at), at + count * rec.itemsize


def _ply_binary_walk(data: bytes, elements: list, at: int, order: str) -> MeshData:
    """Any binary PLY layout: an element with list properties is walked record by record (each list's
    length is its own count: polygons of several sizes, texture-coordinate lists, list elements before
    the faces), the corners then gathered at once. A count below 3 or past the file's end is an error."""
    import struct

    vertex = face = wedge_uv = None
    for name, count, props in elements:
        if not any(p[0] == "list" for p in props):
            records, at = _ply_fixed_records(data, name, count, props, at, order)
            if name == "vertex":
                vertex = records
            continue
        if name == "vertex":
            raise MeshFileError("cannot parse PLY mesh: the vertex element has a list property")
        # per property: (struct of the count, item size) for a list, (None, size) for a scalar
        layout: list[tuple[struct.Struct | None, int]] = []
        for p in props:
            if p[0] == "list" and len(p) == 4:
                layout.append((struct.Struct(order + _ply_type(p[1], order).char), _ply_type(p[2], order).itemsize))
            elif p[0] != "list" and len(p) == 2:
                layout.append((None, _ply_type(p[0], order).itemsize))
            else:
                raise MeshFileError(f"cannot parse PLY mesh: bad properties of element {name!r}")
        indices = ("vertex_indices", "vertex_index")
        target = next((i for i, p in enumerate(props) if name == "face" and p[0] == "list" and p[3] in indices), -1)
        if name == "face" and target < 0:
            raise MeshFileError("cannot parse PLY mesh: element 'face' has no vertex_indices list")
        wedge = _wedge_list(props) if name == "face" else -1
        starts, corners, uv_starts, uv_counts = [], [], [], []
        end = len(data)
        for k in range(count):
            for j, (counter, size) in enumerate(layout):
                if counter is None:
                    at += size
                    continue
                if at + counter.size > end:
                    raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} {name} records, the file ends at record {k}")
                (c,) = counter.unpack_from(data, at)
                at += counter.size
                if j == target:
                    if c < 3:
                        raise MeshFileError(f"the mesh file has faces with fewer than 3 vertices (face {k} has {c})")
                    starts.append(at)
                    corners.append(c)
                elif j == wedge:
                    uv_starts.append(at)
                    uv_counts.append(c)
                elif c < 0:
                    raise MeshFileError(f"cannot parse PLY mesh: {name} record {k} has a list of {c} entries")
                at += c * size
            if at > end:
                raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} {name} records, the file ends at record {k}")
        if name == "face":
            face = _gathered_fans(data, np.asarray(starts, np.int64), np.asarray(corners, np.int64), _ply_type(props[target][2], order))
            if wedge >= 0 and _wedges_fit(corners, uv_counts):
                uv_type = _ply_type(props[wedge][2], order)
                wedge_uv = _wedge_uvs(corners, _gathered(data, np.asarray(uv_starts, np.int64), np.asarray(uv_counts, np.int64), uv_type))
    return _ply_mesh(vertex, face, wedge_uv)


def _ply_ascii_walk(data: bytes, elements: list, at: int) -> MeshData:
    """An ASCII PLY read as the stream of numbers it is, each list at its own count. trimesh (which read
    them before) refused a texture-coordinate list before the corners (a numpy broadcast error), dropped
    faces of fewer than 3 corners without a word, and where the line check cannot run (a list element
    before the faces) read a face claiming 255 corners as the triangle its line gave."""
    tokens = data[at:].split()
    pos, end = 0, len(tokens)
    vertex = face = wedge_uv = None
    for name, count, props in elements:
        if not any(p[0] == "list" for p in props):
            names = [p[1] for p in props if len(p) == 2]
            if len(names) != len(props) or len(set(names)) != len(names):
                raise MeshFileError(f"cannot parse PLY mesh: bad properties of element {name!r}")
            for p in props:
                _ply_type(p[0], "<")  # (a known type)
            n = count * len(props)
            if pos + n > end:
                raise MeshFileError(f"cannot parse PLY mesh: the header declares {count} {name} records, the file ends first")
            if name == "vertex":
                try:
                    values = np.array(tokens[pos : pos + n]).astype(np.float64).reshape(count, len(props))
                except ValueError:
                    raise MeshFileError("cannot parse PLY mesh: a vertex value is not a number") from None
                vertex = np.empty(count, [(a, np.float64) for a in names])
                for j, a in enumerate(names):
                    vertex[a] = values[:, j]
            pos += n
            continue
        if name == "vertex":
            raise MeshFileError("cannot parse PLY mesh: the vertex element has a list property")
        if any((p[0] == "list") != (len(p) == 4) or (p[0] != "list" and len(p) != 2) for p in props):
            raise MeshFileError(f"cannot parse PLY mesh: bad properties of element {name!r}")
        lists = [p[0] == "list" for p in props]
        indices = ("vertex_indices", "vertex_index")
        target = next((i for i, p in enumerate(props) if name == "face" and p[0] == "list" and p[3] in indices), -1)
        if name == "face" and target < 0:
            raise MeshFileError("cannot parse PLY mesh: element 'face' has no vertex_indices list")
        wedge = _wedge_list(props) if name == "face" else -1
        starts, corners, uv_starts, uv_counts = [], [], [], []
        ends = f"cannot parse PLY mesh: the header declares {count} {name} records, the file ends at record "
        try:
            for k in range(count):
                for j, is_list in enumerate(lists):
                    if not is_list:
                        pos += 1
                        continue
                    if pos >= end:
                        raise MeshFileError(ends + str(k))
                    c = int(tokens[pos])
                    pos += 1
                    if j == target and c < 3:
                        raise MeshFileError(f"the mesh file has faces with fewer than 3 vertices (face {k} has {c})")
                    if c < 0:
                        raise MeshFileError(f"cannot parse PLY mesh: {name} record {k} has a list of {c} entries")
                    if j == target:
                        starts.append(pos)
                        corners.append(c)
                    elif j == wedge:
                        uv_starts.append(pos)
                        uv_counts.append(c)
                    pos += c
                if pos > end:
                    raise MeshFileError(ends + str(k))
        except ValueError as e:
            raise MeshFileError(f"cannot parse PLY mesh: a list count of element {name!r} is not a whole number ({e})") from None
        if name == "face":
            if not starts:
                face = np.zeros((0, 3), np.int64)
                continue
            cs = np.asarray(corners, np.int64)
            offsets = _corner_offsets(cs)
            flat = np.repeat(np.asarray(starts, np.int64), cs) + np.arange(int(cs.sum())) - np.repeat(offsets, cs)
            try:
                values = np.array([tokens[i] for i in flat]).astype(np.int64)
            except ValueError:
                raise MeshFileError("cannot parse PLY mesh: a face index is not a whole number") from None
            face = _fans(values, offsets, cs)
            if wedge >= 0 and _wedges_fit(corners, uv_counts):
                wedge_uv = _wedge_uvs(corners, _ascii_floats(tokens, uv_starts, uv_counts))
    return _ply_mesh(vertex, face, wedge_uv)  # (numbers after the last element are ignored, as by the binary readers)


def _fans(indices: np.ndarray, offsets: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """The fan triangles, in face order, of polygons whose ``corners`` indices start at ``offsets`` of ``indices``."""
    parts, keys = [], []
    for c in np.unique(corners):
        sel = np.flatnonzero(corners == c)
        idx = indices[offsets[sel][:, None] + np.arange(c)]
        parts.append(np.stack([np.repeat(idx[:, :1], c - 2, 1), idx[:, 1:-1], idx[:, 2:]], -1).reshape(-1, 3))
        keys.append((sel[:, None] * int(corners.max()) + np.arange(c - 2)).reshape(-1))
    return np.concatenate(parts)[np.argsort(np.concatenate(keys), kind="stable")]


def _gathered_fans(data: bytes, starts: np.ndarray, corners: np.ndarray, itype: np.dtype) -> np.ndarray:
    """The fan triangles, in face order, of the polygons whose ``corners`` indices of type ``itype`` begin at
    byte offsets ``starts`` of ``data``."""
    if len(starts) == 0:
        return np.zeros((0, 3), np.int64)
    offsets = _corner_offsets(corners)
    at = np.repeat(starts, corners) + (np.arange(int(corners.sum())) - np.repeat(offsets, corners)) * itype.itemsize
    raw = np.frombuffer(data, np.uint8)
    values = raw[at[:, None] + np.arange(itype.itemsize)].copy().view(itype)[:, 0].astype(np.int64)
    return _fans(values, offsets, corners)


def _corner_offsets(corners: np.ndarray) -> np.ndarray:
    """Where each polygon's first corner is in the list of every polygon's corners."""
    return np.concatenate([[0], np.cumsum(corners)[:-1]]).astype(np.int64)


_WEDGE_NAMES = ("texcoord", "texcoords", "texture_coordinates")


def _wedge_list(props: list) -> int:
    """The face property that holds per-corner texture coordinates (MeshLab's ``property list uchar float
    texcoord``: u, v for each corner), or -1."""
    return next((i for i, p in enumerate(props) if p[0] == "list" and len(p) == 4 and p[3] in _WEDGE_NAMES), -1)


def _wedges_fit(corners: list, uv_counts: list) -> bool:
    """Whether every face's per-corner uv list holds two numbers per corner (else the lists are dropped)."""
    return len(corners) > 0 and len(uv_counts) == len(corners) and np.array_equal(np.asarray(uv_counts), 2 * np.asarray(corners))


def _wedge_uvs(corners: list, values: np.ndarray) -> np.ndarray:
    """(triangles, 3, 2) uvs of the fan triangles' corners from the faces' per-corner lists' ``values`` (in
    face order, two per corner: `_wedges_fit`)."""
    cs = np.asarray(corners, np.int64)
    uv = np.asarray(values, np.float64).reshape(-1, 2)
    ordinal = _fans(np.arange(int(cs.sum())), _corner_offsets(cs), cs)  # each triangle corner's place in the corner list
    return uv[ordinal]


def _gathered(data: bytes, starts: np.ndarray, counts: np.ndarray, itype: np.dtype) -> np.ndarray:
    """The ``counts`` values of type ``itype`` at byte offsets ``starts`` of ``data``, concatenated."""
    offsets = _corner_offsets(counts)
    at = np.repeat(starts, counts) + (np.arange(int(counts.sum())) - np.repeat(offsets, counts)) * itype.itemsize
    raw = np.frombuffer(data, np.uint8)
    return raw[at[:, None] + np.arange(itype.itemsize)].copy().view(itype)[:, 0].astype(np.float64)


def _ascii_floats(tokens: list, starts: list, counts: list) -> np.ndarray:
    cs = np.asarray(counts, np.int64)
    flat = np.repeat(np.asarray(starts, np.int64), cs) + np.arange(int(cs.sum())) - np.repeat(_corner_offsets(cs), cs)
    try:
        return np.array([tokens[i] for i in flat]).astype(np.float64)
    except ValueError:
        raise MeshFileError("cannot parse PLY mesh: a face texcoord is not a number") from None


def _ply_mesh(vertex, face, wedge_uv: np.ndarray | None = None) -> MeshData:
    """The mesh of a PLY's vertex records and triangles; ``wedge_uv`` (triangles, 3, 2): per-corner uvs
    (MeshLab's face texcoord), used where the vertices have none: a vertex per distinct (vertex, uv)."""
    names: tuple[str, ...] = (vertex.dtype.names or ()) if vertex is not None else ()
    if vertex is None or face is None or not all(a in names for a in "xyz"):
        raise MeshFileError("cannot parse PLY mesh: no vertex x, y, z or no face element")

    def columns(*axes: str) -> np.ndarray:
        return np.stack([vertex[a].astype(np.float64) for a in axes], 1)

    v = columns("x", "y", "z")
    normals = columns("nx", "ny", "nz") if all(a in names for a in ("nx", "ny", "nz")) else None
    uvs = None
    for pair in (("texture_u", "texture_v"), ("s", "t"), ("u", "v"), ("texture_s", "texture_t")):
        if all(a in names for a in pair):
            uvs = columns(*pair)
            break
    if len(face) and (face.min() < 0 or face.max() >= len(v)):
        raise MeshFileError("the mesh file has face indices out of range")
    if uvs is None and wedge_uv is not None and len(wedge_uv) == len(face):
        keys = np.concatenate([face.reshape(-1, 1).astype(np.float64), wedge_uv.reshape(-1, 2)], 1)
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        src = uniq[:, 0].astype(np.int64)
        return MeshData(v[src], inverse.reshape(-1, 3), None if normals is None else normals[src], uniq[:, 1:])
    return MeshData(vertices=v, faces=face, normals=normals, uvs=uvs)
