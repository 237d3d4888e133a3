"""A sequence job on a worker: the animated scene, and one renderer per frame sharing the geometry.

A sequence's tile task ``n`` is tile ``n % T`` of frame index ``n // T`` (T
tiles per frame: `service.protocol.frames`). The worker evaluates frame k
itself (``scene_at(scene, k)``, the one evaluation every still path uses), so
the farm's frame k is the in-process still render of that scene. Each
frame's renderer takes its BVH from the worker's `GeometryCache`: a frame
whose geometry did not move (camera-only or material-only animation) builds
none; only the scene buffers (camera, materials, lights) are uploaded again. A
frame whose shapes moved refits the resident tree of the same primitives
(worker/resident_geometry.py), or builds one when the refit tree would be too
slow to trace or the primitives changed.
Frames are handed out in order, so a couple of renderers in an LRU suffice.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from service.scene import Scene, tile_grid
from service.scene.limits import Limits
from service.scene.timeline import scene_at

from .scene_cache import GeometryCache, SceneCache

if TYPE_CHECKING:
    from .assets import AssetSource
    from .device import Device
    from .render import SceneRenderer

log = logging.getLogger("clfarm.worker")


def bvh_outcome(r: SceneRenderer) -> str:
    """What a frame's BVH cost, as the worker logs it: "BVH refit (N ms)", "BVH built (N ms)", "BVH reused"."""
    if r.bvh_refit:
        return f"BVH refit ({1000 * r.bvh_seconds:.0f} ms)"
    return f"BVH built ({1000 * r.bvh_seconds:.0f} ms)" if r.bvh_built else "BVH reused"


def is_sequence(scene: Scene) -> bool:
    return scene.animation is not None and scene.animation.frame_count() > 1


class FrameRenderers:
    """The renderers of a sequence's frames (a few, least recently used first out)."""

    def __init__(
        self,
        job_id: str,
        scene: Scene,
        assets: AssetSource,
        device: Device,
        geometry: GeometryCache,
        limits: Limits,
        keep: int = 2,
        **renderer_options,
    ):
        """``renderer_options``: more of SceneRenderer's keywords for every frame (the farm's
        prepared-BVH store, the preparation reports)."""
        if scene.animation is None:
            raise ValueError("a sequence needs an animation block")
        self.job_id = job_id
        self.scene = scene
        self.assets = assets
        self.device = device
        self.geometry = geometry
        self.limits = limits
        self.grid = tile_grid(scene.film)
        self.frames = list(scene.animation.frames())
        self._renderers: SceneCache[SceneRenderer] = SceneCache(keep)
        self.renderer_options = renderer_options

    def frame_of(self, task_index: int) -> tuple[int, int]:
        """(scene frame number, tile index within the frame) of tile task ``task_index``."""
        i, t = divmod(task_index, len(self.grid))
        if i >= len(self.frames):
            raise ValueError(f"tile task {task_index}: the job has {len(self.frames)} frames of {len(self.grid)} tiles")
        return self.frames[i], t

    def renderer(self, frame: int) -> SceneRenderer:
        from .render import SceneRenderer

        def build() -> SceneRenderer:
            r = SceneRenderer(
                scene_at(self.scene, frame, self.limits), self.assets, self.device, geometry_cache=self.geometry, **self.renderer_options
            )
            log.info("job %s frame %d: ready in %.2f s (%s)", self.job_id, frame, r.prepare_seconds, bvh_outcome(r))
            return r

        return self._renderers.get(str(frame), build)
