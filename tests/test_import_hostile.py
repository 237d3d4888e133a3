"""Hostile imports: every refusal names the element (glTF JSON path; XML file, line and plugin)."""

from __future__ import annotations

import json
import os

import pytest
from gltf_builder import quad_builder
from test_cli import clfarm

from service.importers import FolderSource, ImportRefused, Options, import_bytes
from service.scene import Limits


def _gltf(doc: dict, tmp_path, limits: Limits | None = None):
    return import_bytes("gltf", json.dumps(doc).encode(), "t.gltf", FolderSource(tmp_path), limits or Limits(), Options())


def _xml(text: str, tmp_path, name: str = "scene.xml", **options):
    path = tmp_path / name
    path.write_text(text)
    return import_bytes("mitsuba", text.encode(), name, FolderSource(tmp_path), Limits(), Options(**options), key=str(path.resolve()))


def _refused(fn, *needles):
    with pytest.raises(ImportRefused) as e:
        fn()
    text = "; ".join(e.value.messages)
    for n in needles:
        assert n in text, text
    return text


# -- glTF -----------------------------------------------------------------------------------
def test_accessor_past_its_buffer_view_is_refused_before_decoding(tmp_path):
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0}]
    d["accessors"][0]["count"] = 400
    _refused(lambda: _gltf(d, tmp_path), "accessors[0]", "meshes[0].primitives[0].attributes.POSITION", "past the end of bufferViews[0]")


def test_buffer_view_past_its_buffer_and_short_buffer(tmp_path):
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0}]
    d["bufferViews"][1]["byteLength"] = 10**6
    _refused(lambda: _gltf(d, tmp_path), "bufferViews[1]", "past the end of buffers[0]")
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0}]
    d["buffers"][0]["uri"] = "data:application/octet-stream;base64,AAAA"
    _refused(lambda: _gltf(d, tmp_path), "buffers[0]", "fewer than its byteLength")


def test_data_uri_larger_than_declared_is_refused_undecoded(tmp_path):
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0}]
    d["buffers"][0]["uri"] = "data:application/octet-stream;base64," + "A" * 4_000_000
    _refused(lambda: _gltf(d, tmp_path), "buffers[0].uri", "more than the")


def test_counts_past_the_limits(tmp_path):
    d = quad_builder().doc([0, 1, 2])
    d["nodes"] = [{"mesh": 0}, {"mesh": 0}, {"mesh": 0}]
    _refused(lambda: _gltf(d, tmp_path, Limits(max_triangles=5)), "max_triangles=5", "meshes[0].primitives[0]")
    _refused(lambda: _gltf(d, tmp_path, Limits(max_inline_vertices=3)), "accessors[0].count", "exceeds the limit of 3")


def test_unsupported_extension_required(tmp_path):
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0}]
    d["extensionsRequired"] = ["KHR_texture_transform", "KHR_draco_mesh_compression"]
    _refused(lambda: _gltf(d, tmp_path), "extensionsRequired[1]", "KHR_draco_mesh_compression")
    d["extensionsUsed"], d["extensionsRequired"] = ["EXT_meshopt_compression", "EXT_vendor_thing"], []  # optional: imported
    warnings = _gltf(d, tmp_path).warnings
    assert any("extensionsUsed[1]" in w and "EXT_vendor_thing" in w for w in warnings)
    # meshopt is checked where a buffer view uses it (tests/test_import_gltf_extensions.py): none does here, nothing to tell
    assert not any("EXT_meshopt_compression" in w for w in warnings)


@pytest.mark.parametrize("uri", ["../secret.bin", "/etc/passwd", "a/../../b.bin", "file:///etc/passwd", "C:/x.bin"])
def test_references_outside_the_folder(tmp_path, uri):
    d = quad_builder().doc([0], inline=False)
    d["nodes"] = [{"mesh": 0}]
    d["buffers"][0]["uri"] = uri
    _refused(lambda: _gltf(d, tmp_path), "buffers[0].uri")


def test_symlink_out_of_the_folder(tmp_path):
    (tmp_path / "outside.bin").write_bytes(b"\0" * 1000)
    inner = tmp_path / "scene"
    inner.mkdir()
    os.symlink(tmp_path / "outside.bin", inner / "scene.bin")
    d = quad_builder().doc([0], inline=False)
    d["nodes"] = [{"mesh": 0}]
    _refused(lambda: _gltf(d, inner), "buffers[0].uri", "outside the scene's folder")


def test_node_cycle_and_index_out_of_range(tmp_path):
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0, "children": [1]}, {"children": [0]}]
    _refused(lambda: _gltf(d, tmp_path), "nodes[1].children[0]", "reached twice")
    d["nodes"] = [{"mesh": 7}]
    _refused(lambda: _gltf(d, tmp_path), "nodes[0].mesh", "not an index of meshes")


@pytest.mark.parametrize(
    "patch",
    [
        {"cameras": [{"type": "perspective", "perspective": {"yfov": "wide"}}]},
        {"materials": [{"pbrMetallicRoughness": {"metallicFactor": "shiny"}}]},
        {"nodes": [{"mesh": 0, "translation": ["x", 0, 0]}]},
        {"accessors": [{"count": "many"}]},
    ],
)
def test_values_of_the_wrong_type_are_refused_not_crashes(tmp_path, patch):
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0}, {"camera": 0}]
    d["scenes"] = [{"nodes": [0, 1]}]
    d["meshes"][0]["primitives"][0]["material"] = 0
    d["materials"] = [{}]
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 1.0}}]
    for k, v in patch.items():
        if k == "accessors":
            d[k][0].update(v[0])
        else:
            d[k] = v if k != "nodes" else v + [{"camera": 0}]
    with pytest.raises(ImportRefused):
        _gltf(d, tmp_path)


def test_garbage_glb(tmp_path):
    with pytest.raises(ImportRefused, match="not a valid glTF"):
        import_bytes("gltf", b"glTF\x02\x00\x00\x00\xff\xff", "x.glb", FolderSource(tmp_path))


# -- Mitsuba XML ------------------------------------------------------------------------------
LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<scene version="3.0.0"><string name="x" value="&lol3;"/></scene>"""

EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE scene [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<scene version="3.0.0"><shape type="obj"><string name="filename" value="&xxe;"/></shape></scene>"""


@pytest.mark.parametrize("text", [LAUGHS, EXTERNAL], ids=["billion-laughs", "external-entity"])
def test_entities_and_dtds_are_refused(tmp_path, text):
    _refused(lambda: _xml(text, tmp_path), "scene.xml", "DTDs and entities are not allowed")


def test_include_cycle_and_depth(tmp_path):
    (tmp_path / "a.xml").write_text('<scene version="3.0.0">\n<include filename="b.xml"/>\n</scene>')
    (tmp_path / "b.xml").write_text('<scene version="3.0.0">\n\n<include filename="a.xml"/>\n</scene>')
    _refused(lambda: _xml('<scene version="3.0.0"><include filename="a.xml"/></scene>', tmp_path), "b.xml line 3", "include cycle")
    for i in range(12):
        (tmp_path / f"d{i}.xml").write_text(f'<scene version="3.0.0"><include filename="d{i + 1}.xml"/></scene>')
    (tmp_path / "d12.xml").write_text('<scene version="3.0.0"/>')
    _refused(lambda: _xml('<scene version="3.0.0"><include filename="d0.xml"/></scene>', tmp_path), "deeper than 8")


@pytest.mark.parametrize("name", ["../x.obj", "/etc/passwd.obj", "meshes/../../x.obj"])
def test_xml_references_outside_the_folder(tmp_path, name):
    text = f'<scene version="3.0.0">\n  <shape type="obj">\n    <string name="filename" value="{name}"/>\n  </shape>\n</scene>'
    _refused(lambda: _xml(text, tmp_path), '<shape type="obj"> (scene.xml line 2)')


def test_unsupported_plugin_named_with_its_line(tmp_path):
    text = '<scene version="3.0.0">\n<shape type="cube">\n<bsdf type="blendbsdf" id="mix"/>\n</shape>\n</scene>'
    _refused(lambda: _xml(text, tmp_path), '<bsdf type="blendbsdf" id="mix"> (scene.xml line 3)', "'blendbsdf' is not supported")


def test_deep_nesting_is_refused(tmp_path):
    text = '<scene version="3.0.0">' + "<shape type='cube'>" * 5000 + "</shape>" * 5000 + "</scene>"
    _refused(lambda: _xml(text, tmp_path), "nest deeper than 64")


def test_undefined_parameter_and_bad_version(tmp_path):
    text = '<scene version="3.0.0">\n<shape type="sphere"><float name="radius" value="$r"/></shape></scene>'
    _refused(lambda: _xml(text, tmp_path), "$r is not defined", "line 2")
    _refused(lambda: _xml('<scene version="0.6.0"/>', tmp_path), "only Mitsuba 3")


def test_cli_exit_code_2_names_the_element(tmp_path):
    (tmp_path / "s.xml").write_text('<scene version="3.0.0">\n<emitter type="projector"/>\n</scene>')
    r = clfarm("import", tmp_path / "s.xml", "-o", tmp_path / "out.json")
    assert r.returncode == 2, r.stderr
    assert "projector" in r.stderr and "line 2" in r.stderr
