"""Surface maps (docs/surface-maps.md): normal maps, textured roughness and metallic, alpha masks, uv anisotropy.

* A flat normal map (0.5, 0.5, 1) renders what no map renders; a map of one
  constant tilt lights a diffuse plane under a directional light as the tilted
  plane would: ρ/π · E cos θ, θ between the tilted normal and the light, for a
  tilt along +u and one along +v (the tangent frame's handedness).
* The MikkTSpace-convention tangents (worker/tangents.py) of a uv-mapped quad in
  any orientation are its analytic ∂p/∂u with the right handedness (a mirrored
  uv layout flips the sign); on a uv sphere they are the analytic
  (cos φ, 0, −sin φ) away from the poles; a mesh's own `tangents` win.
* An alpha-masked quad between a directional light and a floor: its opaque half
  is seen by the camera and shadows the floor where the shadow's closed form puts
  it; its cut-out half is invisible and casts no shadow (the floor there has
  ρ/π · E cos θ). The geometry core's batch queries skip it too.
* A roughness texture of one value r renders as roughness r (GGX and Beckmann); a metallicRoughness
  texture whose B is 0 on one half and 1 on the other renders those halves as
  gltf_pbr with metallic 0 and 1.
* Anisotropic roughness (GGX and Beckmann) follows the surface's uv: a plane turned 90° about its
  normal with alpha_u and alpha_v exchanged renders the same highlight; without
  the exchange, a different one.
* Errors name the field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from tests.scenes import scene
from worker.render import render_frame
from worker.tangents import vertex_tangents

RHO, E = 0.5, 2.0


def constant(rgb) -> dict:
    """A texture of one value (a checkerboard of two equal colours: exact texels, no file)."""
    return {"type": "checkerboard", "color0": list(rgb), "color1": list(rgb)}


def floor_scene(material: dict, lights: list, width=16, spp=4, film=4.0, extra=()):
    """A floor (y = 0; +u along +x, +v along -z) seen straight down by an orthographic camera."""
    floor = {"type": "rectangle", "material": material, "transform": [{"scale": 10.0}, {"rotate_x": -90}]}
    cam = {"type": "orthographic", "eye": [0, 5, 0], "target": [0, 0, 0], "up": [0, 0, -1], "film_width": film}
    return scene([floor, *extra], lights=lights, cam=cam, width=width, height=width, spp=spp, max_depth=2)


def render(d) -> np.ndarray:
    image, _ = render_frame(validate_scene(d))
    return image.rgba


def sun(theta_deg: float, axis=(1.0, 0.0)) -> dict:
    """A directional light travelling down, tilted theta toward +x (axis (1, 0)) or +z (axis (0, 1))."""
    t = math.radians(theta_deg)
    return {"type": "directional", "direction": [axis[0] * math.sin(t), -math.cos(t), axis[1] * math.sin(t)], "irradiance": E}


def test_a_flat_normal_map_renders_as_no_map():
    ball = {"type": "sphere", "center": [0.6, 0.5, 0.3], "radius": 0.5, "material": "ball"}

    def picture(maps: dict):
        d = floor_scene({"type": "diffuse", "reflectance": RHO, **maps}, [sun(25.0)], width=24, spp=4, extra=[ball])
        d["materials"]["ball"] = {"type": "rough_plastic", "diffuse_reflectance": 0.4, "roughness": 0.4, **maps}
        d["integrator"]["max_depth"] = 4
        return render(d)

    plain = picture({})
    flat = picture({"normal_map": constant((0.5, 0.5, 1.0))})
    assert plain[..., 0].std() > 0.02  # the ball and its shadow: not a uniform picture
    np.testing.assert_allclose(flat, plain, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("axis,tilt,theta", [("u", 30.0, 0.0), ("u", 30.0, -30.0), ("v", 25.0, 40.0)])
def test_a_constant_tilt_map_equals_the_tilted_plane(axis, tilt, theta):
    a = math.radians(tilt)
    # tangent space (x along +u, y along +v, z the normal), encoded as (n + 1) / 2
    n_t = (math.sin(a), 0.0, math.cos(a)) if axis == "u" else (0.0, math.sin(a), math.cos(a))
    mat = {"type": "diffuse", "reflectance": RHO, "normal_map": constant([(c + 1) / 2 for c in n_t])}
    # world: +u is +x, +v is -z on this floor; the light tilts in the same plane as the normal
    light = sun(theta, (1.0, 0.0) if axis == "u" else (0.0, 1.0))
    n_w = np.array([math.sin(a), math.cos(a), 0.0]) if axis == "u" else np.array([0.0, math.cos(a), -math.sin(a)])
    to_light = -np.asarray(light["direction"])
    cos_t = float(n_w @ to_light / np.linalg.norm(to_light))
    got = render(floor_scene(mat, [light]))[..., 0]
    np.testing.assert_allclose(got, RHO / math.pi * E * cos_t, rtol=2e-4)
    # and not the untilted plane's: the map matters
    assert abs(cos_t - math.cos(math.radians(theta))) > 0.1


def rotation(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("mirrored", [False, True])
def test_mikktspace_tangents_of_a_quad_are_its_dp_du(mirrored):
    rng = np.random.default_rng(3)
    R = rotation(rng)
    quad = np.array([(0, 0, 0), (2, 0, 0), (2, 1, 0), (0, 1, 0)], np.float64) @ R.T  # 2 x 1, in any orientation
    uv = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64)
    if mirrored:
        uv[:, 0] = 1 - uv[:, 0]
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    t = vertex_tangents(quad[tris], None, uv[tris])
    dp_du = (R @ np.array([1.0, 0, 0])) * (-1 if mirrored else 1)
    np.testing.assert_allclose(t[..., :3].reshape(-1, 3), np.tile(dp_du, (6, 1)), atol=1e-6)
    # the bitangent w (n x t) runs along +v: up the quad's 1-long side, whichever way u runs
    n = R @ np.array([0, 0, 1.0])
    b = t[..., 3:4].reshape(-1, 1) * np.cross(n, t[..., :3].reshape(-1, 3))
    np.testing.assert_allclose(b, np.tile(R @ np.array([0, 1.0, 0]), (6, 1)), atol=1e-6)
    assert np.all(t[..., 3] == (-1 if mirrored else 1))


def test_mikktspace_tangents_of_a_uv_sphere_are_analytic():
    nu, nv = 48, 24
    phi = np.linspace(0, 2 * np.pi, nu + 1)
    theta = np.linspace(0, np.pi, nv + 1)  # from the bottom: v = theta / pi
    P, T = np.meshgrid(phi, theta, indexing="ij")
    pos = np.stack([np.sin(T) * np.sin(P), -np.cos(T), np.sin(T) * np.cos(P)], -1)  # u = phi / 2pi as sphere_uv's
    uv = np.stack([P / (2 * np.pi), T / np.pi], -1)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    pos_f, uv_f = pos.reshape(-1, 3), uv.reshape(-1, 2)
    t = vertex_tangents(pos_f[faces], pos_f[faces], uv_f[faces]).reshape(-1, 4)
    corner_phi = P.reshape(-1)[faces.reshape(-1)]
    corner_theta = T.reshape(-1)[faces.reshape(-1)]
    away = (corner_theta > 0.3) & (corner_theta < np.pi - 0.3)
    expected = np.stack([np.cos(corner_phi), np.zeros_like(corner_phi), -np.sin(corner_phi)], -1)
    err = np.degrees(np.arccos(np.clip(np.sum(t[:, :3] * expected, -1), -1, 1)))
    # the uv seam (u = 0 and u = 1 are different vertices) averages one side only: half a column off
    seam = (corner_phi < 1e-9) | (corner_phi > 2 * np.pi - 1e-9)
    assert err[away & ~seam].max() < 0.1, err[away & ~seam].max()
    assert err[away & seam].max() < 360.0 / nu / 2 + 0.1
    n = pos_f[faces].reshape(-1, 3)
    bit = t[away, 3:4] * np.cross(n[away], t[away, :3])  # along +v: increasing theta
    dv = np.stack([np.cos(corner_theta) * np.sin(corner_phi), np.sin(corner_theta), np.cos(corner_theta) * np.cos(corner_phi)], -1)
    assert np.all(np.sum(bit * dv[away], -1) > 0.99)


def test_a_meshs_own_tangents_are_used():
    """A mesh whose given tangent says +u runs along -x (contrary to its uvs): the tilt follows the given frame."""
    a = math.radians(30.0)
    mesh = {
        "type": "mesh",
        "vertices": [[-5, 0, 5], [5, 0, 5], [5, 0, -5], [-5, 0, -5]],
        "indices": [[0, 1, 2], [0, 2, 3]],
        "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]],
        "tangents": [[-1, 0, 0, -1]] * 4,  # -x, and w = -1 keeps the bitangent along -z (+v)
        "material": {"type": "diffuse", "reflectance": RHO, "normal_map": constant(((math.sin(a) + 1) / 2, 0.5, (math.cos(a) + 1) / 2))},
    }
    d = floor_scene({"type": "diffuse", "reflectance": 0.0}, [sun(30.0)])
    d["shapes"] = [mesh]
    got = render(d)[..., 0]
    # the normal tilts toward -x and the light comes from -x at 30 deg: head on, cos 0 (the uvs alone: cos 60)
    np.testing.assert_allclose(got, RHO / math.pi * E, rtol=2e-4)


def masked_scene(width=48):
    """A black quad at height 1 over [-1, 1]^2 whose u < 0.5 half (x < 0) is opaque and the rest cut out, a sun
    along (1, -1, 0) and a floor, seen from above over [-3, 3]^2."""
    blocker = {
        "type": "rectangle",
        "material": {
            "type": "diffuse",
            "reflectance": 0.0,
            "opacity": {"type": "checkerboard", "color0": 1.0, "color1": 0.0, "checks": [2, 1]},
            "alpha_cutoff": 0.5,
        },
        "transform": [{"rotate_x": -90}, {"translate": [0, 1.0, 0]}],
    }
    return floor_scene({"type": "diffuse", "reflectance": RHO}, [sun(45.0)], width=width, spp=1, film=6.0, extra=[blocker])


def test_an_alpha_mask_hides_the_cut_out_part_from_camera_and_shadow_rays():
    W = 48
    got = render(masked_scene(W))[..., 0]
    centres = (np.arange(W) + 0.5) / W * 6 - 3
    z, x = np.meshgrid(centres, centres, indexing="ij")  # rows run along +z, columns along +x
    inside = np.abs(z) < 1 - 0.1
    lit = RHO / math.pi * E * math.cos(math.radians(45.0))
    seen_blocker = inside & (x > -0.9) & (x < -0.1)  # the opaque half: black
    shadow = inside & (x > 0.1) & (x < 0.9)  # the floor behind the cut-out half, shadowed by the opaque half
    through = inside & (x > 1.1) & (x < 1.9)  # shadowed only if the cut-out half were there
    clear = (np.abs(z) > 1.1) | (x > 2.1) | (x < -1.1)
    assert seen_blocker.sum() > 80 and shadow.sum() > 80 and through.sum() > 80
    assert np.all(got[seen_blocker] == 0.0)
    assert np.all(got[shadow] == 0.0)
    np.testing.assert_allclose(got[through], lit, rtol=1e-4)
    np.testing.assert_allclose(got[clear], lit, rtol=1e-4)


def test_the_photon_mapper_sees_the_mask_as_the_path_tracer_does():
    """Photons and the gather's shadow rays go through the cut-out half; the opaque half blocks them."""
    W = 24
    d = masked_scene(W)
    d["integrator"] = {"type": "photon", "spp": 1, "photons": 20000}
    got = render(d)[..., 0]
    path = render(masked_scene(W))[..., 0]
    np.testing.assert_allclose(got, path, atol=0.01 * path.max())  # the direct light: the same shadow rays


def test_the_geometry_cores_queries_skip_cut_out_hits():
    """scene_intersect / scene_occluded (the photon and volume integrators' queries) through RayQueries."""
    from worker.device import default_device
    from worker.geometry import GeometryBuffers, RayQueries
    from worker.scene_compile import compile_scene

    cs = compile_scene(validate_scene(masked_scene()))
    assert cs.alpha_masks.size
    q = RayQueries(default_device(), GeometryBuffers.build(cs.triangles, cs.spheres), masks=cs.alpha_masks)
    o = np.array([[-0.5, 3, 0.2], [0.5, 3, 0.2], [0.5, 3, 5.0]], np.float32)  # over the opaque half, the cut-out half, nothing
    d = np.tile(np.array([0, -1, 0], np.float32), (3, 1))
    t, _, _, _ = q.closest(o, d)
    np.testing.assert_allclose(t, [2.0, 3.0, 3.0], rtol=1e-5)  # the blocker at y = 1, else the floor at y = 0
    np.testing.assert_array_equal(q.occluded(o, d, tmax=2.5), [1, 0, 0])


@pytest.mark.parametrize("distribution", ["ggx", "beckmann"])
def test_a_constant_roughness_texture_is_that_roughness(distribution):
    balls = [{"type": "sphere", "center": [x, 0.5, 0], "radius": 0.45, "material": m} for x, m in ((-1.0, "a"), (0.0, "b"), (1.0, "c"))]

    def picture(rough: dict, plastic_rough: dict):
        d = scene(balls, lights=[sun(30.0), {"type": "environment", "radiance": 0.3}], width=32, height=16, spp=4, max_depth=4)
        d["camera"] = {"eye": [0, 0.8, 4], "target": [0, 0.5, 0], "up": [0, 1, 0], "fov": 40}
        d["materials"] = {
            "a": {"type": "rough_conductor", "material": "Cu", "distribution": distribution, **rough},
            "b": {"type": "rough_plastic", "diffuse_reflectance": [0.6, 0.2, 0.1], "distribution": distribution, **plastic_rough},
            "c": {"type": "rough_dielectric", "ior": 1.5, "distribution": distribution, **rough},
        }
        return render(d)

    tex = {"roughness_texture": constant((0.5, 0.5, 0.5))}
    # the rough plastic textured in both: a scalar roughness gives its base the rough coat's tabulated
    # transmittance, a texture the smooth coat's 1 - F (worker/rough_coat_transmittance.py), so the two differ
    plain = picture({"roughness": 0.5}, tex)
    textured = picture(tex, tex)
    assert plain[..., :3].mean() > 0.05
    np.testing.assert_allclose(textured, plain, rtol=1e-4, atol=1e-5)
    coated = picture({"roughness": 0.5}, {"roughness": 0.5})
    assert not np.allclose(coated, plain, rtol=1e-3)  # the plastic's coat table is in use


def test_a_metallic_roughness_texture_halves_equal_metallic_0_and_1():
    W = 16
    base = {"type": "gltf_pbr", "base_color": [0.9, 0.5, 0.2], "roughness": 0.4}
    lights = [sun(20.0), {"type": "environment", "radiance": 0.2}]

    def picture(**mat):
        d = floor_scene({**base, **mat}, lights, width=W, spp=8, film=4.0)
        d["integrator"]["max_depth"] = 3
        return render(d)

    # the floor's u runs 0..1 over x in [-10, 10]; the film sees x in [-2, 2]: u = 0.5 at x = 0.
    # B (metallic) is 0 where u < 0.5 and 1 beyond; G (roughness) is 1: the factor's own roughness.
    mr = {"type": "checkerboard", "color0": [0.0, 1.0, 0.0], "color1": [0.0, 1.0, 1.0], "checks": [2, 1]}
    textured = picture(metallic=1.0, metallic_roughness_texture=mr)
    dielectric, metal = picture(metallic=0.0), picture(metallic=1.0)
    assert abs(dielectric[..., 2].mean() - metal[..., 2].mean()) > 0.02
    left, right = slice(0, W // 2 - 1), slice(W // 2 + 1, W)
    np.testing.assert_allclose(textured[:, left], dielectric[:, left], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(textured[:, right], metal[:, right], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("distribution", ["ggx", "beckmann"])
def test_anisotropic_roughness_follows_the_uv_tangent(distribution):
    """Seen straight down with the sun 20 deg off toward +x: the half vector tilts along x, so the
    highlight depends on the alpha along x; f is evaluated exactly (a delta light, no noise)."""

    def picture(ax, ay, turn):
        mat = {"type": "rough_conductor", "material": "Al", "alpha_u": ax, "alpha_v": ay, "distribution": distribution}
        d = floor_scene(mat, [sun(20.0)], width=8, spp=1)
        d["shapes"][0]["transform"] = [{"rotate_z": turn}, {"scale": 10.0}, {"rotate_x": -90}]
        return render(d)[..., 0]

    a = picture(0.3, 0.05, 0.0)  # u along x: the wide lobe across the tilt
    b = picture(0.05, 0.3, 90.0)  # turned: u along z, so the wide one is alpha_v, along x again
    c = picture(0.05, 0.3, 0.0)  # the narrow lobe along x
    np.testing.assert_allclose(a, b, rtol=1e-4)
    assert a.mean() > 2.0 * c.mean()


@pytest.mark.parametrize(
    "material,integrator,message",
    [
        (
            {"type": "rough_conductor", "roughness": 0.3, "roughness_texture": constant((0.5, 0.5, 0.5))},
            "path",
            "roughness_texture: give one of roughness, alpha, alpha_u/alpha_v, roughness_texture",
        ),
        ({"type": "diffuse", "normal_map": constant((0.5, 0.5, 1.0))}, "photon", "material.normal_map: integrator.type photon"),
        ({"type": "diffuse", "alpha_cutoff": 1.5}, "path", "alpha_cutoff"),
        ("emission_texture", "path", "emission_texture: multiplies emission, which is not given"),
        ("emission_texture", "volume", "shapes[0].emission_texture: integrator.type volume"),
    ],
)
def test_map_errors_name_the_field(material, integrator, message):
    d = floor_scene({"type": "diffuse"} if material == "emission_texture" else material, [sun(0.0)])
    if material == "emission_texture":
        d["shapes"][0]["emission_texture"] = HALF
        if integrator != "path":
            d["shapes"][0]["emission"] = 1.0
    if integrator == "photon":
        d["integrator"] = {"type": "photon", "spp": 1}
    if integrator == "volume":
        d["integrator"] = {"type": "volume", "spp": 1}
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert message in str(e.value)


def test_mesh_tangents_must_match_the_vertices():
    d = floor_scene({"type": "diffuse"}, [sun(0.0)])
    d["shapes"] = [{"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 0, 1]], "indices": [[0, 1, 2]], "tangents": [[1, 0, 0, 1]]}]
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert "tangents: must have one entry per vertex" in str(e.value)


HALF = {"type": "checkerboard", "color0": 1.0, "color1": 0.0, "checks": [2, 1]}  # 1 where u < 0.5, else 0


def test_an_emission_texture_is_seen_where_it_is():
    """Looking up at a downward emitter (+u along +x; the image's right is -x): E0 over x < 0, black over x > 0."""
    light = {
        "type": "rectangle",
        "material": {"type": "diffuse", "reflectance": 0.0},
        "emission": 4.0,
        "emission_texture": HALF,
        "transform": [{"rotate_x": 90}, {"translate": [0, 1, 0]}],
    }
    cam = {"type": "orthographic", "eye": [0, -2, 0], "target": [0, 1, 0], "up": [0, 0, -1], "film_width": 2.0}
    got = render(scene([light], cam=cam, width=16, height=16, spp=1, max_depth=1))[..., 0]
    np.testing.assert_allclose(got[:, 9:], 4.0, rtol=1e-6)
    np.testing.assert_allclose(got[:, :7], 0.0, atol=1e-7)


def test_an_emission_texture_lights_as_the_emitter_it_describes():
    """A 2 x 2 emitter whose texture is 1 on one half and 0 on the other lights the floor as a 1 x 2
    emitter over that half does: next-event estimation samples it with the texture (BSDF-sampled hits too)."""

    def picture(light: dict) -> np.ndarray:
        d = floor_scene({"type": "diffuse", "reflectance": RHO}, [], width=16, spp=64, film=8.0, extra=[light])
        d["integrator"]["max_depth"] = 2
        return render(d)[..., 0]

    down = [{"rotate_x": 90}, {"translate": [0, 1.0, 0]}]
    textured = picture(
        {
            "type": "rectangle",
            "material": {"type": "diffuse", "reflectance": 0.0},
            "emission": 3.0,
            "emission_texture": HALF,
            "transform": down,
        }
    )
    half = picture(
        {
            "type": "rectangle",
            "material": {"type": "diffuse", "reflectance": 0.0},
            "emission": 3.0,
            "transform": [{"scale": [0.5, 1, 1]}, {"translate": [-0.5, 0, 0]}, *down],
        }
    )
    centres = (np.arange(16) + 0.5) / 16 * 8 - 4
    z, x = np.meshgrid(centres, centres, indexing="ij")
    # not under the emitters (the camera sees their black backs), nor next to them (grazing light: the noisiest pixels)
    outside = np.hypot(np.maximum(np.abs(x) - 1, 0), np.maximum(np.abs(z) - 1, 0)) > 0.9
    a, b = textured[outside], half[outside]
    assert b.mean() > 0.01 and a[x[outside] < 0].mean() > 2 * a[x[outside] > 0].mean()  # lit from the emitting half
    np.testing.assert_allclose(a.mean(), b.mean(), rtol=0.03)
    np.testing.assert_allclose(a, b, rtol=0.5, atol=0.05 * b.max())  # 64 spp: pixel noise up to ~40 %


def test_the_committed_example_maps_are_what_their_script_writes_and_the_example_uses_them():
    import importlib.util
    import json
    from pathlib import Path

    import OpenImageIO as oiio

    from worker.assets import AssetSource
    from worker.scene_compile import compile_scene

    examples = Path(__file__).resolve().parents[1] / "examples"
    spec = importlib.util.spec_from_file_location("make_material_maps", examples / "textures" / "make_material_maps.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for name, pixels in (("roughness-stripes.png", mod.roughness_stripes()), ("normal-bumps.png", mod.normal_bumps())):
        committed = np.asarray(oiio.ImageBuf(str(examples / "textures" / name)).get_pixels(oiio.UINT8))
        np.testing.assert_array_equal(committed.reshape(pixels.shape), pixels)
    normals = mod.normal_bumps().astype(np.float64) / 255 * 2 - 1
    assert np.abs(np.linalg.norm(normals, axis=-1) - 1).max() < 0.02 and normals[..., 2].min() > 0.3  # unit, facing out
    d = json.loads((examples / "materials.json").read_text())
    sc = validate_scene(d)
    cs = compile_scene(sc, AssetSource(base_dir=examples))
    assert len(cs.material_maps) == 3  # the striped roughness, the normal map, the brushed aluminium's uv frame
    assert {"striped-silver", "bumpy-plastic"} <= set(d["materials"])


def _sphere_highlight_f64(x, y, wi, ax, ay, pole) -> np.ndarray:
    """E f cos θi of a unit sphere at the origin (F = 1, GGX, Smith's separable G) seen along -z at (x, y), lit from
    wi, its alpha_u along pole × n (the tangent of the sphere's u around that pole), in float64."""
    from tests.test_microfacet import ggx_D_f64, ggx_lambda_f64

    n = np.stack([x, y, np.sqrt(np.clip(1 - x**2 - y**2, 0, None))], -1)
    t = np.cross(np.asarray(pole, float), n)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    b = np.cross(n, t)
    local = lambda w: np.stack([(w * t).sum(-1), (w * b).sum(-1), (w * n).sum(-1)], -1)  # noqa: E731
    wo_l, wi_l = local(np.broadcast_to([0.0, 0.0, 1.0], n.shape)), local(np.broadcast_to(wi, n.shape))
    h = wo_l + wi_l
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    g = 1 / (1 + ggx_lambda_f64(wo_l, ax, ay)) / (1 + ggx_lambda_f64(wi_l, ax, ay))
    return E * ggx_D_f64(h, ax, ay) * g / (4 * wo_l[..., 2])


def test_an_analytic_spheres_anisotropy_runs_along_its_u_around_world_y():
    """The analytic sphere's uv frame (kernels/scene/surface_maps.cl surface_uv_tangent): alpha_u along y × n, the
    tangent of sphere_uv's u, as the closed form says pixel by pixel (each pixel's 8 × 8 points averaged); Mitsuba's
    sphere runs it around its own z axis (dp/du), which differs here by more than 2× in some pixels: the importer warns unless
    the Mitsuba sphere's to_world sends z to ±y (bench/scene_fuzz.py round 8, 8045; tests/test_import_mitsuba.py)."""
    ax, ay, width, film = 0.12, 0.45, 24, 2.4
    wi = np.array([0.35, 0.25, 1.0]) / np.linalg.norm([0.35, 0.25, 1.0])
    metal = {"type": "rough_conductor", "base_color": [1, 1, 1], "alpha_u": ax, "alpha_v": ay}
    ball = {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": metal}
    cam = {"type": "orthographic", "eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0], "film_width": film}
    light = {"type": "directional", "direction": (-wi).tolist(), "irradiance": E}
    img = render(scene([ball], lights=[light], cam=cam, width=width, height=width, spp=64, max_depth=2))[..., 0]
    k = 8  # points per pixel side: pixel (row i, column j) covers x in film (j / width - 1/2), y in film (1/2 - i / width)
    s = (np.arange(width * k) + 0.5) / (width * k) * film - film / 2
    X, Y = np.meshgrid(s, -s)
    inside = X**2 + Y**2 < 0.9**2
    lit = np.where(inside, X * wi[0] + Y * wi[1] + np.sqrt(np.clip(1 - X**2 - Y**2, 0, None)) * wi[2], 0.0) > 0.1
    whole = (inside & lit).reshape(width, k, width, k).all(axis=(1, 3))  # pixels wholly on the lit sphere
    xs, ys = np.where(inside, X, 0.5), np.where(inside, Y, 0.5)  # off the sphere: any point on it (dropped below)
    want, mitsubas = (
        np.where(inside, _sphere_highlight_f64(xs, ys, wi, ax, ay, pole), 0).reshape(width, k, width, k).mean(axis=(1, 3))
        for pole in ((0, 1, 0), (0, 0, 1))
    )
    assert whole.sum() > 200
    np.testing.assert_allclose(img[whole], want[whole], rtol=0.01, atol=0.002 * want.max())
    np.testing.assert_allclose(img[whole].mean(), want[whole].mean(), rtol=2e-3)
    assert np.abs(mitsubas[whole] / want[whole] - 1).max() > 0.3  # the pole matters: this sphere tells the two apart
