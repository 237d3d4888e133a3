"""What the Mitsuba importer cannot render as Mitsuba does is never silent (bench/scene_fuzz.py round 6).

A property the importer never reads warns, naming the plugin and the field (Mitsuba refuses a property it does
not know and uses one it knows: `principal_point_offset_x` shifted Mitsuba's image while clfarm's stayed centred,
without a word; it is read now, as `camera.shift`: tests/test_camera_shift.py). Mitsuba's path integrator renders
black at max_depth 0 and refuses rr_depth 0 (probed with 3.9.1): both refused, naming the integrator. A mask on a
disk is refused by the importer, naming the mask's line (it was a validation error of the converted scene,
`shapes[2].material`, naming no XML). A mask on an emitting shape warns (Mitsuba emits over its holes too).
Round 8: the direct integrator's emitter_samples / bsdf_samples are read (noise only) but for Mitsuba 3.9.1's
delta-emitter rule (a point light counted emitter_samples times), which warns; clfarm renders the light once, its
closed form."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from service.importers import FolderSource, Options, import_bytes, import_path
from service.importers.errors import ImportRefused
from service.scene import Limits, validate_scene

REFERENCES = Path(__file__).parent / "data" / "import" / "mitsuba"
SENSOR = """<sensor type="perspective"><float name="fov" value="40"/>{extra}
<transform name="to_world"><lookat origin="0, 1, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
<sampler type="stratified"><integer name="sample_count" value="4"/><boolean name="jitter" value="false"/></sampler>
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>
<string name="pixel_format" value="rgba"/><rfilter type="box"/></film></sensor>"""
MASK = """<bsdf type="mask"><texture type="checkerboard" name="opacity"><rgb name="color0" value="0"/>
<rgb name="color1" value="1"/></texture><bsdf type="diffuse"/></bsdf>"""


def _import(body: str, tmp_path):
    text = f'<scene version="3.0.0">\n{body}\n<emitter type="constant"/></scene>'
    return import_bytes("mitsuba", text.encode(), "s.xml", FolderSource(tmp_path), Limits(), Options())


def _unread(result) -> list[str]:
    return [w for w in result.warnings if "is not read by the importer" in w]


def test_an_unread_property_warns_naming_its_plugin_and_field(tmp_path):
    body = SENSOR.format(extra='<float name="shutter_open" value="0.1"/>') + (
        '<shape type="sphere"><float name="bogus" value="1"/><bsdf type="diffuse"><float name="shine" value="2"/></bsdf></shape>'
    )
    unread = _unread(_import(body, tmp_path))
    assert len(unread) == 3
    assert any("'shutter_open'" in w and '<sensor type="perspective">' in w and "s.xml line 2" in w for w in unread)
    assert any("'bogus'" in w and '<shape type="sphere">' in w for w in unread)
    assert any("'shine'" in w and '<bsdf type="diffuse">' in w for w in unread)


def test_what_the_importer_reads_or_knows_to_be_harmless_does_not_warn(tmp_path):
    body = SENSOR.format(extra='<float name="near_clip" value="0.1"/>') + (
        '<shape type="sphere"><point name="center" x="0" y="0" z="0"/><float name="radius" value="0.5"/>'
        '<bsdf type="roughconductor"><string name="material" value="Au"/><float name="alpha" value="0.2"/>'
        '<boolean name="sample_visible" value="false"/></bsdf></shape>'
    )
    assert _unread(_import(body, tmp_path)) == []  # the sampler's jitter and the film's pixel_format too
    # and none of the reference scenes (every supported plugin) leaves a property unread
    for path in sorted(REFERENCES.glob("*.xml")):
        result, _ = import_path(path, options=Options(spp=4))
        assert _unread(result) == [], path.name


@pytest.mark.parametrize(
    "integrator, needle",
    [
        ('<integer name="max_depth" value="0"/>', "max_depth 0 renders nothing"),
        ('<integer name="rr_depth" value="0"/>', "rr_depth must be greater than zero"),
    ],
)
def test_a_path_integrator_mitsuba_renders_black_or_refuses_is_refused(tmp_path, integrator, needle):
    with pytest.raises(ImportRefused) as e:
        _import(f'<integrator type="path">{integrator}</integrator>' + SENSOR.format(extra=""), tmp_path)
    assert needle in str(e.value) and '<integrator type="path">' in str(e.value)
    ok = _import('<integrator type="path"><integer name="max_depth" value="1"/><integer name="rr_depth" value="1"/></integrator>', tmp_path)
    assert (ok.scene["integrator"]["max_depth"], ok.scene["integrator"]["rr_depth"]) == (1, 1)


def test_a_mask_on_a_disk_is_refused_by_the_importer_naming_the_mask(tmp_path):
    with pytest.raises(ImportRefused) as e:
        _import(f'<shape type="disk">\n{MASK}</shape>', tmp_path)
    assert "a mask (opacity) on a disk is not supported" in str(e.value) and "s.xml line 3" in str(e.value)
    # the same mask on a rectangle converts to a valid scene
    validate_scene(_import(f'<shape type="rectangle">\n{MASK}</shape>', tmp_path).scene)


def test_a_mask_on_an_emitting_shape_warns_that_mitsuba_emits_over_its_holes(tmp_path):
    emitter = '<emitter type="area"><rgb name="radiance" value="2"/></emitter>'
    lit = _import(f'<shape type="rectangle">{MASK}{emitter}</shape>', tmp_path)
    assert any("a mask on an emitting shape" in w for w in lit.warnings)
    unlit = _import(f'<shape type="rectangle">{MASK}</shape>', tmp_path)
    assert not any("a mask on an emitting shape" in w for w in unlit.warnings)
    assert any("shadow rays against the whole shape" in w for w in unlit.warnings)  # Mitsuba's mask and its path tracer


DIRECT_FLOOR = """<integrator type="direct">{samples}</integrator>
<sensor type="orthographic"><transform name="to_world"><scale x="0.05" y="0.05"/>
<lookat origin="0, 3, 0" target="0, 0, 0" up="0, 0, -1"/></transform>
<sampler type="independent"><integer name="sample_count" value="16"/></sampler>
<film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/><rfilter type="box"/></film></sensor>
<shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
<bsdf type="diffuse"><rgb name="reflectance" value="0.6"/></bsdf></shape>
<emitter type="point"><point name="position" x="0" y="2" z="0"/><rgb name="intensity" value="8"/></emitter>"""
FLOOR_RADIANCE = 0.6 / math.pi * 8 / 2**2  # a diffuse floor straight under a point light: rho/pi * I / h^2


def _direct_floor(samples: str, tmp_path):
    text = f'<scene version="3.0.0">{DIRECT_FLOOR.format(samples=samples)}</scene>'
    (tmp_path / "floor.xml").write_text(text)
    return import_bytes("mitsuba", text.encode(), "floor.xml", FolderSource(tmp_path), Limits(), Options())


def test_the_direct_integrators_sample_counts_are_read_and_mitsubas_delta_light_rule_warns(tmp_path):
    from worker.render import render_frame

    two = _direct_floor('<integer name="emitter_samples" value="2"/><integer name="bsdf_samples" value="3"/>', tmp_path)
    assert _unread(two) == []
    assert sum("counts each delta emitter (point) emitter_samples times" in w for w in two.warnings) == 1
    assert (two.scene["integrator"]["type"], two.scene["integrator"]["max_depth"]) == ("path", 2)
    one = _direct_floor('<integer name="emitter_samples" value="1"/>', tmp_path)
    assert _unread(one) == [] and not any("delta emitter" in w for w in one.warnings)
    # clfarm renders the light once: the floor's closed form, whatever emitter_samples says
    image, _ = render_frame(validate_scene(two.scene), None)
    np.testing.assert_allclose(image.rgba[..., :3].mean(), FLOOR_RADIANCE, rtol=2e-3)
    # no delta emitter (a constant environment only): emitter_samples changes only the noise, no warning
    sky = _import('<integrator type="direct"><integer name="emitter_samples" value="4"/></integrator>', tmp_path)
    assert _unread(sky) == [] and not any("delta emitter" in w for w in sky.warnings)
    zero = _direct_floor('<integer name="bsdf_samples" value="0"/>', tmp_path)
    assert any("bsdf_samples 0" in w for w in zero.warnings)
    with pytest.raises(ImportRefused, match="emitter_samples and bsdf_samples must be >= 0"):
        _direct_floor('<integer name="emitter_samples" value="-1"/>', tmp_path)


def test_mitsubas_direct_integrator_counts_a_point_light_emitter_samples_times(tmp_path):
    """The rule the warning states, on Mitsuba itself where it is installed: emitter_samples 1 renders the closed
    form, 2 twice it."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    means = {}
    for n in (1, 2):
        _direct_floor(f'<integer name="emitter_samples" value="{n}"/>', tmp_path)
        means[n] = float(np.array(mi.render(mi.load_file(str(tmp_path / "floor.xml"))))[..., :3].mean())
    np.testing.assert_allclose(means[1], FLOOR_RADIANCE, rtol=2e-3)
    np.testing.assert_allclose(means[2] / means[1], 2.0, rtol=1e-3)


def test_a_box_filters_radius_which_mitsuba_refuses_warns_and_renders_mitsubas_half_pixel(tmp_path):
    """Mitsuba 3.9.1's box filter has no radius (it refuses the scene: "unreferenced property"); the importer read it
    and rendered a wider box (bench/scene_fuzz.py round 9). Now: one warning naming the filter, and Mitsuba's 0.5."""
    body = SENSOR.replace('<rfilter type="box"/>', '<rfilter type="box"><float name="radius" value="1.5"/></rfilter>').format(extra="")
    result = _import(body, tmp_path)
    assert result.scene["film"]["filter"] == {"type": "box", "radius": 0.5}
    box = [w for w in result.warnings if "box" in w and "'radius'" in w]
    assert len(box) == 1 and "has no radius" in box[0] and "s.xml line" in box[0]
    assert _unread(result) == []
    try:
        import mitsuba as mi
    except ImportError:
        return
    mi.set_variant("scalar_rgb")
    with pytest.raises(RuntimeError, match="unreferenced property"):
        mi.load_dict({"type": "box", "radius": 1.5})


def test_a_top_level_texture_no_ref_names_warns_once_not_per_property(tmp_path):
    """A top-level texture that no <ref> names is read by nothing (Mitsuba ignores it too): one note, not "'color0' is
    not read ... the image is rendered without it" for each property (bench/scene_fuzz.py round 9); a named one is read."""
    checks = (
        '<texture type="checkerboard" id="{id}"><rgb name="color0" value="0.2"/><rgb name="color1" value="0.7"/>'
        '<transform name="to_uv"><scale x="3" y="3"/></transform></texture>'
    )
    body = SENSOR.format(extra="") + checks.format(id="unused") + checks.format(id="used")
    body += '<shape type="rectangle"><bsdf type="diffuse"><ref name="reflectance" id="used"/></bsdf></shape>'
    result = _import(body, tmp_path)
    assert _unread(result) == []
    notes = [w for w in result.warnings if "no <ref> names this texture" in w]
    assert len(notes) == 1 and 'id="unused"' in notes[0]
    assert result.scene["shapes"][0]["material"]["reflectance"]["color0"] == [0.2, 0.2, 0.2]
