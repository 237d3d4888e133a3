"""A sequence's camera-only frame reuses the previous frame's resident scene (worker/frame_renderers.py
`camera_only`, worker/render.py `SceneRenderer.with_camera`), and every frame, reused or prepared, is
bit-identical to the frame prepared fresh (its own compile, BVH and uploads)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from geometry_kernels import device

ROOT = Path(__file__).resolve().parent.parent
FLYTHROUGH = ROOT / "examples" / "animation" / "flythrough.json"


def sequence(tracks=None, frames: int = 4, shutter=None) -> dict:
    """The example fly-through at 16x16, 2 spp, ``frames`` frames (its own camera tracks, or ``tracks``)."""
    d = json.loads(FLYTHROUGH.read_text())
    d["film"].update(width=16, height=16, tile_size=8)
    d["integrator"].update(spp=2, max_depth=3)
    d["animation"]["end"] = frames
    if tracks is not None:
        d["animation"]["tracks"] = tracks
    else:
        for t in d["animation"]["tracks"]:
            t["interpolation"] = "linear"
            t["keys"] = [dict(k, frame=min(k["frame"], frames)) for k in (t["keys"][0], t["keys"][-1])]
    if shutter is not None:
        d["camera"]["shutter"] = shutter
    return d


def image_of(renderer) -> np.ndarray:
    from service.imaging.assemble import FilmAccumulator
    from service.scene import tile_grid

    acc = FilmAccumulator(renderer.scene.film)
    for tile in tile_grid(renderer.scene.film):
        acc.add(renderer.render_tile(tile))
    return np.asarray(acc.image().rgba)


def frames_and_fresh(d: dict):
    """(FrameRenderers after the sequence, [(image with reuse, fresh image)] per frame)."""
    from service.scene import DEFAULT_LIMITS, validate_scene
    from service.scene.timeline import scene_at
    from worker.assets import AssetSource
    from worker.frame_renderers import FrameRenderers
    from worker.render import SceneRenderer
    from worker.scene_cache import GeometryCache

    scene = validate_scene(d)
    seq = FrameRenderers("job", scene, AssetSource(), device(), GeometryCache(2), DEFAULT_LIMITS)
    pairs = []
    for k in seq.frames:
        reused = image_of(seq.renderer(k))
        fresh = image_of(SceneRenderer(scene_at(scene, k, DEFAULT_LIMITS), AssetSource(), device()))
        pairs.append((reused, fresh))
    return seq, pairs


def assert_bit_identical(pairs) -> None:
    for k, (reused, fresh) in enumerate(pairs):
        assert reused.tobytes() == fresh.tobytes(), f"frame index {k} differs from its fresh preparation"
    assert any(pairs[0][0].tobytes() != p[0].tobytes() for p in pairs[1:]), "the frames should differ"


def test_a_camera_only_sequence_reuses_the_scene_and_every_frame_is_the_fresh_one_bit_for_bit(caplog):
    caplog.set_level("INFO", logger="clfarm.worker")
    seq, pairs = frames_and_fresh(sequence())
    assert_bit_identical(pairs)
    assert seq.scene_reuses == len(seq.frames) - 1
    assert seq.geometry.builds == 1
    assert sum("scene reused (camera only)" in r.getMessage() for r in caplog.records) == len(seq.frames) - 1


def test_a_material_only_sequence_updates_its_scene_buffers_and_equals_the_fresh_ones():
    """(tests/test_frame_shading_reuse.py: which buffers, and reuse disabled as the reference)"""
    keys = [{"frame": 1, "value": [0.9, 0.1, 0.1]}, {"frame": 3, "value": [0.1, 0.9, 0.1]}]
    tracks = [{"target": "materials.red.reflectance", "interpolation": "linear", "keys": keys}]
    seq, pairs = frames_and_fresh(sequence(tracks, frames=3))
    assert_bit_identical(pairs)
    assert seq.scene_reuses == seq.scene_updates == 2 and seq.frames_prepared == 1
    assert seq.geometry.builds == 1  # the BVH is the resident one


def test_a_moving_geometry_sequence_prepares_its_frames_and_equals_the_fresh_ones():
    keys = [{"frame": 1, "value": {"translate": [0, 0, 0]}}, {"frame": 3, "value": {"translate": [0.2, 0.1, 0]}}]
    tracks = [{"target": "shapes[7].transform", "interpolation": "linear", "keys": keys}]
    seq, pairs = frames_and_fresh(sequence(tracks, frames=3))
    assert_bit_identical(pairs)
    assert seq.scene_reuses == 0 and seq.frames_prepared == 3


def test_camera_only_compares_the_evaluated_scenes_parts():
    from service.scene import DEFAULT_LIMITS, validate_scene
    from service.scene.timeline import scene_at
    from worker.frame_renderers import camera_only

    scene = validate_scene(sequence())
    a, b = scene_at(scene, 1, DEFAULT_LIMITS), scene_at(scene, 2, DEFAULT_LIMITS)
    assert camera_only(a, b)
    assert camera_only(a, a)
    assert a.integrator.seed != b.integrator.seed  # (the seed is set, not compared)
    film = b.model_copy(update={"film": b.film.model_copy(update={"width": 24})})
    assert not camera_only(a, film)
    depth = b.model_copy(update={"integrator": b.integrator.model_copy(update={"max_depth": 4})})
    assert not camera_only(a, depth)
    light = b.model_copy(update={"lights": [*b.lights[:-1], b.lights[-1].model_copy(update={"intensity": 2.0})]}) if b.lights else None
    if light is not None:
        assert not camera_only(a, light)
    shape = b.model_copy(update={"shapes": [*b.shapes[:-1], b.shapes[-1].model_copy(update={"material": "red"})]})
    assert not camera_only(a, shape)
    photon = b.model_copy(update={"integrator": b.integrator.model_copy(update={"type": "photon"})})
    assert not camera_only(photon, photon)


def test_tiles_of_two_frames_that_share_a_scene_interleave_and_still_equal_the_fresh_ones():
    """A reused frame shares the film and sample buffers with the one before: a worker may render a tile of
    frame 1 after frame 2's renderer was made (a retried tile), one tile at a time."""
    from service.imaging.assemble import FilmAccumulator
    from service.scene import DEFAULT_LIMITS, tile_grid, validate_scene
    from service.scene.timeline import scene_at
    from worker.assets import AssetSource
    from worker.frame_renderers import FrameRenderers
    from worker.render import SceneRenderer
    from worker.scene_cache import GeometryCache

    scene = validate_scene(sequence(frames=2))
    seq = FrameRenderers("job", scene, AssetSource(), device(), GeometryCache(2), DEFAULT_LIMITS)
    one, two = seq.renderer(1), seq.renderer(2)
    assert seq.scene_reuses == 1 and two.film is one.film
    accs = [FilmAccumulator(one.scene.film), FilmAccumulator(two.scene.film)]
    for tile in tile_grid(one.scene.film):
        accs[1].add(two.render_tile(tile))
        accs[0].add(one.render_tile(tile))
    for k, acc in zip((1, 2), accs, strict=True):
        fresh = image_of(SceneRenderer(scene_at(scene, k, DEFAULT_LIMITS), AssetSource(), device()))
        assert np.asarray(acc.image().rgba).tobytes() == fresh.tobytes(), f"frame {k}"
