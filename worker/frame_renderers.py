"""A sequence job on a worker: the animated scene, and one renderer per frame sharing the geometry.

A sequence's tile task ``n`` is tile ``n % T`` of frame index ``n // T`` (T
tiles per frame: `service.protocol.frames`). The worker evaluates frame k
itself (``scene_at(scene, k)``, the one evaluation every still path uses), so
the farm's frame k is the in-process still render of that scene. Each
frame's renderer takes its BVH from the worker's `GeometryCache` (or the
previous frame's renderer, below): a frame whose geometry did not move builds
none. A frame whose shapes moved refits the resident tree of the same primitives
(worker/resident_geometry.py), or builds one when the refit tree would be too
slow to trace or the primitives changed.
Frames are handed out in order, so a couple of renderers in an LRU suffice.

A frame whose evaluated scene differs from the previous frame's only in the
camera and the seed (`camera_only`: the scenes' parts compared, exactly) does
not prepare at all: it is the previous renderer with the camera's arguments
made again (`SceneRenderer.with_camera`: every device buffer shared, no scene
compile, no BVH lookup, no upload). ``scene_reuses`` counts them; the worker
logs "scene reused (camera only)".

A frame whose evaluated scene differs from the previous frame's only in its
materials, its lights[], its shapes' inline materials or emission, the camera
and the seed (`shading_only`, exactly; the shutter closed, no shape that
follows the camera when the camera moved) keeps the resident geometry and
programs as well: the scene is compiled again and only the buffers whose
bytes changed are uploaded (`SceneRenderer.with_scene_buffers`: the materials,
the lights, their alias table and lane tables; no BVH lookup, no geometry
upload). ``scene_updates`` counts them (and ``scene_reuses`` too); the worker
logs "scene reused (buffers updated: materials, ...)". Where the compiled
geometry turns out different after all, the frame is prepared as any other.

``frames_prepared`` counts the frames prepared in full (a `SceneRenderer`),
``prepare_seconds`` sums every frame's preparation: the worker reports them
with the job (worker/loop.py).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from service.scene import Scene, tile_grid
from service.scene.limits import Limits
from service.scene.shapes import BezierPatches, BSplineSurface, Curve
from service.scene.timeline import scene_at, shutter_open

from .scene_cache import GeometryCache, SceneCache
from .scene_device import GeometryChanged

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


# Shapes whose triangles follow the camera (tessellated to a pixel tolerance, ribbons facing the eye:
# worker/tessellation): a frame with any compiles its geometry again when the camera moves.
VIEW_DEPENDENT_SHAPES = (BezierPatches, BSplineSurface, Curve)


def camera_only(previous: Scene, scene: Scene) -> bool:
    """Whether ``scene`` (frame k evaluated) renders from ``previous``'s device buffers with only its camera
    and seed set: everything but the camera, the integrator's seed and the one-frame animation block is equal
    (pydantic equality, field by field: the unchanged parts of two evaluated frames are mostly the same
    objects), the shutter is closed in both (an open one evaluates the geometry over the frame), no shape's
    triangles depend on the view, and the integrator is not photon mapping (its photon passes follow the seed)."""
    if shutter_open(previous) or shutter_open(scene) or scene.integrator.type == "photon":
        return False
    if any(isinstance(shape, VIEW_DEPENDENT_SHAPES) for shape in scene.shapes):
        return False
    if previous.integrator.model_copy(update={"seed": scene.integrator.seed}) != scene.integrator:
        return False
    same_rest = previous.model_copy(update={"camera": scene.camera, "integrator": scene.integrator, "animation": scene.animation})
    return same_rest == scene


def shading_only(previous: Scene, scene: Scene) -> bool:
    """Whether ``scene`` (frame k evaluated) has ``previous``'s geometry, so that it renders over ``previous``'s
    resident BVH and geometry buffers with its scene buffers updated (`SceneRenderer.with_scene_buffers`):
    everything but the materials, the lights, each shape's inline material and emission, the camera, the
    integrator's seed and the one-frame animation block is equal (pydantic equality, field by field), the
    shutter is closed in both (an open one evaluates the geometry over the frame), no shape's triangles follow
    the camera where the camera differs, and the integrator is not photon mapping (its photon map follows the
    lights). A material's alpha mask or a shape's emission can still change what the geometry core holds: the
    renderer compares the compiled geometry too."""
    if shutter_open(previous) or shutter_open(scene) or scene.integrator.type == "photon":
        return False
    if previous.camera != scene.camera and any(isinstance(shape, VIEW_DEPENDENT_SHAPES) for shape in scene.shapes):
        return False
    if previous.integrator.model_copy(update={"seed": scene.integrator.seed}) != scene.integrator:
        return False
    if len(previous.shapes) != len(scene.shapes):
        return False
    for old, new in zip(previous.shapes, scene.shapes, strict=True):
        if old is not new and old.model_copy(update={"material": new.material, "emission": new.emission}) != new:
            return False
    parts = ("camera", "integrator", "animation", "materials", "lights", "shapes")
    same_rest = previous.model_copy(update={part: getattr(scene, part) for part in parts})
    return same_rest == scene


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
        reuse_scene: bool = True,
        photon_source_of: Callable[[int], Callable[[int], np.ndarray]] | None = None,
        **renderer_options,
    ):
        """``renderer_options``: more of SceneRenderer's keywords for every frame (the farm's
        prepared-BVH store, the preparation reports). ``reuse_scene``: a camera-only frame takes the
        previous frame's renderer (`camera_only`); False prepares every frame (a fresh reference).
        ``photon_source_of(frame index)``: a photon-mapping sequence's frame's ``photon_source`` (its
        passes' maps, fetched from the farm: each frame has its own); None: each frame traces its own."""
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
        self.photon_source_of = photon_source_of
        self.reuse_scene = reuse_scene
        self._last: SceneRenderer | None = None  # the frame prepared last (a camera-only frame's source)
        self.scene_reuses = 0  # frames that reused the previous frame's resident scene (camera only, or its buffers updated)
        self.scene_updates = 0  # of those, the frames whose scene buffers were updated (materials, lights)
        self.frames_prepared = 0  # frames prepared in full (a SceneRenderer: compile, BVH lookup or build, every upload)
        self.prepare_seconds = 0.0  # every frame's preparation, summed (reused or not)

    def photon_frame_of(self, task_index: int) -> int:
        """The scene frame number whose photons photon task ``task_index`` traces (service/protocol/photons.py)."""
        from service.protocol.photons import photon_task_of

        integ = self.scene.integrator
        i = photon_task_of(task_index, integ.passes, integ.photon_tasks)[0]  # type: ignore[union-attr]
        if i >= len(self.frames):
            raise ValueError(f"photon task {task_index}: the job has {len(self.frames)} frames")
        return self.frames[i]

    def frame_of(self, task_index: int) -> tuple[int, int]:
        """(scene frame number, tile index within the frame) of tile task ``task_index``."""
        i, t = divmod(task_index, len(self.grid))
        if i >= len(self.frames):
            raise ValueError(f"tile task {task_index}: the job has {len(self.frames)} frames of {len(self.grid)} tiles")
        return self.frames[i], t

    def renderer(self, frame: int) -> SceneRenderer:
        from .render import SceneRenderer

        def build() -> SceneRenderer:
            t0 = time.perf_counter()
            scene = scene_at(self.scene, frame, self.limits)
            last = self._last
            r: SceneRenderer | None = None
            if self.reuse_scene and last is not None and camera_only(last.scene, scene):
                r = last.with_camera(scene)
                outcome = "scene reused (camera only)"
            elif self.reuse_scene and last is not None and shading_only(last.scene, scene):
                try:
                    r = last.with_scene_buffers(scene)
                    self.scene_updates += 1
                    outcome = f"scene reused (buffers updated: {', '.join(r.scene_buffers.changed) or 'none'})"
                except GeometryChanged as e:  # (a material's alpha mask, say): prepared as any other frame
                    log.info("job %s frame %d: %s", self.job_id, frame, e)
            if r is not None:
                self.scene_reuses += 1
            else:
                options = dict(self.renderer_options)
                if self.photon_source_of is not None and scene.integrator.type == "photon":
                    options["photon_source"] = self.photon_source_of(self.frames.index(frame))
                r = SceneRenderer(scene, self.assets, self.device, geometry_cache=self.geometry, **options)
                self.frames_prepared += 1
                outcome = bvh_outcome(r)
            self._last = r
            seconds = time.perf_counter() - t0  # (with the frame's evaluation)
            self.prepare_seconds += seconds
            log.info("job %s frame %d: ready in %.1f ms (%s)", self.job_id, frame, 1000 * seconds, outcome)
            return r

        return self._renderers.get(str(frame), build)
