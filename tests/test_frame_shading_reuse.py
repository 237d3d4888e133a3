"""A sequence frame whose materials or lights changed keeps the resident geometry and programs and uploads only the
scene buffers whose bytes changed (worker/frame_renderers.py `shading_only`, worker/render.py
`SceneRenderer.with_scene_buffers`, worker/scene_device.py `SceneBuffers.updated`); every frame stays
bit-identical to the frame prepared with reuse disabled (``reuse_scene=False``: its own compile and uploads)."""

from __future__ import annotations

import time

import numpy as np
from farm_fixtures import farm_factory  # noqa: F401
from geometry_kernels import device
from test_frame_scene_reuse import image_of, sequence

RED = [{"frame": 1, "value": [0.9, 0.1, 0.1]}, {"frame": 3, "value": [0.1, 0.9, 0.1]}]
MATERIAL_TRACKS = [{"target": "materials.red.reflectance", "interpolation": "linear", "keys": RED}]
INTENSITY = [{"frame": 1, "value": [0.5, 0.5, 0.5]}, {"frame": 3, "value": [2.0, 1.0, 0.2]}]
POSITION = [{"frame": 1, "value": [0.3, 0.6, 0.4]}, {"frame": 3, "value": [-0.3, 0.5, 0.4]}]
LIGHT_TRACKS = [
    {"target": "lights[0].intensity", "interpolation": "linear", "keys": INTENSITY},
    {"target": "lights[0].position", "interpolation": "linear", "keys": POSITION},
]


def with_point_light(d: dict) -> dict:
    d["lights"] = [{"type": "point", "position": [0.3, 0.6, 0.4], "intensity": [0.5, 0.5, 0.5]}]
    return d


def reused_and_reference(d: dict):
    """(the FrameRenderers that reused, its frames' renderers, [(its frame's image, that frame's with reuse disabled)])."""
    from service.scene import DEFAULT_LIMITS, validate_scene
    from worker.assets import AssetSource
    from worker.frame_renderers import FrameRenderers
    from worker.scene_cache import GeometryCache

    scene = validate_scene(d)
    seq = FrameRenderers("job", scene, AssetSource(), device(), GeometryCache(2), DEFAULT_LIMITS)
    ref = FrameRenderers("ref", scene, AssetSource(), device(), GeometryCache(2), DEFAULT_LIMITS, reuse_scene=False)
    renderers = [seq.renderer(k) for k in seq.frames]
    pairs = [(image_of(r), image_of(ref.renderer(k))) for k, r in zip(seq.frames, renderers, strict=True)]
    assert ref.scene_reuses == 0 and ref.frames_prepared == len(ref.frames)
    return seq, renderers, pairs


def assert_frames_identical(pairs) -> None:
    for k, (reused, fresh) in enumerate(pairs):
        assert reused.tobytes() == fresh.tobytes(), f"frame index {k} differs from the frame prepared with reuse disabled"
    assert len({p[0].tobytes() for p in pairs}) == len(pairs), "every frame should differ from the others"


def assert_shares_geometry(seq, renderers, uploaded: set[str]) -> None:
    first, *later = renderers
    for r in later:
        assert r.device_geometry is first.device_geometry, "the BVH and primitive buffers are the first frame's"
        assert set(r.scene_buffers.changed) == uploaded, r.scene_buffers.changed
        for name, buf in r.scene_buffers.by_name.items():
            assert (buf is first.scene_buffers.by_name[name]) == (name not in uploaded), name
    assert (seq.scene_reuses, seq.scene_updates, seq.frames_prepared) == (2, 2, 1)
    assert (seq.geometry.builds, seq.geometry.refits) == (1, 0)


def test_a_material_keyed_sequence_uploads_the_materials_only_and_every_frame_is_the_reference_bit_for_bit(caplog):
    caplog.set_level("INFO", logger="clfarm.worker")
    seq, renderers, pairs = reused_and_reference(sequence(MATERIAL_TRACKS, frames=3))
    assert_frames_identical(pairs)
    # the red diffuse's record and its lane-table column; the lights (the ceiling's) are the same
    assert_shares_geometry(seq, renderers, {"materials", "tables"})
    assert sum("scene reused (buffers updated: materials, tables)" in r.getMessage() for r in caplog.records) == 2


def test_a_light_keyed_sequence_uploads_the_lights_only_and_every_frame_is_the_reference_bit_for_bit():
    seq, renderers, pairs = reused_and_reference(with_point_light(sequence(LIGHT_TRACKS, frames=3)))
    assert_frames_identical(pairs)
    assert_shares_geometry(seq, renderers, {"lights", "light_table", "tables"})


def test_a_light_emission_and_camera_keyed_sequence_is_reused_too():
    """The fly-through's camera tracks, the point light's and the ceiling light's emission (a shape's field)."""
    d = with_point_light(sequence(frames=3))
    emission = [{"frame": 1, "value": [18.0, 14.0, 7.0]}, {"frame": 3, "value": [4.0, 9.0, 12.0]}]
    d["animation"]["tracks"] += [*LIGHT_TRACKS, {"target": "shapes[0].emission", "interpolation": "linear", "keys": emission}]
    seq, renderers, pairs = reused_and_reference(d)
    assert_frames_identical(pairs)
    assert (seq.scene_updates, seq.frames_prepared) == (2, 1)
    assert {"emissions", "lights", "light_table"} <= set(renderers[-1].scene_buffers.changed)


def test_a_material_whose_alpha_mask_changes_prepares_its_frames(caplog):
    """An alpha cutoff is a material's number, but the geometry core holds the masks: the compiled geometry
    differs, and the frame is prepared in full (its own BVH: a masked scene's is not shared)."""
    caplog.set_level("INFO", logger="clfarm.worker")
    cut = [{"frame": 1, "value": 0.2}, {"frame": 3, "value": 0.8}]
    d = sequence([{"target": "materials.red.alpha_cutoff", "interpolation": "linear", "keys": cut}], frames=3)
    d["materials"]["red"]["opacity"] = {"type": "checkerboard", "scale": [4, 4]}
    seq, _, pairs = reused_and_reference(d)
    assert_frames_identical(pairs)
    assert (seq.scene_reuses, seq.frames_prepared) == (0, 3)
    assert sum("alpha_masks differ from the resident geometry" in r.getMessage() for r in caplog.records) == 2


def test_shading_only_compares_the_evaluated_scenes_parts():
    from service.scene import DEFAULT_LIMITS, validate_scene
    from service.scene.timeline import scene_at
    from worker.frame_renderers import camera_only, shading_only

    scene = validate_scene(sequence(MATERIAL_TRACKS, frames=3))
    a, b = scene_at(scene, 1, DEFAULT_LIMITS), scene_at(scene, 2, DEFAULT_LIMITS)
    assert shading_only(a, b) and not camera_only(a, b)
    emission = b.model_copy(update={"shapes": [b.shapes[0].model_copy(update={"emission": (1.0, 2.0, 3.0)}), *b.shapes[1:]]})
    assert shading_only(a, emission)
    moved = b.model_copy(update={"shapes": [*b.shapes[:-1], b.shapes[-1].model_copy(update={"transform": None})]})
    assert not shading_only(a, moved)
    fewer = b.model_copy(update={"shapes": b.shapes[:-1]})
    assert not shading_only(a, fewer)
    film = b.model_copy(update={"film": b.film.model_copy(update={"width": 24})})
    assert not shading_only(a, film)
    depth = b.model_copy(update={"integrator": b.integrator.model_copy(update={"max_depth": 4})})
    assert not shading_only(a, depth)
    photon = b.model_copy(update={"integrator": b.integrator.model_copy(update={"type": "photon"})})
    assert not shading_only(photon, photon)


def test_scene_buffers_updated_uploads_the_arrays_whose_bits_changed():
    """0.0 and -0.0 are equal numbers but not the same bytes: a buffer that held one is made again for the other;
    the (u, v) records are made again where the (u, v)s differ."""
    from service.scene import validate_scene
    from service.scene.timeline import scene_at
    from worker.assets import AssetSource
    from worker.scene_compile import compile_scene
    from worker.scene_device import SceneBuffers, changed_geometry

    scene = scene_at(validate_scene(sequence(MATERIAL_TRACKS, frames=3)), 1)
    cs = compile_scene(scene, AssetSource())
    first = SceneBuffers(device(), cs)
    same = SceneBuffers.updated(device(), compile_scene(scene, AssetSource()), first, cs)
    assert same.changed == () and same.kernel_args == first.kernel_args
    signed = compile_scene(scene, AssetSource())
    signed.emissions = signed.emissions.copy()
    zero = np.flatnonzero(signed.emissions.reshape(-1) == 0.0)[0]
    signed.emissions.reshape(-1)[zero] = -0.0
    assert SceneBuffers.updated(device(), signed, first, cs).changed == ("emissions",)
    signed.tri_uvs = signed.tri_uvs + np.float32(0.25)
    uvs = SceneBuffers.updated(device(), signed, first, cs)
    assert uvs.changed == ("emissions", "tri_uvs")
    assert uvs.uvs_view.tobytes() == signed.tri_uvs.tobytes()
    assert changed_geometry(cs, signed) == []
    signed.triangles = signed.triangles + np.float32(0.5)
    assert changed_geometry(cs, signed) == ["triangles"]


# -- through the farm -----------------------------------------------------------------------------------
def test_a_sequence_job_reports_its_frames_reused_and_prepared_and_its_bvh_work(farm_factory):
    """Frame 2 changes a material only (reused, its buffers updated), frame 3 moves a box too (a step key:
    prepared, its BVH refit or built): one worker reports 2 prepared, 1 reused, 2 BVHs made, on the job and
    in its heartbeat."""
    move = [{"frame": 1, "value": {"translate": [0, 0, 0]}}, {"frame": 3, "value": {"translate": [0.2, 0.1, 0]}}]
    tracks = [*MATERIAL_TRACKS, {"target": "shapes[7].transform", "interpolation": "step", "keys": move}]
    farm = farm_factory(workers=1)
    farm.wait_workers(1)
    job = farm.wait_job(farm.client.submit(sequence(tracks, frames=3))["id"])
    assert job["state"] == "done", job
    assert (job["frames_prepared"], job["frames_reused"]) == (2, 1), job
    assert job["bvh_builds"] >= 1 and job["bvh_builds"] + job["bvh_refits"] == 2, job
    assert job["prepare_seconds"] > 0.0
    deadline = time.monotonic() + 15  # the heartbeat reports the counters about once a second
    # (wait for both counters: a heartbeat sent between frame 2's reuse and frame 3's preparation carries 1 and 1)
    while ((worker := farm.client.workers()[0])["scene_reuses"], worker["frames_prepared"]) < (1, 2) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert (worker["scene_reuses"], worker["frames_prepared"]) == (1, 2), worker
    assert worker["prepare_seconds"] >= job["prepare_seconds"] - 1e-6
