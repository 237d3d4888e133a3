"""The photon integrator under an open shutter (worker/photon_time.py: one time per pass, stratified over the
shutter; kernels/integrators/photon_trace.cl and photon_gather.cl: the pass's photons and its gather at it).

* one pass is the still at its time: a disk lamp sliding and growing over a floor (photons emitted from the moving
  emitter, direct light from the photon map or by next-event estimation at the time), and a panning camera over a
  box under a point light (the camera ray and the BVH at the time);
* several passes converge to the average of photon stills over the shutter, far nearer it than the sharp frame;
* a box sliding and turning (moving triangles: the BVH and the normals at the time): one pass is its still;
* keyed point, spot and directional lights (position, intensity, cone, direction, irradiance keyed over the
  shutter): one pass's photons leave each in its state at the pass's time, the still at that time;
* a static scene with the shutter open keeps the closed shutter's bits; tiled == untiled;
* through the farm (photon tasks at the pass's time, gather tiles at it) the image is the in-process render's;
* a 1-pass render under an open shutter logs that it is a still at one time.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from farm_fixtures import assert_same_image, shared_farm  # noqa: F401

from service.scene import validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.motion_stills import FRAME, block_error
from tests.test_motion_bdpt import panning
from tests.test_motion_blur_mesh import box_moving
from tests.test_motion_emitters import DISK, over_a_floor
from tests.test_motion_light_keys import keyed_lights, ramp
from worker.photon_time import pass_time
from worker.render import render_frame


def photon(d: dict, passes: int = 1, direct: str = "photons", photons: int = 20_000) -> dict:
    """``d`` rendered by photon mapping (its spp and seed; ``passes`` passes of ``photons`` photons)."""
    integ = d["integrator"]
    return {
        **d,
        "integrator": {
            "type": "photon",
            "spp": integ["spp"],
            "seed": integ["seed"],
            "passes": passes,
            "photons": photons,
            "photon_tasks": 2,
            "radius": 0.12,
            "alpha": 0.999,
            "max_depth": 3,
            "direct_lighting": direct,
        },
    }


def render_at(d: dict) -> np.ndarray:
    return render_frame(scene_at(validate_scene(d), FRAME))[0].rgba.astype(np.float64)


def frame_seed(d: dict) -> int:
    """The sample seed of frame FRAME of ``d`` (a hash of the scene's seed and the frame)."""
    return scene_at(validate_scene(d), FRAME).integrator.seed


def still_at(d: dict, u: float) -> np.ndarray:
    """``d`` with its shutter closed at the time ``u`` (0..1) over frame FRAME's shutter [FRAME − ½, FRAME + ½],
    with frame FRAME's sample seed (so that its one pass draws the numbers of the frame's pass)."""
    still = scene_at_time(validate_scene(d), FRAME - 0.5 + u).model_copy(update={"animation": None})
    still = still.model_copy(update={"integrator": still.integrator.model_copy(update={"seed": frame_seed(d)})})
    return render_frame(still)[0].rgba.astype(np.float64)


@pytest.mark.parametrize("direct", ["photons", "nee"])
def test_one_pass_is_the_photon_still_at_its_time(direct):
    """The pass's photons leave the moving lamp where it is at the pass's time (and the gather's next-event
    estimation samples it there): the render is the still at that time, not the frame's."""
    d = photon(over_a_floor(DISK, 2), direct=direct)
    u = pass_time(frame_seed(d), 0, 1)
    blur, still = render_at(d), still_at(d, u)
    sharp = still_at(d, 0.5)
    assert np.abs(sharp - still).mean() > 20 * np.abs(blur - still).mean(), (np.abs(sharp - still).mean(), np.abs(blur - still).mean())
    np.testing.assert_allclose(blur, still, rtol=1e-4, atol=1e-5)


def test_one_pass_of_a_panning_camera_is_the_still_at_its_time():
    d = photon(panning(2), direct="nee")
    u = pass_time(frame_seed(d), 0, 1)
    blur, still, sharp = render_at(d), still_at(d, u), still_at(d, 0.5)
    assert np.abs(sharp - still).mean() > 20 * np.abs(blur - still).mean(), (np.abs(sharp - still).mean(), np.abs(blur - still).mean())
    np.testing.assert_allclose(blur, still, rtol=1e-4, atol=1e-5)


def test_one_pass_of_a_moving_box_is_the_still_at_its_time():
    """A box sliding (not turning: a turning triangle's vertices are interpolated between the motion keys, near
    its still's but not its bits), under the point light alone (environment photons start on the scene's
    bounding sphere, which over the shutter bounds the motion: other photons, the same expectation)."""
    d = photon(box_moving(2), direct="nee")
    d["lights"] = [light for light in d["lights"] if light["type"] != "environment"]
    for key in d["animation"]["tracks"][0]["keys"]:
        key["value"].pop("rotate", None)
    u = pass_time(frame_seed(d), 0, 1)
    blur, still, sharp = render_at(d), still_at(d, u), still_at(d, 0.5)
    assert np.abs(sharp - still).mean() > 20 * np.abs(blur - still).mean(), (np.abs(sharp - still).mean(), np.abs(blur - still).mean())
    np.testing.assert_allclose(blur, still, rtol=1e-4, atol=1e-5)


def keyed_light(kind: str) -> dict:
    """One keyed light over the box on a floor (tests/test_motion_light_keys.py keyed_lights; one light, so the
    light choice's pmf is 1 at every time): "point" sliding 0.8 along x and brightening 0.3 → 1.5, "spot" and
    "directional" as there (a spot's cone widening and fading, a sun swinging 60° and brightening),
    "sun-irradiance" that sun with its irradiance keyed alone."""
    d = keyed_lights("directional" if kind == "sun-irradiance" else kind, 2)
    if kind == "point":
        d["lights"] = [{"type": "point", "position": [-0.4, 0.2, 0.9], "intensity": 0.3}]
        slide = ramp("lights[0].position", [-0.4, 0.2, 0.9], [0.4, 0.2, 0.9])
        d["animation"]["tracks"] = [slide, ramp("lights[0].intensity", [0.3] * 3, [1.5, 1.2, 0.9])]
    elif kind == "sun-irradiance":
        d["animation"]["tracks"] = d["animation"]["tracks"][1:]
    return photon(d)


@pytest.mark.parametrize("kind", ["point", "spot", "directional", "sun-irradiance"])
def test_one_pass_of_a_keyed_light_is_the_photon_still_at_its_time(kind):
    """The pass's photons leave the keyed light in its state at the pass's time (kernels/lights/light_emit.cl),
    not the frame's: the render (photon-mapped direct light, so all of it comes from the emitted photons) is the
    still at that time. The swinging sun is not to the bits: its direction at the time goes along the chord
    between the shutter's 9 steps' unit directions, the still's is the normalised interpolation of the keys, and
    a few pixels at the box's shadow edge differ (measured: mean 5.6e-5 against the frame's state's 0.018, max
    0.007); its irradiance keyed alone is to the bits. (Before the fix the sun's photons left it in the frame's
    state: the error was the frame's state's, 0.018.)"""
    d = keyed_light(kind)
    u = pass_time(frame_seed(d), 0, 1)
    blur, still, sharp = render_at(d), still_at(d, u), still_at(d, 0.5)
    err, err_sharp = np.abs(blur - still).mean(), np.abs(sharp - still).mean()
    if kind == "directional":
        assert err < 0.01 * err_sharp, (err, err_sharp)
        return
    assert err_sharp > 20 * err, (err_sharp, err)
    np.testing.assert_allclose(blur, still, rtol=1e-4, atol=1e-5)


def test_passes_converge_to_the_average_of_photon_stills():
    """8 passes (8 times over the shutter) against the mean of 8 photon stills at evenly spaced times."""
    d = photon(over_a_floor(DISK, 4), passes=8)
    blur = render_at(d)
    stills = np.mean([still_at(photon(over_a_floor(DISK, 4, seed=100 + j)), (j + 0.5) / 8) for j in range(8)], axis=0)
    sharp = still_at(d, 0.5)
    err, err_sharp = block_error(blur, stills, 8), block_error(sharp, stills, 8)
    assert err < 0.5 * err_sharp, (err, err_sharp)


def test_a_static_scene_keeps_its_bits_and_tiled_is_untiled():
    d = photon(over_a_floor(DISK, 2), passes=2)
    d["animation"]["tracks"] = []
    closed = photon(over_a_floor(DISK, 2, shutter=(0.0, 0.0)), passes=2)
    closed["animation"]["tracks"] = []
    assert np.array_equal(render_at(d), render_at(closed))
    moving = photon(over_a_floor(DISK, 2), passes=2)
    tiled = photon(over_a_floor(DISK, 2, tile=8), passes=2)
    np.testing.assert_allclose(render_at(tiled), render_at(moving), rtol=1e-5, atol=1e-6)


def test_a_moving_lamp_under_photon_through_the_farm_is_the_in_process_render(shared_farm, tmp_path):  # noqa: F811
    """Frame FRAME alone (a one-frame job) of the sliding lamp, 2 passes of 2 photon tasks: each photon task
    traces its pass's photons at the pass's time, each gather tile gathers at it."""
    d = photon(over_a_floor(DISK, 2, tile=16), passes=2)
    d["animation"] = {**d["animation"], "start": FRAME, "end": FRAME}
    res = shared_farm.client.submit(d)
    assert res["photon_tasks"] == 4, res
    job = shared_farm.wait_job(res["id"])
    assert job["state"] == "done", job
    shared_farm.client.fetch_image(res["id"], tmp_path / "farm.exr")
    assert_same_image(tmp_path / "farm.exr", render_frame(scene_at(validate_scene(d), FRAME))[0])


def test_a_one_pass_render_under_an_open_shutter_logs_that_it_is_a_still(caplog):
    """One pass is one time: the worker says so (a warning, not a refusal); two passes, or a closed shutter, say
    nothing."""

    def notes(d: dict) -> list[str]:
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="clfarm.worker"):
            render_at(d)
        return [r.getMessage() for r in caplog.records if "a still at one time" in r.getMessage()]

    assert len(notes(photon(over_a_floor(DISK, 1), photons=2000))) >= 1  # (one per renderer: render_frame has 2)
    assert notes(photon(over_a_floor(DISK, 1), passes=2, photons=2000)) == []
    assert notes(photon(over_a_floor(DISK, 1, shutter=(0.0, 0.0)), photons=2000)) == []
