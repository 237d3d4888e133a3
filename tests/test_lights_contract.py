"""The contract of the new lights and cameras: what it takes, and what it refuses with the field named.

Each integrator draws the lights it can, or the scene is refused before any
worker sees it: ``lights[0]: integrator.type volume: spot lights are not
supported`` (the photon mapper draws spot and directional lights, not an
environment image; the volume compositor none of the three). Over real HTTP too (the API's 422), with an uploaded environment
image checked as a worker reads it.
"""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

from service.scene import validate_scene
from service.scene.errors import SceneError
from tests.scenes import camera, scene

BALL = {"type": "sphere", "radius": 1.0}


def errors(d) -> list[str]:
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    return e.value.messages


SPOT = {"type": "spot", "position": [0, 3, 0], "direction": [0, -1, 0], "intensity": 2.0}
SUN = {"type": "directional", "direction": [0, -1, 0], "irradiance": 2.0}
SKY = {"type": "environment", "file": "sky.exr"}


def test_the_photon_mapper_refuses_an_environment_image():
    d = scene([BALL], lights=[{"type": "point", "position": [0, 3, 0], "intensity": 1.0}, SKY])
    d["integrator"] = {"type": "photon", "spp": 4}
    assert "lights[1]: integrator.type photon: environment map lights are not supported" in errors(d)


@pytest.mark.parametrize(
    "light, what",
    [(SPOT, "spot lights"), (SUN, "directional lights"), (SKY, "environment map lights")],
    ids=["spot", "directional", "envmap"],
)
def test_the_volume_compositor_refuses_the_lights_it_does_not_draw(light, what):
    d = json.loads((Path(__file__).resolve().parents[1] / "examples" / "volume-shells.json").read_text())
    d["lights"] = [light]
    assert f"lights[0]: integrator.type volume: {what} are not supported" in str(errors(d))


def test_the_photon_mapper_takes_spot_and_directional_lights():
    d = scene([BALL], lights=[SPOT, SUN])
    d["integrator"] = {"type": "photon", "spp": 4}
    validate_scene(d)


def test_the_path_tracer_takes_every_light_and_a_constant_environment_stays_for_all():
    validate_scene(scene([BALL], lights=[SPOT, SUN, SKY]))
    d = scene([BALL], lights=[{"type": "environment", "radiance": 0.5}])
    d["integrator"] = {"type": "photon", "spp": 4}
    validate_scene(d)


@pytest.mark.parametrize(
    "light, message",
    [
        ({**SPOT, "target": [0, 0, 0]}, "give exactly one of direction or target"),
        ({**SPOT, "direction": None, "target": [0, 3, 0]}, "target: must differ from position"),
        ({**SPOT, "cutoff_angle": 20, "beam_width": 30}, "beam_width: must be at most cutoff_angle"),
        ({**SPOT, "cutoff_angle": 100}, "cutoff_angle"),
        ({**SUN, "direction": [0, 0, 0]}, "direction: must be a non-zero vector"),
        ({**SUN, "angular_radius": -1}, "angular_radius"),
        ({"type": "environment", "radiance": 1.0, "file": "sky.exr"}, "give exactly one of radiance or an image"),
        ({"type": "environment"}, "give exactly one of radiance or an image"),
        ({"type": "environment", "file": "sky.png"}, "file: must end in .exr or .hdr"),
        ({"type": "environment", "asset": "ab" * 32}, "format: is required with asset"),
        ({**SKY, "rotation": [{"scale": 2}]}, "rotation: the steps must compose to a rotation"),
        ({**SKY, "rotation": [{"translate": [1, 0, 0]}]}, "rotation: the steps must compose to a rotation"),
        ({"type": "environment", "radiance": 1.0, "rotation": [{"rotate_y": 10}]}, "rotation: turns an image"),
    ],
)
def test_bad_lights_are_refused_with_the_field_named(light, message):
    msgs = errors(scene([BALL], lights=[light]))
    assert any(m.startswith("lights[0]") and message in m for m in msgs), msgs


@pytest.mark.parametrize(
    "cam, message",
    [
        ({"type": "orthographic", "fov": 40}, "fov: an orthographic camera has none"),
        ({"type": "orthographic", "fov": None}, "give exactly one of film_width, film_height or scale"),
        ({"type": "orthographic", "fov": None, "film_width": 2, "scale": 1}, "give exactly one of film_width, film_height or scale"),
        ({"type": "perspective", "fov": None}, "fov: is required by a perspective camera"),
        ({"fov": 40, "scale": 2}, "scale: only an orthographic camera takes it"),
        ({"fov": 40, "aperture_radius": 0.1}, "aperture_radius: only a thin_lens camera takes it"),
        ({"type": "thin_lens", "fov": 40, "focus_distance": 2}, "aperture_radius: is required by a thin_lens camera"),
        ({"type": "thin_lens", "fov": 40, "aperture_radius": 0.1}, "give exactly one of focus_distance or focus_on"),
        ({"type": "thin_lens", "fov": 40, "aperture_radius": 0.1, "focus_on": [0, 0, 5]}, "focus_on: must lie in front of the camera"),
        ({"fov": 40, "fov_axis": "z"}, "fov_axis"),
    ],
)
def test_bad_cameras_are_refused_with_the_field_named(cam, message):
    d = scene([BALL], cam={**camera((0, 0, 3), (0, 0, 0)), **cam})
    d["camera"] = {k: v for k, v in d["camera"].items() if v is not None}
    msgs = errors(d)
    assert any(m.startswith("camera") and message in m for m in msgs), msgs


def test_existing_scenes_keep_their_meaning():
    sc = validate_scene(scene([BALL]))
    assert sc.camera.type == "perspective" and sc.camera.fov_axis == "y"


# -- over HTTP -------------------------------------------------------------------------


def exr_bytes(image) -> bytes:
    import tempfile
    from pathlib import Path

    import OpenImageIO as oiio

    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "sky.exr")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(image.shape[1], image.shape[0], 3, oiio.FLOAT))
        out.write_image(np.ascontiguousarray(image, np.float32))
        out.close()
        return Path(path).read_bytes()


@pytest.fixture(scope="module")
def http(api_farm):  # noqa: F811
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


def test_api_refuses_an_unsupported_light_for_the_integrator_with_422(http):
    d = tiny_scene()
    d["integrator"] = {"type": "photon", "spp": 4}
    d["lights"] = [{"type": "environment", "asset": "ab" * 32, "format": "exr"}]
    r = http.post("/v1/jobs", json=d)
    assert r.status_code == 422
    assert "lights[0]: integrator.type photon: environment map lights are not supported" in r.json()["errors"]


def test_api_checks_the_environment_image_asset(http):
    good = http.post("/v1/assets", content=exr_bytes(np.full((8, 16, 3), 2.5))).json()["sha256"]
    bad = http.post("/v1/assets", content=b"not an image at all" * 10).json()["sha256"]
    d = tiny_scene()
    d["lights"] = [{"type": "environment", "asset": bad, "format": "exr"}]
    r = http.post("/v1/jobs", json=d)
    assert r.status_code == 422 and any(e.startswith("lights[0].asset: ") for e in r.json()["errors"])
    d["lights"] = [{"type": "environment", "file": "sky.exr"}]
    r = http.post("/v1/jobs", json=d)
    assert r.status_code == 422
    assert any(e.startswith("lights[0].file: a farm scene names environment images by asset sha256") for e in r.json()["errors"])
    d["lights"] = [{"type": "environment", "asset": good, "format": "exr"}]
    assert http.post("/v1/jobs", json=d).status_code in (200, 201, 202)


def test_the_cli_uploads_the_environment_image_a_scene_names_by_file(api_farm, tmp_path, http):  # noqa: F811
    import OpenImageIO as oiio

    from service.client import prepare_scene
    from service.scene.limits import DEFAULT_LIMITS

    out = oiio.ImageOutput.create(str(tmp_path / "sky.hdr"))
    out.open(str(tmp_path / "sky.hdr"), oiio.ImageSpec(16, 8, 3, oiio.FLOAT))
    out.write_image(np.full((8, 16, 3), 3.0, np.float32))
    out.close()
    d = tiny_scene()
    d["lights"] = [{"type": "environment", "file": "sky.hdr", "rotation": [{"rotate_y": 30}]}]
    sent = prepare_scene(d, tmp_path, api_farm.client, DEFAULT_LIMITS)
    light = sent["lights"][0]
    assert "file" not in light and light["format"] == "hdr" and len(light["asset"]) == 64
    assert http.head(f"/v1/assets/{light['asset']}").status_code == 200
    assert http.post("/v1/jobs", json=sent).status_code in (200, 201, 202)
    # a file outside the scene's folder is refused, the field named
    d["lights"] = [{"type": "environment", "file": "../elsewhere.exr"}]
    with pytest.raises(Exception, match=r"lights\[0\]\.file"):
        prepare_scene(d, tmp_path, api_farm.client, DEFAULT_LIMITS)
