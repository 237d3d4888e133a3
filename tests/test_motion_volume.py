"""The volume integrator under an open shutter (kernels/integrators/volume.cl: each camera sample's time, the path
integrator's PATH_TIME_DIM; the camera ray, every shadow ray and next-event estimation at it).

A homogeneous medium (a constant grid) fills a slab between a floor and what moves above it:
* a disk lamp sliding and growing (next-event estimation on a moving emitter, its shadow ray through the medium),
  a box sliding and turning under a point light (moving triangles, their normals at the time; seen through the
  medium), a camera panning over the shutter, and a point light flashing within it that also lights the medium's
  gradient shading (its keyed state at the time) converge to the average of volume stills over the shutter; the
  frame's sharp image is far off;
* a static scene with the shutter open keeps the closed shutter's bits; tiled == untiled;
* the medium cannot move: a track on the volume is refused over validate_scene, naming the track's field.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.motion_stills import FRAME, block_error
from tests.test_motion_bdpt import panning
from tests.test_motion_disks import q_axis
from tests.test_motion_emitters import DISK, over_a_floor
from tests.test_motion_light_keys import keyed_lights
from worker.assets import AssetSource
from worker.render import render_frame

# a slab of constant density between the floor (z = 0) and the lamp (z = 0.7): bluish, opacity 0.12 per 0.1
MEDIUM = {
    "file": "medium.npy",
    "bounds": {"min": [-1.6, -1.6, 0.05], "max": [1.6, 1.6, 0.45]},
    "step": 0.1,
    "reference_step": 0.1,
    "transfer": {"points": [[0, 0.5, 0.7, 1.0, 0.12], [1, 0.5, 0.7, 1.0, 0.12]]},
}


def in_a_medium(d: dict, folder) -> dict:
    """``d`` drawn by the volume integrator through MEDIUM (its grid written to ``folder``)."""
    np.save(folder / MEDIUM["file"], np.ones((4, 4, 4), np.float32))
    integ = d["integrator"]
    return {**d, "integrator": {"type": "volume", "spp": integ["spp"], "seed": integ["seed"]}, "volume": MEDIUM}


def render_at(d: dict, folder) -> np.ndarray:
    return render_frame(scene_at(validate_scene(d), FRAME), AssetSource(folder))[0].rgba.astype(np.float64)


def average_of_stills(d: dict, folder, n: int = 16) -> np.ndarray:
    """The mean of ``n`` volume stills of ``d`` (shutter closed) at evenly spaced times over frame FRAME's shutter."""
    scene = validate_scene(d)
    out = []
    for j in range(n):
        still = scene_at_time(scene, FRAME - 0.5 + (j + 0.5) / n).model_copy(update={"animation": None})
        still = still.model_copy(update={"integrator": still.integrator.model_copy(update={"seed": 100 + j})})
        out.append(render_frame(still, AssetSource(folder))[0].rgba.astype(np.float64))
    return np.mean(out, axis=0)


def box_sliding(spp: int, shutter=(-0.5, 0.5)) -> dict:
    """A box sliding 1.2 a frame along x and turning about z above the floor, lit by a point light."""
    keys = [{"frame": f, "value": {"translate": [1.2 * (f - 2), 0, 0.3], "rotate": q_axis(40 * (f - 2), (0, 0, 1))}} for f in (1, 2, 3)]
    d = over_a_floor({"type": "box", "min": [-0.4, -0.4, -0.2], "max": [0.4, 0.4, 0.2]}, spp, shutter=shutter)
    d["shapes"][0]["material"] = {"type": "diffuse", "reflectance": [0.9, 0.3, 0.2]}
    d["animation"]["tracks"][0]["keys"] = keys
    d["lights"] = [{"type": "point", "position": [0.3, -0.6, 2.5], "intensity": 8}]
    return d


def moving(what: str, spp: int, shutter=(-0.5, 0.5)) -> dict:
    """The scene where ``what`` moves over the shutter (the medium does not)."""
    if what == "disk lamp":
        return over_a_floor(DISK, spp, shutter=shutter)
    if what == "box":
        return box_sliding(spp, shutter)
    if what == "camera":
        return panning(spp, shutter)
    return keyed_lights("point", spp, shutter)  # a point light flashing within the shutter


@pytest.mark.parametrize("what", ["disk lamp", "box", "camera", "keyed light, shaded medium"])
def test_motion_in_a_medium_is_the_average_of_volume_stills(tmp_path, what):
    def scene(spp, shutter=(-0.5, 0.5)):
        d = in_a_medium(moving(what, spp, shutter), tmp_path)
        if what.endswith("shaded medium"):  # the medium's own Blinn-Phong lit by the flash in its state then
            d["volume"] = {**d["volume"], "shading": {"ambient": 0.1}}
        return d

    stills = average_of_stills(scene(16, (0.0, 0.0)), tmp_path)
    blur = render_at(scene(256), tmp_path)  # (block errors measured at 128 spp: 0.1-0.22 of the sharp frame's)
    sharp = render_at(scene(64, (0.0, 0.0)), tmp_path)
    err, err_sharp = block_error(blur, stills, 8), block_error(sharp, stills, 8)
    assert err < 0.2 * err_sharp, (err, err_sharp)
    assert abs(blur[..., :3].mean() / stills[..., :3].mean() - 1) < 0.03, (blur[..., :3].mean(), stills[..., :3].mean())


def test_a_static_scene_in_a_medium_keeps_its_bits_with_the_shutter_open(tmp_path):
    d = in_a_medium(over_a_floor(DISK, 8, size=16), tmp_path)
    d["animation"]["tracks"] = []
    d["shapes"][0] = {**DISK, "transform": [{"translate": [0.2, 0, 0.7]}]}
    closed = {**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render_at(d, tmp_path), render_at(closed, tmp_path))


def test_motion_in_a_medium_is_the_same_tiled_and_untiled(tmp_path):
    for whole, tiled in [
        (over_a_floor(DISK, 4, size=16, tile=16), over_a_floor(DISK, 4, size=16, tile=8)),
        (box_sliding(4), box_sliding(4)),
    ]:
        whole["film"] = {**whole["film"], "width": 16, "height": 16, "tile_size": 16}
        tiled["film"] = {**tiled["film"], "width": 16, "height": 16, "tile_size": 8}
        np.testing.assert_array_equal(render_at(in_a_medium(tiled, tmp_path), tmp_path), render_at(in_a_medium(whole, tmp_path), tmp_path))


@pytest.mark.parametrize("field", ["transform", "density_scale"])
def test_a_track_on_the_medium_is_refused_naming_it(tmp_path, field):
    d = in_a_medium(over_a_floor(DISK, 4), tmp_path)
    value = {"transform": {"translate": [0.5, 0, 0]}, "density_scale": 2.0}[field]
    d["animation"]["tracks"].append({"target": f"volume.{field}", "keys": [{"frame": 1, "value": value}, {"frame": 3, "value": value}]})
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    want = f"animation.tracks[1].target: volume.{field}: the volume cannot be keyed"
    assert any(m.startswith(want) for m in e.value.messages), e.value.messages
