"""The new lights against closed forms: an HDR environment image, spot and directional lights.

* A convex diffuse sphere under a uniform sky sees the sky over its whole
  hemisphere: its radiance is ρ·L exactly, whether the sky is a constant
  `radiance` or an image of that colour (and however the image is rotated).
* An image with a small, bright sun: the path tracer with next-event estimation
  and MIS, and BSDF sampling alone (``PATH_BSDF_ONLY``, no light-sampling code at
  all), are independent estimators of the same image; their means agree, and
  light sampling is the less noisy one.
* A spot light above a diffuse floor: the floor's radiance is
  ρ/π · I · falloff(θ) · cos θ / d² (Mitsuba's falloff: 1 to beam_width, linear in
  angle to 0 at cutoff_angle), pixel by pixel (the orthographic camera maps
  pixels to floor points exactly).
* A directional light: a plane tilted θ from it has radiance ρ/π · E cos θ, with
  an angular radius too (the disk's irradiance is E facing it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.imaging.assemble import FilmAccumulator
from service.scene import validate_scene
from service.scene.tiles import tile_grid
from tests.scenes import camera, scene
from worker.assets import AssetSource
from worker.integrators.path import PathTracer
from worker.render import SceneRenderer, render_frame


def write_exr(path, image) -> None:
    import OpenImageIO as oiio

    image = np.ascontiguousarray(image, np.float32)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(image.shape[1], image.shape[0], 3, oiio.FLOAT))
    out.write_image(image)
    out.close()


def render(d, assets=None, **path_kw):
    sc = validate_scene(d)
    if not path_kw:
        image, _ = render_frame(sc, assets)
        return image.rgba
    r = SceneRenderer(sc, assets)
    r.integrator = PathTracer(r.device, sc, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, r.compiled.camera, **path_kw)
    acc = FilmAccumulator(sc.film)
    for t in tile_grid(sc.film):
        acc.add(r.render_tile(t))
    return acc.image().rgba


RHO = 0.5


def sphere_under(light, spp=64):
    ball = {"type": "sphere", "radius": 1.0, "material": {"type": "diffuse", "reflectance": RHO}}
    return scene([ball], lights=[light], cam=camera((0, 0, 4), (0, 0, 0), fov=32), spp=spp, max_depth=2, width=24, height=24)


@pytest.mark.parametrize(
    "extra", [{}, {"rotation": [{"rotate_x": 30}, {"rotate_y": 70}]}, {"scale": 4.0}], ids=["plain", "rotated", "scaled"]
)
def test_diffuse_sphere_under_a_constant_image_map_is_rho_times_L(tmp_path, extra):
    colour = np.array([0.8, 0.5, 0.2], np.float32)
    write_exr(tmp_path / "flat.exr", np.broadcast_to(colour, (16, 32, 3)))
    L = colour * extra.get("scale", 1.0)
    rgba = render(sphere_under({"type": "environment", "file": "flat.exr", **extra}), AssetSource(tmp_path))
    rgb, a = rgba[..., :3], rgba[..., 3]
    inside, outside = a > 0.999, a < 1e-6
    assert inside.sum() > 100 and outside.sum() > 100
    # every pixel of the ball: rho L within its noise (64 spp of a cosine-weighted integral of a constant)
    np.testing.assert_allclose(rgb[inside].mean(axis=0), RHO * L, rtol=0.01)
    np.testing.assert_allclose(rgb[inside], np.broadcast_to(RHO * L, rgb[inside].shape), rtol=0.08)
    np.testing.assert_allclose(rgb[outside], np.broadcast_to(L, rgb[outside].shape), rtol=1e-5)  # the sky itself


def test_an_image_map_and_the_constant_radiance_give_the_same_picture(tmp_path):
    write_exr(tmp_path / "flat.exr", np.full((8, 16, 3), 0.6, np.float32))
    img = render(sphere_under({"type": "environment", "file": "flat.exr"}, spp=128), AssetSource(tmp_path))
    const = render(sphere_under({"type": "environment", "radiance": 0.6}, spp=128))
    inside = const[..., 3] > 0.999
    assert abs(img[inside, :3].mean() / const[inside, :3].mean() - 1.0) < 0.01


def sun_sky(w=64, h=32) -> np.ndarray:
    """A dim gradient sky and a small sun (a 3×3-texel square of radiance 60) high in the sky."""
    img = np.empty((h, w, 3), np.float32)
    img[...] = np.linspace(0.6, 0.1, h, dtype=np.float32)[:, None, None] * np.array([0.6, 0.8, 1.0], np.float32)
    img[6:9, 40:43] = (60.0, 55.0, 45.0)
    return img


def sun_scene():
    shapes = [
        {"type": "rectangle", "material": {"type": "diffuse", "reflectance": 0.6}, "transform": [{"scale": 3.0}, {"rotate_x": -90}]},
        {"type": "sphere", "center": [0, 0.6, 0], "radius": 0.6, "material": {"type": "diffuse", "reflectance": [0.7, 0.5, 0.3]}},
    ]
    return scene(
        shapes,
        lights=[{"type": "environment", "file": "sun.exr", "rotation": [{"rotate_y": 25}]}],
        cam=camera((0, 2.5, 4.5), (0, 0.4, 0), fov=40),
        width=32,
        height=32,
        spp=512,
        max_depth=3,
        rr_depth=10,
        sampler="independent",  # no stratification of the BSDF samples: variances compare as the estimators'
    )


def test_envmap_light_sampling_with_mis_agrees_with_bsdf_sampling_alone(tmp_path):
    write_exr(tmp_path / "sun.exr", sun_sky())
    assets = AssetSource(tmp_path)
    runs = {}
    for seed in (0, 1):
        d = sun_scene()
        d["integrator"]["seed"] = seed
        runs["mis", seed] = render(d, assets)
        runs["bsdf", seed] = render(d, assets, prelude="#define PATH_BSDF_ONLY 1")
    floor = runs["mis", 0][..., 3] > 0.999  # the sky pixels themselves are the same lookups in both
    m = (runs["mis", 0] + runs["mis", 1])[floor, :3].mean(axis=0)
    b = (runs["bsdf", 0] + runs["bsdf", 1])[floor, :3].mean(axis=0)
    # the sun's light dominates: a different pdf or a missing MIS weight shows as a several-% bias
    np.testing.assert_allclose(m, b, rtol=0.02)

    # and importance sampling is what makes it converge: far less noise (seed to seed) than BSDF sampling
    def noise(kind):
        return float(np.median(np.abs(runs[kind, 0] - runs[kind, 1])[floor, :3]))

    assert noise("mis") < 0.5 * noise("bsdf")


def envmap_direction(u, v, rotation):
    """World direction of image coordinates (u, v) turned by the light's rotation (the documented mapping)."""
    th, ph = math.pi * v, 2 * math.pi * u
    local = np.array([math.sin(th) * math.sin(ph), math.cos(th), -math.sin(th) * math.cos(ph)])
    light = validate_scene(scene([], lights=[{"type": "environment", "radiance": 1.0}])).lights[0]
    light = light.model_validate({"type": "environment", "file": "x.exr", "rotation": rotation})
    return light.rotation_matrix() @ local


@pytest.mark.parametrize("rotation", [[], [{"rotate_y": 90}], [{"rotate_x": 20}, {"rotate_y": -130}]], ids=["plain", "y90", "xy"])
def test_the_envmap_sun_casts_its_shadow_where_its_direction_says(tmp_path, rotation):
    """A black ball on a white floor under a sky that is all sun: the shadow lies opposite the
    sun's direction (of the documented (u, v) mapping and rotation), so sampling, lookup and
    rotation agree with each other and with the contract."""
    sky = np.full((32, 64, 3), 0.01, np.float32)
    sky[10:12, 15:17] = 400.0  # centred at u = 16/64, v = 11/32
    write_exr(tmp_path / "sun.exr", sky)
    D = envmap_direction(16 / 64, 11 / 32, rotation)  # toward the sun
    assert D[1] > 0.3
    c = np.array([0.0, 0.5, 0.0])
    shadow = c - (c[1] / D[1]) * D  # the floor point whose ray to the sun hits the ball's centre
    lit = c + (c[1] / D[1]) * D * np.array([1, -1, 1])  # its mirror image about the ball's foot: in the sun
    d = floor_scene([{"type": "environment", "file": "sun.exr", "rotation": rotation}], width=48, spp=64, film=6.0)
    d["shapes"].append({"type": "sphere", "center": c.tolist(), "radius": 0.45, "material": {"type": "diffuse", "reflectance": 0.0}})
    lum = render(d, AssetSource(tmp_path))[..., :3].mean(axis=-1)

    def at(p):  # floor_points' mapping: column from x, row from z
        return lum[int((p[2] + 3.0) / 6.0 * 48), int((p[0] + 3.0) / 6.0 * 48)]

    assert at(shadow) < 0.2 * at(lit)


def floor_scene(lights, width=48, spp=16, film=4.0):
    """A diffuse floor (y = 0, reflectance RHO) seen straight down by an orthographic camera of `film` world units."""
    floor = {"type": "rectangle", "material": {"type": "diffuse", "reflectance": RHO}, "transform": [{"scale": 10.0}, {"rotate_x": -90}]}
    cam = {"type": "orthographic", "eye": [0, 5, 0], "target": [0, 0, 0], "up": [0, 0, -1], "film_width": film}
    return scene([floor], lights=lights, cam=cam, width=width, height=width, spp=spp, max_depth=2)


def floor_points(width, film, sub=4):
    """World (x, z) of `sub`² points in each pixel of floor_scene's image: (rows, cols, sub², 2)."""
    s = (np.arange(sub) + 0.5) / sub
    px = (np.arange(width)[:, None] + s[None, :]).reshape(-1) / width  # film fraction, sub-positions per pixel
    x = (px * 2 - 1) * film / 2  # image right is +x (camera right = forward x up = (0,-1,0) x (0,0,-1))
    z = (px * 2 - 1) * film / 2  # image down is +z (camera up is -z)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    pts = np.stack([xx, zz], axis=-1).reshape(width, sub, width, sub, 2).transpose(0, 2, 1, 3, 4)
    return pts.reshape(width, width, sub * sub, 2)


def mitsuba_spot_falloff(cos_t, cutoff_deg, beam_deg):
    theta = np.arccos(np.clip(cos_t, -1, 1))
    cutoff, beam = math.radians(cutoff_deg), math.radians(beam_deg)
    f = np.where(cos_t >= math.cos(beam), 1.0, (cutoff - theta) / (cutoff - beam))
    return np.where(cos_t > math.cos(cutoff), f, 0.0)


def test_spot_light_irradiance_follows_the_falloff_in_closed_form():
    h, I, cutoff, beam, film, W = 1.5, 5.0, 40.0, 25.0, 4.0, 48
    light = {"type": "spot", "position": [0, h, 0], "direction": [0, -1, 0], "intensity": I, "cutoff_angle": cutoff, "beam_width": beam}
    rgba = render(floor_scene([light], width=W, film=film))
    p = floor_points(W, film)
    d2 = p[..., 0] ** 2 + p[..., 1] ** 2 + h * h
    cos_t = h / np.sqrt(d2)
    expected = (RHO / math.pi * I * mitsuba_spot_falloff(cos_t, cutoff, beam) * cos_t / d2).mean(axis=-1)
    got = rgba[..., 0]
    lit = expected > 0.02 * expected.max()
    assert lit.sum() > 500
    np.testing.assert_allclose(got[lit], expected[lit], rtol=0.01, atol=2e-4)
    assert np.abs(got[~lit]).max() < 0.03 * expected.max()  # the cone's edge is where Mitsuba puts it
    # the falloff region (between beam and cutoff) is tested, not just the full beam
    theta = np.degrees(np.arccos(h / np.sqrt(d2.mean(axis=-1))))
    assert ((theta > beam + 2) & (theta < cutoff - 2) & lit).sum() > 100


def test_a_narrow_spot_beside_a_stronger_point_light_is_picked_often_enough_and_stays_in_closed_form():
    """Light selection is a defensive mixture (worker/scene_compile.py `selection_weights`): by power alone, a 5-8
    degree spot beside a point light of 30x its power was picked once in ~30 samples, and the floor it lights was
    lit by rare large samples (bench/scene_fuzz.py 8032, 8040, 9101: blocks 3.5-4.6x the noise against Mitsuba).
    Now each of the two lights is picked at least a quarter of the time; the floor is still the sum of the two
    closed forms (the estimator divides by the pmf it sampled with), and each pixel's noise in the spot is what a
    pmf of ~0.27 gives (its relative rms ~0.2 at 64 spp; by power, 0.033: ~0.7)."""
    from worker.scene_compile import compile_scene

    h, I, cutoff, beam, film, W, Ip, xp = 1.5, 5.0, 8.0, 5.0, 1.0, 48, 0.5, 2.5
    spot = {"type": "spot", "position": [0, h, 0], "direction": [0, -1, 0], "intensity": I, "cutoff_angle": cutoff, "beam_width": beam}
    point = {"type": "point", "position": [xp, h, 0], "intensity": Ip}
    d = floor_scene([spot, point], width=W, film=film, spp=64)
    cs = compile_scene(validate_scene(d))
    kinds, pmf = cs.lights[:, 0, 0], cs.lights[:, 0, 3].astype(np.float64)
    spot_power = 2 * math.pi * (1 - 0.5 * (math.cos(math.radians(cutoff)) + math.cos(math.radians(beam)))) * I
    by_power = spot_power / (spot_power + 4 * math.pi * Ip)
    assert by_power < 0.04 and abs(pmf.sum() - 1) < 1e-6
    assert pmf.min() > 0.25 and abs(pmf.min() - (0.5 * by_power + 0.25)) < 1e-5, (kinds, pmf)
    rgba = render(d)
    p = floor_points(W, film)
    d2 = p[..., 0] ** 2 + p[..., 1] ** 2 + h * h
    cos_t = h / np.sqrt(d2)
    dp2 = (p[..., 0] - xp) ** 2 + p[..., 1] ** 2 + h * h
    expected = (RHO / math.pi * (I * mitsuba_spot_falloff(cos_t, cutoff, beam) * cos_t / d2 + Ip * h / np.sqrt(dp2) / dp2)).mean(axis=-1)
    in_spot = mitsuba_spot_falloff(cos_t, cutoff, beam).min(axis=-1) > 0.99  # whole pixels in the beam
    assert in_spot.sum() > 80
    got = rgba[..., 0]
    assert abs(got[in_spot].mean() / expected[in_spot].mean() - 1) < 0.06  # (~3 sigma of ~110 pixels)
    rel_rms = float(np.sqrt(np.mean((got[in_spot] / expected[in_spot] - 1) ** 2)))
    assert rel_rms < 0.4, rel_rms  # (expected ~0.2; the power pmf: ~0.7)
    outside = mitsuba_spot_falloff(cos_t, cutoff, beam).max(axis=-1) == 0  # the point light alone
    np.testing.assert_allclose(got[outside].mean(), expected[outside].mean(), rtol=0.03)


@pytest.mark.parametrize("tilt", [0.0, 35.0, 70.0])
@pytest.mark.parametrize("radius", [0.0, 4.0])
def test_directional_light_gives_E_cos_theta(tilt, radius):
    E = 2.0
    t = math.radians(tilt)
    light = {"type": "directional", "direction": [math.sin(t), -math.cos(t), 0.0], "irradiance": E, "angular_radius": radius}
    rgba = render(floor_scene([light], width=16, spp=64 if radius else 4))
    np.testing.assert_allclose(rgba[..., 0].mean(), RHO / math.pi * E * math.cos(t), rtol=0.01 if radius else 1e-4)
    np.testing.assert_allclose(rgba[..., 0], RHO / math.pi * E * math.cos(t), rtol=0.05 if radius else 1e-4)


def test_soft_sun_shadow_has_a_penumbra_and_the_hard_one_none():
    """A black blocker at height 1 over x < 0, the sun travelling along (1, -1, 0): the shadow's edge
    falls at x = 1; a sun of angular radius 8 deg spreads it over about 2 sqrt(2) tan 8 / cos 45 = 0.56
    world units (9 pixels), a hard sun over none."""
    blocker = {
        "type": "rectangle",
        "material": {"type": "diffuse", "reflectance": 0.0},
        "transform": [{"rotate_x": -90}, {"translate": [-1.0, 1.0, 0]}],
    }

    def shadow_row(radius):
        light = {"type": "directional", "direction": [1, -1, 0], "irradiance": 2.0, "angular_radius": radius}
        d = floor_scene([light], width=64, spp=64)
        d["shapes"].append(blocker)
        return render(d)[32, 32:, 0]  # x > 0: the floor in view

    full = RHO / math.pi * 2.0 * math.cos(math.pi / 4)

    def partial(row):
        return int(((row > 0.05 * full) & (row < 0.95 * full)).sum())

    hard, soft = shadow_row(0.0), shadow_row(8.0)
    assert hard[:10].max() < 1e-6 and hard[-10:].min() > 0.99 * full
    assert partial(hard) <= 1
    assert 6 <= partial(soft) <= 12


@pytest.mark.parametrize("kind", ["spot", "directional"])
def test_the_photon_mapper_draws_spot_and_directional_lights_in_closed_form(kind):
    """Direct light carried by photons alone (``direct_lighting: photons``): the density estimate
    of the floor's irradiance is the closed form (the emission's directions and powers are right)."""
    h, I, cutoff, beam, E, tilt = 1.5, 5.0, 40.0, 25.0, 2.0, math.radians(30)
    if kind == "spot":
        light = {"type": "spot", "position": [0, h, 0], "direction": [0, -1, 0], "intensity": I, "cutoff_angle": cutoff, "beam_width": beam}
    else:
        light = {"type": "directional", "direction": [math.sin(tilt), -math.cos(tilt), 0.0], "irradiance": E}
    d = floor_scene([light], width=24, film=3.0)
    d["shapes"][0]["transform"] = [{"scale": 2.0}, {"rotate_x": -90}]  # a small floor: few photons miss it
    d["integrator"] = {
        "type": "photon",
        "spp": 4,
        "photons": 400_000,
        "nearest": 64,
        "max_depth": 1,
        "direct_lighting": "photons",
        "radius": 0.08,
    }
    rgba = render(d)
    p = floor_points(24, 3.0)
    if kind == "spot":
        d2 = p[..., 0] ** 2 + p[..., 1] ** 2 + h * h
        cos_t = h / np.sqrt(d2)
        expected = (RHO / math.pi * I * mitsuba_spot_falloff(cos_t, cutoff, beam) * cos_t / d2).mean(axis=-1)
        inner = np.degrees(np.arccos(h / np.sqrt(d2.mean(axis=-1)))) < beam - 3  # away from the falloff's kink (blurred)
    else:
        expected = np.full((24, 24), RHO / math.pi * E * math.cos(tilt))
        inner = np.ones((24, 24), bool)
        inner[[0, -1], :] = inner[:, [0, -1]] = False
    rel = np.abs(rgba[..., 0] - expected)[inner] / expected[inner]
    assert inner.sum() > 50
    assert rel.mean() < 0.03, rel.mean()
