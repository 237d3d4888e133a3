"""In-process renders keep tiles in flight on several lanes (worker/render.py): a lane
is a second renderer of the resident scene with its own queue, film and sample buffers.
The image must not depend on it: bit-identical with one lane and with several, with a
filter whose footprint crosses tile borders (the frame adds tiles in grid order)."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from tests.test_tiling import make_scene
from worker.render import SceneRenderer, render_frame


@pytest.mark.parametrize("filt", [None, {"type": "box"}])
def test_the_image_is_identical_with_the_overlap_on_and_off(filt):
    sc = make_scene(16, filt)  # 40x36 film: 9 tiles, odd, so the lanes get unequal shares
    one, _ = render_frame(sc, lanes=1)
    two, _ = render_frame(sc, lanes=2)
    three, _ = render_frame(sc, lanes=3)
    for other in (two, three):
        for name in ("rgba", "depth", "normal", "albedo", "coverage"):
            assert getattr(one, name).tobytes() == getattr(other, name).tobytes(), name


def test_a_lane_has_its_own_queue_and_buffers_and_renders_the_same_tile():
    sc = make_scene(16)
    r = SceneRenderer(sc)
    lane = r.lane()
    assert lane.device.queue is not r.device.queue and lane.device.ctx is r.device.ctx
    assert lane.film is not r.film and lane.samples is not r.samples and lane.integrator is not r.integrator
    assert lane.geometry is r.geometry and lane.scene_buffers is r.scene_buffers
    from service.scene.tiles import tile_grid

    tile = tile_grid(sc.film)[4]
    a, b = r.render_tile(tile), lane.render_tile(tile)
    for name in ("sum_wl", "sum_w", "aov_sum", "aov_count"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def test_photon_mapping_stays_on_one_lane():
    d = make_scene(16).model_dump(mode="json", exclude_none=True)
    d["integrator"] = {"type": "photon", "spp": 2, "photons": 2000}
    sc = validate_scene(d)
    r = SceneRenderer(sc)
    assert not r.can_lane
    with pytest.raises(ValueError, match="one lane"):
        r.lane()


def test_the_resident_scene_keeps_no_host_copy_of_the_bvh_and_reports_its_buffers():
    """After the upload the BVH lives on the device only (on PoCL that is host memory:
    a second copy would double a mesh scene's largest buffers); render_frame reports
    the preparation and the device buffers' size."""
    sc = make_scene(16)
    r = SceneRenderer(sc)
    assert r.geometry.bvh.nodes.size == 0 and r.geometry.bvh.prims.size == 0 and r.geometry.host_dropped
    with pytest.raises(RuntimeError, match="dropped"):
        r.geometry.upload(r.device)
    assert r.device_bytes() >= r.device_geometry.nbytes > 0
    timings: dict = {}
    render_frame(sc, timings=timings)
    assert timings["device_bytes"] == r.device_bytes()
    assert timings["prepare_seconds"] > 0 and timings["prepare_cpu_seconds"] > 0


def test_tiles_are_added_and_reported_in_grid_order_while_the_lanes_render(monkeypatch):
    """render_frame's progress hears tile 1 of 9 before the last tile is rendered (the last tile
    waits for it: with the frame assembled only after every lane finished, it would wait out the
    timeout and the order below would fail), and every tile once, in grid order."""
    import threading

    sc = make_scene(16)
    events: list[str] = []
    first_reported = threading.Event()
    render_tile = SceneRenderer.render_tile

    def tracked(self, tile, *args, **kwargs):
        if tile.index == 8:
            first_reported.wait(timeout=20)
        result = render_tile(self, tile, *args, **kwargs)
        events.append(f"rendered {tile.index}")
        return result

    def progress(done: int, total: int) -> None:
        events.append(f"progress {done}/{total}")
        first_reported.set()

    monkeypatch.setattr(SceneRenderer, "render_tile", tracked)
    image, _ = render_frame(sc, lanes=2, progress=progress)
    assert [e for e in events if e.startswith("progress")] == [f"progress {k}/9" for k in range(1, 10)]
    assert events.index("progress 1/9") < events.index("rendered 8")
    monkeypatch.setattr(SceneRenderer, "render_tile", render_tile)
    assert image.rgba.tobytes() == render_frame(sc, lanes=1)[0].rgba.tobytes()
