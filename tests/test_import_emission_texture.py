"""Mitsuba's area emitter with a bitmap `radiance` imports as the shape's `emission_texture` (bench/scene_fuzz.py
round 7: it was refused, `a texture is not supported for 'radiance'`).

The bitmap's rows are placed as a bitmap reflectance's (Mitsuba's image row 0 at v = 0 on a rectangle's
v = (y + 1) / 2: the bottom edge), so a 2 × 2 nearest bitmap seen head-on by an orthographic camera shows its
file's bottom-left texel in the image's top-left quadrant; where Mitsuba is installed, its own image of the same
XML (a rectangle, a disk and a cube, turned) agrees block by block."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from image_blocks import blocks

from service.importers import Options, import_path, write_imported
from service.scene import validate_scene
from service.scene.texturefile import srgb_to_linear
from worker.assets import AssetSource
from worker.render import render_frame

TEXELS = np.array([[[200, 30, 30], [30, 200, 30]], [[30, 30, 200], [220, 220, 40]]], np.uint8)  # file rows, top first


def write_png(path: Path, texels: np.ndarray) -> None:
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(texels.shape[1], texels.shape[0], 3, oiio.UINT8))
    out.write_image(texels)
    out.close()


def xml(shape: str, sensor: str, spp: int) -> str:
    return f"""<scene version="3.0.0"><integrator type="path"><integer name="max_depth" value="1"/></integrator>
<sensor type="{sensor}"><transform name="to_world">{"<scale x='1' y='1'/>" if sensor == "orthographic" else ""}
<lookat origin="{"0,0,3" if sensor == "orthographic" else "0.3,0.2,3.5"}" target="0,0,0" up="0,1,0"/></transform>
{"" if sensor == "orthographic" else '<float name="fov" value="50"/>'}
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/><rfilter type="box"/></film>
<sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler></sensor>
<shape type="{shape}"><transform name="to_world">{'<rotate y="1" angle="20"/>' if sensor != "orthographic" else ""}</transform>
<emitter type="area"><texture type="bitmap" name="radiance"><string name="filename" value="glow.png"/>
<string name="filter_type" value="nearest"/></texture></emitter></shape></scene>"""


def render_imported(path: Path, out: Path) -> np.ndarray:
    result, source = import_path(path, options=Options())
    shape = result.scene["shapes"][0]
    assert shape["emission"] == [1.0, 1.0, 1.0] and shape["emission_texture"]["type"] == "image"
    write_imported(result, source, out / "scene.json")
    image, _ = render_frame(validate_scene(result.scene), AssetSource(base_dir=out))
    return image.rgba[..., :3].astype(np.float64)


def scene_file(tmp_path: Path, shape: str, sensor: str, spp: int) -> Path:
    write_png(tmp_path / "glow.png", TEXELS)
    path = tmp_path / f"{shape}.xml"
    path.write_text(xml(shape, sensor, spp))
    (tmp_path / "out").mkdir()
    return path


def test_the_bitmap_lies_on_the_rectangle_as_mitsuba_puts_it(tmp_path):
    img = render_imported(scene_file(tmp_path, "rectangle", "orthographic", 4), tmp_path / "out")
    linear = srgb_to_linear(TEXELS.astype(np.float64) / 255.0)
    # image top-left quadrant: the file's bottom-left texel (row 0 at v = 0, the rectangle's bottom edge)
    np.testing.assert_allclose(img[2, 2], linear[1, 0], rtol=1e-3)
    np.testing.assert_allclose(img[2, 13], linear[1, 1], rtol=1e-3)
    np.testing.assert_allclose(img[13, 2], linear[0, 0], rtol=1e-3)
    np.testing.assert_allclose(img[13, 13], linear[0, 1], rtol=1e-3)


@pytest.mark.parametrize("shape", ["rectangle", "disk", "cube"])
def test_mitsuba_renders_the_same_glow(tmp_path, shape):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    path = scene_file(tmp_path, shape, "perspective", 64)
    theirs = np.array(mi.render(mi.load_file(str(path)))).astype(np.float64)[..., :3]
    ours = render_imported(path, tmp_path / "out")
    rel = np.abs(blocks(ours, 16) - blocks(theirs, 16)).mean() / theirs.mean()  # (4 x 4 blocks of the 64² image)
    assert rel < 0.03, rel


FLOOR_LIT_BY_CUBE = """<scene version="3.0.0"><integrator type="path"><integer name="max_depth" value="2"/></integrator>
<sensor type="perspective"><float name="fov" value="45"/><transform name="to_world"><lookat origin="0,3,4" target="0,0,0" up="0,1,0"/>
</transform><film type="hdrfilm"><integer name="width" value="24"/><integer name="height" value="24"/><rfilter type="box"/></film>
<sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler></sensor>
<shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
<bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf></shape>
<shape type="cube"><transform name="to_world"><scale value="0.4"/><rotate x="0.3" y="1" z="0.2" angle="30"/>
<translate y="0.8"/></transform><emitter type="area">{radiance}</emitter></shape></scene>"""
UNIFORM_CHECKS = (
    '<texture type="checkerboard" name="radiance"><rgb name="color0" value="0.8, 0.4, 0.3"/><rgb name="color1" value="0.8, 0.4, 0.3"/>'
    "</texture>"
)


def test_a_textured_radiance_on_overlapping_uvs_warns_and_clfarm_lights_the_scene_with_all_of_it(tmp_path):
    """bench/scene_fuzz.py round 9 (9061): Mitsuba 3.9.1 samples a textured area emitter in (u, v) (its
    eval_parameterization: one point per (u, v)), so on a cube, whose six faces share the unit square, its light on the
    floor comes short: with a checkerboard of one colour 0.91 of its own RGB radiance of that colour. clfarm's textured
    cube lights the floor as its plain one does; the importer warns on a cube and on a mesh whose (u, v) charts
    overlap (the prism PLY), not on a rectangle or the UV ball."""
    from bench.scene_fuzz import prism_ply, uv_sphere_obj

    path = tmp_path / "cube.xml"
    images = {}
    for name, radiance in (("checks", UNIFORM_CHECKS), ("rgb", '<rgb name="radiance" value="0.8, 0.4, 0.3"/>')):
        path.write_text(FLOOR_LIT_BY_CUBE.format(spp=64, radiance=radiance))
        result, _ = import_path(path, options=Options())
        assert any("cover the texture more than once" in w for w in result.warnings) == (name == "checks")
        image, _ = render_frame(validate_scene(result.scene), AssetSource(base_dir=tmp_path))
        images[name] = image.rgba[..., :3].astype(np.float64).mean(axis=(0, 1))
    np.testing.assert_allclose(images["checks"], images["rgb"], rtol=2e-3)  # the same light (the same samples)
    (tmp_path / "prism.ply").write_text(prism_ply())
    (tmp_path / "ball.obj").write_text(uv_sphere_obj())
    write_png(tmp_path / "glow.png", TEXELS)
    for shape, warns in (
        ('type="ply"><string name="filename" value="prism.ply"/>', True),
        ('type="obj"><string name="filename" value="ball.obj"/>', False),
        ('type="rectangle">', False),
    ):
        path.write_text(
            f'<scene version="3.0.0"><shape {shape}<emitter type="area"><texture type="bitmap" name="radiance">'
            '<string name="filename" value="glow.png"/></texture></emitter></shape></scene>'
        )
        result, _ = import_path(path, options=Options())
        assert any("cover the texture more than once" in w for w in result.warnings) == warns, shape
    try:
        import mitsuba as mi
    except ImportError:
        return
    mi.set_variant("scalar_rgb")
    theirs = {}
    for name, radiance in (("checks", UNIFORM_CHECKS), ("rgb", '<rgb name="radiance" value="0.8, 0.4, 0.3"/>')):
        scene = mi.load_string(FLOOR_LIT_BY_CUBE.format(spp=256, radiance=radiance))
        theirs[name] = np.array(mi.render(scene, spp=256))[..., :3].mean(axis=(0, 1))
    np.testing.assert_allclose(theirs["rgb"], images["rgb"], rtol=0.03)  # Mitsuba's plain cube is clfarm's
    assert (theirs["checks"] / theirs["rgb"]).max() < 0.97  # its textured one comes short (the rule the warning states)
