"""Refitting a BVH to moved geometry (worker/bvh/refit.py, worker/bvh/_refit.c, worker/resident_geometry.py).

The refit tree against brute force: its boxes hold every primitive of the new
frame and every node holds its children; its lanes are the new geometry's; rays
find what brute force and a rebuilt tree find. A moving-mesh sequence in
process: every frame bit-identical to a still render built from scratch; a
shape that moves far rebuilds (the SAH threshold); a topology that changes
builds. One small farm: ``bvh_refits`` on the job and the worker's heartbeat.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
from farm_fixtures import farm_factory, tiny_scene  # noqa: F401
from geometry_kernels import device
from test_bvh import random_scene, rays_into, reference

from tests.bvh_walk import walk_tree
from worker.bvh.build import EMPTY_REF, NODE_FLOATS, PAR_ROWS, SPH_ROWS, TRI_ROWS, build_bvh, decode_leaf
from worker.bvh.refit import refit_bvh, sah_cost, topology_key
from worker.geometry import GeometryBuffers, RayQueries

ROWS = {0: TRI_ROWS, 1: SPH_ROWS, 2: PAR_ROWS}


@pytest.fixture(scope="module")
def dev():
    return device()


def parallelograms(rng, n: int, scale: float = 4.0) -> np.ndarray:
    """(2n, 3, 3) float32: n random parallelograms as the triangle pairs (p0, p1, p2), (p0, p2, p3)."""
    p0 = rng.uniform(-scale, scale, (n, 3)).astype(np.float32)
    e1 = rng.normal(scale=0.4, size=(n, 3)).astype(np.float32)
    e2 = rng.normal(scale=0.4, size=(n, 3)).astype(np.float32)
    p1, p3 = p0 + e1, p0 + e2
    p2 = p1 + e2
    return (
        np.concatenate([np.stack([p0, p1, p2], 1), np.stack([p0, p2, p3], 1)]).reshape(2, n, 3, 3).transpose(1, 0, 2, 3).reshape(-1, 3, 3)
    )


def scene_of_every_kind(rng, n_tri: int = 2000, n_par: int = 150, n_sph: int = 200):
    """Loose triangles, parallelograms (pairs 2i, 2i + 1 after the triangles) and spheres."""
    tris, sph = random_scene(rng, n_tri, n_sph)
    quads = parallelograms(rng, n_par)
    pairs = (n_tri + np.arange(2 * n_par).reshape(-1, 2)).astype(np.int32)
    return np.concatenate([tris, quads]), sph, pairs


def moved(rng, tris, sph, pairs):
    """Another frame of the same primitives: a third of the triangles (whole parallelograms among
    them) turned and carried away, a third of the spheres moved and resized, the rest static."""
    tris, sph = tris.copy(), sph.copy()
    angle = 0.7
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    sel = np.zeros(len(tris), bool)
    sel[: len(tris) // 3] = True
    sel[pairs[::2].ravel()] = True  # every other parallelogram, both its triangles
    tris[sel] = (tris[sel].astype(np.float64) @ rot.T + [1.5, -0.5, 0.8]).astype(np.float32)
    sph[::3, :3] += np.float32(0.9)
    sph[::3, 3] *= np.float32(1.3)
    return tris, sph


def walk(bvh, tris, sph, pairs):
    """Brute force over the tree: every child box holds its primitives (or its node's boxes),
    every lane is the geometry's as the builder writes it; returns the primitive ids per kind."""
    W = bvh.packet_width
    nodes = bvh.nodes.reshape(-1, NODE_FLOATS)
    children = nodes[:, 48:56].view(np.int32)
    seen: dict[int, list[int]] = {0: [], 1: [], 2: []}
    pair_of = {int(a): (int(a), int(b)) for a, b in pairs}

    def leaf_points(ref):
        kind, npk, off = decode_leaf(ref)
        rows = ROWS[kind]
        pts = []
        for p in range(npk):
            pk = bvh.prims[(off + p * rows) * W : (off + (p + 1) * rows) * W].reshape(rows, W)
            if kind == 0:
                ids = pk[9].view(np.int32)
                t = tris[ids]
                np.testing.assert_array_equal(pk[0:3].T, t[:, 0])
                np.testing.assert_array_equal(pk[3:6].T, t[:, 1] - t[:, 0])
                np.testing.assert_array_equal(pk[6:9].T, t[:, 2] - t[:, 0])
                pts.append(t.reshape(-1, 3))
            elif kind == 2:
                ia, ib = pk[9].view(np.int32), pk[11].view(np.int32)
                assert all(pair_of[int(a)] == (int(a), int(b)) for a, b in zip(ia, ib, strict=True))
                a, b = tris[ia], tris[ib]
                np.testing.assert_array_equal(pk[0:3].T, a[:, 0])
                np.testing.assert_array_equal(pk[3:6].T, a[:, 1] - a[:, 0])
                np.testing.assert_array_equal(pk[6:9].T, b[:, 2] - b[:, 0])
                ids = ia
                pts.append(np.concatenate([a.reshape(-1, 3), b[:, 2]]))
            else:
                ids = pk[5].view(np.int32)
                s = sph[ids]
                np.testing.assert_array_equal(pk[0:3].T, s[:, :3])
                np.testing.assert_array_equal(pk[3], np.abs(s[:, 3]))
                r = np.abs(s[:, 3:])
                pts.append(np.concatenate([s[:, :3] - r, s[:, :3] + r]))
            seen[kind].extend(np.unique(ids).tolist())
        return np.concatenate(pts)

    def inner(ref, lo, hi):
        sub, valid = nodes[ref], children[ref] != EMPTY_REF
        for a in range(3):
            assert np.all(sub[16 * a : 16 * a + 8][valid] >= lo[a]) and np.all(sub[16 * a + 8 : 16 * a + 16][valid] <= hi[a])
            # and tightly: the parent's box is the union of the child's boxes
            assert sub[16 * a : 16 * a + 8][valid].min() == lo[a] and sub[16 * a + 8 : 16 * a + 16][valid].max() == hi[a]

    def leaf(ref, lo, hi):
        pts = leaf_points(ref)
        if lo is not None:
            assert np.all(pts >= lo) and np.all(pts <= hi), "a leaf box misses a primitive of the new frame"

    walk_tree(bvh, leaf, inner)
    return seen


# -- the refit itself -------------------------------------------------------------------------------
def test_refit_of_unmoved_geometry_is_the_build_bit_for_bit():
    rng = np.random.default_rng(41)
    tris, sph, pairs = scene_of_every_kind(rng)
    built = build_bvh(tris, sph, pairs=pairs)
    assert {
        decode_leaf(int(r))[0] for r in built.nodes.reshape(-1, NODE_FLOATS)[:, 48:56].view(np.int32).ravel() if r < 0 and r != EMPTY_REF
    } == {0, 1, 2}
    r = refit_bvh(built.nodes, built.prims, built.root, built.packet_width, tris, sph)
    assert r.bvh.nodes.tobytes() == built.nodes.tobytes() and r.bvh.prims.tobytes() == built.prims.tobytes()
    assert len(r.prim_spans) == len(r.node_spans) == 0 and r.stats["packets_changed"] == 0
    assert sah_cost(r.bvh.nodes, r.bvh.root, 8) == sah_cost(built.nodes, built.root, 8) > 1


def test_refit_tree_holds_every_moved_primitive_and_nodes_hold_their_children():
    rng = np.random.default_rng(42)
    tris, sph, pairs = scene_of_every_kind(rng)
    built = build_bvh(tris, sph, pairs=pairs)
    t2, s2 = moved(rng, tris, sph, pairs)
    r = refit_bvh(built.nodes, built.prims, built.root, built.packet_width, t2, s2)
    assert r.bvh.root == built.root and r.bvh.nodes.size == built.nodes.size and r.bvh.prims.size == built.prims.size
    # the structure is the source's: child references and leaf codes, and the lanes' ids
    child = slice(48, 56)
    assert np.array_equal(r.bvh.nodes.reshape(-1, 64)[:, child].view(np.int32), built.nodes.reshape(-1, 64)[:, child].view(np.int32))
    seen = walk(r.bvh, t2, s2, pairs)
    n_loose = len(tris) - 2 * len(pairs)
    assert sorted(seen[0]) == list(range(n_loose)) and sorted(seen[2]) == sorted(pairs[:, 0].tolist())
    assert sorted(seen[1]) == list(range(len(sph)))
    # the changed ranges: exactly where the refit's buffers differ from the source's
    for new, old, spans in ((r.bvh.prims, built.prims, r.prim_spans), (r.bvh.nodes, built.nodes, r.node_spans)):
        differs = new.view(np.uint32) != old.view(np.uint32)
        inside = np.zeros(new.size, bool)
        for a, b in spans:
            inside[a:b] = True
        assert differs.any() and not (differs & ~inside).any()
        assert inside.sum() < new.size, "static primitives' packets are not rewritten"


def test_rays_through_the_refit_tree_hit_what_brute_force_and_a_rebuilt_tree_hit(dev):
    rng = np.random.default_rng(43)
    tris, sph, pairs = scene_of_every_kind(rng, n_tri=1200, n_par=100, n_sph=120)
    source = GeometryBuffers.build(tris, sph, parallelograms=pairs)
    t2, s2 = moved(rng, tris, sph, pairs)
    r = refit_bvh(source.bvh.nodes, source.bvh.prims, source.bvh.root, 8, t2, s2)
    refit = RayQueries(dev, GeometryBuffers.from_bvh(r.bvh, t2, s2, pairs))
    rebuilt = RayQueries(dev, GeometryBuffers.build(t2, s2, parallelograms=pairs))
    o, d = rays_into(rng, 1500)
    got, want = refit.closest(o, d), rebuilt.closest(o, d)
    for a, b in zip(got, want, strict=True):  # t, u, v, prim: the same primitive tests, in another order
        assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    assert np.array_equal(refit.occluded(o, d, 2.0), rebuilt.occluded(o, d, 2.0))
    prim, best, _, clear = reference(o, d, t2, s2)
    t, _, _, p = got
    hit = t >= 0
    assert clear.mean() > 0.8 and hit.sum() > 300
    assert np.array_equal(hit[clear], np.isfinite(best)[clear])
    ok = clear & hit
    np.testing.assert_allclose(t[ok], best[ok], rtol=2e-5, atol=1e-6)  # (a parallelogram: t from p0, e1, e2)
    # a parallelogram hit reports either of its triangles; brute force names the one it hit
    partner = {int(a): int(b) for a, b in pairs} | {int(b): int(a) for a, b in pairs}
    assert all(int(a) == int(b) or partner.get(int(a)) == int(b) for a, b in zip(p[ok], prim[ok], strict=True))


def test_sah_cost_rises_when_shapes_move_through_each_other_and_not_for_a_translation():
    rng = np.random.default_rng(44)
    a = (rng.uniform(-1, 1, (3000, 1, 3)) + rng.normal(scale=0.05, size=(3000, 3, 3))).astype(np.float32)
    b = (rng.uniform(-1, 1, (3000, 1, 3)) + rng.normal(scale=0.05, size=(3000, 3, 3))).astype(np.float32)
    tris = np.concatenate([a, b])  # two interleaved clouds: the tree's leaves mix them
    none = np.zeros((0, 4), np.float32)
    built = build_bvh(tris)
    base = sah_cost(built.nodes, built.root, 8)
    shifted = refit_bvh(built.nodes, built.prims, built.root, 8, tris + np.float32(5.0), none)
    assert sah_cost(shifted.bvh.nodes, built.root, 8) == pytest.approx(base, rel=1e-3), "a rigid translation keeps the tree's quality"
    apart = np.concatenate([a, b + np.float32(6.0)])
    far = refit_bvh(built.nodes, built.prims, built.root, 8, apart, none)
    rebuilt = build_bvh(apart)
    assert sah_cost(far.bvh.nodes, built.root, 8) > 1.5 * sah_cost(rebuilt.nodes, rebuilt.root, 8)


def test_a_tree_that_is_not_of_these_primitives_is_refused():
    rng = np.random.default_rng(45)
    tris, sph = random_scene(rng, 500, 50)
    built = build_bvh(tris, sph)
    with pytest.raises(ValueError, match="triangle id out of range"):
        refit_bvh(built.nodes, built.prims, built.root, 8, tris[:-1], sph)
    with pytest.raises(ValueError, match="sphere id out of range"):
        refit_bvh(built.nodes, built.prims, built.root, 8, tris, sph[:-1])
    broken = built.nodes.copy()
    broken.reshape(-1, 64)[0, 48:56].view(np.int32)[:] = 0  # node 0 its own child
    with pytest.raises(ValueError, match="out of order"):
        refit_bvh(broken, built.prims, built.root, 8, tris, sph)
    # a record lane (an ellipsoid) cannot be refit: its frames build
    from worker.bvh.ellipsoids import Ellipsoids

    ell = Ellipsoids(index=np.array([3]), centre=sph[3:4, :3].astype(np.float64), matrix=np.diag([0.2, 0.1, 0.3])[None])
    with_records = build_bvh(tris, sph, ellipsoids=ell)
    with pytest.raises(ValueError, match="record lane"):
        refit_bvh(with_records.nodes, with_records.prims, with_records.root, 8, tris, sph)
    # the topology key: counts and pairs, not positions
    pairs = np.array([[0, 1]], np.int32)
    assert topology_key(tris, sph, pairs) == topology_key(tris + np.float32(1), sph * 2, pairs)
    assert topology_key(tris, sph, pairs) != topology_key(tris, sph, pairs[:0])
    assert topology_key(tris, sph, pairs) != topology_key(tris[:-1], sph, pairs)


def assert_patched_upload_is_the_refit(dev, prepared, source, src_prims: np.ndarray):
    """The patched upload (forced: PoCL is a CPU device) of ``prepared``: the device's nodes and prims are the refit
    tree's, the source frame's prims untouched; the patched device geometry returned."""
    import pyopencl as cl

    from worker.resident_geometry import upload

    want_nodes, want_prims = prepared.refit.bvh.nodes.copy(), prepared.refit.bvh.prims.copy()
    patched = upload(prepared, dev, patch=True)

    def read(buf, n):
        out = np.empty(n, np.float32)
        cl.enqueue_copy(dev.queue, out, buf)
        return out

    assert read(patched.nodes, want_nodes.size).tobytes() == want_nodes.tobytes()
    assert read(patched.prims, want_prims.size).tobytes() == want_prims.tobytes()
    assert read(source.device.prims, src_prims.size).tobytes() == src_prims.tobytes(), "the previous frame's tree is kept"
    return patched


def test_a_refit_uploads_only_its_changed_ranges_on_a_device_with_memory_of_its_own(dev):
    """The patched upload (forced here: PoCL is a CPU device, which uploads nothing at all):
    the source's buffers copied on the device, the changed ranges written; the result is the
    refit tree's buffers, and the source's are untouched."""
    import pyopencl as cl

    from worker.resident_geometry import PreparedGeometry, ResidentGeometry, coalesce, upload

    rng = np.random.default_rng(46)
    tris, sph, pairs = scene_of_every_kind(rng, n_tri=800, n_par=40, n_sph=60)
    geo = GeometryBuffers.build(tris, sph, parallelograms=pairs)
    src_nodes, src_prims = geo.bvh.nodes.copy(), geo.bvh.prims.copy()
    source = ResidentGeometry(geo, geo.upload(dev, drop_host=True), "t", 1.0, 1.0)
    t2, s2 = moved(rng, tris, sph, pairs)
    r = refit_bvh(src_nodes, src_prims, geo.bvh.root, 8, t2, s2)
    prepared = PreparedGeometry(GeometryBuffers.from_bvh(r.bvh, t2, s2, pairs), r, 1.0, 1.0, 0.0, source)
    want_nodes, want_prims = r.bvh.nodes.copy(), r.bvh.prims.copy()
    patched = assert_patched_upload_is_the_refit(dev, prepared, source, src_prims)
    assert patched.kernel_args[3] == source.device.kernel_args[3] and patched.n_primitives == source.device.n_primitives
    assert 0 < r.changed_floats < want_prims.size + want_nodes.size
    spans = np.array([[0, 2], [3, 5], [10, 11], [40, 50]])
    assert coalesce(spans, 2).tolist() == [[0, 11], [40, 50]] and coalesce(spans, 9).tolist() == spans.tolist()


# -- a sequence in process ----------------------------------------------------------------------------
def grid_mesh(n: int = 10, bump: float = 0.15, material: str = "red") -> dict:
    x, y = np.meshgrid(np.linspace(-0.5, 0.5, n + 1), np.linspace(-0.5, 0.5, n + 1))
    z = bump * np.sin(6 * x) * np.cos(5 * y)
    v = np.stack([x, y, z], -1).reshape(-1, 3)
    i = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, 1:], i[1:, :-1]
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return {"type": "mesh", "vertices": v.round(5).tolist(), "indices": f.tolist(), "material": material}


def moving_mesh_sequence(frames: int = 4, far: float = 0.0, size: int = 32) -> dict:
    """tiny_scene (its sphere, floor and light) with a bumpy mesh that slides and turns over the frames
    and a sphere whose centre moves; ``far``: a second mesh, first on top of the first, moves that
    far away on the last frame."""
    d = tiny_scene(width=size, height=size, tile=16, spp=2, seed=5, name="refit")
    d["shapes"].append({**grid_mesh(), "transform": [{"translate": [0.7, 0.6, 0.3]}]})
    turn = {"translate": [0.4, 0.8, 0.2], "rotate": [0, 0.2588190, 0, 0.9659258]}
    tracks = [
        {
            "target": "shapes[3].transform",
            "keys": [{"frame": 1, "value": {"translate": [0.7, 0.6, 0.3]}}, {"frame": frames, "value": turn}],
        },
        {"target": "shapes[0].center", "keys": [{"frame": 1, "value": [0, 0.6, 0]}, {"frame": frames, "value": [-0.3, 0.7, 0.1]}]},
    ]
    if far:
        d["shapes"].append({**grid_mesh(bump=0.1), "transform": [{"translate": [0.7, 0.6, 0.32]}]})
        keys = [{"frame": k, "value": {"translate": [0.7 + (far if k == frames else 0.0), 0.6, 0.32]}} for k in (frames - 1, frames)]
        tracks.append({"target": "shapes[4].transform", "interpolation": "step", "keys": keys})
    d["animation"] = {"start": 1, "end": frames, "tracks": tracks}
    return d


def render_frames(scene, cache, frames=None):
    """Each frame of ``scene`` through a worker's FrameRenderers (the geometry cache given): (renderer, image) per frame."""
    from service.imaging.assemble import FilmAccumulator
    from service.scene import DEFAULT_LIMITS, tile_grid
    from worker.assets import AssetSource
    from worker.frame_renderers import FrameRenderers

    seq = FrameRenderers("job", scene, AssetSource(), device(), cache, DEFAULT_LIMITS)
    out = []
    for k in frames or seq.frames:
        r = seq.renderer(k)
        acc = FilmAccumulator(r.scene.film)
        for tile in tile_grid(r.scene.film):
            acc.add(r.render_tile(tile))
        out.append((r, acc.image()))
    return out


def still(scene, k):
    """Frame k rendered as a still, its BVH built from scratch."""
    from service.scene import DEFAULT_LIMITS
    from service.scene.timeline import scene_at
    from worker.assets import AssetSource
    from worker.render import render_frame

    image, _ = render_frame(scene_at(scene, k, DEFAULT_LIMITS), AssetSource(), device())
    return image


def test_a_moving_mesh_sequence_refits_and_every_frame_is_the_rebuilt_still_bit_for_bit(caplog):
    from service.scene import validate_scene
    from worker.scene_cache import GeometryCache

    scene = validate_scene(moving_mesh_sequence(frames=4))
    cache: GeometryCache = GeometryCache(2, max_sah_ratio=1.5)
    with caplog.at_level(logging.INFO, logger="clfarm.worker"):
        frames = render_frames(scene, cache)
    assert [(r.bvh_built, r.bvh_refit) for r, _ in frames] == [(True, False)] + [(False, True)] * 3
    assert (cache.builds, cache.refits) == (1, 3)
    assert sum("BVH refit (" in m and " ms)" in m for m in caplog.messages) == 3
    images = [img.rgba for _, img in frames]
    assert not np.array_equal(images[0], images[-1]), "the mesh and the sphere moved"
    for k, img in enumerate(images, start=1):
        ref = still(scene, k).rgba
        assert float(ref[..., :3].mean()) > 0.01
        assert np.array_equal(img, ref), f"frame {k}: the refit tree's image differs from the rebuilt one's"


def test_a_shape_that_moves_far_rebuilds_and_a_topology_change_builds(caplog):
    from service.scene import validate_scene
    from worker.scene_cache import GeometryCache

    scene = validate_scene(moving_mesh_sequence(frames=3, far=2.5, size=16))
    # the refit trees' SAH cost over the built one's: frame 2 about 1.03, frame 3 about 1.4
    cache: GeometryCache = GeometryCache(2, max_sah_ratio=1.2)
    with caplog.at_level(logging.INFO, logger="clfarm.worker.bvh"):
        frames = render_frames(scene, cache)
    # frame 2: small moves, refit; frame 3: the second mesh leaves the first (their leaves mixed both)
    assert [(r.bvh_built, r.bvh_refit) for r, _ in frames] == [(True, False), (False, True), (True, False)]
    assert any("rebuilding" in m and "bvh_refit_max_sah_ratio" in m for m in caplog.messages)
    assert np.array_equal(frames[2][1].rgba, still(scene, 3).rgba)
    # with the threshold out of the way the same frame refits, and renders the same image
    lax: GeometryCache = GeometryCache(2, max_sah_ratio=1000.0)
    refit = render_frames(scene, lax)
    assert [r.bvh_refit for r, _ in refit] == [False, True, True]
    assert np.array_equal(refit[2][1].rgba, frames[2][1].rgba)
    # another job's geometry with one more shape, on the same worker: another topology, built
    more = moving_mesh_sequence(frames=3, size=16)
    more["shapes"].append({"type": "sphere", "center": [-1, 0.3, 0], "radius": 0.3, "material": "red"})
    again = render_frames(validate_scene(more), lax, frames=[1])
    assert again[0][0].bvh_built and not again[0][0].bvh_refit


# -- through the farm -----------------------------------------------------------------------------------
def test_bvh_refits_are_counted_on_the_job_and_the_workers_heartbeat(farm_factory):
    farm = farm_factory(workers=1)
    farm.wait_workers(1)
    scene = moving_mesh_sequence(frames=3, size=16)
    job = farm.wait_job(farm.client.submit(scene)["id"])
    assert job["state"] == "done", job
    assert (job["bvh_builds"], job["bvh_refits"]) == (1, 2), "one worker: frame 1 built, frames 2 and 3 refit"
    deadline = time.monotonic() + 15  # the heartbeat reports the counters about once a second
    while (worker := farm.client.workers()[0])["bvh_refits"] < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert (worker["bvh_builds"], worker["bvh_refits"]) == (1, 2), worker
