"""Moving disks under an open shutter (worker/motion_blur.py: moving_disks, worker/bvh/disks.py: Disks' motion,
kernels/geometry/disk_intersector.cl: a MOVING_DISK record).

* Rays at random times hit what float64 brute force over the piecewise-linear motion (centre and half-axes linear
  between steps) hits: the distance, the disk (its triangle A) and the disk's local (x, y) from the barycentrics;
  still disks in the same records keep theirs; the segments' boxes hold the disk at and between their steps.
* A disk that turns (its normal too) and slides over the shutter converges to the average of stills at evenly
  spaced times (the block error falls with spp, well below the sharp frame's), the same tiled and untiled.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.image_blocks import blocks
from tests.motion_rays import trace_at
from tests.motion_stills import FRAME, average_of_stills, block_error, render_at_frame, shape_in_front_of_a_wall
from tests.test_motion_steps import piecewise
from worker.bvh.build import EMPTY_REF
from worker.bvh.disks import Disks
from worker.render import render_frame

_XY = np.array([[(-1, -1), (1, -1), (1, 1)], [(-1, -1), (1, 1), (-1, 1)]], np.float64)  # scene_compile's square


def rotations(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(n, 3, 3) Rodrigues rotations about the unit ``axes`` (n, 3) by ``angles`` (n,)."""
    k = np.zeros((len(axes), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    k -= np.transpose(k, (0, 2, 1))
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def tumbling_disks(rng, n=24, k=4, still_every=4) -> tuple[np.ndarray, Disks]:
    """(the disks' square triangles (2 n, 3, 3) float32 at the frame (the shutter's open), n random elliptic disks
    turning about random axes by up to ±1.2 rad over the shutter and sliding, at k steps (linear between, as the
    device takes them); every ``still_every``-th (the last of each run) holds still."""
    c = rng.uniform(-3, 3, (n, 3))
    a, b = rng.normal(size=(n, 3)) * 0.8, rng.normal(size=(n, 3)) * 0.8
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle, slide = rng.uniform(-1.2, 1.2, n), rng.uniform(-1.0, 1.0, (n, 3))
    moving = np.arange(n) % still_every != still_every - 1
    motion = []
    for s in np.linspace(0, 1, k):
        rot = rotations(axis, angle * s * moving)
        motion.append(np.stack([c + s * slide * moving[:, None], np.einsum("nij,nj->ni", rot, a), np.einsum("nij,nj->ni", rot, b)], 1))
    motion_a = np.stack(motion)
    tris = c[:, None, None] + _XY[None, ..., :1] * a[:, None, None] + _XY[None, ..., 1:] * b[:, None, None]  # (n, 2, 3, 3)
    ids = np.arange(2 * n).reshape(n, 2)
    disks = Disks(ids, c, a, b, moving=moving, times=np.linspace(0, 1, k), motion=motion_a)
    return tris.reshape(-1, 3, 3).astype(np.float32), disks


def reference(o: np.ndarray, d: np.ndarray, cab: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64: (t of the hit ahead per disk (inf: miss), its local (x, y), the distance of the hit from the rim
    in (x, y) units) for one ray against disks (k, 3, 3) of rows c, a, b."""
    c, a, b = cab[:, 0], cab[:, 1], cab[:, 2]
    n = np.cross(a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((c - o) * n).sum(1) / (n @ d)
    p = o + t[:, None] * d - c
    xy = np.linalg.solve(np.stack([a, b, n], 2), p[..., None])[:, :2, 0]
    r = np.linalg.norm(xy, axis=1)
    return np.where((t > 0) & (r <= 1), t, np.inf), xy, np.abs(r - 1)


def test_rays_at_random_times_hit_what_brute_force_hits():
    rng = np.random.default_rng(21)
    tris, disks = tumbling_disks(rng)
    assert disks.records().shape[1] == 40 and len(disks.records()) == len(disks.boxes()[0]) == 6 + 18 * 3
    n = 1500
    times = rng.uniform(0, 1, n).astype(np.float32)
    o = rng.uniform(-8, 8, (n, 3)).astype(np.float32)
    aim = piecewise(disks.motion[:, :, 0], 0.5)[rng.integers(0, len(disks), n)] + rng.normal(size=(n, 3)) * 0.5
    d = ((aim - o) * rng.uniform(0.3, 3.0, (n, 1))).astype(np.float32)
    out, occ = trace_at(np.zeros((0, 4), np.float32), None, o, d, times, triangles=tris, disks=disks)
    prim = out[:, 3].copy().view(np.int32)
    checked, hits = 0, {True: 0, False: 0}
    for q in range(n):
        cab = piecewise(disks.motion, float(times[q]))
        t, xy, rim = reference(o[q].astype(np.float64), d[q].astype(np.float64), cab)
        order = np.argsort(t)
        best, second = t[order[0]], t[order[1]]
        if np.any(rim < 1e-3) or (np.isfinite(best) and second < best * (1 + 1e-3)):
            continue  # near a rim or a near tie: either answer is right
        checked += 1
        hit = bool(np.isfinite(best))
        assert (prim[q] != EMPTY_REF) == hit and bool(occ[q]) == hit, (q, times[q], prim[q], best)
        if not hit:
            continue
        i = int(order[0])
        assert prim[q] == 2 * i, (q, prim[q], i)
        np.testing.assert_allclose(out[q, 0], best, rtol=2e-4)
        y = 2.0 * np.float64(out[q, 2]) - 1.0
        np.testing.assert_allclose([2.0 * np.float64(out[q, 1]) + y, y], xy[i], atol=2e-3)
        hits[bool(disks.moving[i])] += 1
    assert checked > 0.8 * n and hits[True] > 150 and hits[False] > 30, (checked, hits)


def test_segment_boxes_hold_the_disk_between_their_steps():
    rng = np.random.default_rng(22)
    _, disks = tumbling_disks(rng, k=3)
    lo, hi = disks.boxes()
    still = ~disks.moving
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    rim = np.stack([np.cos(phi), np.sin(phi)], 1)
    m, km = disks.motion[:, disks.moving], int(disks.moving.sum())
    for j in range(len(disks.times) - 1):
        seg_lo, seg_hi = lo[still.sum() + j * km :][:km], hi[still.sum() + j * km :][:km]
        for s in np.linspace(0, 1, 9):
            c, a, b = (m[j, :, q] + s * (m[j + 1, :, q] - m[j, :, q]) for q in range(3))
            points = c[:, None] + rim[None, :, :1] * a[:, None] + rim[None, :, 1:] * b[:, None]
            assert np.all(points >= seg_lo[:, None]) and np.all(points <= seg_hi[:, None])
        # and tight: the union of the exact boxes at its two ends
        ends = [(m[i, :, 0], np.sqrt(m[i, :, 1] ** 2 + m[i, :, 2] ** 2)) for i in (j, j + 1)]
        want_lo = np.minimum(*(c - h for c, h in ends))
        want_hi = np.maximum(*(c + h for c, h in ends))
        assert np.all(seg_lo <= want_lo) and np.all(seg_lo >= want_lo - 1e-4)
        assert np.all(seg_hi >= want_hi) and np.all(seg_hi <= want_hi + 1e-4)


@pytest.mark.parametrize("mirror", [False, True])
def test_a_compiled_moving_disk_is_the_shape_at_every_step(mirror):
    """The frame's (c, a, b) carried to each step are the shape's own there, also flipped or mirrored (where the
    square's axes exchange roles), its square's triangles leave the triangle tree's moving triangles (the disk
    moves as one) and keep their motion rows for shading."""
    from worker.motion_blur import shutter_steps
    from worker.scene_compile import PRIM_FLAG_MOVING, _disk_square, compile_scene

    d = tumbling(8)
    d["shapes"][0]["flip_normals"] = True
    if mirror:
        d["shapes"][0]["transform"] = [{"scale": [-1.4, 0.5, 1.0]}]
        for key in d["animation"]["tracks"][0]["keys"]:
            key["value"]["scale"] = [-1.4, 0.5, 1.0]
    scene = scene_at(validate_scene(d), FRAME)
    cs = compile_scene(scene)
    disks, steps = cs.disks, shutter_steps(scene)
    assert steps is not None and disks.n_moving() == 1 and len(disks.times) == len(steps.times) > 2
    for k, u in enumerate(steps.times):
        shape = scene_at_time(scene, FRAME - 0.5 + u).shapes[0]
        np.testing.assert_allclose(disks.motion[k, 0], np.stack(_disk_square(shape)[2]), atol=1e-9)
    assert np.all(cs.tri_info[disks.triangle_ids(), 3] & PRIM_FLAG_MOVING)
    assert not len(cs.moving_triangles)  # the rectangle holds still, the disk moves as a disk


def q_axis(degrees: float, axis=(0.4, 0.8, 0.45)) -> list[float]:
    h = np.radians(degrees) / 2
    u = np.asarray(axis) / np.linalg.norm(axis)
    return [*(float(x) for x in u * np.sin(h)), float(np.cos(h))]


def tumbling(spp: int, shutter=(-0.5, 0.5), tile: int = 32, seed: int = 5) -> dict:
    """An elliptic disk turning 70° per frame about an oblique axis (its normal turns too) and sliding right, in front
    of a wall; the shutter [-0.5, 0.5] of frame 2 sees 70° of its turn."""
    keys = [
        {"frame": f, "value": {"translate": [0.8 * (f - 2), 0, 0], "rotate": q_axis(70 * (f - 2)), "scale": [1.4, 0.5, 1.0]}}
        for f in (1, 2, 3)
    ]
    shape = {
        "type": "disk",
        "radius": 1.0,
        "transform": [{"scale": [1.4, 0.5, 1.0]}],
        "material": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2]},
    }
    return shape_in_front_of_a_wall(shape, keys, spp, shutter, tile, seed)


@pytest.fixture(scope="module")
def stills() -> np.ndarray:
    return average_of_stills(tumbling(8, shutter=(0.0, 0.0)))


def test_a_tumbling_disk_converges_to_the_average_of_stills(stills):
    def error(image: np.ndarray) -> float:
        return block_error(image, stills)

    sharp = error(render_at_frame(tumbling(64, shutter=(0.0, 0.0))))
    coarse, fine = error(render_at_frame(tumbling(32))), error(render_at_frame(tumbling(256)))
    # measured (32 / 256 spp against 24 stills at 8 spp): 0.0047 / 0.0026, the sharp frame 0.0087
    assert fine < 0.75 * coarse and fine < 0.5 * sharp, (coarse, fine, sharp)


def test_a_tumbling_disk_is_the_same_tiled_and_untiled():
    image = render_at_frame(tumbling(8))
    assert np.array_equal(image, render_at_frame(tumbling(8, tile=8)))
