"""The Mitsuba importer tells what the OBJ/PLY readers leave out of the meshes its shapes reference (an
OBJ's polylines, a concave polygon fan-triangulated), once per file, naming the first shape's element and
line: the converted scene may name a derived copy (smoothed, rewound) that holds only what was kept, so the
farm's own check of that copy could not tell it."""

from __future__ import annotations

from service.importers import FolderSource, Options, import_bytes
from service.scene import Limits, validate_scene

SENSOR = """<sensor type="perspective"><float name="fov" value="40"/>
<transform name="to_world"><lookat origin="0, 1, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film></sensor>"""
LINES_OBJ = "v -1 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\nf 1 2 3\n"  # no normals: the scene names a smoothed copy
CONCAVE_OBJ = "v 0 0 0\nv 2 0 0\nv 2 2 0\nv 1 0.5 0\nv 0 2 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1 5//1\n"
CLEAN_PLY = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
CLEAN_PLY += b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"


def _import(tmp_path, sensor: str = SENSOR):
    (tmp_path / "lines.obj").write_text(LINES_OBJ)
    (tmp_path / "concave.obj").write_text(CONCAVE_OBJ)
    (tmp_path / "clean.ply").write_bytes(CLEAN_PLY)
    shapes = "\n".join(
        f'<shape type="{name.rsplit(".", 1)[1]}"><string name="filename" value="{name}"/></shape>'
        for name in ("lines.obj", "clean.ply", "lines.obj", "concave.obj")
    )
    text = f'<scene version="3.0.0">\n{sensor}\n{shapes}\n<emitter type="constant"/></scene>'
    return import_bytes("mitsuba", text.encode(), "s.xml", FolderSource(tmp_path), Limits(), Options())


def test_the_referenced_mesh_files_warnings_name_the_shape_and_the_line(tmp_path):
    result = _import(tmp_path)
    validate_scene(result.scene, Limits())
    assert result.scene["shapes"][0]["file"].startswith("mitsuba-derived/")  # the copy the farm would check
    mesh = [w for w in result.warnings if "lines.obj" in w or "concave.obj" in w or "clean.ply" in w]
    assert len(mesh) == 2, mesh  # lines.obj once (two shapes name it), clean.ply none
    assert mesh[0].startswith("<shape type=\"obj\"> (s.xml line 5): 'lines.obj': line 4: 2 'l' line(s) (polylines) ignored")
    assert mesh[1].startswith("<shape type=\"obj\"> (s.xml line 8): 'concave.obj': line 7 ('f 1//1 2//1 3//1 4//1 5//1'): ")
    assert "1 concave polygon(s) fan-triangulated" in mesh[1]


def test_without_a_sensor_the_meshes_are_read_once_and_warn_once(tmp_path):
    result = _import(tmp_path, sensor="")
    assert any("no sensor" in w for w in result.warnings)
    assert sum("'lines.obj': line 4" in w for w in result.warnings) == 1
