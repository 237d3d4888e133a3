"""Mesh and scene files as real exporters write them: Blender, Maya, 3ds Max, MeshLab, ZBrush, Houdini,
scanner software (OBJ, PLY), Sketchfab, three.js and gltf-transform (glTF/GLB). Each file is written here
by code with its exporter's quirks, from polygons whose triangles, areas, bounds, normals and uvs the test
computes by brute force (one loop per polygon corner), and loads to those; what clfarm leaves out is a
warning naming the line, what it cannot read an error naming it (docs/import.md, "Mesh files")."""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

from service.scene import meshfile
from service.scene.meshfile import MeshFileError, load_mesh

# ---- the geometry every exporter writes -------------------------------------------------


def polygons(seed: int = 5):
    """A 4×3 grid of bent convex quads, a convex pentagon and a triangle: (positions (n, 3), normals (n, 3),
    uvs (n, 2), polygons as lists of vertex indices)."""
    rng = np.random.default_rng(seed)
    xs, ys = np.linspace(-1.0, 2.0, 5), np.linspace(0.0, 1.5, 4)
    v = np.array([[x, y, 0.05 * rng.normal()] for y in ys for x in xs])
    polys = [[r * 5 + c, r * 5 + c + 1, (r + 1) * 5 + c + 1, (r + 1) * 5 + c] for r in range(3) for c in range(4)]
    angles = np.linspace(0.0, 2 * np.pi, 6)[:-1]
    pent = np.stack([3.0 + 0.5 * np.cos(angles), 0.5 + 0.5 * np.sin(angles), np.full(5, 0.25)], 1)
    polys.append(list(range(len(v), len(v) + 5)))
    v = np.concatenate([v, pent, [[-2.0, 0.0, 1.0], [-1.5, 0.0, 1.0], [-2.0, 0.5, 1.5]]])
    polys.append([len(v) - 3, len(v) - 2, len(v) - 1])
    n = rng.normal(size=v.shape) + [0.0, 0.0, 3.0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    uv = rng.uniform(0.0, 1.0, (len(v), 2))
    return v, n, uv, polys


def fan_corners(v, n, uv, polys) -> np.ndarray:
    """The reference: each polygon's fan triangles from its first corner, one row per triangle of its
    corners' positions, normals and uvs (a loop per corner, no meshfile code), in a canonical order."""
    rows = []
    for poly in polys:
        for i in range(1, len(poly) - 1):
            tri = (poly[0], poly[i], poly[i + 1])
            row = [c for k in tri for c in v[k]]
            row += [c for k in tri for c in n[k]] if n is not None else []
            row += [c for k in tri for c in uv[k]] if uv is not None else []
            rows.append(row)
    return _canonical(np.array(rows))


def loaded_corners(mesh, normals: bool, uvs: bool) -> np.ndarray:
    cols = [mesh.vertices[mesh.faces].reshape(len(mesh.faces), -1)]
    if normals:
        cols.append(mesh.normals[mesh.faces].reshape(len(mesh.faces), -1))
    if uvs:
        cols.append(mesh.uvs[mesh.faces].reshape(len(mesh.faces), -1))
    return _canonical(np.concatenate(cols, 1))


def _canonical(rows: np.ndarray) -> np.ndarray:
    rows = np.round(rows, 5)
    return rows[np.lexsort(rows.T[::-1])]


def area(vertices: np.ndarray, faces: np.ndarray) -> float:
    p = vertices[faces]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def reference_area(v, polys) -> float:
    """Half the length of each polygon's Newell vector area (exact for planar convex polygons; the bent quads:
    their two fan triangles' areas, computed the same way)."""
    total = 0.0
    for poly in polys:
        for i in range(1, len(poly) - 1):
            a, b, c = v[poly[0]], v[poly[i]], v[poly[i + 1]]
            total += 0.5 * float(np.linalg.norm(np.cross(b - a, c - a)))
    return total


def f6(x: float) -> str:
    return f"{x:.6f}"


# ---- OBJ as each exporter writes it -----------------------------------------------------


def blender_obj(v, n, uv, polys) -> bytes:
    """Blender 4.x: a header comment, ``mtllib`` with a space in the name, ``o`` objects, 4-digit normals,
    ``s 0`` / ``s 1``, ``usemtl`` switching inside an object, v/t/n corners, attributes deduplicated."""
    out = ["# Blender 4.1.0", "# www.blender.org", "mtllib my scene.mtl", "o Grid"]
    out += [f"v {f6(a)} {f6(b)} {f6(c)}" for a, b, c in v]
    out += [f"vn {a:.4f} {b:.4f} {c:.4f}" for a, b, c in np.round(n, 4)]
    out += [f"vt {f6(a)} {f6(b)}" for a, b in uv]
    out += ["s 0", "usemtl Material.001"]
    for k, poly in enumerate(polys):
        if k == 6:
            out += ["usemtl Material.002", "s 1"]
        if k == len(polys) - 1:
            out += ["o Triangle", "usemtl Material.001"]
        out.append("f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in poly))
    return ("\n".join(out) + "\n").encode()


def maya_obj(v, n, uv, polys) -> bytes:
    """Maya: ``g default`` before the data, ``s off``, a named group with ``usemtl initialShadingGroup``,
    and attributes written per corner (every corner its own vt and vn, indexed separately)."""
    out = ["# This file uses centimeters as units for non-parametric coordinates.", "", "mtllib pCube1.mtl", "g default"]
    out += [f"v {f6(a)} {f6(b)} {f6(c)}" for a, b, c in v]
    corner_uv = [uv[i] for poly in polys for i in poly]
    corner_n = [n[i] for poly in polys for i in poly]
    out += [f"vt {f6(a)} {f6(b)}" for a, b in corner_uv]
    out += [f"vn {f6(a)} {f6(b)} {f6(c)}" for a, b, c in corner_n]
    out += ["s off", "g pCube1", "usemtl initialShadingGroup"]
    at = 0
    for poly in polys:
        out.append("f " + " ".join(f"{i + 1}/{at + j + 1}/{at + j + 1}" for j, i in enumerate(poly)))
        at += len(poly)
    return ("\n".join(out) + "\n").encode()


def max_obj(v, n, uv, polys) -> bytes:
    """3ds Max: CRLF lines, comment blocks with counts, two spaces after ``v``, three-component ``vt u v w``,
    ``s 2`` groups, a trailing space after each face."""
    out = ["# 3ds Max Wavefront OBJ Exporter v0.97b - (c)2007 guruware", "# File Created: 18.12.2026 07:00:00", "", "mtllib Box.mtl"]
    out += ["", "#", "# object Box001", "#", ""]
    out += [f"v  {f6(a)} {f6(b)} {f6(c)}" for a, b, c in v] + [f"# {len(v)} vertices", ""]
    out += [f"vn {f6(a)} {f6(b)} {f6(c)}" for a, b, c in n] + [f"# {len(n)} vertex normals", ""]
    out += [f"vt {f6(a)} {f6(b)} 0.000000" for a, b in uv] + [f"# {len(uv)} texture coords", ""]
    out += ["g Box001", "usemtl 01___Default", "s 2"]
    out += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in poly) + " " for poly in polys]
    out += [f"# {len(polys)} polygons", ""]
    return "\r\n".join(out).encode()


def zbrush_obj(v, uv, polys) -> bytes:
    """ZBrush: ``#MRGB`` polypaint comment blocks among the vertices, v/t corners, no normals."""
    out = ["#ZBrush", "", "mtllib Dog.mtl", "usemtl defaultMat"]
    for k, (a, b, c) in enumerate(v):
        out.append(f"v {f6(a)} {f6(b)} {f6(c)}")
        if k % 4 == 3:
            out.append("#MRGB " + "ff808080" * 4)
    out += [f"vt {f6(a)} {f6(b)}" for a, b in uv]
    out += ["g Dog"]
    out += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in poly) for poly in polys]
    return ("\n".join(out) + "\n").encode()


def houdini_obj(v, polys) -> bytes:
    """Houdini: an empty ``g`` line, empty groups, positions only, relative (negative) indices."""
    out = ["# Houdini Geometry", "g", "g empty_group", "g piece0"]
    out += [f"v {float(a)!r} {float(b)!r} {float(c)!r}" for a, b, c in v]
    out += ["f " + " ".join(str(i - len(v)) for i in poly) for poly in polys]
    out += ["g piece1", ""]
    return "\n".join(out).encode()


def meshlab_obj(v, n, polys) -> bytes:
    """MeshLab: ``# Vertices:`` counts, each ``vn`` before its ``v``, vertex colours ``v x y z r g b``, v//n corners."""
    out = ["####", "#", "# OBJ File Generated by Meshlab", "#", "####", f"# Vertices: {len(v)}", f"# Faces: {len(polys)}", "####"]
    for (a, b, c), (p, q, r) in zip(v, n, strict=True):
        out += [f"vn {f6(p)} {f6(q)} {f6(r)}", f"v {f6(a)} {f6(b)} {f6(c)} 0.752941 0.752941 0.752941"]
    out += ["# 0 vertices, 0 vertices normals", ""]
    out += ["f " + " ".join(f"{i + 1}//{i + 1}" for i in poly) for poly in polys]
    return ("\n".join(out) + "\n").encode()


def windows_tool_obj(v, n, uv, polys) -> bytes:
    """A Windows tool / hand edit: a UTF-8 byte order mark, CRLF, tabs, indented lines, ``#`` comments after
    data, exponents, ``v x y z w``, ``\\`` line continuations."""
    out = ["\ufeff# exported", "o part # the only one"]
    for k, (a, b, c) in enumerate(v):
        out.append(f"v\t{a:.7e}\t{b:.7e}\t{c:.7e}" + ("\t1.0" if k % 2 else "") + ("  # corner" if k == 3 else ""))
    out += [f"  vn {f6(a)} {f6(b)} {f6(c)}" for a, b, c in n]
    out += [f"vt {f6(a)} {f6(b)}\t# uv" for a, b in uv]
    for k, poly in enumerate(polys):
        corners = [f"{i + 1}/{i + 1}/{i + 1}" for i in poly]
        if k == 2:
            out += ["f " + " ".join(corners[:2]) + " \\", "   " + " ".join(corners[2:])]
        else:
            out.append("f " + " ".join(corners) + ("  # a face" if k == 0 else ""))
    return ("\r\n".join(out) + "\r\n").encode("utf-8")


EXPORTERS = {
    "blender": (lambda g: blender_obj(*g), True, True),
    "maya": (lambda g: maya_obj(*g), True, True),
    "3dsmax": (lambda g: max_obj(*g), True, True),
    "zbrush": (lambda g: zbrush_obj(g[0], g[2], g[3]), False, True),
    "houdini": (lambda g: houdini_obj(g[0], g[3]), False, False),
    "meshlab": (lambda g: meshlab_obj(g[0], g[1], g[3]), True, False),
    "windows": (lambda g: windows_tool_obj(*g), True, True),
}


@pytest.fixture(params=["c", "numpy"])
def reader(request, monkeypatch):
    """Each file read by the C scanner and by the numpy reader it falls back to (the extension not built)."""
    if request.param == "numpy":
        monkeypatch.setattr(meshfile, "_objscan", None)
    return request.param


@pytest.mark.parametrize("exporter", sorted(EXPORTERS))
def test_obj_files_as_exporters_write_them_load_to_their_polygons(exporter, reader):
    v, n, uv, polys = geometry = polygons()
    write, has_n, has_uv = EXPORTERS[exporter]
    data = write(geometry)
    mesh = load_mesh(data, "obj")
    assert mesh.warnings == ()
    assert len(mesh.faces) == sum(len(p) - 2 for p in polys)
    assert (mesh.normals is not None) == has_n and (mesh.uvs is not None) == has_uv
    n_ref = np.round(n, 4) if exporter == "blender" else n  # (Blender writes 4 digits)
    np.testing.assert_allclose(
        loaded_corners(mesh, has_n, has_uv), fan_corners(v, n_ref if has_n else None, uv if has_uv else None, polys), atol=2e-5
    )
    np.testing.assert_allclose(mesh.vertices[np.unique(mesh.faces)].min(0), v.min(0), atol=1e-6)
    np.testing.assert_allclose(mesh.vertices[np.unique(mesh.faces)].max(0), v.max(0), atol=1e-6)
    assert area(mesh.vertices, mesh.faces) == pytest.approx(reference_area(v, polys), rel=1e-6)


def test_a_concave_polygon_is_fanned_as_mitsuba_does_with_a_warning_naming_its_line(reader):
    """An L-shaped hexagon (area 3) written from its reflex corner's neighbour: the fan from the first corner
    folds (area 4, Mitsuba 3.9.1's `surface_area()` of the same file), and the warning names the line; the
    same polygon from a corner that sees all the others is fanned exactly, without one."""
    L = "v 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 0\n"
    folded = load_mesh((L + "o L\nf 3 4 5 6 1 2\n").encode(), "obj")
    assert area(folded.vertices, folded.faces) == pytest.approx(4.0) and len(folded.faces) == 4
    assert len(folded.warnings) == 1 and folded.warnings[0].startswith("line 8 ('f 3 4 5 6 1 2'): 1 concave polygon")
    exact = load_mesh((L + "f 1 2 3 4 5 6\n").encode(), "obj")
    assert area(exact.vertices, exact.faces) == pytest.approx(3.0) and exact.warnings == ()
    bent = load_mesh(b"v 0 0 0\nv 1 0 0.2\nv 1 1 0\nv 0 1 0.2\nf 1 2 3 4\n", "obj")  # non-planar, not concave
    assert bent.warnings == ()


def test_polylines_points_and_free_form_lines_are_ignored_with_a_warning(reader):
    data = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nl 1 2 3\nl 2 3\np 1\nf 1 2 3\ncurv 0 1 1 2\nsurf 0 1 0 1 1 2 3\n"
    mesh = load_mesh(data, "obj")
    assert len(mesh.faces) == 1
    assert mesh.warnings == (
        "line 4: 2 'l' line(s) (polylines) ignored: only faces are rendered",
        "line 6: 1 'p' line(s) (points) ignored: only faces are rendered",
        "line 8: 1 'curv' line(s) (curves) ignored: only faces are rendered",
        "line 9: 1 'surf' line(s) (free-form surfaces) ignored: only faces are rendered",
    )


@pytest.mark.parametrize(
    "body, line, message",
    [
        ("v 0 0 0\nv nan 0 0\nv 1 1 0\nf 1 2 3\n", "line 2 ('v nan 0 0')", "non-finite"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 inf\nf 1 2 3\n", "line 3 ('v 1 1 inf')", "non-finite"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n\nf 1 2 4\n", "line 6 ('f 1 2 4')", "vertex index is out of range (the file has 3 v lines"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 0 1 2\n", "line 4 ('f 0 1 2')", "vertex index is out of range"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf -4 -3 -2\n", "line 4 ('f -4 -3 -2')", "vertex index is out of range"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1/1 2/1 3/2\n", "line 5 ('f 1/1 2/1 3/2')", "texture coordinate index is out of range"),
        (
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nvn 0 0 1\nf 1//1 2//1 3//7\n",
            "line 5 ('f 1//1 2//1 3//7')",
            "normal index is out of range (the file has 1 vn lines",
        ),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 2\n", "line 5 ('f 1 2')", "fewer than 3 vertices"),
        ("\ufeffv 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nf 1 2 5\r\n", "line 4 ('f 1 2 5')", "out of range"),
        ("v 0 0 0 # a\nv 1 0 0\n  v 1 1 0\nf 1 2 \\\n 4\n", "line 5 ('f 1 2  4')", "out of range"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0.5\nf 1/1 2/1 3/1\n", "line 4 ('vt 0.5')", "a 'vt' line has fewer than 2 numbers"),
        ("v 0 0 0\nv 1 0 0\nv 1 1.0.0 0\nf 1 2 3\n", "line 3 ('v 1 1.0.0 0')", "a 'v' line does not parse"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 2 x3\n", "line 5 ('f 1 2 x3')", "not an integer"),
    ],
)
def test_bad_obj_files_are_refused_naming_the_line(body, line, message, reader):
    with pytest.raises(MeshFileError) as e:
        load_mesh(body.encode(), "obj")
    assert str(e.value).startswith(line + ":") and message in str(e.value), str(e.value)


def test_a_byte_order_mark_hid_the_first_vertex():
    """Before: the first line read as '\\ufeffv …', not a vertex, so `f 1 2 3` pointed past the end."""
    mesh = load_mesh("\ufeffv 5 5 5\nv 0 0 0\nv 1 0 0\nf 1 2 3\n".encode(), "obj")
    np.testing.assert_allclose(mesh.vertices[mesh.faces[0]], [[5, 5, 5], [0, 0, 0], [1, 0, 0]])


def test_a_crlf_file_with_empty_lines_is_read_by_the_scanners_not_trimesh():
    """3ds Max's empty CRLF lines (a lone \\r) read as indented lines: the file went to trimesh, which
    triangulates quads its own way and is ~10x slower; now the C scanner and the numpy reader take it."""
    data = max_obj(*polygons())
    assert meshfile._obj_scan_c(data) is not None
    v, *_ = meshfile._obj_scan_numpy(data)
    assert len(v) == len(polygons()[0])


def test_the_api_returns_what_a_mesh_file_left_out_as_the_jobs_warnings(api_farm):
    """A farm scene naming an OBJ asset: the reader's warnings come back on the submit result and the job,
    naming the shape; an exporter's clean file gives none."""
    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        clean = http.post("/v1/assets", content=blender_obj(*polygons())).json()["sha256"]
        lines = http.post("/v1/assets", content=b"v 0 0 0\nv 1 0 0\nv 1 1 0\nl 1 2\nf 1 2 3\n").json()["sha256"]
        scene = tiny_scene()
        scene["shapes"] += [{"type": "mesh", "asset": clean, "format": "obj"}, {"type": "mesh", "asset": lines, "format": "obj"}]
        r = http.post("/v1/jobs", json=scene)
        assert r.status_code == 201, r.text
        expected = ["shapes[4].asset: line 4: 1 'l' line(s) (polylines) ignored: only faces are rendered"]
        assert r.json()["warnings"] == expected
        assert http.get(f"/v1/jobs/{r.json()['id']}").json()["warnings"] == expected
        http.delete(f"/v1/jobs/{r.json()['id']}")


# ---- glTF / GLB -------------------------------------------------------------------------


def _gltf(doc: dict, tmp_path, name: str = "scene.gltf", data: bytes | None = None):
    import json

    from service.importers import FolderSource, Options, import_bytes

    body = data if data is not None else json.dumps(doc).encode()
    return import_bytes("gltf", body, name, FolderSource(tmp_path), options=Options())


def _refusal(fn) -> str:
    from service.importers import ImportRefused

    with pytest.raises(ImportRefused) as e:
        fn()
    return str(e.value)


def test_a_node_with_both_matrix_and_trs_is_refused_naming_it(tmp_path):
    """Invalid glTF (a node has one or the other) that was read as the matrix alone, silently."""
    from gltf_builder import quad_builder

    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0, "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 0, 0, 1], "translation": [0, 3, 0], "scale": [2, 2, 2]}]
    assert _refusal(lambda: _gltf(d, tmp_path)) == "nodes[0]: has both matrix and translation/scale (glTF allows one or the other)"
    del d["nodes"][0]["translation"], d["nodes"][0]["scale"]
    assert np.asarray(_gltf(d, tmp_path).scene["shapes"][0]["vertices"])[:, 0].min() == 5.0


def test_quantized_meshes_as_gltf_transform_and_gltfpack_write_them(tmp_path):
    """KHR_mesh_quantization (required by gltf-transform's `quantize` and gltfpack): normalized int16
    positions placed by the node's scale and offset, int8 normals, unorm16 uvs, and gltfpack's raw uint16
    uvs scaled by KHR_texture_transform. It was refused as an unsupported required extension."""
    from gltf_builder import GltfBuilder

    rng = np.random.default_rng(2)
    p = rng.uniform(-1.0, 1.0, (4, 3))
    n = rng.normal(size=(4, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    uv = rng.uniform(0.0, 1.0, (4, 2))
    qp, qn = np.round(p * 32767).astype(np.int16), np.round(n * 127).astype(np.int8)
    qu, raw = np.round(uv * 65535).astype(np.uint16), np.round(uv * 1024).astype(np.uint16)
    b = GltfBuilder()
    pos, nrm = b.accessor(qp, "VEC3", 5122, normalized=True), b.accessor(qn, "VEC3", 5120, normalized=True)
    uvn, uvr = b.accessor(qu, "VEC2", 5123, normalized=True), b.accessor(raw, "VEC2", 5123)
    idx = b.accessor([0, 1, 2, 0, 2, 3], "SCALAR", 5121)
    b.mesh(
        [
            {"attributes": {"POSITION": pos, "NORMAL": nrm, "TEXCOORD_0": uvn}, "indices": idx, "material": 0},
            {"attributes": {"POSITION": pos, "TEXCOORD_0": uvr}, "indices": idx, "material": 1},
        ]
    )
    d = b.doc([b.node(mesh=0, scale=[2.0, 2.0, 2.0], translation=[1.0, 0.0, -3.0])])
    d["images"], d["textures"] = [{"uri": "t.png"}], [{"source": 0}]
    scaled = {"index": 0, "extensions": {"KHR_texture_transform": {"scale": [1 / 1024, 1 / 1024]}}}
    d["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}, {"pbrMetallicRoughness": {"baseColorTexture": scaled}}]
    d["extensionsUsed"] = d["extensionsRequired"] = ["KHR_mesh_quantization", "KHR_texture_transform"]
    from gltf_builder import png_bytes

    (tmp_path / "t.png").write_bytes(png_bytes())
    result = _gltf(d, tmp_path)
    assert not [w for w in result.warnings if "quantiz" in w or "normalized" in w]
    first, second = result.scene["shapes"]
    world = np.maximum(qp / 32767.0, -1.0) * 2.0 + [1.0, 0.0, -3.0]
    np.testing.assert_allclose(first["vertices"], world, atol=1e-6)
    np.testing.assert_allclose(np.asarray(first["vertices"]), p * 2.0 + [1.0, 0.0, -3.0], atol=1e-4)
    unit = qn / 127.0 / np.linalg.norm(qn / 127.0, axis=1, keepdims=True)
    np.testing.assert_allclose(first["normals"], unit, atol=1e-6)
    np.testing.assert_allclose(first["uvs"], np.stack([qu[:, 0] / 65535, 1 - qu[:, 1] / 65535], 1), atol=1e-9)
    np.testing.assert_allclose(second["uvs"], np.stack([raw[:, 0] / 1024, 1 - raw[:, 1] / 1024], 1), atol=1e-9)
    assert first["indices"] == second["indices"] == [[0, 1, 2], [0, 2, 3]]
    # the same file without the extension: core glTF's float positions, refused naming the accessor
    d["extensionsUsed"], d["extensionsRequired"] = ["KHR_texture_transform"], []
    assert _refusal(lambda: _gltf(d, tmp_path)).startswith("accessors[0].componentType (meshes[0].primitives[0].attributes.POSITION)")
    # a raw (not normalized) ubyte uv without it was read as 0..255
    b2 = GltfBuilder()
    pos2 = b2.accessor(p[:3], "VEC3")
    uv2 = b2.accessor(raw[:3].astype(np.uint8), "VEC2", 5121)
    b2.mesh([{"attributes": {"POSITION": pos2, "TEXCOORD_0": uv2}}])
    message = _refusal(lambda: _gltf(b2.doc([b2.node(mesh=0)]), tmp_path))
    assert message.startswith(
        "accessors[1].normalized (meshes[0].primitives[0].attributes.TEXCOORD_0): integer components must be normalized"
    )
    assert "KHR_mesh_quantization" in message


def _view(b, arr) -> int:
    """A buffer view of ``arr``'s bytes (4-aligned) in builder ``b``."""
    while len(b.blob) % 4:
        b.blob.append(0)
    b.d["bufferViews"].append({"buffer": 0, "byteOffset": len(b.blob), "byteLength": arr.nbytes})
    b.blob += arr.tobytes()
    return len(b.d["bufferViews"]) - 1


def test_sparse_accessors_as_gltf_transform_writes_them(tmp_path):
    """gltf-transform's `sparse` (and Blender's shape keys): POSITION as a base view with a few elements
    replaced, and a sparse accessor without a buffer view (zeros, then the substitutions). They were
    refused outright. Reference: the dense arrays the sparse ones encode."""
    from gltf_builder import GltfBuilder

    dense = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], np.float32)
    base = dense.copy()
    base[[1, 4]] = 9.0  # wrong until the substitution
    b = GltfBuilder()
    pos = b.accessor(base, "VEC3")
    b.d["accessors"][pos]["sparse"] = {
        "count": 2,
        "indices": {"bufferView": _view(b, np.array([1, 4], np.uint16)), "componentType": 5123},
        "values": {"bufferView": _view(b, dense[[1, 4]])},
    }
    zero_based = {"componentType": 5126, "count": 6, "type": "VEC3"}
    zero_based["sparse"] = {
        "count": 6,
        "indices": {"bufferView": _view(b, np.arange(6, dtype=np.uint8)), "componentType": 5121},
        "values": {"bufferView": _view(b, (dense + [0, 0, 1]).astype(np.float32)), "byteOffset": 0},
    }
    b.d["accessors"].append(zero_based)
    idx = b.accessor([0, 1, 2, 0, 2, 3, 1, 4, 5, 1, 5, 2], "SCALAR", 5123)
    b.mesh([{"attributes": {"POSITION": pos}, "indices": idx}, {"attributes": {"POSITION": len(b.d["accessors"]) - 2}, "indices": idx}])
    bad = _view(b, np.array([1, 6], np.uint16))
    d = b.doc([b.node(mesh=0)])
    first, second = _gltf(d, tmp_path).scene["shapes"]
    np.testing.assert_allclose(first["vertices"], dense)
    np.testing.assert_allclose(second["vertices"], dense + [0, 0, 1])
    assert area(np.asarray(first["vertices"]), np.asarray(first["indices"])) == pytest.approx(2.0)
    d["accessors"][pos]["sparse"]["count"] = 7
    assert _refusal(lambda: _gltf(d, tmp_path)) == f"accessors[{pos}].sparse.count: 7 substitutions for 6 elements"
    d["accessors"][pos]["sparse"]["count"] = 2
    d["accessors"][pos]["sparse"]["values"]["byteOffset"] = 8
    assert _refusal(lambda: _gltf(d, tmp_path)).startswith(f"accessors[{pos}].sparse.values: 2 elements of 12 bytes from byte 8 run past")
    d["accessors"][pos]["sparse"]["values"]["byteOffset"] = 0
    d["accessors"][pos]["sparse"]["indices"]["bufferView"] = bad
    assert _refusal(lambda: _gltf(d, tmp_path)) == f"accessors[{pos}].sparse.indices: [1] = 6 is past the accessor's 6 elements"


# ---- PLY as each exporter writes it -----------------------------------------------------

_STRUCT = {"char": "b", "uchar": "B", "short": "h", "ushort": "H", "int": "i", "uint": "I", "float": "f", "double": "d"}
_STRUCT.update({"int8": "b", "uint8": "B", "int16": "h", "uint16": "H", "int32": "i", "uint32": "I", "float32": "f", "float64": "d"})


def ply_file(
    fmt: str, header_extra: list[str], vprops: list[tuple[str, str]], vrows, face_lists, face_scalars, frows, extra=(), nl="\n"
) -> bytes:
    """A PLY file: ``vprops`` (type, name) rows ``vrows``; faces with the lists ``face_lists`` (count type,
    item type, name) then the scalars ``face_scalars`` (type, name), each row ``frows`` a tuple of one list
    per list property then the scalars; ``extra`` elements (name, props, rows) after the faces."""
    head = ["ply", f"format {fmt} 1.0", *header_extra, f"element vertex {len(vrows)}"]
    head += [f"property {t} {n}" for t, n in vprops] + [f"element face {len(frows)}"]
    head += [f"property list {c} {i} {n}" for c, i, n in face_lists] + [f"property {t} {n}" for t, n in face_scalars]
    for name, props, rows in extra:
        head += [f"element {name} {len(rows)}"] + [f"property {t} {n}" for t, n in props]
    head.append("end_header")
    out = bytearray((nl.join(head) + nl).encode())
    if fmt == "ascii":
        lines = [" ".join(str(x) for x in r) for r in vrows]
        for row in frows:
            lists, scalars = row[: len(face_lists)], row[len(face_lists) :]
            lines.append(" ".join(" ".join(str(x) for x in [len(li), *li]) for li in lists) + "".join(f" {x}" for x in scalars))
        for _, _, rows in extra:
            lines += [" ".join(str(x) for x in r) for r in rows]
        return bytes(out) + (nl.join(lines) + nl).encode()
    import struct

    order = "<" if fmt == "binary_little_endian" else ">"
    for r in vrows:
        out += struct.pack(order + "".join(_STRUCT[t] for t, _ in vprops), *r)
    for row in frows:
        lists, scalars = row[: len(face_lists)], row[len(face_lists) :]
        for (c, i, _), li in zip(face_lists, lists, strict=True):
            out += struct.pack(order + _STRUCT[c] + _STRUCT[i] * len(li), len(li), *li)
        out += struct.pack(order + "".join(_STRUCT[t] for t, _ in face_scalars), *scalars)
    for _, props, rows in extra:
        for r in rows:
            out += struct.pack(order + "".join(_STRUCT[t] for t, _ in props), *r)
    return bytes(out)


XYZ = [("float", "x"), ("float", "y"), ("float", "z")]
NXYZ = [("float", "nx"), ("float", "ny"), ("float", "nz")]
RGBA8 = [("uchar", "red"), ("uchar", "green"), ("uchar", "blue"), ("uchar", "alpha")]


def _rgb8(k: int) -> tuple[int, int, int, int]:
    return (40 * k) % 256, (90 + 7 * k) % 256, 255 - k, 255


def ply_exporters(v, n, uv, polys):
    """name: (file, has normals, has uvs, colours (n, 3) uchar or floats or None)."""
    nv = len(v)
    rgb = np.array([_rgb8(k)[:3] for k in range(nv)])
    out = {}
    # Blender 4.x: binary LE, x y z nx ny nz s t red green blue alpha, uchar/uint lists
    rows = [(*v[k], *n[k], *uv[k], *_rgb8(k)) for k in range(nv)]
    vprops = XYZ + NXYZ + [("float", "s"), ("float", "t")] + RGBA8
    out["blender"] = (
        ply_file(
            "binary_little_endian",
            ["comment Created in Blender version 4.1.0"],
            vprops,
            rows,
            [("uchar", "uint", "vertex_indices")],
            [],
            [(p,) for p in polys],
        ),
        True,
        True,
        rgb,
    )
    # MeshLab: binary LE, normals and colours per vertex, a per-corner texcoord list, face flags and a material index
    vprops = [("float", "x"), ("float", "y"), ("float", "z"), *NXYZ, *RGBA8, ("float", "quality")]
    rows = [(*v[k], *n[k], *_rgb8(k), 0.5) for k in range(nv)]
    frows = [(p, [c for i in p for c in uv[i]], 0, 3) for p in polys]
    out["meshlab"] = (
        ply_file(
            "binary_little_endian",
            ["comment VCGLIB generated", "comment TextureFile tex.png"],
            vprops,
            rows,
            [("uchar", "int", "vertex_indices"), ("uchar", "float", "texcoord")],
            [("int", "flags"), ("uchar", "material_index")],
            frows,
        ),
        True,
        True,
        rgb,
    )
    # a scanner (Stanford / Artec style): ASCII, confidence and intensity, vertex_index, edges, a camera
    rows = [(*np.round(v[k], 6), 0.9, 0.25) for k in range(nv)]
    extra = [
        ("edge", [("int", "vertex1"), ("int", "vertex2")], [(0, 1), (1, 2)]),
        ("camera", [("float", "view_px"), ("float", "view_py"), ("float", "view_pz")], [(0.0, 0.0, 5.0)]),
    ]
    out["scanner"] = (
        ply_file(
            "ascii",
            ["comment zipper output", "obj_info num_cols 640", "obj_info num_rows 480"],
            XYZ + [("float", "confidence"), ("float", "intensity")],
            rows,
            [("uchar", "int", "vertex_index")],
            [],
            [(p,) for p in polys],
            extra,
        ),
        False,
        False,
        None,
    )
    # an SGI-era big-endian tool: double positions, int counts, ushort indices, u v
    rows = [(*v[k], *uv[k]) for k in range(nv)]
    out["big_endian"] = (
        ply_file(
            "binary_big_endian",
            [],
            [("double", "x"), ("double", "y"), ("double", "z"), ("float", "u"), ("float", "v")],
            rows,
            [("int", "ushort", "vertex_indices")],
            [],
            [(p,) for p in polys],
        ),
        False,
        True,
        None,
    )
    # photogrammetry (Windows): a CRLF header, texture_u/texture_v, float colours, uint counts and indices, a material element
    frgb = np.round(rgb / 255.0, 4)
    rows = [(*v[k], *uv[k], *frgb[k]) for k in range(nv)]
    vprops = XYZ + [("float", "texture_u"), ("float", "texture_v"), ("float", "red"), ("float", "green"), ("float", "blue")]
    extra = [("material", [("uchar", "ambient_red"), ("float", "ambient_coeff")], [(10, 0.5)])]
    out["photogrammetry"] = (
        ply_file(
            "binary_little_endian",
            ["comment Agisoft Metashape"],
            vprops,
            rows,
            [("uint", "uint", "vertex_indices")],
            [],
            [(p,) for p in polys],
            extra,
            nl="\r\n",
        ),
        False,
        True,
        frgb,
    )
    return out


@pytest.mark.parametrize("exporter", ["blender", "meshlab", "scanner", "big_endian", "photogrammetry"])
def test_ply_files_as_exporters_write_them_load_to_their_polygons(exporter):
    from service.scene.plycolors import ply_vertex_colors, srgb_decode

    v, n, uv, polys = polygons()
    data, has_n, has_uv, colours = ply_exporters(v, n, uv, polys)[exporter]
    mesh = load_mesh(data, "ply")
    assert len(mesh.faces) == sum(len(p) - 2 for p in polys)
    assert (mesh.normals is not None) == has_n and (mesh.uvs is not None) == has_uv
    v_ref = np.round(v, 6) if exporter == "scanner" else v
    ref = fan_corners(v_ref, n if has_n else None, uv if has_uv else None, polys)
    np.testing.assert_allclose(loaded_corners(mesh, has_n, has_uv), ref, atol=2e-6)
    assert area(mesh.vertices, mesh.faces) == pytest.approx(reference_area(v, polys), rel=1e-5)
    if colours is not None:  # (MeshLab's per-corner uvs agree at each vertex here: no vertex is split, the order kept)
        got = ply_vertex_colors(data, len(mesh.vertices))
        want = srgb_decode(colours / 255.0) if colours.dtype.kind == "i" else colours
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_meshlab_per_corner_texcoords_were_dropped_silently():
    """MeshLab writes a textured mesh's uvs per face corner (``property list uchar float texcoord``);
    they were skipped as an unknown list: a textured MeshLab PLY rendered untextured. Now a vertex per
    distinct (vertex, uv): a seam (one vertex, two uvs) becomes two vertices."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    frows = [([0, 1, 2], [0.0, 0.0, 1.0, 0.0, 1.0, 1.0]), ([0, 2, 3], [0.5, 0.5, 1.0, 1.0, 0.0, 1.0])]
    for fmt in ("ascii", "binary_little_endian", "binary_big_endian"):
        data = ply_file(
            fmt, [], XYZ, [tuple(p) for p in v], [("uchar", "int", "vertex_indices"), ("uchar", "float", "texcoord")], [], frows
        )
        mesh = load_mesh(data, "ply")
        assert len(mesh.vertices) == 5 and len(mesh.faces) == 2  # vertex 0 has two uvs
        np.testing.assert_allclose(mesh.uvs[mesh.faces], [[[0, 0], [1, 0], [1, 1]], [[0.5, 0.5], [1, 1], [0, 1]]])
        np.testing.assert_allclose(mesh.vertices[mesh.faces], v[[[0, 1, 2], [0, 2, 3]]])
    from service.scene.plycolors import ply_vertex_colors

    coloured = ply_file(
        "ascii",
        [],
        XYZ + RGBA8[:3],
        [(*p, 200, 100, 50) for p in v],
        [("uchar", "int", "vertex_indices"), ("uchar", "float", "texcoord")],
        [],
        frows,
    )
    with pytest.raises(MeshFileError, match="its per-corner texcoord list splits the vertices a colour belongs to"):
        ply_vertex_colors(coloured, len(load_mesh(coloured, "ply").vertices))


def _glb(doc: dict, blob: bytes) -> bytes:
    """A GLB as three.js' GLTFExporter and Sketchfab write it: the JSON chunk padded with spaces, the BIN
    chunk with zeros to 4 bytes (the buffer's byteLength the unpadded length)."""
    import json
    import struct

    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binp = blob + b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(binp)
    return (
        b"glTF"
        + struct.pack("<II", 2, total)
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(binp), 0x004E4942)
        + binp
    )


def test_a_glb_as_three_js_and_sketchfab_write_it(tmp_path):
    """One mesh of five primitives with their own materials: 8-, 16- and 32-bit indices, a strip, a fan,
    one without indices; emissive strength, a texture transform, an image file whose uri has
    percent-escapes and one as a data: URI; a camera without aspectRatio; a padded BIN chunk of an odd
    length; an unknown optional extension. Every triangle against the brute-force strips and fans; the
    only warnings are the ones these features deserve."""
    import base64

    from gltf_builder import GltfBuilder, png_bytes

    b = GltfBuilder()
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    pos = [b.accessor(quad + [2 * k, 0, 0], "VEC3") for k in range(6)]
    uv = b.accessor([[0, 0], [1, 0], [1, 1], [0, 1]], "VEC2")
    i8 = b.accessor([0, 1, 2, 0, 2, 3], "SCALAR", 5121)
    i16 = b.accessor([0, 1, 2, 0, 2, 3], "SCALAR", 5123)
    i32 = b.accessor([0, 1, 2, 0, 2, 3], "SCALAR", 5125)
    strip = b.accessor([1, 2, 0, 3], "SCALAR", 5123)  # (1 2 0), (0 2 3) after the turn
    prims = [
        {"attributes": {"POSITION": pos[0], "TEXCOORD_0": uv}, "indices": i8, "material": 0},
        {"attributes": {"POSITION": pos[1], "TEXCOORD_0": uv}, "indices": i16, "material": 1},
        {"attributes": {"POSITION": pos[2]}, "indices": i32, "material": 2},
        {"attributes": {"POSITION": pos[3]}, "indices": strip, "mode": 5, "material": 2},
        {"attributes": {"POSITION": pos[4]}, "mode": 6, "material": 2},
    ]
    b.mesh(prims, "Sketchfab_model")
    b.blob += b"\x01"  # an odd length: the BIN chunk padded past byteLength
    cam = b.node(camera=0, translation=[5.0, 0.5, 8.0])
    d = b.doc([b.node(mesh=0), cam])
    del d["buffers"][0]["uri"]
    (tmp_path / "base color.png").write_bytes(png_bytes())
    d["images"] = [{"uri": "base%20color.png"}, {"uri": "data:image/png;base64," + base64.b64encode(png_bytes(rgb=(1, 2, 3))).decode()}]
    d["textures"] = [{"source": 0}, {"source": 1}]
    transform = {"KHR_texture_transform": {"offset": [0.5, 0.0], "scale": [2.0, 2.0]}}
    d["materials"] = [
        {"name": "painted", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "extensions": transform}}, "doubleSided": True},
        {
            "name": "screen",
            "pbrMetallicRoughness": {"baseColorTexture": {"index": 1}},
            "doubleSided": True,
            "emissiveFactor": [1.0, 0.5, 0.25],
            "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}},
        },
        {"name": "plain", "pbrMetallicRoughness": {"baseColorFactor": [0.2, 0.4, 0.6, 1.0]}, "doubleSided": True},
    ]
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 0.6, "znear": 0.1}}]
    d["extensionsUsed"] = ["KHR_texture_transform", "KHR_materials_emissive_strength", "EXT_vendor_thing"]
    d["extensionsRequired"] = []
    result = _gltf(None, tmp_path, "model.glb", _glb(d, bytes(b.blob)))
    shapes = result.scene["shapes"]
    assert [s["material"] for s in shapes] == ["painted", "screen", "plain", "plain", "plain"]
    fans = [[0, 1, 2], [0, 2, 3]]
    for k, s in enumerate(shapes):
        np.testing.assert_allclose(s["vertices"], quad + [2 * k, 0, 0])
        assert s["indices"] == ([[1, 2, 0], [0, 2, 3]] if k == 3 else fans)
        assert area(np.asarray(s["vertices"]), np.asarray(s["indices"])) == pytest.approx(1.0)
    gl_uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    np.testing.assert_allclose(shapes[0]["uvs"], np.stack([gl_uv[:, 0] * 2 + 0.5, 1 - gl_uv[:, 1] * 2], 1))
    np.testing.assert_allclose(shapes[1]["emission"], [4.0, 2.0, 1.0])
    assert "base color.png" in result.files and any(name.startswith("gltf-images/image1") for name in result.files)
    assert result.scene["camera"]["fov"] == pytest.approx(np.degrees(0.6)) and result.scene["film"] == {"width": 640, "height": 480}
    # (the emitting "screen" lights the scene: no added environment)
    assert result.warnings == ["extensionsUsed[2]: the optional extension 'EXT_vendor_thing' is not supported; ignored"]
    d["extensionsRequired"] = ["EXT_vendor_thing"]
    message = _refusal(lambda: _gltf(None, tmp_path, "model.glb", _glb(d, bytes(b.blob))))
    assert message.startswith("extensionsRequired[0]: the extension 'EXT_vendor_thing' is not supported")


def test_a_windows_tool_obj_renders_its_square(tmp_path):
    """The kernels see the file's square: a BOM, CRLF, trailing comments, a quad and a polyline (before:
    the BOM made it 'face indices out of range', the trailing comments 'a number does not parse')."""
    from surface_render import assert_covers_square, render_alpha

    corners = [(-0.5, -0.5, 0.0), (0.5, -0.5, 0.0), (0.5, 0.5, 0.0), (-0.5, 0.5, 0.0)]
    text = "\ufeff# exported\r\nmtllib a b.mtl\r\no Sq\r\n" + "".join(f"v {a} {b} {c} # corner\r\n" for a, b, c in corners)
    (tmp_path / "sq.obj").write_bytes((text + "s 0\r\nusemtl M\r\nf 1 2 3 4\r\nl 1 3\r\n").encode())
    assert_covers_square(render_alpha({"type": "mesh", "file": str(tmp_path / "sq.obj")}), 0.5)


# ---- OBJ + MTL scenes -------------------------------------------------------------------

BLENDER_MTL = """# Blender 4.1.0 MTL File: 'my scene.blend'
# www.blender.org

newmtl Material.001
Ns 250.000000
Ka 1.000000 1.000000 1.000000
Kd 0.800000 0.200000 0.100000
Ks 0.500000 0.500000 0.500000
Ke 0.000000 0.000000 0.000000
Ni 1.450000
d 1.000000
illum 2
map_Kd -s 2 2 1 -o 0.5 0 0 textures\\wood grain.png
norm textures/normal.png
map_Bump -bm 0.5 bump.png

newmtl Material.002
Pr 0.350000
Pm 1.000000
Kd 0.9 0.9 0.9
Ke 2.0 1.0 0.5
d 0.5
illum 7
"""


def test_an_obj_with_its_mtl_imports_as_blender_wrote_it(tmp_path):
    """`clfarm import` of a Blender OBJ + MTL: one mesh per material (usemtl switching inside an object),
    Blender's Kd/Ks/Ns/Ka/illum → gltf_pbr as Blender's importer reads them back (roughness 1 − √(Ns/1000)), with its
    texture (-s/-o as scale/offset, a Windows backslash path, a space in the name), norm → normal map, a height map
    dropped (warning), Ni ≠ 1.5 dropped (warning), Pr/Pm → gltf_pbr with Ke's emission,
    d < 1 opaque (warning); each part's geometry the brute-force fans of its polygons; rendered."""
    from gltf_builder import png_bytes

    from service.importers import import_path, write_imported
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    v, n, uv, polys = geometry = polygons()
    (tmp_path / "model.obj").write_bytes(blender_obj(*geometry))
    (tmp_path / "my scene.mtl").write_text(BLENDER_MTL)
    (tmp_path / "textures").mkdir()
    for name in ("textures/wood grain.png", "textures/normal.png", "bump.png"):
        (tmp_path / name).write_bytes(png_bytes())
    result, source = import_path(tmp_path / "model.obj")
    scene = result.scene
    assert [(s["name"], s["material"]) for s in scene["shapes"]] == [("Material.001", "Material.001"), ("Material.002", "Material.002")]
    first, second = scene["materials"]["Material.001"], scene["materials"]["Material.002"]
    assert first["type"] == second["type"] == "two_sided"  # (MTL has no sides: both shaded, as diffuse and blinn_phong are)
    first, second = first["bsdf"], second["bsdf"]
    assert first["type"] == "gltf_pbr" and first["metallic"] == 0.0 and first["roughness"] == pytest.approx(0.5)  # Ns 250
    assert first["base_color"] == [0.8, 0.2, 0.1]  # (times the texture, as the MTL specification multiplies map_Kd by Kd)
    assert first["base_color_texture"] == {
        "type": "image",
        "file": "textures/wood grain.png",
        "colorspace": "srgb",
        "scale": [2.0, 2.0],
        "offset": [0.5, 0.0],
    }
    assert first["normal_map"] == {"type": "image", "file": "textures/normal.png", "colorspace": "linear"}
    assert second == {"type": "gltf_pbr", "base_color": [0.9, 0.9, 0.9], "metallic": 1.0, "roughness": 0.35}
    assert scene["shapes"][1]["emission"] == [2.0, 1.0, 0.5]  # (Ke: radiance, Blender's colour × strength)
    assert scene["shapes"][1]["emission_two_sided"] is True and "emission_two_sided" not in scene["shapes"][0]
    assert sorted(result.warnings) == sorted(
        [
            "model.obj: material 'Material.001': map_Bump (line 15) dropped: a height map (clfarm takes normal maps: 'norm')",
            "model.obj: material 'Material.001': Ni 1.45 dropped: gltf_pbr's F0 0.04 is an ior of 1.5",
            "model.obj: material 'Material.002': d 0.5 (dissolve) rendered opaque (clfarm has no partial transparency)",
            "model.obj has no camera (OBJ holds none): added one that frames the whole scene",
        ]
    ), result.warnings
    write_imported(result, source, tmp_path / "out" / "scene.json")
    loaded = [load_mesh(tmp_path / "out" / s["file"], "ply") for s in scene["shapes"]]
    first_polys = [p for k, p in enumerate(polys) if k < 6 or k == len(polys) - 1]
    second_polys = [p for k, p in enumerate(polys) if 6 <= k < len(polys) - 1]
    for mesh, part in zip(loaded, (first_polys, second_polys), strict=True):
        np.testing.assert_allclose(loaded_corners(mesh, True, True), fan_corners(v, np.round(n, 4), uv, part), atol=2e-5)
    assert validate_scene(scene)
    scene["film"], scene["integrator"]["spp"] = {"width": 16, "height": 12}, 2
    image, _ = render_frame(validate_scene(scene), AssetSource(base_dir=tmp_path / "out"))
    assert np.isfinite(image.rgba).all() and image.rgba[..., :3].mean() > 0.01


def test_an_obj_without_its_mtl_or_materials_still_imports_with_warnings(tmp_path):
    """Maya's mtllib missing, a usemtl the library lacks, a texture file missing: warnings, defaults."""
    from service.importers import import_path

    (tmp_path / "a.obj").write_bytes(maya_obj(*polygons()))
    result, _ = import_path(tmp_path / "a.obj")
    assert result.scene["materials"] == {"default": {"type": "diffuse", "reflectance": [0.8, 0.8, 0.8]}}
    assert "a.obj: mtllib 'pCube1.mtl' not found: its materials are a diffuse 0.8" in result.warnings
    assert "a.obj: usemtl 'initialShadingGroup': no such material in the MTL files; a diffuse 0.8 used" in result.warnings
    (tmp_path / "pCube1.mtl").write_text(
        "newmtl initialShadingGroup\nillum 4\nKd 0.00 0.00 0.00\nNi 1.00\nmap_Kd -clamp on file_missing.png\n"
    )
    result, _ = import_path(tmp_path / "a.obj")
    assert result.scene["materials"]["initialShadingGroup"] == {"type": "dielectric", "ior": 1.5}
    assert any("map_Kd (line 5): 'file_missing.png' not found; dropped" in w for w in result.warnings), result.warnings
    assert any("Ni 1 with illum 4 (refraction): ior 1.5 used" in w for w in result.warnings)


def test_an_obj_scene_submitted_over_rest_is_converted_by_the_farm(api_farm):
    """REST `{"import": {"format": "obj", ...}}`: the farm reads the uploaded OBJ, its MTL and texture."""
    from gltf_builder import png_bytes

    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        up = {
            name: http.post("/v1/assets", content=body).json()["sha256"]
            for name, body in (
                ("model.obj", blender_obj(*polygons())),
                ("my scene.mtl", BLENDER_MTL.encode()),
                ("textures/wood grain.png", png_bytes()),
                ("textures/normal.png", png_bytes()),
                ("bump.png", png_bytes()),
            )
        }
        files = {k: s for k, s in up.items() if k != "model.obj"}
        body = {"import": {"format": "obj", "asset": up["model.obj"], "files": files, "name": "model.obj"}, "overrides": {"spp": 1}}
        r = http.post("/v1/jobs", json=body)
        assert r.status_code == 201, r.text
        assert "model.obj has no camera (OBJ holds none): added one that frames the whole scene" in r.json()["warnings"]
        stored = http.get(f"/v1/jobs/{r.json()['id']}/scene").json()
        assert [s["material"] for s in stored["shapes"]] == ["Material.001", "Material.002"]
        http.delete(f"/v1/jobs/{r.json()['id']}")


def test_obj_vertex_colours_as_meshlab_writes_them_become_the_meshes_colours(tmp_path):
    """``v x y z r g b`` (MeshLab: its sRGB bytes / 255): the imported parts carry them (vertex_colors, the
    derived PLY's linear floats, sRGB-decoded as PLY's integer colours are); `load_mesh` keeps geometry."""
    from service.importers import import_path, write_imported
    from service.scene import validate_scene
    from service.scene.plycolors import ply_vertex_colors, srgb_decode

    v, n, uv, polys = polygons()
    rgb = np.random.default_rng(4).integers(0, 256, (len(v), 3)) / 255.0
    lines = [f"v {a:.6f} {b:.6f} {c:.6f} {r:.6f} {g:.6f} {bl:.6f}" for (a, b, c), (r, g, bl) in zip(v, rgb, strict=True)]
    lines += ["f " + " ".join(str(i + 1) for i in p) for p in polys]
    (tmp_path / "scan.obj").write_text("\n".join(lines) + "\n")
    result, source = import_path(tmp_path / "scan.obj")
    (shape,) = result.scene["shapes"]
    assert shape["vertex_colors"] is True
    validate_scene(result.scene)
    write_imported(result, source, tmp_path / "out" / "scene.json")
    data = (tmp_path / "out" / shape["file"]).read_bytes()
    mesh = load_mesh(data, "ply")
    colours = ply_vertex_colors(data, len(mesh.vertices))
    match = np.argmin(np.linalg.norm(mesh.vertices[:, None] - v[None], axis=2), axis=1)  # each part vertex's file vertex
    np.testing.assert_allclose(colours, srgb_decode(np.round(rgb[match], 6)), atol=1e-6)
    assert load_mesh(tmp_path / "scan.obj", "obj").colors is None


def test_blender_objects_with_and_without_uvs_in_one_file_keep_their_own_uvs(tmp_path):
    """Blender writes a UV-mapped object's ``f 1/1/1`` and an unmapped one's ``f 5//1`` into one file:
    the file went to trimesh, whose one mesh drops every uv, and the OBJ scene import made it one part
    under one material. Now the numpy reader takes mixed corners: each material's part keeps its own."""
    from service.importers import import_path

    text = (
        "mtllib m.mtl\no Mapped\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
        "usemtl textured\nf 1/1/1 2/2/1 3/3/1 4/4/1\no Plain\nv 0 0 1\nv 2 0 1\nv 2 2 1\nvn 0 0 1\nusemtl plain\nf 5//2 6//2 7//2\n"
    )
    (tmp_path / "two.obj").write_text(text)
    (tmp_path / "m.mtl").write_text("newmtl textured\nKd 1 1 1\nnewmtl plain\nKd 0.5 0.5 0.5\n")
    mesh = load_mesh(tmp_path / "two.obj", "obj")
    assert len(mesh.faces) == 3 and mesh.uvs is None and mesh.normals is not None
    result, source = import_path(tmp_path / "two.obj")
    assert [s["material"] for s in result.scene["shapes"]] == ["textured", "plain"]
    parts = meshfile.load_obj_parts(tmp_path / "two.obj").parts
    np.testing.assert_allclose(parts[0][1].uvs[parts[0][1].faces], [[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]])
    assert parts[1][1].uvs is None and area(parts[1][1].vertices, parts[1][1].faces) == pytest.approx(2.0)
    assert not [w for w in result.warnings if "layout" in w]


def test_clfarm_submit_prints_what_the_farm_read_a_mesh_file_without(api_farm, tmp_path):
    """`clfarm submit scene.json` naming an OBJ with a polyline: the farm's warning on stderr."""
    import json

    from inprocess_cli import clfarm_in_process

    (tmp_path / "lines.obj").write_bytes(b"v 0 0 0\nv 1 0 0\nv 1 1 0\nl 1 2\nf 1 2 3\n")
    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "file": "lines.obj"})
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    r = clfarm_in_process("submit", tmp_path / "scene.json", env={"CLFARM_URL": api_farm.url})
    assert r.exit_code == 0, r.stderr
    assert "shapes[3].asset: line 4: 1 'l' line(s) (polylines) ignored" in " ".join(r.stderr.split())
