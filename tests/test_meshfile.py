"""The numpy mesh readers (service/scene/meshfile.py) against trimesh, the general reader
they fall back to: the same triangles, normals and (u, v) on every layout the fast path
takes, and the refusals (out-of-range indices, truncated PLY bodies, bad numbers)."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import meshfile
from service.scene.meshfile import MeshFileError, load_mesh


def corners(mesh) -> np.ndarray:
    """The triangles' corners (and their attributes) in a canonical order."""
    cols = [mesh.vertices[mesh.faces].reshape(len(mesh.faces), -1)]
    if mesh.normals is not None:
        cols.append(mesh.normals[mesh.faces].reshape(len(mesh.faces), -1))
    if mesh.uvs is not None:
        cols.append(mesh.uvs[mesh.faces].reshape(len(mesh.faces), -1))
    rows = np.round(np.concatenate(cols, 1), 6)
    return rows[np.lexsort(rows.T[::-1])]


def general(data: bytes, fmt: str):
    return meshfile._checked(meshfile._load_general(data, fmt), None)


def fast(data: bytes, fmt: str):
    mesh = meshfile._obj_fast(data) if fmt == "obj" else meshfile._ply_fast(data)
    return meshfile._checked(mesh, None)


def grid(n: int = 6, seed: int = 3):
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 1, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), rng.uniform(0, 0.1, n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    quads = np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1)
    nrm = rng.normal(size=(n * n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return v, quads, nrm, v[:, :2].copy()


def obj_text(v, faces, nrm=None, uv=None, layout="v", negative=False) -> bytes:
    lines = ["# a grid", "o grid", "mtllib none.mtl"]
    lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    if uv is not None:
        lines += [f"vt {a:.6f} {b:.6f}" for a, b in uv]
    if nrm is not None:
        lines += [f"vn {a:.6f} {b:.6f} {c:.6f}" for a, b, c in nrm]
    lines += ["usemtl x", "s off"]
    n = len(v)
    for face in faces:
        ids = [i - n if negative else i + 1 for i in face]
        if layout == "v":
            lines.append("f " + " ".join(str(i) for i in ids))
        elif layout == "v/t":
            lines.append("f " + " ".join(f"{i}/{i}" for i in ids))
        elif layout == "v//n":
            lines.append("f " + " ".join(f"{i}//{i}" for i in ids))
        else:
            lines.append("f " + " ".join(f"{i}/{i}/{i}" for i in ids))
    return ("\n".join(lines) + "\n").encode()


@pytest.mark.parametrize("layout", ["v", "v/t", "v//n", "v/t/n"])
@pytest.mark.parametrize("negative", [False, True])
def test_obj_layouts_read_as_trimesh_reads_them(layout, negative):
    v, quads, nrm, uv = grid()
    data = obj_text(v, quads, nrm if "n" in layout else None, uv if "t" in layout else None, layout, negative)
    ours, ref = fast(data, "obj"), general(data, "obj")
    assert len(ours.faces) == 2 * len(quads)
    assert (ours.normals is None) == ("n" not in layout) and (ours.uvs is None) == ("t" not in layout)
    np.testing.assert_allclose(corners(ours), corners(ref), atol=1e-6)


def test_obj_corners_with_their_own_attribute_indices_get_their_own_vertices():
    """f 1/3/2 ...: the (v, vt, vn) combinations become vertices, as trimesh makes them."""
    data = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nvn 0 0 -1\nf 1/1/1 2/2/1 3/3/2\nf 2/3/2 4/1/1 3/2/1\n"
    ours, ref = fast(data, "obj"), general(data, "obj")
    assert ours.normals is not None and ours.uvs is not None
    np.testing.assert_allclose(corners(ours), corners(ref), atol=1e-6)


def test_obj_polygons_are_fan_triangulated():
    data = b"v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf 1 2 3 4 5\nf 1 2 3\n"
    ours = fast(data, "obj")
    assert ours.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 1, 2]]


@pytest.mark.parametrize(
    "data,message",
    [
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "out of range"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "out of range"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n", "out of range"),
        (b"v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "OBJ"),
        (b"v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "fewer than 3 numbers"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "fewer than 3 vertices"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1.5 2 3\n", "not an integer"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles"),
        (b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
    ],
)
def test_bad_obj_files_are_refused_with_the_reason(data, message):
    with pytest.raises(MeshFileError, match=message):
        load_mesh(data, "obj")


def test_obj_layouts_the_c_scanner_leaves_alone_still_load():
    """Corners of two layouts in one file: the numpy reader reads them (trimesh did), as trimesh does."""
    data = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf 2 4 3\n"
    assert meshfile._obj_scan_c(data) is None
    ours = load_mesh(data, "obj")
    assert len(ours.faces) == 2 and ours.uvs is None  # (one face has none: the mesh has none)
    np.testing.assert_allclose(corners(ours), corners(general(data, "obj")), atol=1e-6)


def ply_bytes(v, faces, nrm=None, uv=None, order="<", extra_face_prop=False, index_type="int") -> bytes:
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if nrm is not None:
        fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    if uv is not None:
        fields += [("s", "f4"), ("t", "f4")]
    fields += [("red", "u1")]
    rec = np.zeros(len(v), [(n, order + t) for n, t in fields])
    for i, a in enumerate("xyz"):
        rec[a] = v[:, i]
    if nrm is not None:
        for i, a in enumerate(("nx", "ny", "nz")):
            rec[a] = nrm[:, i]
    if uv is not None:
        rec["s"], rec["t"] = uv[:, 0], uv[:, 1]
    k = faces.shape[1]
    it = {"int": "i4", "uint": "u4", "ushort": "u2"}[index_type]
    ff = [("n", "u1"), ("i", order + it, (k,))] + ([("flags", order + "i4")] if extra_face_prop else [])
    frec = np.zeros(len(faces), ff)
    frec["n"], frec["i"] = k, faces
    head = ["ply", f"format binary_{'little' if order == '<' else 'big'}_endian 1.0", "comment made by a test"]
    head += [f"element vertex {len(v)}"] + [f"property {'float' if t == 'f4' else 'uchar'} {n}" for n, t in fields]
    head += [f"element face {len(faces)}", f"property list uchar {index_type} vertex_indices"]
    head += ["property int flags"] if extra_face_prop else []
    head += ["end_header"]
    return ("\n".join(head) + "\n").encode() + rec.tobytes() + frec.tobytes()


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("attrs", [False, True])
@pytest.mark.parametrize("quads", [False, True])
def test_binary_ply_reads_as_trimesh_reads_it(order, attrs, quads):
    v, q, nrm, uv = grid()
    faces = q if quads else np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    data = ply_bytes(v, faces, nrm if attrs else None, uv if attrs else None, order, extra_face_prop=quads, index_type="uint")
    ours, ref = fast(data, "ply"), general(data, "ply")
    assert len(ours.faces) == 2 * len(q) and (ours.normals is not None) == attrs and (ours.uvs is not None) == attrs
    np.testing.assert_allclose(corners(ours), corners(ref), atol=1e-6)


_STRUCT = {"uchar": "B", "ushort": "H", "int": "i", "uint": "I", "float": "f"}


def walked_ply(order: str, faces: list[dict], props: list[tuple], before: list[tuple] = (), v=None) -> bytes:
    """A PLY written record by record, binary (``order`` "le" or "be") or ``"ascii"`` (a record a line):
    ``props`` are the face element's properties in order, ``("list", count type, item type, name)`` or
    ``(type, name)``; each face is {name: value}, a list's count written as given by ``"#" + name`` when
    present (a count that lies). ``before``: elements ``(name, props, records)`` between the vertices and
    the faces."""
    import struct

    e = "<" if order == "le" else ">"
    fmt = "ascii" if order == "ascii" else f"binary_{'little' if order == 'le' else 'big'}_endian"
    v = grid(4)[0] if v is None else v
    head = ["ply", f"format {fmt} 1.0", f"element vertex {len(v)}"] + [f"property float {a}" for a in "xyz"]
    if order == "ascii":
        lines = [" ".join(f"{x:.7g}" for x in p) for p in v]
    else:
        body = b"".join(struct.pack(e + "fff", *p) for p in v)

    def element(name, props, records):
        nonlocal body
        head.append(f"element {name} {len(records)}")
        head.extend("property " + " ".join(p) for p in props)
        for r in records:
            words: list = []
            for p in props:
                if p[0] == "list":
                    words.append((p[1], r.get("#" + p[3], len(r[p[3]]))))
                    words.extend((p[2], x) for x in r[p[3]])
                else:
                    words.append((p[0], r[p[1]]))
            if order == "ascii":
                lines.append(" ".join(str(x) for _, x in words))
            else:
                body += b"".join(struct.pack(e + _STRUCT[t], x) for t, x in words)

    for name, eprops, records in before:
        element(name, eprops, records)
    element("face", props, faces)
    text = ("\n".join([*head, "end_header"]) + "\n").encode()
    return text + ("\n".join(lines) + "\n").encode() if order == "ascii" else text + body


def fans(polygons) -> np.ndarray:
    """The brute-force reference: each polygon fan-triangulated, in order."""
    return np.array([(p[0], p[i], p[i + 1]) for p in polygons for i in range(1, len(p) - 1)], np.int64)


@pytest.mark.parametrize("order", ["le", "be", "ascii"])
@pytest.mark.parametrize("count_type", ["uchar", "ushort", "int"])
@pytest.mark.parametrize("index_type", ["int", "uint", "ushort"])
@pytest.mark.parametrize("name", ["vertex_indices", "vertex_index"])
def test_ply_with_polygons_of_several_sizes_and_extra_lists_reads_every_face(order, count_type, index_type, name):
    """trimesh reads a binary PLY's lists at the first record's length: triangles and quads mixed (as
    Blender writes them) were refused as "PLY is unexpected length!", and so was any extra list (texture
    coordinates per face, a list element before the faces); an ASCII one with a texture-coordinate list
    before the corners was a numpy broadcast error. Now each record is read at its own length."""
    polys = [[0, 1, 2], [2, 3, 4, 5], [5, 6, 7], [8, 9, 10, 11, 12], [3, 4, 5, 6]]
    index = ("list", count_type, index_type, name)
    layouts = {
        "mixed": ([index], [{name: p} for p in polys], []),
        "scalars around": ([("uchar", "flags"), index, ("int", "material")], [{"flags": 7, name: p, "material": 2} for p in polys], []),
        "uv list before": ([("list", "uchar", "float", "texcoord"), index], [{"texcoord": [0.5] * 2 * len(p), name: p} for p in polys], []),
        "list element before": (
            [index],
            [{name: p} for p in polys],
            [("group", [("list", "uchar", "int", "ids")], [{"ids": [1, 2, 3]}, {"ids": []}])],
        ),
    }
    for layout, (props, faces, before) in layouts.items():
        mesh = load_mesh(walked_ply(order, faces, props, before), "ply")
        if layout == "uv list before":  # per-corner uvs (MeshLab's): a vertex per (vertex, uv), the same corners
            np.testing.assert_allclose(mesh.vertices[mesh.faces], grid(4)[0][fans(polys)], atol=1e-6, err_msg=layout)
            np.testing.assert_array_equal(mesh.uvs[mesh.faces], 0.5)
            continue
        np.testing.assert_array_equal(mesh.faces, fans(polys), err_msg=layout)
        np.testing.assert_allclose(mesh.vertices, grid(4)[0], atol=1e-6, err_msg=layout)


@pytest.mark.parametrize("order", ["le", "be", "ascii"])
@pytest.mark.parametrize("count_type", ["uchar", "ushort", "int"])
@pytest.mark.parametrize(
    "faces, message",
    [
        ([[0, 1, 2], [], [5, 6, 7]], "fewer than 3 vertices"),
        ([[0, 1, 2], [4], [5, 6, 7]], "fewer than 3 vertices"),
        ([[0, 1, 2], [4, 5], [5, 6, 7]], "fewer than 3 vertices"),
        ([[0, 1], [2, 3, 4]], "fewer than 3 vertices"),
        ([[0, 1, 2], [2, 3, 4, "#255"]], "the file ends"),  # a count past the file's end (it read as a triangle)
        ([[0, 1, 2, "#255"], [2, 3, 4]], "the file ends"),
        ([[0, 1, 2], [2, 3, 4, 5], [0, 1, 2, "#9"]], "the file ends"),
    ],
)
@pytest.mark.parametrize("group", [False, True])
def test_ply_faces_whose_counts_lie_are_refused_naming_why(order, count_type, faces, message, group):
    """trimesh dropped an ASCII face of fewer than 3 corners without a word and, with a list element
    before the faces (``group``: where the line check cannot run), read a face claiming 255 corners as
    a triangle. (Without one, an ASCII line that gives fewer corners than it claims is named as such.)"""
    records = []
    for f in faces:
        lie = [x for x in f if isinstance(x, str)]
        records.append(
            {"vertex_indices": [x for x in f if not isinstance(x, str)], **({"#vertex_indices": int(lie[0][1:])} if lie else {})}
        )
    before = [("group", [("list", "uchar", "int", "ids")], [{"ids": [1, 2]}])] if group else []
    data = walked_ply(order, records, [("list", count_type, "int", "vertex_indices")], before)
    short_line = r"|claims \d+ corners but its line gives" if order == "ascii" and not group else ""
    with pytest.raises(MeshFileError, match=message + short_line):
        load_mesh(data, "ply")


@pytest.mark.parametrize("cut", [10, 200, -1])
def test_a_truncated_binary_ply_is_refused(cut):
    v, q, _, _ = grid()
    data = ply_bytes(v, q)
    body = data.index(b"end_header\n") + 11
    with pytest.raises(MeshFileError, match="PLY"):
        load_mesh(data[: body + cut] if cut >= 0 else data[:-1], "ply")


def test_ply_face_indices_out_of_range_are_refused():
    v, q, _, _ = grid(3)
    with pytest.raises(MeshFileError, match="out of range"):
        load_mesh(ply_bytes(v, q + 100), "ply")


def test_obj_numbers_at_the_end_of_the_file_without_a_newline():
    data = b"v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nv 1 1 1\r\nf -4 -3 -2\r\nf 2 4 3"
    ours = load_mesh(data, "obj")
    assert ours.faces.tolist() == [[0, 1, 2], [1, 3, 2]]
    np.testing.assert_allclose(corners(ours), corners(general(data, "obj")))


needs_scanner = pytest.mark.skipif(meshfile._objscan is None, reason="the C OBJ scanner is not built (setup.py)")


def numbers_of_every_form(rng, n: int) -> list[str]:
    """Decimals as files write them: fixed, %g with exponents, 17 significant digits
    (strtod's path in the scanner), signs, leading/trailing points, integers."""
    x = rng.normal(scale=10.0 ** rng.integers(-30, 30, n), size=n)
    forms = ["{:.6f}", "{:.9g}", "{:.17g}", "{:+.3e}", "{:.0f}", "{:.4E}"]
    out = [forms[i % len(forms)].format(value) for i, value in enumerate(x)]
    return out + ["1.", ".5", "-.25", "-0", "+7", "0.000000000000000000000001234", "123456789012345678901234"]


def bits(a: np.ndarray) -> np.ndarray:
    """A float64 array's bit patterns (equal means equal to the last bit, -0.0 apart from 0.0)."""
    return a.view(np.uint64) if a.dtype == np.float64 else a


# split_bytes of `_obj_scan_c`: the default (these files are scanned in one part) and 1 (every
# file is cut in two at the line start after its middle, the parts scanned on two threads)
SPLITS = pytest.mark.parametrize("split", [meshfile._OBJ_SPLIT_BYTES, 1], ids=["one-part", "two-parts"])


@needs_scanner
@SPLITS
@pytest.mark.parametrize("layout", ["v", "v/t", "v//n", "v/t/n"])
@pytest.mark.parametrize("negative", [False, True])
def test_the_c_scanner_reads_what_the_numpy_reader_reads_bit_for_bit(layout, negative, split):
    """The C scanner is an accelerator of the numpy reader: the same arrays, to the bit
    (correctly rounded decimals, the same 0-based and negative-index resolution), whether it
    scans the file in one part or two (relative indices in the second part count back over
    the first's vertices)."""
    v, quads, nrm, uv = grid(5)
    data = obj_text(v, quads, nrm if "n" in layout else None, uv if "t" in layout else None, layout, negative)
    nums = numbers_of_every_form(np.random.default_rng(7), 60)
    # more vertices after the faces (some with a 4th component), then a CRLF quad of negative indices
    more = [f"v {nums[i]} {nums[i + 1]} {nums[i + 2]}" + (f" {nums[i + 3]}" if i % 2 else "") for i in range(0, len(nums) - 3, 3)]
    more += ["vt 0.5 0.25 0", "vn 0 0 1"]
    tail = {"v": "", "v/t": "/-1", "v//n": "//-1", "v/t/n": "/-1/-1"}[layout]
    data += ("\n".join(more) + "\n").encode() + ("f " + " ".join(f"{-i}{tail}" for i in (1, 2, 3, 4)) + "\r\n").encode()
    c, ref = meshfile._obj_scan_c(data, split), meshfile._obj_scan_numpy(data)
    assert c is not None
    for got, want in zip(c, ref, strict=True):
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(bits(got), bits(want))


@needs_scanner
@pytest.mark.parametrize(
    "data",
    [
        b"v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",  # a word where a number is
        b"v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",  # a short line
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",  # a face of two corners
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1.5 2 3\n",  # a face index that is not an integer
        b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",  # not a decimal: numpy decides
        b"v 0x1p3 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf 1 2 3\n",  # mixed layouts
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\n f 1 2 3\n",  # an indented line
        b"v 0 0 0\nv 1 0 0 \\\n 2\nv 0 1 0\nf 1 2 3\n",  # a line continuation
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/ 2/ 3/\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 1234567890123456\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",  # no faces
    ],
)
def test_the_c_scanner_leaves_every_odd_file_to_the_numpy_reader(data):
    """Whatever is not the plain layout gets None from the scanner, in one part or two: the numpy
    reader then names the reason (test_bad_obj_files_are_refused_with_the_reason) or hands it to trimesh."""
    assert meshfile._obj_scan_c(data) is None
    assert meshfile._obj_scan_c(data, split_bytes=1) is None


@needs_scanner
def test_the_c_scanner_checks_the_arrays_it_is_given():
    data = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    counts = meshfile._objscan.count(data)
    assert counts == (3, 0, 0, 1, 3, 1)
    rest = (np.empty((0, 2)), np.empty((0, 3)), np.empty((3, 1), np.int64), np.empty(1, np.int64))
    with pytest.raises(ValueError, match="smaller"):
        meshfile._objscan.fill(data, counts, np.empty((1, 3)), *rest)
    with pytest.raises(ValueError, match="bad counts"):
        meshfile._objscan.fill(data, (3, 0, 0, 1, 3, 7), np.empty((3, 3)), *rest)
    v = np.empty((3, 3))
    assert meshfile._objscan.fill(data, counts, v, *rest) is True
    assert v.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]] and rest[2].ravel().tolist() == [0, 1, 2]


@needs_scanner
def test_the_c_scanner_on_mutated_files_agrees_with_numpy_or_leaves_them_to_it():
    """Random edits of a small OBJ (digits, signs, slashes, points, newlines, backslashes): every
    file the scanner accepts, numpy reads to the same arrays; the others are numpy's to judge."""
    base = b"v 0 0 0\nv 1.5 0 -2e-3\nv 0 1 0\nv 1 1 1\nvt 0 0\nvt 1 0\nvn 0 0 1\n"
    base += b"f 1/1/1 2/2/1 3/1/1\nf -1/-1/-1 -2/-2/-1 -3/-1/-1 -4/-2/-1\n"
    alphabet = b"0123456789 ./-+eE\nvtnf\r\t#x\\"
    rng = np.random.default_rng(11)
    accepted = 0
    for _ in range(1000):
        d = bytearray(base)
        for _ in range(int(rng.integers(1, 4))):
            i, ch = int(rng.integers(len(d))), alphabet[int(rng.integers(len(alphabet)))]
            op = int(rng.integers(3))
            if op == 0:
                d[i] = ch
            elif op == 1:
                d.insert(i, ch)
            else:
                del d[i]
        c = meshfile._obj_scan_c(bytes(d))
        assert _same_scan(c, meshfile._obj_scan_c(bytes(d), split_bytes=1)), bytes(d)  # (two parts: the same verdict and arrays)
        if c is None:
            continue
        accepted += 1
        for got, want in zip(c, meshfile._obj_scan_numpy(bytes(d)), strict=True):
            assert got.dtype == want.dtype and got.shape == want.shape, bytes(d)
            np.testing.assert_array_equal(bits(got), bits(want), err_msg=repr(bytes(d)))
    assert accepted > 100  # the edits leave many files in the plain layout


def _same_scan(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return all(x.dtype == y.dtype and x.shape == y.shape and np.array_equal(bits(x), bits(y)) for x, y in zip(a, b, strict=True))
