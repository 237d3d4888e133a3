"""A PLY mesh's vertex colours (``vertex_colors: true``; service/scene/plycolors.py).

* A binary PLY written here with uchar red/green/blue renders bit for bit as the same triangle written
  inline with ``colors`` = the bytes over 255, sRGB-decoded (integer colours are display colours);
  without ``vertex_colors`` the file's colours are ignored (the image is the plain reflectance's).
* An ASCII PLY with float colours (linear, as they are) renders as the inline triangle with those colours.
* A mesh asking for the colours of a PLY that has none, or of an OBJ, is refused naming the field.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.meshfile import MeshFileError
from service.scene.plycolors import ply_vertex_colors, srgb_decode
from tests.test_import_vertex_colors import _render, _triangle_scene

TRIANGLE = np.array([[-1, -1, 0], [3, -1, 0], [-1, 3, 0]], np.float32)  # tests/test_import_vertex_colors.py's view-filling one
BYTES = np.array([[255, 51, 26], [26, 230, 77], [51, 77, 255]], np.uint8)
RHO = [0.9, 0.8, 0.7]


def binary_ply(colors: np.ndarray | None) -> bytes:
    props = "property float x\nproperty float y\nproperty float z\n"
    if colors is not None:
        props += "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    head = "ply\nformat binary_little_endian 1.0\nelement vertex 3\n" + props
    head += "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + ([("red", "u1"), ("green", "u1"), ("blue", "u1")] if colors is not None else [])
    v = np.zeros(3, np.dtype(fields))
    v["x"], v["y"], v["z"] = TRIANGLE.T
    if colors is not None:
        v["red"], v["green"], v["blue"] = colors.T
    face = np.zeros(1, np.dtype([("n", "u1"), ("i", "<i4", (3,))]))
    face["n"], face["i"] = 3, [0, 1, 2]
    return head.encode() + v.tobytes() + face.tobytes()


def ascii_ply(colors: np.ndarray) -> bytes:
    head = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "property float red\nproperty float green\nproperty float blue\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rows = "".join(" ".join(f"{x:.9g}" for x in (*p, *c)) + "\n" for p, c in zip(TRIANGLE, colors, strict=True))
    return (head + rows + "3 0 1 2\n").encode()


def _file_scene(name: str, vertex_colors: bool = True) -> dict:
    d = _triangle_scene(RHO, colors=None)
    d["shapes"][0] = {"type": "mesh", "file": name, "material": {"type": "diffuse", "reflectance": RHO}, "vertex_colors": vertex_colors}
    return d


def test_a_binary_plys_uchar_colours_render_as_the_same_colours_inline(tmp_path):
    (tmp_path / "tri.ply").write_bytes(binary_ply(BYTES))
    linear = srgb_decode(BYTES / 255.0)
    np.testing.assert_allclose(ply_vertex_colors(binary_ply(BYTES), 3), linear)
    from_file = _render(_file_scene("tri.ply"), tmp_path)
    inline = _render(_triangle_scene(RHO, colors=linear.tolist()))
    np.testing.assert_array_equal(from_file, inline)
    ignored = _render(_file_scene("tri.ply", vertex_colors=False), tmp_path)
    np.testing.assert_array_equal(ignored, _render(_triangle_scene(RHO, colors=None)))
    assert np.abs(ignored - from_file).mean() > 0.1


def test_an_ascii_plys_float_colours_are_linear(tmp_path):
    linear = np.array([[1.0, 0.2, 0.1], [0.1, 0.9, 0.3], [0.2, 0.3, 1.0]])
    (tmp_path / "tri.ply").write_bytes(ascii_ply(linear))
    np.testing.assert_allclose(ply_vertex_colors(ascii_ply(linear), 3), linear, atol=1e-7)
    np.testing.assert_array_equal(
        _render(_file_scene("tri.ply"), tmp_path), _render(_triangle_scene(RHO, colors=ply_vertex_colors(ascii_ply(linear)).tolist()))
    )


def test_colours_a_file_lacks_or_an_obj_are_refused():
    with pytest.raises(MeshFileError, match="no vertex colours"):
        ply_vertex_colors(binary_ply(None), 3)
    with pytest.raises(SceneError, match=r"shapes\[0\]\.vertex_colors|vertex_colors: reads a PLY"):
        validate_scene(_file_scene("tri.obj"))


def test_mitsubas_vertex_color_mesh_attribute_becomes_the_plys_vertex_colors(tmp_path):
    from tests.test_import_mitsuba import _xml

    (tmp_path / "tri.ply").write_bytes(binary_ply(BYTES))
    (tmp_path / "bare.ply").write_bytes(binary_ply(None))
    attr = '<texture type="mesh_attribute" name="reflectance"><string name="name" value="vertex_color"/></texture>'
    body = (
        f'<bsdf type="diffuse" id="vc">{attr}</bsdf>'
        '<shape type="ply"><string name="filename" value="tri.ply"/><ref id="vc"/></shape>'
        '<shape type="ply"><string name="filename" value="tri.ply"/>'
        f'<bsdf type="twosided"><bsdf type="diffuse">{attr}</bsdf></bsdf></shape>'
    )
    result = _xml(body, tmp_path)
    s = result.scene
    validate_scene(s)
    assert sum("integer vertex colours" in w for w in result.warnings) == 2  # Mitsuba takes uchar raw; clfarm as sRGB
    for shape in s["shapes"]:
        assert shape["vertex_colors"] is True and shape["material"]["reflectance"] == [1.0, 1.0, 1.0]
    assert s["shapes"][1]["material"]["two_sided"] is True
    from service.importers import ImportRefused

    with pytest.raises(ImportRefused, match="no vertex colours"):
        _xml(f'<shape type="ply"><string name="filename" value="bare.ply"/><bsdf type="diffuse">{attr}</bsdf></shape>', tmp_path)
    with pytest.raises(ImportRefused, match="needs a ply shape"):
        _xml(f'<shape type="rectangle"><bsdf type="diffuse">{attr}</bsdf></shape>', tmp_path)
    other = attr.replace("vertex_color", "face_color")
    with pytest.raises(ImportRefused, match="mesh_attribute 'face_color' is not supported"):
        _xml(f'<shape type="ply"><string name="filename" value="tri.ply"/><bsdf type="diffuse">{other}</bsdf></shape>', tmp_path)


def test_a_vertex_colour_face_of_mitsubas_two_bsdf_twosided_colours_that_face(tmp_path):
    """Round 8 of bench/scene_fuzz.py (8035, 8075): the mesh_attribute inside a twosided with two BSDFs reached the
    scene as `material.bsdf.reflectance: 'mesh_attribute'` (a SceneError naming no XML). Now the front face is the
    PLY's colours times white: seen from the front under a white environment its radiance is the colour (a diffuse
    albedo's closed form); a rough plastic back face takes no vertex colour (the same image as without them); a
    diffuse back face would be coloured too, which warns."""
    from tests.test_import_mitsuba import _xml

    colour = np.array([0.8, 0.3, 0.15])
    (tmp_path / "tri.ply").write_bytes(ascii_ply(np.tile(colour, (3, 1))))
    attr = '<texture type="mesh_attribute" name="reflectance"><string name="name" value="vertex_color"/></texture>'
    back = '<bsdf type="roughplastic"><rgb name="diffuse_reflectance" value="0.2, 0.5, 0.7"/><float name="alpha" value="0.3"/></bsdf>'
    shape = (
        '<shape type="ply"><string name="filename" value="tri.ply"/>'
        f'<bsdf type="twosided"><bsdf type="diffuse">{attr}</bsdf>{back}</bsdf></shape>'
    )
    result = _xml(shape, tmp_path)
    imported = result.scene["shapes"][0]
    assert imported["vertex_colors"] is True
    assert imported["material"]["type"] == "two_sided" and imported["material"]["bsdf"]["reflectance"] == [1.0, 1.0, 1.0]
    assert imported["material"]["back"]["type"] == "rough_plastic"
    assert not any("multiply both faces" in w for w in result.warnings)

    def seen_from(z: float, vertex_colors: bool) -> np.ndarray:
        d = _triangle_scene(RHO, colors=None)
        d["camera"] = {**d["camera"], "eye": [0.0, 0.0, z]}
        d["shapes"][0] = {**imported, "file": str(tmp_path / "tri.ply"), "vertex_colors": vertex_colors}
        return _render(d, tmp_path)

    front = seen_from(3.0, True)
    assert np.abs(front - colour).mean() < 0.015, np.abs(front - colour).mean()
    behind = seen_from(-3.0, True)
    np.testing.assert_array_equal(behind, seen_from(-3.0, False))  # the plastic back: no colour
    assert np.abs(behind - colour).mean() > 0.05  # and it is the back face seen, not the front

    warned = _xml(shape.replace(back, '<bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>'), tmp_path)
    assert sum("multiply both faces" in w for w in warned.warnings) == 1
    validate_scene(warned.scene)
