"""Bidirectional path tracing under an open shutter (kernels/integrators/bdpt.cl: each camera sample's time, both
subpaths and every connection at it).

* A disk and a sphere lamp sliding and growing over a floor, rendered by bdpt with the shutter open, converge to the
  average of bdpt stills over the shutter and to the path tracer's blurred image of the same scene; the frame's
  sharp image is far off.
* A keyed point light that flashes within the shutter (dark at the frame) and a spot whose cone widens: bdpt's blur
  against its stills.
* A box sliding and turning (moving triangles) under bdpt against the path tracer's blur.
* A static scene with the shutter open keeps the closed shutter's bits; tiled == untiled (to the light image's
  summation order, as a still bdpt render).
* A camera that moves over the shutter: the camera subpath and light tracing at its pinhole of the time, against
  bdpt stills and the path tracer's blur; tiled == untiled. A bdpt job with the shutter open is accepted over HTTP
  (photon mapping under an open shutter: tests/test_motion_photon.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from farm_fixtures import api_farm  # noqa: F401

from service.scene import SceneError, validate_scene
from tests.motion_stills import block_error
from tests.test_motion_emitters import DISK, SPHERE, average_of_stills, over_a_floor, render_at
from tests.test_motion_light_keys import keyed_lights


def bdpt(d: dict) -> dict:
    """``d`` rendered by bdpt (the same samples, depth and seed)."""
    return {**d, "integrator": {**d["integrator"], "type": "bdpt"}}


@pytest.mark.parametrize("shape", [DISK, SPHERE], ids=["disk", "sphere"])
def test_a_moving_emitter_under_bdpt_is_the_average_of_stills_and_the_path_tracers_blur(shape):
    stills = average_of_stills(bdpt(over_a_floor(shape, 16, shutter=(0.0, 0.0))))
    blur = render_at(bdpt(over_a_floor(shape, 64)))
    path = render_at(over_a_floor(shape, 64))
    sharp = render_at(bdpt(over_a_floor(shape, 64, shutter=(0.0, 0.0))))
    err, err_path, err_sharp = block_error(blur, stills, 8), block_error(blur, path, 8), block_error(sharp, stills, 8)
    assert err < 0.2 * err_sharp, (err, err_sharp)
    assert err_path < 0.2 * err_sharp, (err_path, err_sharp)
    assert abs(blur[..., :3].mean() / stills[..., :3].mean() - 1) < 0.03, (blur[..., :3].mean(), stills[..., :3].mean())
    assert abs(blur[..., :3].mean() / path[..., :3].mean() - 1) < 0.03, (blur[..., :3].mean(), path[..., :3].mean())


@pytest.mark.parametrize("kind", ["point", "spot"])
def test_a_keyed_light_under_bdpt_is_the_average_of_stills(kind):
    stills = average_of_stills(bdpt(keyed_lights(kind, 16, shutter=(0.0, 0.0))))
    blur = render_at(bdpt(keyed_lights(kind, 64)))
    sharp = render_at(bdpt(keyed_lights(kind, 64, shutter=(0.0, 0.0))))
    err, err_sharp = block_error(blur, stills, 8), block_error(sharp, stills, 8)
    assert err < 0.2 * err_sharp, (err, err_sharp)
    assert abs(blur[..., :3].mean() / stills[..., :3].mean() - 1) < 0.03, (blur[..., :3].mean(), stills[..., :3].mean())


def test_a_moving_box_under_bdpt_is_the_path_tracers_blur():
    """A box sliding and turning (moving triangles: their segment records and normals at the time) under a point
    light, without test_motion_blur_mesh's environment light (bdpt refuses it)."""
    from tests.test_motion_blur_mesh import box_moving, render

    def lit(d: dict) -> dict:
        return {**d, "lights": [x for x in d["lights"] if x["type"] == "point"]}

    path = render(lit(box_moving(256)))
    blur = render(bdpt(lit(box_moving(64))))
    sharp = render(bdpt(lit(box_moving(64, shutter=(0.0, 0.0)))))
    err, err_sharp = block_error(blur, path, 8), block_error(sharp, path, 8)
    assert err < 0.2 * err_sharp, (err, err_sharp)  # measured: 0.00012 against 0.0034
    assert abs(blur[..., :3].mean() / path[..., :3].mean() - 1) < 0.02, (blur[..., :3].mean(), path[..., :3].mean())


def test_a_static_scene_under_bdpt_keeps_its_bits_with_the_shutter_open():
    d = bdpt(over_a_floor(DISK, 8, size=16))
    d["animation"]["tracks"] = []
    d["shapes"][0] = {**DISK, "transform": [{"translate": [0.2, 0, 0.7]}]}
    closed = {**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render_at(d), render_at(closed))


def test_a_moving_emitter_under_bdpt_is_the_same_tiled_and_untiled():
    """As a still bdpt render (tests/test_bdpt.py): the same samples at the same times, only the light image's
    splats summed in another order."""
    for whole, tiled in [
        (over_a_floor(DISK, 4), over_a_floor(DISK, 4, tile=8)),
        (over_a_floor(SPHERE, 4), over_a_floor(SPHERE, 4, tile=8)),
        (keyed_lights("spot", 4), keyed_lights("spot", 4, tile=8)),
    ]:
        a, b = render_at(bdpt(whole)), render_at(bdpt(tiled))
        assert a[..., :3].mean() > 0.01
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def panning(spp: int, shutter=(-0.5, 0.5), tile: int = 32) -> dict:
    """`keyed_lights`' box on a floor under one still point light, the camera's eye sliding 0.8 a frame along x
    (nothing else moving): the box's edges and shadow sweep across the film."""
    d = keyed_lights("point", spp, shutter, tile)
    d["lights"] = [{"type": "point", "position": [-0.7, 0.2, 0.9], "intensity": 1.0}]
    eye = [{"frame": 1, "value": [-0.8, -2.2, 3.2]}, {"frame": 3, "value": [0.8, -2.2, 3.2]}]
    d["animation"]["tracks"] = [{"target": "camera.eye", "keys": eye}]
    return d


def test_a_camera_moving_over_the_shutter_under_bdpt_is_the_path_tracers_blur():
    """The camera subpath starts at the pinhole of the sample's time, and light tracing connects to it there
    (kernels/integrators/bdpt.cl bdpt_camera_at)."""
    path = render_at(panning(256))
    blur = render_at(bdpt(panning(64)))
    sharp = render_at(bdpt(panning(64, shutter=(0.0, 0.0))))
    err, err_sharp = block_error(blur, path, 8), block_error(sharp, path, 8)
    # measured: 0.00010 against the sharp frame's 0.00034; with light tracing connected to the frame's camera
    # (the camera subpath still the time's): 0.00034
    assert err < 0.5 * err_sharp, (err, err_sharp)
    assert abs(blur[..., :3].mean() / path[..., :3].mean() - 1) < 0.01, (blur[..., :3].mean(), path[..., :3].mean())
    np.testing.assert_allclose(render_at(bdpt(panning(4, tile=8))), render_at(bdpt(panning(4))), rtol=1e-5, atol=1e-6)


def test_bdpt_under_an_open_shutter_is_accepted_over_http(api_farm):  # noqa: F811
    import httpx

    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=bdpt(over_a_floor(DISK, 4)))
    assert r.status_code == 201, r.text
