"""Motion blur with K time steps per frame (camera.shutter.steps; worker/motion_blur.py, worker/bvh/moving_triangles.py,
worker/bvh/ellipsoids.py: MovingSpheres, kernels/geometry/moving_triangle_intersector.cl, ellipsoid_intersector.cl,
kernels/scene/scene_data.cl: surface_at_time).

* The default K: 2 for a translation, enough steps for a turn that the chords stay within the tolerance of the
  shape's size (brute force over the path), the cap for a half turn; an explicit value overrides; bad values are
  refused naming camera.shutter.steps (over HTTP: tests/test_animation.py, whose module has the API farm).
* The BVH's segment primitives: every (triangle or sphere, segment) is in a leaf whose box holds it at both of its
  steps and mid-segment, its record says its time interval (brute force over the tree).
* Rays at random times hit what brute force over the piecewise-linear motion hits.
* A box turning 90° and a sphere on a circular path converge to the average of stills at evenly spaced times as K
  grows (K = 2 follows the chord and fails); the normal AOV of a turning plane is its normal turned to each
  sample's time (numpy rotation), not the frame's.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import closest_of, device, ref_triangles

import kernels
from service.scene import SceneError, validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.bvh_walk import walk_tree
from tests.image_blocks import blocks
from tests.motion_rays import trace_at
from tests.test_motion_blur_mesh import EDGE, TRACE_AT
from worker.bvh.build import EMPTY_REF, SPH_ROWS, TRI_ROWS, build_bvh, decode_leaf
from worker.bvh.ellipsoids import MovingSpheres
from worker.bvh.moving_triangles import MovingTriangles
from worker.geometry import GeometryBuffers
from worker.motion_blur import CHORD_TOLERANCE, shutter_steps
from worker.render import render_frame
from worker.scene_compile import compile_scene

FRAME = 2


def quat_y(degrees: float, axis: int = 1) -> list[float]:
    """The rotation by ``degrees`` about the y axis (``axis`` 2: the z axis), as a quaternion (x, y, z, w)."""
    h = np.radians(degrees) / 2
    q = [0.0, 0.0, 0.0, float(np.cos(h))]
    q[axis] = float(np.sin(h))
    return q


def turning(
    spp: int, shape: dict, degrees: float = 90.0, steps: int | None = None, shutter=(-0.5, 0.5), seed: int = 5, axis: int = 1
) -> dict:
    """``shape`` turning about the y axis (``axis`` 2: the z axis, the view's) at a steady ``degrees`` per frame
    (keys at frames 1, 2, 3), in front of a wall; the shutter [-0.5, 0.5] sees ``degrees`` of the turn."""
    cam = {"eye": [0, 0.6, 5], "target": [0, 0, 0], "fov": 40, "shutter": {"open": shutter[0], "close": shutter[1]}}
    if steps is not None:
        cam["shutter"]["steps"] = steps
    return {
        "camera": cam,
        "film": {"width": 32, "height": 32, "tile_size": 32, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 2, "seed": seed},
        "shapes": [
            {**shape, "material": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2]}},
            {"type": "rectangle", "transform": [{"scale": 3}, {"translate": [0, 0, -1.5]}]},
        ],
        "lights": [{"type": "environment", "radiance": 1.0}, {"type": "point", "position": [1, 2, 3], "intensity": 6}],
        "animation": {
            "start": 1,
            "end": 3,
            "tracks": [
                {
                    "target": "shapes[0].transform",
                    "keys": [{"frame": f, "value": {"rotate": quat_y(degrees * (f - 1), axis)}} for f in (1, 2, 3)],
                }
            ],
        },
    }


BOX = {"type": "box", "min": [-0.9, -0.25, -0.25], "max": [0.9, 0.25, 0.25]}
ORBIT = {"type": "sphere", "center": [1.2, 0.0, 0.0], "radius": 0.4}  # turned about z: a circular path across the view


def frame_steps(d: dict) -> int:
    cs = compile_scene(scene_at(validate_scene(d), FRAME))
    return len(cs.moving_triangles.times) if len(cs.moving_triangles) else len(cs.moving_spheres.times)


def chord_error(d: dict, k: int) -> float:
    """Brute force: the farthest the box's corners get from the piecewise-linear path through k steps, over its size."""
    scene = validate_scene(d)
    lo, hi = np.array(BOX["min"]), np.array(BOX["max"])
    corners = np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)])

    def at(u):
        m = scene_at_time(scene, FRAME - 0.5 + u).shapes[0].matrix()
        return corners @ m[:3, :3].T + m[:3, 3]

    steps = [at(u) for u in np.linspace(0, 1, k)]
    worst = 0.0
    for u in np.linspace(0, 1, 241):
        j = min(int(u * (k - 1)), k - 2)
        f = u * (k - 1) - j
        worst = max(worst, float(np.linalg.norm(at(u) - (steps[j] + f * (steps[j + 1] - steps[j])), axis=1).max()))
    return worst / float(np.linalg.norm(hi - lo))


def test_the_default_steps_follow_the_turn():
    slide = turning(4, BOX)
    slide["animation"]["tracks"][0]["keys"] = [{"frame": f, "value": {"translate": [f - 2.0, 0, 0], "scale": 1 + 0.1 * f}} for f in (1, 3)]
    assert frame_steps(slide) == 2  # a translation and a linear scale: the chord is exact
    k = frame_steps(turning(4, BOX, degrees=30))
    assert 3 <= k < 16
    assert chord_error(turning(4, BOX, degrees=30), k) <= CHORD_TOLERANCE
    assert chord_error(turning(4, BOX, degrees=30), 2) > 10 * CHORD_TOLERANCE
    assert frame_steps(turning(4, BOX, degrees=180)) == 16  # the cap
    assert frame_steps(turning(4, BOX, degrees=30, steps=5)) == 5  # an explicit value overrides
    assert frame_steps(turning(4, ORBIT, degrees=90, axis=2)) > 2
    # the shutter closed: no steps at all
    assert shutter_steps(scene_at(validate_scene(turning(4, BOX, shutter=(0.0, 0.0))), FRAME)) is None


def test_a_swing_back_to_where_it_was_at_the_close_still_moves():
    """A box that slides out and back within the shutter (the same place at its open and close) blurs."""
    d = turning(16, BOX, shutter=(-1.0, 1.0))
    d["animation"]["tracks"][0]["keys"] = [{"frame": f, "value": {"translate": [x, 0, 0]}} for f, x in ((1, 0.0), (2, 1.0), (3, 0.0))]
    assert frame_steps(d) > 2  # the kink at the middle
    sharp = render({**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}})
    assert np.abs(render(d) - sharp).max() > 0.1


@pytest.mark.parametrize("bad", [1, 0, 65, 2.5, "4", True])
def test_bad_steps_are_refused_by_their_field(bad):
    d = turning(4, BOX)
    d["camera"]["shutter"]["steps"] = bad
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert any("camera.shutter.steps" in m for m in e.value.messages), e.value.messages


def test_segments_beyond_max_triangles_are_refused_by_the_steps_field(monkeypatch):
    """K - 1 segments of every moving triangle count against max_triangles, before they are made: a
    20M-triangle moving mesh at 64 steps would be 1.26e9 segments (a worker out of memory)."""
    from service.scene import Limits
    from worker import motion_blur

    real = motion_blur.get_settings()
    small = real.model_copy(update={"limits": Limits(max_triangles=12 * 7)})  # a box: 12 triangles
    monkeypatch.setattr(motion_blur, "get_settings", lambda: small)
    assert frame_steps(turning(4, BOX, degrees=30, steps=8)) == 8  # 12 x 7 segments: at the limit
    with pytest.raises(SceneError) as e:
        frame_steps(turning(4, BOX, degrees=30, steps=9))
    assert e.value.messages[0].startswith("camera.shutter.steps: 9 time steps make 96 segments of 12 moving triangles")


def rotating_triangles(rng, n_static=200, n_moving=150, k=4):
    """Static and moving random triangles: the moving ones turn about their centres by up to ±1.2 rad and slide,
    evaluated at k steps (their motion between steps is then linear, as the device takes it)."""
    c = rng.uniform(-4, 4, (n_static + n_moving, 1, 3))
    tris = (c + rng.normal(scale=0.3, size=(n_static + n_moving, 3, 3))).astype(np.float32)
    index = np.sort(rng.choice(len(tris), n_moving, replace=False))
    base = tris[index].astype(np.float64)
    centre = base.mean(axis=1, keepdims=True)
    angle, slide = rng.uniform(-1.2, 1.2, n_moving), rng.uniform(-1.0, 1.0, (n_moving, 1, 3))
    steps = []
    for u in np.linspace(0, 1, k):
        a = angle * u
        rot = np.zeros((n_moving, 3, 3))
        rot[:, 0, 0] = rot[:, 1, 1] = np.cos(a)
        rot[:, 0, 1], rot[:, 1, 0] = -np.sin(a), np.sin(a)
        rot[:, 2, 2] = 1
        steps.append(np.einsum("kij,kvj->kvi", rot, base - centre) + centre + u * slide)
    return tris, MovingTriangles(index.astype(np.int64), np.stack(steps), np.linspace(0, 1, k))


def orbiting_spheres(rng, n=40, k=4):
    """Spheres on circular paths (centre turning about the z axis by up to ±1.5 rad), radius growing a little."""
    c = rng.uniform(-3, 3, (n, 3))
    r = rng.uniform(0.1, 0.4, n)
    angle = rng.uniform(-1.5, 1.5, n)
    u = np.linspace(0, 1, k)[:, None]
    cs, sn = np.cos(angle * u), np.sin(angle * u)
    centres = np.stack([cs * c[:, 0] - sn * c[:, 1], sn * c[:, 0] + cs * c[:, 1], np.broadcast_to(c[:, 2], cs.shape)], -1)
    spheres = np.concatenate([c, r[:, None]], 1).astype(np.float32)
    return spheres, MovingSpheres(np.arange(n), centres, r[None] * (1 + 0.2 * u), np.linspace(0, 1, k))


def test_segment_boxes_hold_each_segment():
    rng = np.random.default_rng(8)
    tris, mt = rotating_triangles(rng)
    spheres, ms = orbiting_spheres(rng)
    bvh = build_bvh(tris, spheres, moving_triangles=mt, moving_spheres=ms)
    assert bvh.stats["motion_steps"] == 4
    W = bvh.packet_width
    slot = {int(i): j for j, i in enumerate(mt.index)}
    found: set[tuple] = set()
    times = np.float32(mt.times)

    def segment_of(t_lo, t_hi, t_inv) -> int:
        j = int(np.flatnonzero(times[:-1] == t_lo)[0])
        assert t_hi == (times[j + 1] if j + 2 < len(times) else 2.0) and t_inv == np.float32(1 / (float(times[j + 1]) - float(t_lo)))
        return j

    def inside(points, lo, hi):
        return np.all(points >= lo) and np.all(points <= hi)

    def leaf(ref, lo, hi):
        kind, npk, off = decode_leaf(ref)
        rows = TRI_ROWS if kind == 0 else SPH_ROWS
        for p in range(npk):
            base = (off + p * rows) * W
            pk = bvh.prims[base : base + rows * W].reshape(rows, W)
            if kind == 0:
                continue
            for lane in range(W):
                if not pk[3, lane] < 0:
                    continue
                rec = bvh.prims[base + int(pk[4, lane : lane + 1].view(np.int32)[0]) :][:24]
                if rec[15] == 2:  # a moving triangle's segment
                    i = slot[int(rec[19:20].view(np.int32)[0])]
                    j = segment_of(rec[20], rec[21], rec[22])
                    a, b = mt.steps[j, i], mt.steps[j + 1, i]
                    assert inside(a, lo, hi) and inside(b, lo, hi) and inside(0.5 * (a + b), lo, hi)
                    for s, want in ((0.0, a), (1.0, b)):  # the record interpolates the segment's steps
                        v0 = rec[0:3] + np.float32(s) * rec[9:12]
                        e1 = rec[3:6] + np.float32(s) * rec[12:15]
                        e2 = rec[6:9] + np.float32(s) * rec[16:19]
                        np.testing.assert_allclose(np.stack([v0, v0 + e1, v0 + e2]), want, atol=1e-5)
                    found.add(("t", i, j))
                elif rec[15] == 1:  # a moving sphere's segment
                    i = int(rec[12:13].view(np.int32)[0])
                    j = segment_of(rec[9], rec[10], rec[11])
                    for s in (0.0, 0.5, 1.0):
                        c = ms.centres[j, i] + s * (ms.centres[j + 1, i] - ms.centres[j, i])
                        r = ms.radii[j, i] + s * (ms.radii[j + 1, i] - ms.radii[j, i])
                        assert inside(np.stack([c - r, c + r]), lo, hi)
                    np.testing.assert_allclose(rec[0:3], ms.centres[j, i], atol=1e-5)
                    np.testing.assert_allclose(rec[0:3] + rec[3:6], ms.centres[j + 1, i], atol=1e-5)
                    found.add(("s", i, j))

    walk_tree(bvh, leaf)
    want = {("t", i, j) for i in range(len(mt)) for j in range(3)} | {("s", i, j) for i in range(len(ms)) for j in range(3)}
    assert found == want


def piecewise(steps: np.ndarray, u: float) -> np.ndarray:
    k = len(steps)
    j = min(int(u * (k - 1)), k - 2)
    f = u * (k - 1) - j
    return steps[j] + f * (steps[j + 1] - steps[j])


def ref_spheres(o, d, c, r):
    """(n_rays, n_spheres) t of the nearest hit ahead (inf: miss), float64, and where the ray grazes the sphere."""
    oc = o[:, None, :] - c[None]
    a = np.sum(d * d, -1)[:, None]
    b = np.sum(oc * d[:, None, :], -1)
    disc = b * b - a * (np.sum(oc * oc, -1) - r[None] ** 2)
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(disc)
    t0, t1 = (-b - sq) / a, (-b + sq) / a
    t = np.where(t0 > 0, t0, np.where(t1 > 0, t1, np.inf))
    return np.where(disc >= 0, t, np.inf), np.abs(disc) < 1e-3 * a * r[None] ** 2


def test_rays_at_random_times_hit_the_segments_brute_force_hits():
    rng = np.random.default_rng(9)
    tris, mt = rotating_triangles(rng)
    spheres, ms = orbiting_spheres(rng)
    n = 1500
    times = rng.uniform(0, 1, n).astype(np.float32)
    o = rng.uniform(-6, 6, (n, 3)).astype(np.float32)
    d = (rng.normal(size=(n, 3)) * rng.uniform(0.2, 5.0, (n, 1))).astype(np.float32)
    out, occ = trace_at(spheres, ms, o, d, times, triangles=tris, moving_triangles=mt)
    t, prim = out[:, 0], out[:, 3].copy().view(np.int32)
    checked = moving_tri_hits = moving_sphere_hits = 0
    for q in range(n):
        u = float(times[q])
        at = tris.astype(np.float64).copy()
        at[mt.index] = piecewise(mt.steps, u)
        ts, _, _, _, margin, _ = ref_triangles(o[q : q + 1], d[q : q + 1], at.astype(np.float32))
        st, graze = ref_spheres(
            o[q : q + 1].astype(np.float64), d[q : q + 1].astype(np.float64), piecewise(ms.centres, u), piecewise(ms.radii, u)
        )
        both = np.concatenate([ts, st], 1)
        idx, best, second = closest_of(both)
        near = both <= best[:, None] * (1 + 1e-3) + 1e-6
        edge = np.concatenate([np.abs(margin) <= EDGE, graze], 1)
        if (edge & near).any() or (np.isfinite(best) and second[0] < best[0] * (1 + 1e-4)):
            continue  # grazing or ambiguous: either answer is right
        checked += 1
        hit = bool(np.isfinite(best[0]))
        assert (prim[q] != EMPTY_REF) == hit and bool(occ[q]) == hit, (q, u, prim[q], best)
        if not hit:
            continue
        i = int(idx[0])
        want = i if i < len(tris) else -(i - len(tris)) - 1
        assert prim[q] == want, (q, u, prim[q], want)
        np.testing.assert_allclose(t[q], best[0], rtol=2e-4)
        moving_tri_hits += int(i < len(tris) and i in set(mt.index.tolist()))
        moving_sphere_hits += int(i >= len(tris))
    assert checked > 0.9 * n and moving_tri_hits > 30 and moving_sphere_hits > 30, (checked, moving_tri_hits, moving_sphere_hits)


def render(d: dict) -> np.ndarray:
    image, _ = render_frame(scene_at(validate_scene(d), FRAME))
    return image.rgba.astype(np.float64)


def stills_average(d: dict, n: int = 24) -> np.ndarray:
    scene = validate_scene(d)
    shutter = scene.camera.shutter
    out = []
    for j in range(n):
        t = FRAME + shutter.open + (j + 0.5) * (shutter.close - shutter.open) / n
        still = scene_at_time(scene, t).model_copy(update={"animation": None})
        cam = still.camera.model_copy(update={"shutter": None})
        still = still.model_copy(update={"camera": cam, "integrator": still.integrator.model_copy(update={"seed": 100 + j})})
        out.append(render_frame(still)[0].rgba.astype(np.float64))
    return np.mean(out, axis=0)


@pytest.mark.parametrize("shape, axis", [(BOX, 1), (ORBIT, 2)], ids=["box turning 90 degrees", "sphere on a circular path"])
def test_more_steps_converge_to_the_average_of_stills(shape, axis):
    ref = stills_average(turning(32, shape, axis=axis))
    errors = {
        k: np.abs(blocks(render(turning(128, shape, steps=k, axis=axis))[..., :3], 4) - blocks(ref[..., :3], 4)).mean() for k in (2, 4, 16)
    }
    # the chord (K = 2) shrinks the turn: more steps follow the arc (K = 4 and 16 near the noise of the 128 spp
    # render, K = 2 about 3x above it)
    assert errors[4] < 0.6 * errors[2] and errors[16] < 0.5 * errors[2] and errors[16] < 1.2 * errors[4], errors


def test_a_turning_plane_s_normals_are_those_at_each_sample_s_time():
    """A rectangle facing the camera turns 60° about y over the shutter [-1, 0] (up to frame k): the first-hit normal
    AOV of its centre pixels is (the direction of) the mean over the samples' times of its normal turned to each (a
    numpy rotation of the still's normal: 30° on average), not the frame's normal (60°)."""
    plane = {"type": "rectangle", "transform": [{"scale": 0.8}]}
    d = turning(256, plane, degrees=60.0, shutter=(-1.0, 0.0), steps=16)
    d["shapes"] = d["shapes"][:1]
    image, _ = render_frame(scene_at(validate_scene(d), FRAME))
    u = np.linspace(0, 1, 2001)
    turned = np.stack([np.sin(np.radians(60 * u)), 0 * u, np.cos(np.radians(60 * u))], 1)  # R_y(θ) (0, 0, 1)
    want = turned.mean(0) / np.linalg.norm(turned.mean(0))  # the film's normal AOV is the mean's direction
    centre = image.normal[14:18, 14:18].reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(centre.mean(0), want, atol=0.02)
    frame_normal = np.array([np.sin(np.radians(60)), 0, np.cos(np.radians(60))])
    assert np.linalg.norm(centre.mean(0) - frame_normal) > 0.15  # what the frame's normals would give


def test_a_static_scene_and_a_closed_shutter_keep_their_bits_with_any_steps():
    closed = turning(8, BOX, shutter=(0.0, 0.0))
    closed_steps = turning(8, BOX, shutter=(0.0, 0.0))
    closed_steps["camera"]["shutter"]["steps"] = 9
    assert np.array_equal(render(closed), render(closed_steps))
    static = turning(8, BOX, steps=7)
    static["animation"]["tracks"] = []
    static_closed = {**static, "camera": {**static["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render(static), render(static_closed))
    held = turning(8, BOX, steps=7)
    key = {"rotate": quat_y(20)}
    held["animation"]["tracks"][0]["keys"] = [{"frame": 1, "value": key}, {"frame": 3, "value": key}]
    held_closed = {**held, "camera": {**held["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render(held), render(held_closed))


def test_k_steps_are_the_same_tiled_and_untiled():
    d = turning(8, BOX, steps=6)
    tiled = {**d, "film": {**d["film"], "tile_size": 8}}
    assert np.array_equal(render(d), render(tiled))
