"""Mitsuba's area emitter with a checkerboard `radiance` imports as the shape's `emission_texture` (bench/scene_fuzz.py
round 7: it was refused, `a texture is not supported for 'radiance'`).

Mitsuba's checkerboard is color0 where frac(2u) < ½ equals frac(2v) < ½ (2 × 2 checks of the unit square). Seen
head-on by an orthographic camera a rectangle (v = (y + 1) / 2) shows color0 in the image's bottom-left quadrant; an
OBJ quad (Mitsuba reads its v turned, clfarm turns the checkerboard) in the top-left. clfarm holds the radiance
as a grey emission (the largest component) times colours in [0, 1] (Mitsuba 3.9.1's RGB variants refuse
checkerboard colours over 1). Where Mitsuba is installed its own image of the same XML (rectangle, OBJ, a turned
cube) agrees block by block."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from image_blocks import blocks

from service.importers import Options, import_path, write_imported
from service.importers.errors import ImportRefused
from service.scene import validate_scene
from worker.assets import AssetSource
from worker.render import render_frame

COLOR0, COLOR1 = (0.9, 0.3, 0.15), (0.1, 0.6, 0.05)
QUAD = "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"


def xml(shape: str, sensor: str, spp: int) -> str:
    ortho = sensor == "orthographic"
    file = '<string name="filename" value="quad.obj"/>' if shape == "obj" else ""
    return f"""<scene version="3.0.0"><integrator type="path"><integer name="max_depth" value="1"/></integrator>
<sensor type="{sensor}"><transform name="to_world">
<lookat origin="{"0,0,3" if ortho else "0.3,0.2,3.5"}" target="0,0,0" up="0,1,0"/></transform>
{"" if ortho else '<float name="fov" value="50"/>'}
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/><rfilter type="box"/></film>
<sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler></sensor>
<shape type="{shape}">{file}<transform name="to_world">{"" if ortho else '<rotate y="1" angle="20"/>'}</transform>
<emitter type="area"><texture type="checkerboard" name="radiance">
<rgb name="color0" value="{",".join(map(str, COLOR0))}"/><rgb name="color1" value="{",".join(map(str, COLOR1))}"/>
</texture></emitter></shape></scene>"""


def scene_file(tmp_path: Path, shape: str, sensor: str, spp: int) -> Path:
    (tmp_path / "quad.obj").write_text(QUAD)
    path = tmp_path / f"{shape}.xml"
    path.write_text(xml(shape, sensor, spp))
    (tmp_path / "out").mkdir()
    return path


def render_imported(path: Path, out: Path) -> np.ndarray:
    result, source = import_path(path, options=Options())
    shape = result.scene["shapes"][0]
    assert shape["emission"] == [0.9] * 3 and shape["emission_texture"]["type"] == "checkerboard"
    write_imported(result, source, out / "scene.json")
    image, _ = render_frame(validate_scene(result.scene), AssetSource(base_dir=out))
    return image.rgba[..., :3].astype(np.float64)


@pytest.mark.parametrize(("shape", "color0_row"), [("rectangle", 13), ("obj", 2)])
def test_the_checks_lie_where_mitsuba_puts_them(tmp_path, shape, color0_row):
    img = render_imported(scene_file(tmp_path, shape, "orthographic", 4), tmp_path / "out")
    color1_row = 15 - color0_row
    for row, left, right in ((color0_row, COLOR0, COLOR1), (color1_row, COLOR1, COLOR0)):
        np.testing.assert_allclose(img[row, 2], left, rtol=1e-5)
        np.testing.assert_allclose(img[row, 13], right, rtol=1e-5)


def test_a_black_checkerboard_emits_nothing(tmp_path):
    path = tmp_path / "black.xml"
    text = xml("rectangle", "orthographic", 1).replace(",".join(map(str, COLOR0)), "0,0,0")
    path.write_text(text.replace(",".join(map(str, COLOR1)), "-1,0,0"))
    result, _ = import_path(path, options=Options())
    shape = result.scene["shapes"][0]
    assert shape["emission"] == [0.0, 0.0, 0.0] and "emission_texture" not in shape


@pytest.mark.parametrize("shape", ["rectangle", "obj", "cube"])
def test_mitsuba_renders_the_same_checks(tmp_path, shape):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    path = scene_file(tmp_path, shape, "perspective", 64)
    theirs = np.array(mi.render(mi.load_file(str(path)))).astype(np.float64)[..., :3]
    ours = render_imported(path, tmp_path / "out")
    rel = np.abs(blocks(ours, 16) - blocks(theirs, 16)).mean() / theirs.mean()  # (4 x 4 blocks of the 64² image)
    assert rel < 0.03, rel


def test_another_radiance_texture_is_refused_naming_the_plugin_field_and_line(tmp_path):
    path = tmp_path / "other.xml"
    text = xml("rectangle", "orthographic", 1).replace('type="checkerboard" name="radiance"', 'type="mesh_attribute" name="radiance"')
    path.write_text(text)
    with pytest.raises(ImportRefused) as refused:
        import_path(path, options=Options())
    message = str(refused.value)
    assert '<texture type="mesh_attribute" name="radiance"> (other.xml line 8)' in message and "'radiance'" in message
