"""Refitting the BVH of frames whose triangles move while the shutter is open (worker/bvh/refit.py: ``lanes``,
worker/bvh/_refit.c: sphere_boxes, worker/resident_geometry.py, worker/render.py).

* A tree with moving-triangle segments (record lanes of the sphere tree) refit to the geometry it was built
  from is the build bit for bit; refit to the next frame, its record words are those a rebuild writes and
  every segment's leaf box holds it at both of its steps; without the frame's lanes it is refused.
* A 4-frame sequence with the shutter open (a mesh sliding and turning: K time steps a frame) refits frames
  2-4, and every frame is the still rebuilt from scratch, bit for bit.
* The patched upload of such a refit (a device with memory of its own) writes the record words too.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_bvh_refit import assert_patched_upload_is_the_refit, moving_mesh_sequence, render_frames, still

from service.scene import validate_scene
from service.scene.timeline import scene_at
from tests.bvh_walk import walk_tree
from worker.bvh.build import ROW_SPH_ID, ROW_SPH_RADIUS, SPH_ROWS, build_bvh, decode_leaf, sphere_tree_input
from worker.bvh.ellipsoids import record_words
from worker.bvh.refit import refit_bvh, topology_key
from worker.scene_cache import GeometryCache
from worker.scene_compile import compile_scene


def shutter_sequence(frames: int = 4) -> dict:
    """test_bvh_refit's moving-mesh sequence with a shutter of half a frame and 3 time steps; the mesh's keys
    moved out to frames 0 and frames + 1, so that every frame's shutter sees the same steady motion (a shutter
    past the last key would see a kink there, and its own number of steps: another topology)."""
    d = moving_mesh_sequence(frames=frames)
    # (the sphere's centre track goes: a shape's geometry other than its transform changing under an open shutter
    # is refused, timeline._shape_fields_in_shutter; the moving triangles are what this tests)
    d["animation"]["tracks"] = [t for t in d["animation"]["tracks"] if t["target"] != "shapes[0].center"]
    d["camera"]["shutter"] = {"open": -0.25, "close": 0.25, "steps": 3}
    keys = d["animation"]["tracks"][0]["keys"]
    keys[0]["frame"], keys[-1]["frame"] = 0, frames + 1
    return d


def frame_input(scene, k: int):
    cs = compile_scene(scene_at(scene, k))
    tris = np.asarray(cs.triangles, np.float32).reshape(-1, 3, 3)
    sph = np.asarray(cs.spheres, np.float32).reshape(-1, 4)
    pairs = np.asarray(cs.parallelograms, np.int32).reshape(-1, 2)
    return tris, sph, (pairs if len(pairs) else None), cs.moving_triangles


def built(tris, sph, pairs, mt):
    return build_bvh(tris, sph, pairs=pairs, moving_triangles=mt)


def refit(bvh, tris, sph, pairs, mt, lanes=True):
    return refit_bvh(
        bvh.nodes,
        bvh.prims,
        bvh.root,
        bvh.packet_width,
        tris,
        sph,
        lanes=sphere_tree_input(tris, sph, pairs, None, None, mt, None) if lanes else None,
    )


def test_a_tree_with_moving_triangle_segments_refits():
    scene = validate_scene(shutter_sequence())
    f2, f3 = frame_input(scene, 2), frame_input(scene, 3)
    mt2, mt3 = f2[3], f3[3]
    assert len(mt2) == 200 and len(mt2.times) == 3, "the mesh's triangles move over the shutter, in 3 steps"
    assert topology_key(*f2[:2], f2[2] if f2[2] is not None else np.zeros((0, 2)), mt2) == topology_key(
        *f3[:2], f3[2] if f3[2] is not None else np.zeros((0, 2)), mt3
    )
    b2 = built(*f2)
    same = refit(b2, *f2)
    assert np.array_equal(same.bvh.nodes.view(np.int32), b2.nodes.view(np.int32))
    assert np.array_equal(same.bvh.prims.view(np.int32), b2.prims.view(np.int32))
    assert same.changed_floats == 0
    # the next frame: the records a rebuild writes (they follow the packets, in the builder's order), and boxes
    # that hold every segment at both of its steps
    moved = refit(b2, *f3)
    b3 = built(*f3)
    words = record_words(*sphere_tree_input(f3[0], f3[1], f3[2], None, None, mt3, None).records)[0]
    assert words.size and not np.array_equal(words, record_words(*sphere_tree_input(f2[0], f2[1], f2[2], None, None, mt2, None).records)[0])
    assert np.array_equal(moved.bvh.prims[-words.size :].view(np.int32), b3.prims[-words.size :].view(np.int32))
    assert moved.changed_floats > words.size // 2  # the packets' boxes and the records changed
    segments = len(mt3.times) - 1
    steps = np.asarray(mt3.steps, np.float32)  # (K, k, 3, 3)
    held = []
    W = moved.bvh.packet_width

    def leaf(ref, lo, hi):
        kind, packets, offset = decode_leaf(ref)
        if kind != 1 or lo is None:
            return
        for p in range(packets):
            pk = moved.bvh.prims[offset * W + p * SPH_ROWS * W :][: SPH_ROWS * W].reshape(SPH_ROWS, W)
            for lane in range(W):
                seg = int(pk[ROW_SPH_ID, lane].view(np.int32)) - len(f3[1])  # among the appended record lanes
                if pk[ROW_SPH_RADIUS, lane] >= 0 or seg < 0:
                    continue
                j, i = divmod(seg, len(mt3))  # segment-major
                pts = np.concatenate([steps[j, i], steps[j + 1, i]])
                assert np.all(pts >= lo) and np.all(pts <= hi), (j, i)
                held.append(seg)

    walk_tree(moved.bvh, leaf)
    assert sorted(held) == list(range(segments * len(mt3)))
    with pytest.raises(ValueError, match="record lane"):
        refit(b2, *f3, lanes=False)


def test_a_shutter_open_sequence_refits_and_every_frame_is_the_rebuilt_still_bit_for_bit():
    scene = validate_scene(shutter_sequence(frames=4))
    cache = GeometryCache(2, max_sah_ratio=1.5)
    frames = render_frames(scene, cache)
    assert [(r.bvh_built, r.bvh_refit) for r, _ in frames] == [(True, False)] + [(False, True)] * 3
    assert (cache.builds, cache.refits) == (1, 3)
    assert all(len(r.compiled.moving_triangles) == 200 and len(r.compiled.moving_triangles.times) == 3 for r, _ in frames)
    images = [img.rgba for _, img in frames]
    for k, img in enumerate(images, start=1):
        ref = still(scene, k).rgba
        assert float(ref[..., :3].mean()) > 0.01
        assert np.array_equal(img, ref), f"frame {k}: the refit tree's image differs from the rebuilt one's"
    # the blur is there: the same frame with the shutter closed differs
    closed = validate_scene(moving_mesh_sequence(frames=4))
    assert not np.array_equal(images[1], still(closed, 2).rgba)


def test_a_moving_triangle_refit_patches_its_records_on_a_device_with_memory_of_its_own():
    """The patched upload (forced: PoCL is a CPU device) of a refit with moving-triangle segments: the changed
    ranges include the record words after the packets, and the device's buffers are the refit tree's."""
    import pyopencl as cl
    from geometry_kernels import device

    from worker.geometry import GeometryBuffers
    from worker.resident_geometry import PreparedGeometry, ResidentGeometry, upload

    dev = device()
    scene = validate_scene(shutter_sequence())
    f2, f3 = frame_input(scene, 2), frame_input(scene, 3)
    pairs = np.zeros((0, 2), np.int32) if f2[2] is None else f2[2]
    geo = GeometryBuffers.build(f2[0], f2[1], parallelograms=pairs, moving_triangles=f2[3])
    src = geo.bvh
    src_nodes, src_prims, root = src.nodes.copy(), src.prims.copy(), src.root
    source = ResidentGeometry(geo, geo.upload(dev, drop_host=True), "t", 1.0, 1.0)
    lanes = sphere_tree_input(f3[0], f3[1], f3[2], None, None, f3[3], None)
    r = refit_bvh(src_nodes, src_prims, root, src.packet_width, f3[0], f3[1], lanes=lanes)
    words = record_words(*lanes.records)[0]
    assert r.prim_spans[-1].tolist() == [src_prims.size - words.size, src_prims.size]  # the records changed
    prepared = PreparedGeometry(GeometryBuffers.from_bvh(r.bvh, f3[0], f3[1], pairs), r, 1.0, 1.0, 0.0, source)
    assert_patched_upload_is_the_refit(dev, prepared, source, src_prims)
