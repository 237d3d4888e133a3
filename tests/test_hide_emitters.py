"""integrator.hide_emitters: emitting shapes are invisible to camera rays, while every emitter still lights the scene.

Mitsuba 3.9.1's camera rays skip emitter shapes (what lies behind one shows through it; bench/scene_fuzz.py round 6:
6015's edge-on emitter 90x the noise when clfarm drew the shape black). The same scene and seed render with and
without the flag: away from the emitter the camera rays meet the same surfaces and draw the same numbers (the flag
draws none), so the images are equal there; through the emitter the hidden image shows the wall behind it, which a
render without the emitter's shape gives (the emitter faces away from that wall and casts its shadow elsewhere), and
the sky behind it is black and transparent. And the importer maps Mitsuba's path integrator flag onto it."""

from __future__ import annotations

import numpy as np

from service.importers import FolderSource, Options, import_bytes
from service.scene import Limits, validate_scene
from tests.scenes import camera, scene
from worker.render import render_frame

LE = np.array([4.0, 2.0, 1.0], np.float32)
SKY = np.array([0.2, 0.3, 0.4], np.float32)


def lamp_before_a_wall(hide: bool, lamp: bool = True) -> dict:
    """A one-sided emitting square facing the camera, its lower half before a wall, its upper half before the sky;
    the wall lit by the sky and a directional light whose shadow of the lamp falls beside what the lamp hides."""
    wall = {
        "type": "rectangle",
        "material": {"type": "diffuse", "reflectance": 0.6},
        "transform": [{"scale": 1.5}, {"translate": [0, 0, -1]}],
    }
    square = {
        "type": "rectangle",
        "material": {"type": "diffuse", "reflectance": 0.0},
        "emission": LE.tolist(),
        "transform": [{"scale": 0.4}, {"translate": [0, 1.0, 1.0]}],
    }
    d = scene(
        [wall, square] if lamp else [wall],
        lights=[
            {"type": "environment", "radiance": SKY.tolist()},
            {"type": "directional", "direction": [0.6, -0.3, -1.0], "irradiance": 2.0},
        ],
        cam=camera((0, 0, 5), (0, 0, 0), fov=40),
        width=32,
        height=32,
        spp=64,
        max_depth=2,
        tile_size=32,
    )
    d["integrator"]["hide_emitters"] = hide
    return d


def test_camera_rays_go_through_hidden_emitters_which_still_light_the_scene():
    shown = render_frame(validate_scene(lamp_before_a_wall(False)))[0].rgba
    hidden = render_frame(validate_scene(lamp_before_a_wall(True)))[0].rgba
    without = render_frame(validate_scene(lamp_before_a_wall(True, lamp=False)))[0].rgba
    lamp = np.all(np.abs(shown[..., :3] - LE) < 1e-4, axis=-1)  # every sample met the (black) emitter
    sky = shown[..., 3] < 1e-6
    over_sky = lamp & (without[..., 3] < 1e-6)
    over_wall = lamp & (without[..., 3] > 1 - 1e-6)
    assert sky.sum() > 50 and over_sky.sum() > 8 and over_wall.sum() > 8
    np.testing.assert_array_equal(hidden[sky], 0.0)  # the environment is not seen either
    np.testing.assert_array_equal(hidden[over_sky], 0.0)  # through the lamp: the sky, hidden and transparent
    np.testing.assert_array_equal(hidden[over_wall][:, 3], 1.0)  # the wall's coverage
    # through the lamp, the wall as a render without the lamp's shape shows it (the lamp emits away from it)
    ratio = hidden[over_wall][:, :3].mean(axis=0) / without[over_wall][:, :3].mean(axis=0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.04)
    assert without[over_wall][:, :3].mean() > 0.05
    rest = ~lamp & ~sky & (np.abs(shown - hidden).max(axis=-1) < 1e-6)
    assert rest.sum() > 0.8 * (~lamp & ~sky).sum()  # elsewhere the very same image (its silhouette's pixels aside)


def import_text(xml: str, folder):
    return import_bytes("mitsuba", xml.encode(), "s.xml", FolderSource(folder), Limits(), Options(spp=4))


def test_the_importer_maps_mitsubas_hide_emitters(tmp_path):
    xml = """<scene version="3.0.0"><integrator type="path"><boolean name="hide_emitters" value="true"/></integrator>
    <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>
    <emitter type="constant"/></scene>"""
    result = import_text(xml, tmp_path)
    assert result.scene["integrator"]["hide_emitters"] is True
    assert not any("hide_emitters" in w for w in result.warnings)
    shown = import_text(xml.replace('value="true"', 'value="false"'), tmp_path)
    assert not shown.scene["integrator"].get("hide_emitters", False)


def test_another_integrator_drops_hide_emitters_with_a_warning(tmp_path):
    xml = """<scene version="3.0.0"><integrator type="path"><boolean name="hide_emitters" value="true"/></integrator>
    <emitter type="constant"/></scene>"""
    result = import_bytes("mitsuba", xml.encode(), "s.xml", FolderSource(tmp_path), Limits(), Options(spp=4, integrator="photon"))
    assert result.scene["integrator"]["type"] == "photon" and "hide_emitters" not in result.scene["integrator"]
    assert any("hide_emitters dropped" in w for w in result.warnings)
    validate_scene(result.scene)


def spheres_behind_a_lamp(hide: bool, behind: str = "sphere", lamp: str = "rectangle") -> str:
    flag = f'<boolean name="hide_emitters" value="{"true" if hide else "false"}"/>'
    return f"""<scene version="3.0.0">
<integrator type="path">{flag}</integrator>
<shape type="{lamp}"><emitter type="area"><rgb name="radiance" value="2"/></emitter></shape>
<shape type="{behind}"><transform name="to_world"><translate z="-3"/></transform><bsdf type="dielectric"/></shape>
</scene>"""


def test_hide_emitters_with_an_emitter_and_a_sphere_warns_of_mitsubas_short_hits(tmp_path):
    """Scene 7002 of bench/scene_fuzz.py: Mitsuba 3.9.1 places an analytic sphere's hit behind a hidden emitter short;
    the importer says so, naming the integrator, the emitter's shape and the sphere by their lines."""
    result = import_text(spheres_behind_a_lamp(True), tmp_path)
    (warning,) = [w for w in result.warnings if "hide_emitters with" in w]
    assert "s.xml line 2" in warning and '<shape type="rectangle"> (s.xml line 3)' in warning
    assert '<shape type="sphere"> (s.xml line 4)' in warning and "short of the sphere" in warning
    quiet = [
        spheres_behind_a_lamp(False),  # the emitter is seen: Mitsuba's continuation is not taken
        spheres_behind_a_lamp(True, behind="cube"),  # a mesh is placed right
        spheres_behind_a_lamp(True, behind="rectangle", lamp="sphere"),  # an emitting sphere is skipped itself
    ]
    for xml in quiet:
        assert not any("hide_emitters with" in w for w in import_text(xml, tmp_path).warnings), xml
