"""integrator.hide_emitters: camera rays see no emitter, while every emitter still lights the scene.

The same scene and seed render with and without the flag: the flag only drops the camera ray's own emission (it
draws no random numbers), so the two images are equal wherever the camera ray meets a non-emitting surface, and
differ by exactly the emitter's radiance where it meets the emitter (a black emitter: nothing else there). The
background is black and transparent either way's alpha, its radiance gone with the flag. And the importer maps
Mitsuba's path integrator flag onto it."""

from __future__ import annotations

import numpy as np

from service.importers import FolderSource, Options, import_bytes
from service.scene import Limits, validate_scene
from tests.scenes import camera, scene
from worker.render import render_frame

LE = np.array([4.0, 2.0, 1.0], np.float32)
SKY = np.array([0.2, 0.3, 0.4], np.float32)


def emitter_over_a_floor(hide: bool) -> dict:
    floor = {"type": "rectangle", "material": {"type": "diffuse", "reflectance": 0.5}, "transform": [{"scale": 3.0}, {"rotate_x": -90}]}
    lamp = {
        "type": "sphere",
        "radius": 0.5,
        "material": {"type": "diffuse", "reflectance": 0.0},
        "emission": LE.tolist(),
        "transform": [{"translate": [0, 1.0, 0]}],
    }
    d = scene(
        [floor, lamp],
        lights=[{"type": "environment", "radiance": SKY.tolist()}],
        cam=camera((0, 2.5, 5), (0, 0.5, 0), fov=45),
        width=32,
        height=32,
        spp=8,
        max_depth=3,
        tile_size=32,
    )
    d["integrator"]["hide_emitters"] = hide
    return d


def test_hidden_emitters_light_the_scene_but_camera_rays_do_not_see_them():
    shown = render_frame(validate_scene(emitter_over_a_floor(False)))[0].rgba
    hidden = render_frame(validate_scene(emitter_over_a_floor(True)))[0].rgba
    diff = shown[..., :3] - hidden[..., :3]
    sky = shown[..., 3] < 1e-6
    lamp = np.all(np.abs(diff - LE) < 1e-4, axis=-1)  # camera rays that met the emitter in all the pixel's samples
    assert sky.sum() > 50 and lamp.sum() > 10
    np.testing.assert_allclose(shown[sky][:, :3], np.broadcast_to(SKY, (sky.sum(), 3)), rtol=1e-5)
    np.testing.assert_array_equal(hidden[sky], 0.0)  # the environment is not seen either
    np.testing.assert_array_equal(hidden[..., 3], shown[..., 3])  # coverage: the shapes are still there
    np.testing.assert_allclose(hidden[lamp][:, :3], 0.0, atol=1e-6)  # a black emitter seen: nothing
    floor = ~sky & ~lamp & np.all(np.abs(diff) < 1e-6, axis=-1)
    assert floor.sum() > 300  # the lit floor: the very same image
    assert hidden[floor][:, :3].mean() > 0.05  # and it is lit (by the hidden lamp and sky)
    # what differs is only the emitter's silhouette, and by at most its radiance
    edge = ~sky & ~lamp & ~floor
    assert edge.sum() < lamp.sum() + 60
    assert np.all(diff >= -1e-6) and np.all(diff <= LE + 1e-4)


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
