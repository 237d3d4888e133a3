"""A shift lens (`camera.shift`): the film slides in its plane, the frustum goes off-axis.

Closed forms: a point that lands on pixel p unshifted lands on p + (−shift_x W, +shift_y H), in the EXR's
`worldToNDC` (the shifted glFrustum) and in the kernels' images (a small emitter's centroid: the path tracer, a
thin lens focused on it, bdpt, the photon mapper's gather, a moving camera, a shift keyed within the exposure). An
integer-pixel shift is a crop of a wider unshifted film with the same pixel size: the path tracer's image and bdpt's
light tracing alone (its splats land on the shifted image), block by block. The Mitsuba importer maps a
perspective's principal_point_offset_x/_y (ox, oy) to shift (ox, −oy); where Mitsuba is installed, the two
renderers put the same emitter on the same pixel.
Found by bench/scene_fuzz.py round 6 (the offset was dropped: docs/fuzz-references.md).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from service.importers import FolderSource, Options, import_bytes
from service.scene import Limits, SceneError, validate_scene
from service.scene.timeline import scene_at
from tests.image_blocks import blocks
from tests.scenes import cornell_path, scene
from worker.render import render_frame

W, H = 32, 24
SHIFT = (0.25, 0.125)
POINT = (0.5, 0.3, -5.0)  # the emitter's centre, in front of a camera at the origin looking down -z


def pixel_of(point, shift, fov=40.0, width=W, height=H) -> np.ndarray:
    """The closed form: the film position (pixels, y down) where a camera at the origin looking down -z, fov_y
    `fov`, sees `point`."""
    t = math.tan(math.radians(fov) / 2.0)
    x, y, z = point
    sx, sy = x / (-z * t * width / height), y / (-z * t)  # unshifted screen coordinates in [-1, 1]
    return np.array([(sx - 2 * shift[0] + 1) / 2 * width, (1 - (sy - 2 * shift[1])) / 2 * height])


def emitter_scene(shift, integrator: dict | None = None, cam: dict | None = None) -> dict:
    camera = {"eye": [0, 0, 0], "target": [0, 0, -1], "up": [0, 1, 0], "fov": 40.0, "shift": list(shift)} | (cam or {})
    ball = {"type": "sphere", "center": list(POINT), "radius": 0.2, "emission": 5.0}
    d = scene([ball], cam=camera, width=W, height=H, spp=16, max_depth=1)
    if integrator:
        d["integrator"] = integrator
    return d


def centroid(d: dict) -> np.ndarray:
    img, _ = render_frame(validate_scene(d))
    return weighted_centre(img)


def weighted_centre(img) -> np.ndarray:
    """The image's luminance-weighted mean film position (pixels)."""
    lum = img.rgba[..., :3].astype(np.float64).sum(axis=2)
    ys, xs = np.mgrid[0 : lum.shape[0], 0 : lum.shape[1]] + 0.5
    return np.array([(xs * lum).sum(), (ys * lum).sum()]) / lum.sum()


def test_world_to_ndc_puts_a_point_on_its_shifted_pixel():
    cam = validate_scene(emitter_scene(SHIFT)).camera
    ndc = cam.projection_matrix(W / H) @ cam.view_matrix() @ np.array([*POINT, 1.0])
    ndc = ndc[:3] / ndc[3]
    got = np.array([(ndc[0] + 1) / 2 * W, (1 - ndc[1]) / 2 * H])
    np.testing.assert_allclose(got, pixel_of(POINT, SHIFT), atol=1e-9)
    np.testing.assert_allclose(got - pixel_of(POINT, (0, 0)), [-SHIFT[0] * W, SHIFT[1] * H], atol=1e-9)


INTEGRATORS = {
    "path": None,
    "bdpt": {"type": "bdpt", "spp": 8, "max_depth": 1},
    "photon": {"type": "photon", "spp": 8, "max_depth": 1, "photons": 1000, "passes": 1},
}


@pytest.mark.parametrize("name", list(INTEGRATORS))
def test_a_point_lands_on_its_shifted_pixel(name):
    got = centroid(emitter_scene(SHIFT, INTEGRATORS[name]))
    np.testing.assert_allclose(got, pixel_of(POINT, SHIFT), atol=0.15)


def test_a_thin_lens_focused_on_the_point_shifts_it_as_the_pinhole():
    lens = {"type": "thin_lens", "aperture_radius": 0.05, "focus_distance": 5.0}
    np.testing.assert_allclose(centroid(emitter_scene(SHIFT, cam=lens)), pixel_of(POINT, SHIFT), atol=0.15)


def test_a_moving_camera_keeps_its_shift():
    """A camera sliding along x over the shutter (eye and target together): the emitter's pixel moves linearly with
    the eye, so its centroid is its pixel from the mid-shutter camera (the still one), shifted."""
    d = emitter_scene(SHIFT)
    d["camera"]["shutter"] = {"open": -0.5, "close": 0.5}
    slide = [{"frame": 0, "value": [-0.1]}, {"frame": 2, "value": [0.1]}]
    d["animation"] = {
        "start": 1,
        "end": 1,
        "tracks": [
            {"target": "camera.eye", "keys": [{"frame": k["frame"], "value": [k["value"][0], 0, 0]} for k in slide]},
            {"target": "camera.target", "keys": [{"frame": k["frame"], "value": [k["value"][0], 0, -1]} for k in slide]},
        ],
    }
    img, _ = render_frame(scene_at(validate_scene(d), 1))
    np.testing.assert_allclose(weighted_centre(img), pixel_of(POINT, SHIFT), atol=0.15)


def test_a_shift_track_moves_the_film_within_the_exposure():
    """camera.shift keyed from SHIFT at frame 1 to SHIFT + (0.05, 0.025) at frame 2, the shutter open over [1, 2]:
    the emitter's centroid is its pixel at the mean shift (a linear track), not at the frame's own (0.8 px away)."""
    d = emitter_scene(SHIFT)
    d["camera"]["shutter"] = {"open": 0.0, "close": 1.0}
    later = [SHIFT[0] + 0.05, SHIFT[1] + 0.025]
    keys = [{"frame": 1, "value": list(SHIFT)}, {"frame": 2, "value": later}]
    d["animation"] = {"start": 1, "end": 1, "tracks": [{"target": "camera.shift", "keys": keys}]}
    img, _ = render_frame(scene_at(validate_scene(d), 1))
    mean = (SHIFT[0] + 0.025, SHIFT[1] + 0.0125)
    np.testing.assert_allclose(weighted_centre(img), pixel_of(POINT, mean), atol=0.15)


def cornell_strip(width: int, shift_x: float, integrator: dict) -> np.ndarray:
    """The Cornell box on a width x 16 film (fov along y: the pixel size is the same at every width)."""
    d = json.loads(cornell_path().read_text())
    d["camera"]["shift"] = [shift_x, 0.0]
    d["film"].update(width=width, height=16, tile_size=16, filter={"type": "box"})
    d["integrator"] = integrator
    img, _ = render_frame(validate_scene(d))
    return img.rgba[..., :3].astype(np.float64)


@pytest.mark.parametrize(
    "integrator",
    [
        {"type": "path", "spp": 32, "max_depth": 3, "seed": 1},
        {"type": "bdpt", "spp": 32, "max_depth": 3, "seed": 1, "strategy": [2, 1]},  # light tracing alone: the splats
    ],
    ids=["path", "bdpt-light-tracing"],
)
def test_an_integer_pixel_shift_is_a_crop_of_a_wider_film(integrator):
    """16 wide shifted right by 4 pixels = columns 8..24 of the 24-wide unshifted film (whose columns 4..20 are the
    16-wide unshifted one)."""
    shifted = cornell_strip(16, 4 / 16, integrator)
    wide = cornell_strip(24, 0.0, integrator)
    centred = cornell_strip(16, 0.0, integrator)
    a, b, c = blocks(shifted, 4), blocks(wide[:, 8:24], 4), blocks(centred, 4)
    err = float((np.abs(a - b) / (b + 0.05)).mean())
    off = float((np.abs(a - c) / (c + 0.05)).mean())  # what the test tells apart: the unshifted image
    assert err < 0.12 and off > 2 * err, (err, off)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"type": "orthographic", "fov": None, "film_width": 2.0}, "camera.shift: an orthographic camera takes none"),
        ({"shift": [5.0, 0.0]}, r"camera.shift: each component must be finite and within \[-4, 4\]"),
    ],
)
def test_a_shift_that_cannot_be_drawn_is_refused_by_field(change, message):
    d = emitter_scene(SHIFT)
    d["camera"].update(change)
    if d["camera"].get("fov", 0) is None:
        del d["camera"]["fov"]
    with pytest.raises(SceneError, match=message):
        validate_scene(d)


MITSUBA = """<scene version="3.0.0"><integrator type="path"><integer name="max_depth" value="2"/></integrator>
<sensor type="perspective"><float name="fov" value="40"/><string name="fov_axis" value="y"/>
<float name="principal_point_offset_x" value="{ox}"/><float name="principal_point_offset_y" value="{oy}"/>
<transform name="to_world"><lookat origin="0,0,0" target="0,0,-1" up="0,1,0"/></transform>
<film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/><rfilter type="box"/></film>
<sampler type="independent"><integer name="sample_count" value="16"/></sampler></sensor>
<shape type="sphere"><point name="center" x="{x}" y="{y}" z="{z}"/><float name="radius" value="0.2"/>
<emitter type="area"><rgb name="radiance" value="5"/></emitter></shape></scene>"""


def mitsuba_xml(ox: float, oy: float) -> str:
    return MITSUBA.format(ox=ox, oy=oy, w=W, h=H, x=POINT[0], y=POINT[1], z=POINT[2])


def test_the_importer_maps_the_principal_point_offset(tmp_path):
    result = import_bytes("mitsuba", mitsuba_xml(0.25, -0.125).encode(), "s.xml", FolderSource(tmp_path), Limits(), Options())
    assert not [w for w in result.warnings if "principal_point" in w]
    d = result.scene
    assert d["camera"]["shift"] == [0.25, 0.125]
    np.testing.assert_allclose(centroid(d), pixel_of(POINT, SHIFT), atol=0.15)


def test_mitsuba_puts_the_emitter_on_the_same_pixel(tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    img = np.array(mi.render(mi.load_string(mitsuba_xml(0.25, -0.125)))).astype(np.float64)[..., :3].sum(axis=2)
    ys, xs = np.mgrid[0:H, 0:W] + 0.5
    theirs = np.array([(xs * img).sum(), (ys * img).sum()]) / img.sum()
    np.testing.assert_allclose(theirs, pixel_of(POINT, SHIFT), atol=0.15)
