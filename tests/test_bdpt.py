"""Bidirectional path tracing (integrator ``bdpt``) against the path tracer, on PoCL.

* Each strategy (s, t) alone, unweighted, is an unbiased estimator of the light
  carried by paths of s + t - 1 segments: its image agrees with the path tracer's
  light of exactly that length (max_depth k minus max_depth k - 1).
* Combined by MIS, the strategies converge to the path tracer's image on the
  Cornell box (block error falls with spp), with area, point and spot lights, and
  on a scene of glass, a mirror, Blinn-Phong and a small sphere light.
* Light tracing's splats (the per-tile light image) make tiled == untiled, and a
  tile's light image is a function of the tile alone; it survives the tile EXR.
* What bdpt does not draw is refused by field.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.imaging.light_image import LightFilm, filter1
from service.protocol.tile_result import TileResult
from service.scene import SceneError, validate_scene
from service.scene.tiles import tile_grid
from tests.image_blocks import blocks
from tests.scenes import cornell_path
from worker.render import SceneRenderer, render_frame

MAX_DEPTH = 4  # one program build serves every bdpt render here
W = 32


def cornell(integ: dict, width: int = W, tile: int = 16, lights: list | None = None, big_light: bool = False) -> dict:
    """The Cornell box, box-filtered; big_light: its light 2.5 x 2.5 times as large (less noise
    for the strategies that must hit it)."""
    d = json.loads(cornell_path().read_text())
    if big_light:
        m = d["shapes"][0]["transform"][0]["matrix"]
        for row in m[:3]:
            row[0] *= 2.5
            row[1] *= 2.5
        d["shapes"][0]["emission"] = [e / 6.25 for e in d["shapes"][0]["emission"]]
    d["film"].update(width=width, height=width, tile_size=tile, filter={"type": "box"})
    d["integrator"] = integ
    if lights is not None:  # the area light off, these lights on
        d["lights"] = lights
        for s in d["shapes"]:
            s.pop("emission", None)
    return d


def rgb(d: dict) -> np.ndarray:
    img, _ = render_frame(validate_scene(d))
    return img.rgba[..., :3].astype(np.float64)


def bdpt(spp: int, seed: int = 0, **kw) -> dict:
    return {"type": "bdpt", "spp": spp, "max_depth": MAX_DEPTH, "seed": seed, **kw}


def path(spp: int, depth: int = MAX_DEPTH, seed: int = 11) -> dict:
    return {"type": "path", "spp": spp, "max_depth": depth, "rr_depth": 64, "seed": seed}


def block_error(img: np.ndarray, ref: np.ndarray, k: int = 4) -> float:
    a, b = blocks(img, k), blocks(ref, k)
    return float((np.abs(a - b) / (b + 0.05)).mean())


@pytest.fixture(scope="module")
def path_by_depth() -> dict[int, np.ndarray]:
    """The path tracer's Cornell box (big light) at max_depth 1, 2, 3 (no roulette)."""
    return {k: rgb(cornell(path(512, k), big_light=True)) for k in (1, 2, 3)}


@pytest.mark.parametrize("length", [2, 3])
def test_each_strategy_alone_is_unbiased(path_by_depth, length):
    exact = path_by_depth[length] - path_by_depth[length - 1]  # light of exactly `length` segments
    want = exact.mean(axis=(0, 1))
    for s in range(length + 1):
        t = length + 1 - s
        if (s, t) == (1, 1):
            continue
        got = rgb(cornell(bdpt(64, strategy=[s, t]), big_light=True)).mean(axis=(0, 1))
        # Measured over 4 seeds: s >= 1 within 0.7 % (length 2) and 3 % (length 3) of the
        # reference, whose own noise is 1 % at length 3; s = 0 (the camera path must hit the
        # light) within 2.7 % and 9 %. A missing cosine or density factor is off by far more.
        rtol = 0.1 if (s == 0 and length == 3) else 0.035
        np.testing.assert_allclose(got, want, rtol=rtol, err_msg=f"strategy s={s}, t={t}")


def test_bdpt_converges_to_the_path_traced_cornell_box():
    ref = rgb(cornell(path(512)))
    errors = [block_error(rgb(cornell(bdpt(spp))), ref) for spp in (4, 16, 64)]
    img = rgb(cornell(bdpt(64, seed=1)))
    # Measured (against 1024 spp): 0.022 / 0.014 / 0.0057 block errors; means within 0.1 % (seed 2: 0.8 %).
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.015, errors
    np.testing.assert_allclose(img.mean(axis=(0, 1)), ref.mean(axis=(0, 1)), rtol=0.01)


def test_point_and_spot_lights_agree_with_the_path_tracer():
    lights = [
        {"type": "point", "position": [0.3, 0.7, 0.2], "intensity": [1.5, 1.2, 1.0]},
        {"type": "spot", "position": [-0.3, 0.8, 0], "intensity": [3, 3, 3], "direction": [0.2, -1, 0.1], "cutoff_angle": 40},
    ]
    ref = rgb(cornell(path(512), lights=lights)).mean(axis=(0, 1))
    got = rgb(cornell(bdpt(64), lights=lights)).mean(axis=(0, 1))
    np.testing.assert_allclose(got, ref, rtol=0.015)


def test_glass_mirror_and_glossy_agree_with_the_path_tracer():
    d = json.loads((Path(__file__).resolve().parents[1] / "examples" / "bdpt-caustic.json").read_text())
    d["film"].update(width=32, height=24, filter={"type": "box"})
    d["shapes"].append({"type": "sphere", "center": [-1.0, 0.4, -0.5], "radius": 0.4, "material": {"type": "mirror"}})
    glossy = {"type": "blinn_phong", "kd": [0.3, 0.2, 0.2], "ks": [0.5, 0.5, 0.5], "exponent": 40}
    d["shapes"].append({"type": "sphere", "center": [1.0, 0.3, 0.8], "radius": 0.3, "material": glossy})
    d["integrator"] = path(1024)
    ref = rgb(d).mean(axis=(0, 1))
    d["integrator"] = bdpt(64)
    got = rgb(d).mean(axis=(0, 1))
    # Measured: 0.2 % apart.
    np.testing.assert_allclose(got, ref, rtol=0.015)


def test_microfacet_and_thin_materials_agree_with_the_path_tracer():
    d = cornell(path(512), big_light=True)
    d["materials"].update(
        rc={"type": "rough_conductor", "alpha": 0.2},
        rp={"type": "rough_plastic", "alpha": 0.3},
        pbr={"type": "gltf_pbr", "metallic": 0.3, "roughness": 0.4},
    )
    wrapped = {"type": "two_sided", "bsdf": {"type": "rough_conductor", "alpha": 0.1}}
    d["shapes"] += [
        {"type": "sphere", "center": [-0.5, -0.7, 0.2], "radius": 0.3, "material": "rc"},
        {"type": "sphere", "center": [0.45, -0.7, -0.2], "radius": 0.3, "material": "rp"},
        {"type": "sphere", "center": [0.0, -0.3, 0.5], "radius": 0.2, "material": "pbr"},
        {"type": "sphere", "center": [0.2, 0.3, 0.0], "radius": 0.2, "material": {"type": "thin_dielectric"}},
        {"type": "rectangle", "material": wrapped, "transform": [{"scale": 0.25}, {"rotate_y": 40}, {"translate": [-0.5, 0.2, -0.5]}]},
    ]
    ref = rgb(d).mean(axis=(0, 1))
    d["integrator"] = bdpt(64)
    # Measured: within 0.3 %.
    np.testing.assert_allclose(rgb(d).mean(axis=(0, 1)), ref, rtol=0.015)


def test_a_crop_has_the_light_of_the_whole_film_there():
    whole = rgb(cornell(bdpt(64, seed=3)))
    d = cornell(bdpt(64, seed=4))
    d["film"]["crop"] = {"x0": 8, "y0": 4, "x1": 24, "y1": 20}
    part = rgb(d)
    assert part.shape == (16, 16, 3)
    # Fewer light paths, each splatting for more (W H / window pixels): the same light.
    np.testing.assert_allclose(part.mean(axis=(0, 1)), whole[4:20, 8:24].mean(axis=(0, 1)), rtol=0.03)
    # Light tracing alone (direct light by t = 1): measured 2.5 % apart (noise); without the scale, 4x.
    d["integrator"]["strategy"] = [2, 1]
    traced = rgb(d).mean()
    full = rgb(cornell(bdpt(64, seed=3, strategy=[2, 1])))[4:20, 8:24].mean()
    assert abs(traced / full - 1) < 0.06, traced / full


def test_tiled_equals_untiled_and_the_light_image_belongs_to_its_tile():
    whole = cornell(bdpt(8), tile=W)
    tiled = cornell(bdpt(8), tile=8)
    a, b = rgb(whole), rgb(tiled)
    assert a.mean() > 0.05
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)

    sc = validate_scene(tiled)
    tiles = tile_grid(sc.film)
    first = SceneRenderer(sc).render_tile(tiles[5])
    other = SceneRenderer(sc)
    other.render_tile(tiles[2])  # another tile first: nothing carries over
    again = other.render_tile(tiles[5])
    assert first.light is not None and again.light is not None
    assert first.light.width > 8, "light tracing splats beyond its tile"
    assert (first.light.x0, first.light.y0) == (again.light.x0, again.light.y0)
    np.testing.assert_array_equal(first.light.rgb, again.light.rgb)

    back = TileResult.from_exr_bytes(first.to_exr_bytes(W, W))
    assert back.light is not None and (back.light.x0, back.light.y0) == (first.light.x0, first.light.y0)
    np.testing.assert_array_equal(back.light.rgb, first.light.rgb)
    np.testing.assert_array_equal(back.sum_wl, first.sum_wl)
    plain = rgb(cornell(path(2), tile=W))
    assert plain.shape == (W, W, 3)


FILTERS = [{"type": "box"}, {"type": "tent", "radius": 1.3}, {"type": "gaussian"}, {"type": "mitchell", "radius": 2.5}, {"type": "lanczos"}]


@pytest.mark.parametrize("flt", FILTERS, ids=lambda f: f["type"])
def test_light_splats_spread_by_the_normalised_film_filter(flt):
    film = validate_scene(cornell(bdpt(1)) | {"film": {"width": 24, "height": 20, "tile_size": 8, "filter": flt}}).film
    rng = np.random.default_rng(3)
    xy = (rng.random((40, 2)) * [30, 26] - 3).astype(np.float32)  # some near or past the edges
    c = rng.random((40, 3)).astype(np.float32)
    lf = LightFilm(film)
    lf.add(xy, c)
    X, Y = np.meshgrid(np.arange(24) + 0.5, np.arange(20) + 0.5)
    brute = np.zeros((20, 24, 3))
    for (x, y), col in zip(xy.astype(np.float64), c.astype(np.float64), strict=True):
        brute += (filter1(film.filter, X - x) * filter1(film.filter, Y - y) * lf.norm)[..., None] * col
    np.testing.assert_allclose(lf.sum, brute, rtol=1e-12, atol=1e-15)
    # Over the positions within a pixel a splat adds its value on average (the camera samples'
    # filtered estimate of the same pixels has the same expectation).
    grid = (np.stack(np.meshgrid(np.arange(32), np.arange(32)), -1).reshape(-1, 2) + 0.5) / 32 + [12, 9]
    many = LightFilm(film)
    many.add(grid.astype(np.float32), np.ones((len(grid), 3), np.float32))
    np.testing.assert_allclose(many.sum.sum(axis=(0, 1)) / len(grid), 1.0, rtol=2e-3)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["camera"].update(type="thin_lens", aperture_radius=0.05, focus_distance=3.0), r"camera.type: .*thin_lens cameras"),
        (lambda d: d["lights"].append({"type": "directional", "direction": [0, -1, 0], "irradiance": 1}), r"lights\[0\]: .*directional"),
        (lambda d: d["lights"].append({"type": "environment", "radiance": 0.1}), r"lights\[0\]: integrator.type bdpt: environment"),
        (lambda d: d["materials"].update(white={"type": "rough_dielectric"}), r"materials.white: .*rough_dielectric is not supported"),
        (lambda d: d["integrator"].update(strategy=[1, 1]), r"integrator.strategy: \[1, 1\] is not a strategy"),
        (lambda d: d["integrator"].update(strategy=[3, 3]), r"integrator.strategy: \[3, 3\] is not a strategy"),
        (lambda d: d["integrator"].update(max_depth=17), r"integrator.max_depth"),
    ],
)
def test_what_bdpt_does_not_draw_is_refused_by_field(change, message):
    d = cornell(bdpt(4))
    d.setdefault("lights", [])
    change(d)
    with pytest.raises(SceneError, match=message):
        validate_scene(d)
