"""The volume integrator on the device against closed forms and an independent numpy marcher.

* Beer–Lambert: a slab of constant density with opacity a per reference step
  Δs_ref has extinction κ = −ln(1 − a)/Δs_ref; a ray crossing it over length L
  gets opacity 1 − e^{−κL} and radiance rgb(1 − e^{−κL}) + e^{−κL} L_env, for
  every step size (the opacity correction), with or without jitter.
* Front to back (device) equals back-to-front "over" compositing (Porter & Duff 1984) of the
  same samples (tests/volume_reference.py, numpy/scipy) on random volumes,
  including a transformed volume and gradient Blinn-Phong shading.
* Early ray termination at opacity θ changes a sample by at most (1 − θ)
  times the largest radiance any source can contribute.
* An opaque box half inside the volume ends the march at its depth: samples
  match a march truncated there plus the box's closed-form direct lighting,
  times the volume's transmittance toward the light (the numpy march of the
  shadow ray), or without it when ``shadows`` is false.
* Empty-space skipping (4³ blocks whose densities all map to opacity 0) changes
  no sample, and the block density ranges cover every trilinear footprint.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from tests.volume_reference import Marcher, camera_rays, device_samples, slab, volume_scene


def _grid_points(rng, k, lo=0.0, hi=1.0):
    """Random control points on the transfer table's nodes (multiples of 1/16 of the range)."""
    d = np.sort(rng.choice(np.arange(1, 16), size=k - 2, replace=False)) / 16.0
    d = lo + (hi - lo) * np.concatenate([[0.0], d, [1.0]])
    rgb = rng.uniform(0.0, 1.0, (k, 3))
    a = rng.uniform(0.0, 0.6, k)
    a[0] = 0.0
    return [[float(x), *map(float, c), float(y)] for x, c, y in zip(d, rgb, a, strict=False)]


@pytest.mark.parametrize("step", [0.7, 0.1, 0.023, 0.004])
def test_constant_slab_matches_beer_lambert(device, tmp_path, step):
    a, ref, thickness, rgb, env = 0.3, 0.2, 0.5, (0.9, 0.5, 0.2), 0.25
    kappa = -math.log(1.0 - a) / ref
    d = volume_scene(
        width=16,
        height=12,
        spp=2,
        jitter=True,
        step=step,
        reference_step=ref,
        bounds={"min": [-6, -6, -thickness / 2], "max": [6, 6, thickness / 2]},
        transfer={"points": [[0.0, *rgb, a], [2.0, *rgb, a]]},
        early_termination=1.0,
        lights=[{"type": "environment", "radiance": env}],
        cam={"eye": [0.2, -0.1, 3.0], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 50.0},
    )
    out = device_samples(d, np.ones((3, 4, 5), np.float32), tmp_path)
    _, dirs = camera_rays(out["scene"], out["film"])
    L = thickness / np.abs(dirs[..., 2])
    alpha = 1.0 - np.exp(-kappa * L)
    got = out["radiance"]
    np.testing.assert_allclose(got[..., 3], alpha, rtol=2e-5, atol=2e-6)
    for c in range(3):
        np.testing.assert_allclose(got[..., c], rgb[c] * alpha + (1 - alpha) * env, rtol=2e-5, atol=2e-6)
    # the film positions were jittered, so the path lengths differ from sample to sample
    assert np.ptp(L) > 0.01


CASES = {
    "plain": {},
    "transformed": {"transform": [{"scale": [1.2, 0.7, 0.9]}, {"rotate_y": 35}, {"rotate_x": -20}, {"translate": [0.1, -0.05, 0.2]}]},
    "shaded-headlight": {"shading": {"kd": 0.7, "ks": 0.4, "exponent": 12, "ambient": 0.2}},
    "shaded-point-lights": {
        "shading": {"kd": 0.6, "ks": 0.3, "exponent": 30, "ambient": 0.1},
        "_lights": [
            {"type": "point", "position": [2, 2, 2], "intensity": [3, 2, 1]},
            {"type": "point", "position": [-2, 0.5, 1], "intensity": 1.5},
        ],
    },
    "colormap": {
        "transfer": {"colormap": "viridis", "opacity": [[0.0, 0.0], [0.5, 0.4], [1.0, 0.2]], "range": [0.0, 1.0]},
        "density_scale": 1.3,
    },
}


@pytest.mark.parametrize("case", list(CASES))
def test_front_to_back_equals_back_to_front(device, tmp_path, case):
    rng = np.random.default_rng(list(CASES).index(case) + 11)
    grid = rng.uniform(0.0, 1.0, (7, 9, 11)).astype(np.float32)
    extra = dict(CASES[case])
    lights = extra.pop("_lights", [{"type": "environment", "radiance": [0.1, 0.2, 0.3]}])
    kw = {"transfer": {"points": _grid_points(rng, 5)}, "step": 0.043, "reference_step": 0.3, "early_termination": 1.0, **extra}
    d = volume_scene(width=20, height=16, lights=lights, **kw)
    out = device_samples(d, grid, tmp_path)
    scene = out["scene"]
    march = Marcher(scene, grid)
    env = scene.environment().radiance if scene.environment() else (0.0, 0.0, 0.0)
    o, dirs = camera_rays(scene, out["film"][0])
    want = np.zeros((16, 20, 4))
    for y in range(16):
        for x in range(20):
            rgb, alpha = march.ray(o[y, x], dirs[y, x], background=env)
            want[y, x] = (*rgb, alpha)
    got = out["radiance"][0]
    assert (want[..., 3] > 0.2).sum() > 50, "most rays should cross the volume"
    np.testing.assert_allclose(got, want, atol=2e-5, rtol=0)
    # coverage is the accumulated opacity where no surface is hit
    assert np.abs(got[..., 3] - want[..., 3]).max() < 1e-4


@pytest.mark.parametrize("threshold", [0.9, 0.99])
def test_early_termination_changes_pixels_by_less_than_its_threshold(device, tmp_path, threshold):
    rng = np.random.default_rng(5)
    grid = rng.uniform(0.3, 1.0, (10, 10, 10)).astype(np.float32)
    points = _grid_points(rng, 6)
    for p in points[1:]:
        p[4] = 0.5 + 0.5 * p[4]  # dense: most rays reach the threshold
    env = 0.8
    kw = dict(
        transfer={"points": points},
        step=0.02,
        reference_step=0.2,
        lights=[{"type": "environment", "radiance": env}],
        width=20,
        height=16,
        spp=2,
        jitter=True,
    )
    full = device_samples(volume_scene(early_termination=1.0, **kw), grid, tmp_path)["radiance"]
    cut = device_samples(volume_scene(early_termination=threshold, **kw), grid, tmp_path)["radiance"]
    max_radiance = max(env, max(max(p[1:4]) for p in points))
    diff = np.abs(full - cut)
    bound = (1.0 - threshold) * max_radiance
    assert diff[..., :3].max() <= bound + 1e-5
    assert diff[..., 3].max() <= (1.0 - threshold) + 1e-5
    terminated = cut[..., 3] >= threshold
    assert terminated.mean() > 0.3, "the test needs rays that terminate"
    assert diff[terminated][..., :3].max() > 0.05 * bound, "termination should change something"
    assert diff[~terminated].max() < 1e-5, "rays that never reached the threshold are unchanged"


def test_opaque_box_ends_the_march_at_its_depth(device, tmp_path):
    rng = np.random.default_rng(3)
    grid = rng.uniform(0.0, 1.0, (8, 8, 8)).astype(np.float32)
    rho, I, light_pos = 0.6, 6.0, np.array([1.5, 2.5, 3.0])
    box_lo, box_hi = np.array([-0.4, -0.9, -0.3]), np.array([1.4, 0.2, 0.5])
    d = volume_scene(
        width=24,
        height=20,
        transfer={"points": _grid_points(rng, 5)},
        step=0.037,
        reference_step=0.5,
        early_termination=1.0,
        shapes=[{"type": "box", "min": box_lo.tolist(), "max": box_hi.tolist(), "material": {"type": "diffuse", "reflectance": rho}}],
        lights=[{"type": "point", "position": light_pos.tolist(), "intensity": I}],
    )
    out = device_samples(d, grid, tmp_path)
    d["volume"]["shadows"] = False
    unshadowed = device_samples(d, grid, tmp_path)["radiance"][0]
    scene = out["scene"]
    march = Marcher(scene, grid)
    o, dirs = camera_rays(scene, out["film"][0])
    t_in, t_out = slab(o, dirs, box_lo, box_hi)
    hit = (t_in <= t_out) & (t_in > 0)
    got = out["radiance"][0]
    want = np.zeros_like(got)
    want_unshadowed = np.zeros_like(got)
    shadowed = 0
    for y in range(20):
        for x in range(24):
            if hit[y, x]:
                t = t_in[y, x]
                p = o[y, x] + t * dirs[y, x]
                # the face the ray entered through: the axis whose slab entry is t_in
                with np.errstate(divide="ignore"):
                    ta = np.where(dirs[y, x] > 0, (box_lo - o[y, x]) / dirs[y, x], (box_hi - o[y, x]) / dirs[y, x])
                axis = int(np.argmax(ta))
                n = np.zeros(3)
                n[axis] = -np.sign(dirs[y, x, axis])
                wl = light_pos - p
                dist2 = wl @ wl
                cos = max(0.0, n @ wl / math.sqrt(dist2))
                Ls = rho / math.pi * I * cos / dist2
                rgb, alpha = march.ray(o[y, x], dirs[y, x], t_end=t, background=(Ls, Ls, Ls))
                want_unshadowed[y, x] = (*rgb, 1.0)
                # the light reaches p through the volume: times its transmittance along p -> light
                T = 1.0 - march.ray(p, wl / math.sqrt(dist2), t_end=math.sqrt(dist2))[1] if cos > 0 else 1.0
                shadowed += T < 0.9
                rgb, alpha = march.ray(o[y, x], dirs[y, x], t_end=t, background=(Ls * T, Ls * T, Ls * T))
                want[y, x] = (*rgb, 1.0)
            else:
                rgb, alpha = march.ray(o[y, x], dirs[y, x], background=(0.0, 0.0, 0.0))
                want[y, x] = want_unshadowed[y, x] = (*rgb, alpha)
    assert hit.sum() > 60 and (~hit).sum() > 60 and shadowed > 30
    # pixels where the box starts inside the volume: the march really was cut short
    assert (want[hit][:, 3] == 1.0).all()
    np.testing.assert_allclose(got, want, atol=2e-5, rtol=0)  # 2.4e-6 here
    np.testing.assert_allclose(unshadowed, want_unshadowed, atol=2e-5, rtol=0)
    # the depth AOV of box pixels whose volume part stays below 1/2 opacity is the box's depth
    fwd = np.asarray(scene.camera.target) - np.asarray(scene.camera.eye)
    fwd /= np.linalg.norm(fwd)
    depth = t_in * (dirs @ fwd)
    alpha_front = np.array(
        [[march.ray(o[y, x], dirs[y, x], t_end=t_in[y, x])[1] if hit[y, x] else 1.0 for x in range(24)] for y in range(20)]
    )
    thin = hit & (alpha_front < 0.45)
    assert thin.sum() > 5
    np.testing.assert_allclose(out["aov0"][0][..., 0][thin], depth[thin], rtol=1e-4)


def test_empty_space_skipping_changes_nothing(device, tmp_path):
    rng = np.random.default_rng(8)
    n = 40
    z, y, x = np.meshgrid(*[np.arange(n)] * 3, indexing="ij")
    grid = np.zeros((n, n, n), np.float32)
    for _ in range(6):  # sparse blobs in an empty box
        c = rng.uniform(4, n - 4, 3)
        r2 = (x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2
        grid += np.exp(-r2 / rng.uniform(2, 12)).astype(np.float32)
    kw = dict(
        transfer={"points": [[0, 0, 0, 0, 0], [0.0625, 0, 0, 0, 0], [0.5, 1, 0.5, 0.2, 0.6], [1.0, 0.2, 0.6, 1, 0.9]]},
        step=0.013,
        reference_step=0.1,
        width=24,
        height=20,
        spp=2,
        jitter=True,
        shading={"kd": 0.6, "ks": 0.3, "exponent": 16, "ambient": 0.2},
        transform=[{"rotate_y": 25}, {"rotate_x": 15}],
    )
    on = device_samples(volume_scene(**kw), grid, tmp_path)
    off = device_samples(volume_scene(**kw), grid, tmp_path, skip_empty=False)
    assert (on["radiance"][..., 3] > 0.05).mean() > 0.05, "the blobs should be seen"
    for key in ("radiance", "aov0", "aov1"):
        np.testing.assert_array_equal(on[key], off[key])


def test_block_density_ranges_cover_the_trilinear_footprints():
    from worker.integrators.volume import BLOCK, block_density_range

    rng = np.random.default_rng(9)
    grid = rng.uniform(0, 1, (9, 6, 13)).astype(np.float32)
    lo, hi = block_density_range(grid)
    assert lo.shape == (3, 2, 4)
    p = rng.uniform(-0.5, 1.0, (20000, 3)) * np.array([13, 6, 9])  # x, y, z voxel-centre coordinates
    pc = np.clip(p, 0, np.array([12, 5, 8]))
    b = np.floor(pc).astype(int) // BLOCK
    v = map_coordinates(grid, [pc[:, 2], pc[:, 1], pc[:, 0]], order=1, mode="nearest")
    assert (v >= lo[b[:, 2], b[:, 1], b[:, 0]] - 1e-6).all() and (v <= hi[b[:, 2], b[:, 1], b[:, 0]] + 1e-6).all()
