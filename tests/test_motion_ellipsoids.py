"""Moving ellipsoids under an open shutter (worker/motion_blur.py: moving_spheres' maps, worker/bvh/ellipsoids.py:
MovingSpheres, kernels/geometry/ellipsoid_intersector.cl: a mapped MOVING_SPHERE record).

* Rays at random times hit what float64 brute force over the piecewise-linear motion (centre and map A linear
  between steps) hits: the distance, the sphere and the world normal A(s)^-T u; round moving spheres in the same
  records keep theirs; a ray leaving the surface at its time misses it (the next bounce); the segments' boxes
  hold the ellipsoid at and between their steps.
* An ellipsoid that spins and slides over the shutter converges to the average of stills at evenly spaced times
  (the block error falls with spp, well below the sharp frame's), the same tiled and untiled.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import device

import kernels
from service.scene import validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.image_blocks import blocks
from tests.motion_rays import trace_at
from tests.motion_stills import FRAME, average_of_stills, block_error, render_at_frame, shape_in_front_of_a_wall
from tests.test_ellipsoid import oct_decode, random_maps
from tests.test_motion_blur_mesh import TRACE_AT
from tests.test_motion_steps import piecewise
from worker.bvh.build import EMPTY_REF
from worker.bvh.ellipsoids import MovingSpheres
from worker.geometry import GeometryBuffers
from worker.render import render_frame


def spinning_ellipsoids(rng, n=24, k=4, round_every=4):
    """n random ellipsoids turning about z by up to ±1.2 rad over the shutter and sliding, at k steps (linear between,
    as the device takes them); every ``round_every``-th (the last of each run) is a round sphere moving without a map."""
    c, a = random_maps(rng, n)
    c *= 0.6
    angle, slide = rng.uniform(-1.2, 1.2, n), rng.uniform(-1.0, 1.0, (n, 3))
    u = np.linspace(0, 1, k)
    maps, centres = [], []
    for s in u:
        cs, sn = np.cos(angle * s), np.sin(angle * s)
        rot = np.zeros((n, 3, 3))
        rot[:, 0, 0] = rot[:, 1, 1] = cs
        rot[:, 0, 1], rot[:, 1, 0] = -sn, sn
        rot[:, 2, 2] = 1
        maps.append(rot @ a)
        centres.append(c + s * slide)
    maps_a, centres_a = np.stack(maps), np.stack(centres)
    mapped = np.arange(n) % round_every != round_every - 1
    radius = np.sqrt((a**2).sum(2)).max(1)
    maps_a[:, ~mapped] = radius[~mapped, None, None] * np.eye(3)  # the round ones: x = c + r u
    radii = np.broadcast_to(radius, (k, n)).copy()
    spheres = np.concatenate([c, radius[:, None]], 1).astype(np.float32)
    return spheres, MovingSpheres(np.arange(n), centres_a, radii, u, maps=maps_a, mapped=mapped)


def reference(o, d, centres, maps):
    """float64: (t of the nearest hit ahead per ellipsoid (inf: miss), the world normal there per ellipsoid, and
    cos of the angle between the ray and that normal) for one ray."""
    inv = np.linalg.inv(maps)
    f = np.einsum("kij,kj->ki", inv, o[None] - centres)
    g = np.einsum("kij,j->ki", inv, d)
    a, b, c = (g * g).sum(-1), (f * g).sum(-1), (f * f).sum(-1) - 1
    disc = b * b - a * c
    sq = np.sqrt(np.maximum(disc, 0))
    t0, t1 = (-b - sq) / a, (-b + sq) / a
    t = np.where(disc >= 0, np.where(t0 > 1e-9, t0, np.where(t1 > 1e-9, t1, np.inf)), np.inf)
    surface = f + np.where(np.isfinite(t), t, 0)[:, None] * g
    normal = np.einsum("kji,kj->ki", inv, surface)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    cos = np.abs(normal @ d) / np.linalg.norm(d)
    return t, normal, cos


def test_rays_at_random_times_hit_what_brute_force_hits():
    rng = np.random.default_rng(11)
    spheres, ms = spinning_ellipsoids(rng)
    n = 1500
    times = rng.uniform(0, 1, n).astype(np.float32)
    o = (rng.uniform(-8, 8, (n, 3))).astype(np.float32)
    aim = piecewise(ms.centres, 0.5)[rng.integers(0, len(ms), n)] + rng.normal(size=(n, 3)) * 0.6
    d = ((aim - o) * rng.uniform(0.3, 3.0, (n, 1))).astype(np.float32)
    out, occ = trace_at(spheres, ms, o, d, times)
    prim = out[:, 3].copy().view(np.int32)
    checked, hits = 0, {True: 0, False: 0}
    for q in range(n):
        u = float(times[q])
        t, normal, cos = reference(o[q].astype(np.float64), d[q].astype(np.float64), piecewise(ms.centres, u), piecewise(ms.maps, u))
        order = np.argsort(t)
        best, second = t[order[0]], t[order[1]]
        if np.isfinite(best) and (second < best * (1 + 1e-3) or cos[order[0]] < 0.05):
            continue  # grazing or a near tie: either answer is right
        checked += 1
        hit = bool(np.isfinite(best))
        assert (prim[q] != EMPTY_REF) == hit and bool(occ[q]) == hit, (q, u, prim[q], best)
        if not hit:
            continue
        i = int(order[0])
        assert prim[q] == -i - 1, (q, u, prim[q], i)
        np.testing.assert_allclose(out[q, 0], best, rtol=2e-4)
        got = oct_decode(np.float64(out[q, 1]), np.float64(out[q, 2]))
        assert got @ normal[i] > 1 - 1e-4, (q, i, got, normal[i])
        hits[bool(ms.mapped[i])] += 1
    assert checked > 0.85 * n and hits[True] > 200 and hits[False] > 30, (checked, hits)


def test_rays_leaving_a_moving_ellipsoid_at_their_time_do_not_hit_it():
    """A ray from a point of the ellipsoid's surface at its time, into the outer side (the next bounce), misses it
    (the tolerance base holds the float32 rounding of the object-space origin mid-segment too)."""
    rng = np.random.default_rng(13)
    spheres, ms = spinning_ellipsoids(rng, n=1, round_every=2)
    assert ms.mapped[0]
    n = 4000
    times = rng.uniform(0, 1, n)
    unit = rng.normal(size=(n, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    c = np.array([piecewise(ms.centres, u)[0] for u in times])
    a = np.array([piecewise(ms.maps, u)[0] for u in times])
    p = c + np.einsum("nij,nj->ni", a, unit)
    normal = np.einsum("nji,nj->ni", np.linalg.inv(a), unit)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d = rng.normal(size=(n, 3))
    d = np.where((d * normal).sum(1, keepdims=True) < 0, -d, d)  # the outer hemisphere
    d = np.where((d * normal).sum(1, keepdims=True) < 0.05 * np.linalg.norm(d, axis=1, keepdims=True), normal, d)
    out, occ = trace_at(spheres, ms, p.astype(np.float32), d.astype(np.float32), times.astype(np.float32))
    assert not np.any(out[:, 0] > 0) and not occ.any(), (out[:, 0] > 0).sum()
    # and into the inner side, the far wall of the ellipsoid is hit
    out, _ = trace_at(spheres, ms, p.astype(np.float32), (-normal).astype(np.float32), times.astype(np.float32))
    assert np.all(out[:, 0] > 1e-3 * np.linalg.norm(a[:, :, 0], axis=1)), np.min(out[:, 0])


def test_segment_boxes_hold_the_ellipsoid_between_their_steps():
    rng = np.random.default_rng(12)
    _, ms = spinning_ellipsoids(rng, k=3)
    unit = rng.normal(size=(400, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    for j in range(len(ms.times) - 1):
        lo, hi = ms.segment_boxes(j)
        for s in np.linspace(0, 1, 9):
            c = ms.centres[j] + s * (ms.centres[j + 1] - ms.centres[j])
            a = ms.maps[j] + s * (ms.maps[j + 1] - ms.maps[j])
            points = c[:, None] + np.einsum("kij,pj->kpi", a, unit)
            assert np.all(points >= lo[:, None]) and np.all(points <= hi[:, None])


def q_z(degrees: float) -> list[float]:
    h = np.radians(degrees) / 2
    return [0.0, 0.0, float(np.sin(h)), float(np.cos(h))]


def spinning(spp: int, shutter=(-0.5, 0.5), tile: int = 32, seed: int = 5) -> dict:
    """A cigar-shaped ellipsoid turning 60° about the view axis per frame and sliding right, in front of a wall; the
    shutter [-0.5, 0.5] of frame 2 sees 60° of its turn."""
    keys = [
        {"frame": f, "value": {"translate": [0.4 * (f - 2), 0, 0], "rotate": q_z(60 * (f - 2)), "scale": [1.4, 0.35, 0.35]}}
        for f in (1, 2, 3)
    ]
    shape = {
        "type": "sphere",
        "radius": 1.0,
        "transform": [{"scale": [1.4, 0.35, 0.35]}],
        "material": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2]},
    }
    return shape_in_front_of_a_wall(shape, keys, spp, shutter, tile, seed)


@pytest.fixture(scope="module")
def stills() -> np.ndarray:
    return average_of_stills(spinning(8, shutter=(0.0, 0.0)))


def test_a_spinning_ellipsoid_converges_to_the_average_of_stills(stills):
    def error(image: np.ndarray) -> float:
        return block_error(image, stills)

    sharp = error(render_at_frame(spinning(64, shutter=(0.0, 0.0))))
    coarse, fine = error(render_at_frame(spinning(32))), error(render_at_frame(spinning(256)))
    # measured (32 / 256 spp against 24 stills at 8 spp): 0.0051 / 0.0029, the sharp frame 0.0086
    assert fine < 0.75 * coarse and fine < 0.5 * sharp, (coarse, fine, sharp)


def test_a_spinning_ellipsoid_is_the_same_tiled_and_untiled():
    image = render_at_frame(spinning(8))
    assert np.array_equal(image, render_at_frame(spinning(8, tile=8)))
