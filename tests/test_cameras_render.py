"""The camera types in the path tracer: where things land on the film, and what is sharp.

* Orthographic: a box seen straight down projects to the pixel rectangle its
  extent says (film_width world units over the image's width), whatever its
  distance; the EXR's worldToNDC maps its corners to the same place.
* Thin lens: a textured plane at the focus distance is as sharp as through the
  pinhole (the two images agree), and not when the plane is elsewhere; a small
  light off the focal plane spreads over the thin-lens circle of confusion, of
  angular diameter 2 a |z − f| / (z f).
* fov_axis: the same view given along x, y or the diagonal renders the same image.
* Tiled == untiled with a lens: each sample's lens position is its own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.imaging.exr import frame_metadata
from service.scene import validate_scene
from tests.scenes import camera, scene
from worker.render import render_frame


def render(d, tile_size=None, assets=None):
    image, _ = render_frame(validate_scene(d), assets, tile_size=tile_size)
    return image


def box_scene(cam, W=64, spp=4):
    # an emitting box top (y = 1) over [-1, 0.5] x [-0.25, 1.25]: bright where the camera sees it, black elsewhere
    top = {"type": "quad", "vertices": [[-1, 1, 1.25], [0.5, 1, 1.25], [0.5, 1, -0.25], [-1, 1, -0.25]], "emission": 1.0}
    return scene([top], cam=cam, width=W, height=W, spp=spp, max_depth=1)


ORTHO = {"type": "orthographic", "eye": [0, 6, 0], "target": [0, 0, 0], "up": [0, 0, -1], "film_width": 4.0}


@pytest.mark.parametrize("size", [{"film_width": 4.0}, {"film_height": 4.0}, {"scale": 2.0}], ids=["width", "height", "scale"])
def test_orthographic_box_projects_to_the_expected_pixel_rectangle(size):
    cam = {k: v for k, v in ORTHO.items() if k != "film_width"} | size
    rgb = render(box_scene(cam)).rgba[..., 0]
    # 64 px over 4 world units: x in [-1, 0.5] -> columns [16, 40); image up is -z: z in [-0.25, 1.25] -> rows [28, 52)
    want = np.zeros((64, 64), bool)
    want[28:52, 16:40] = True
    np.testing.assert_array_equal(rgb > 0.5, want)
    assert rgb[want].min() == pytest.approx(1.0) and rgb[~want].max() == 0.0


def test_orthographic_rays_are_parallel_so_distance_does_not_change_the_size():
    far = dict(ORTHO, eye=[0, 40, 0])
    a, b = render(box_scene(ORTHO)).rgba, render(box_scene(far)).rgba
    np.testing.assert_array_equal(a[..., 0] > 0.5, b[..., 0] > 0.5)


def test_orthographic_depth_is_the_distance_along_the_view():
    img = render(box_scene(ORTHO))
    assert img.depth[40, 20] == pytest.approx(5.0, rel=1e-5)


def test_orthographic_world_to_ndc_maps_the_box_where_it_renders():
    sc = validate_scene(box_scene(ORTHO))
    m = frame_metadata(sc, 0.0, "test")["worldToNDC"]
    corners = np.array([[-1, 1, 1.25, 1], [0.5, 1, -0.25, 1]], float)
    ndc = (m @ corners.T).T
    ndc = ndc[:, :3] / ndc[:, 3:]
    # NDC x in [-1, 1] left to right, y in [-1, 1] bottom to top: pixel = ((x + 1) / 2 W, (1 - y) / 2 H)
    px = np.column_stack([(ndc[:, 0] + 1) / 2 * 64, (1 - ndc[:, 1]) / 2 * 64])
    np.testing.assert_allclose(px, [[16, 52], [40, 28]], atol=1e-9)
    assert np.all(np.abs(ndc[:, 2]) < 1)  # between the near and far planes


def checker_plane(z, scale=1.0):
    """A checkerboard plane facing +z at depth z, lit by a constant white environment."""
    return {
        "type": "rectangle",
        "material": {"type": "diffuse", "reflectance": {"type": "checkerboard", "color0": 0.9, "color1": 0.1, "checks": [16, 16]}},
        "transform": [{"scale": 2.0 * scale}, {"translate": [0, 0, -z]}],
    }


def lens_scene(cam, shapes, W=48, spp=64, lights=({"type": "environment", "radiance": 1.0},)):
    return scene(shapes, lights=list(lights), cam=cam, width=W, height=W, spp=spp, max_depth=2)


def thin_lens(focus, aperture=0.25, fov=40.0):
    return {"type": "thin_lens", "eye": [0, 0, 0], "target": [0, 0, -1], "fov": fov, "aperture_radius": aperture, "focus_distance": focus}


def test_a_plane_at_the_focus_distance_is_as_sharp_as_through_the_pinhole():
    pin = render(lens_scene(camera((0, 0, 0), (0, 0, -1), fov=40.0), [checker_plane(4.0)])).rgba[..., 0]
    sharp = render(lens_scene(thin_lens(4.0), [checker_plane(4.0)])).rgba[..., 0]
    blurred = render(lens_scene(thin_lens(2.0), [checker_plane(4.0)])).rgba[..., 0]
    # in focus: the same picture up to noise (the lens only changes which ray reaches each film point's pixel)
    assert np.abs(sharp - pin).mean() < 0.01
    # out of focus: the checks' contrast is gone (a blur of ~6 px over checks of 3 px)
    assert np.abs(blurred - pin).mean() > 0.1
    assert blurred.std() < 0.5 * pin.std()


def test_the_blur_of_an_out_of_focus_light_is_the_circle_of_confusion():
    a, f, z, fov, W = 0.2, 2.0, 6.0, 30.0, 96
    bulb = {"type": "sphere", "center": [0, 0, -z], "radius": 0.08, "emission": 100.0}
    img = render(lens_scene(thin_lens(f, a, fov), [bulb], W=W, spp=256, lights=())).rgba[..., 0].astype(np.float64)
    # the thin-lens circle of confusion, in pixels: angle 2 a |z - f| / (z f) over the film's 2 tan(fov/2) / W per pixel
    radius_px = a * abs(z - f) / (z * f) / (2 * math.tan(math.radians(fov) / 2) / W)
    assert 8 < radius_px < 20
    ys, xs = np.mgrid[0:W, 0:W] + 0.5
    w = img / img.sum()
    cx, cy = (w * xs).sum(), (w * ys).sum()
    assert cx == pytest.approx(W / 2, abs=0.2) and cy == pytest.approx(W / 2, abs=0.2)
    r2 = (w * ((xs - cx) ** 2 + (ys - cy) ** 2)).sum()
    # a uniform disk of radius R has <r^2> = R^2 / 2; the pixel's box filter adds 1/6 px^2, and the bulb its own disk (radius bulb_px)
    bulb_px = 0.08 / z / (2 * math.tan(math.radians(fov) / 2) / W)
    est = math.sqrt(2 * (r2 - 1 / 6 - bulb_px**2 / 2))
    assert est == pytest.approx(radius_px, rel=0.03)
    # and it is a disk: nothing beyond its edge (a pixel and a half of slack for the pixel footprint)
    r = np.hypot(xs - W / 2, ys - W / 2)
    assert img[r > radius_px + bulb_px + 1.5].sum() < 1e-3 * img.sum()


def test_thin_lens_tiled_equals_untiled():
    d = lens_scene(thin_lens(3.0), [checker_plane(4.0)], W=32, spp=8)
    whole = render(d, tile_size=32).rgba
    tiled = render(d, tile_size=8).rgba
    np.testing.assert_allclose(tiled, whole, rtol=1e-5, atol=1e-6)


def test_thin_lens_with_no_aperture_is_the_pinhole():
    pin = render(lens_scene(camera((0, 0, 0), (0, 0, -1), fov=40.0), [checker_plane(4.0)], spp=4)).rgba
    lens = render(lens_scene(thin_lens(2.0, aperture=0.0), [checker_plane(4.0)], spp=4)).rgba
    np.testing.assert_allclose(lens, pin, atol=1e-6)


@pytest.mark.parametrize("axis", ["x", "diagonal", "smaller", "larger"])
def test_fov_axis_gives_the_same_view_as_the_equivalent_vertical_fov(axis):
    W, H, fov_y = 48, 24, 30.0
    aspect = W / H
    t = math.tan(math.radians(fov_y) / 2)
    half = {"x": t * aspect, "diagonal": t * math.hypot(1, aspect), "smaller": t, "larger": t * aspect}[axis]
    fov = 2 * math.degrees(math.atan(half))

    def view(**cam):
        d = lens_scene(dict(camera((0, 0, 0), (0, 0, -1)), **cam), [checker_plane(4.0, scale=3.0)], spp=4)
        d["film"].update(width=W, height=H)
        return render(d).rgba

    np.testing.assert_allclose(view(fov=fov, fov_axis=axis), view(fov=fov_y), atol=1e-5)


def test_focus_on_a_point_is_its_distance_along_the_view():
    d = lens_scene(
        {"type": "thin_lens", "eye": [0, 0, 0], "target": [0, 0, -1], "fov": 40, "aperture_radius": 0.2, "focus_on": [1.0, 0.5, -4.0]},
        [checker_plane(4.0)],
    )
    assert validate_scene(d).camera.focus_depth() == pytest.approx(4.0)


def test_the_photon_mapper_and_the_volume_compositor_take_the_same_cameras():
    """Every integrator starts its camera paths in kernels/camera/camera.cl: the photon mapper's
    orthographic image of the box is the path tracer's rectangle; a thin lens blurs the volume
    compositor's picture and focuses it like the path tracer's pinhole does."""
    d = box_scene(ORTHO)
    d["integrator"] = {"type": "photon", "spp": 4, "photons": 2000}
    want = np.zeros((64, 64), bool)
    want[28:52, 16:40] = True
    np.testing.assert_array_equal(render(d).rgba[..., 0] > 0.5, want)

    import json
    from pathlib import Path

    from worker.assets import AssetSource

    examples = Path(__file__).resolve().parents[1] / "examples"
    vol = json.loads((examples / "volume-shells.json").read_text())
    vol["film"].update(width=32, height=32, tile_size=32)
    vol["integrator"]["spp"] = 16
    eye, target = vol["camera"]["eye"], vol["camera"]["target"]
    dist = float(np.linalg.norm(np.subtract(target, eye)))
    assets = AssetSource(examples)

    def lens(aperture, focus):
        return render(
            dict(vol, camera=dict(vol["camera"], type="thin_lens", aperture_radius=aperture, focus_distance=focus)), assets=assets
        ).rgba

    pin = render(vol, assets=assets).rgba[..., :3]
    focused, blurred = lens(0.02 * dist, dist), lens(0.1 * dist, 0.3 * dist)
    assert np.abs(focused[..., :3] - pin).mean() < np.abs(blurred[..., :3] - pin).mean() / 3
