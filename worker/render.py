"""Rendering a scene on this process's device: `SceneRenderer` and `render_frame`.

A `SceneRenderer` makes one scene resident: meshes are loaded and put in
world space, the BVH is built (on a thread of its own, while the scene buffers
upload; the triangles' own buffer after it, so that they are never held twice
while the builder's working memory peaks), the film's and the integrator's
programs are built meanwhile on another (worker/program_prebuild.py) and every
buffer is uploaded once, in the constructor; `render_tile` then only launches kernels. A tile is rendered in
sample passes (``samples_per_pass`` samples per pixel each) so that a worker
can check for cancellation and renew its lease between passes.

Photon mapping adds photon passes: `trace_photons(pass, chunk)` runs one photon
task, and the gather needs each pass's photons, which `photon_source(pass)`
supplies (on the farm: fetched from the API; in-process: traced here, chunk by
chunk, exactly as the farm's photon tasks split them).

`render_frame` keeps both cores busy with *lanes*: `SceneRenderer.lane()` is a
second renderer over the same resident scene (geometry, scene buffers and
programs shared) with its own command queue, film and sample buffers, and a
thread per lane renders every other tile. One lane alone leaves a core idle at
the tail of each pass (the last work-groups, the finish, the Python between
passes); two queues let PoCL run one lane's pass while the other's drains.
Each tile is rendered exactly as one lane renders it and the tiles are added
to the frame in grid order, so the image does not depend on the lane count.
"""

from __future__ import annotations

import copy
import functools
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

from service.imaging.assemble import FilmAccumulator, Image
from service.protocol.tile_result import TileResult
from service.scene import Scene
from service.scene.tiles import Tile, splat_region, tile_grid
from service.settings import get_settings
from service.startup_timeline import mark

from .assets import AssetSource
from .device import Device, default_device

if TYPE_CHECKING:
    import numpy as np

    from .integrators.photon import PhotonTracer
from . import program_prebuild, resident_geometry
from .bvh.refit import AVAILABLE as refit_available
from .bvh.refit import topology_key
from .bvh_sharing import BvhShare, SharingStats, build_or_fetch
from .film import SampleBuffers, TileFilm
from .heap_trim import trim_heap
from .integrators import make_integrator
from .integrators.bdpt import BidirectionalTracer
from .scene_cache import GeometryCache, geometry_key
from .scene_compile import GeometryInput, compile_scene
from .scene_device import SceneBuffers

MIN_PASS_ITEMS = 32768
# SceneRenderer's preparation steps, in order (what `on_prepare` reports).
PREPARE_STEPS = ("scene", "bvh", "programs")
# Tiles in flight in render_frame (one per core here: 2).
LANES = 2


class RenderCancelled(Exception):
    """should_stop() returned True between two sample passes."""


class SceneRenderer:
    def __init__(
        self,
        scene: Scene,
        assets: AssetSource | None = None,
        device: Device | None = None,
        samples_per_pass: int | None = None,
        photon_source: Callable[[int], np.ndarray] | None = None,
        on_prepare: Callable[[str, int, int], None] | None = None,
        bvh_share: BvhShare | None = None,
        bvh_stats: SharingStats | None = None,
        geometry_cache: GeometryCache | None = None,
    ):
        """``geometry_cache``: where a resident BVH of the same geometry content is taken from (a
        sequence's frames), or one of the same topology is refit from (worker/resident_geometry.py);
        ``bvh_built`` says whether this renderer made one (built it, or fetched it from ``bvh_share``:
        worker/bvh_sharing.py), ``bvh_refit`` whether it refit one, ``bvh_seconds`` what that took.
        ``on_prepare(phase, step, steps)`` hears each preparation step as it begins."""
        t0 = time.perf_counter()
        # The preparation's steps, reported as they begin (a worker shows its job's
        # `preparing` stage with them): meshes and textures, BVH and upload, programs.
        step = on_prepare or (lambda phase, k, n: None)
        step("scene", 0, len(PREPARE_STEPS))
        trim_heap()  # what an earlier scene's render freed (a worker's previous job: ~65 MB after a 1.3M statue)
        self.scene = scene
        self.assets = assets
        self.device = device or default_device()
        self.samples_per_pass = samples_per_pass or get_settings().samples_per_pass
        # The BVH builds (in C, without the GIL, on its own threads) from the moment the
        # geometry is in world space (compile_scene's on_geometry), while this thread makes the
        # shading data and uploads the scene buffers. The resident geometry carries the alpha
        # masks (they follow the materials), the ellipsoids', moving spheres' and disks' records too: a
        # frame with any makes its own. Moving triangles' segments (an open shutter) are refit
        # (worker/bvh/refit.py: their boxes and records again), keyed by their motion as well.
        pool = ThreadPoolExecutor(1, thread_name_prefix="clfarm-bvh")
        started: dict = {}
        # set when the BVH is made, or as soon as no build is coming (a fetched blob, being checked):
        # then the triangles' device array need not wait for the builder's peak to pass (geometry_ready)
        no_build_peak = threading.Event()

        def start_geometry(g: GeometryInput) -> None:
            mark("geometry in world space: BVH starts")
            step("bvh", 1, len(PREPARE_STEPS))
            cache = geometry_cache
            if g.alpha_masks.size or len(g.ellipsoids) or len(g.moving_spheres) or len(g.disks):  # (records)
                cache = None
            key = geometry_key(g.triangles, g.spheres, g.parallelograms) if cache is not None else ""
            if key and len(g.moving_triangles):
                key += "+motion:" + g.moving_triangles.content_key()
            cached = cache.lookup(key) if cache is not None else None
            started.update(cache=cache, key=key, cached=cached)
            if cached is None:
                # (or fetches it: a BVH another worker built for the same geometry; worker/bvh_sharing.py)
                build = functools.partial(
                    build_or_fetch,
                    g.triangles,
                    g.spheres,
                    g.parallelograms,
                    bvh_share,
                    bvh_stats,
                    on_no_build=no_build_peak.set,
                    ellipsoids=g.ellipsoids,
                    moving_spheres=g.moving_spheres,
                    moving_triangles=g.moving_triangles,
                    disks=g.disks,
                )
                if cache is None:
                    started["build"] = pool.submit(build)
                    started["build"].add_done_callback(lambda _: no_build_peak.set())
                    return
                # a sequence's frame: refit a resident tree of the same primitives, or build (and keep) one
                topology = started["topology"] = topology_key(g.triangles, g.spheres, g.parallelograms, g.moving_triangles)
                source = cache.latest(lambda item: item.topology == topology) if refit_available else None
                if source is None:
                    started["build"] = pool.submit(resident_geometry.built, build)
                else:
                    refit = functools.partial(resident_geometry.refit_or_build, moving_triangles=g.moving_triangles)
                    started["build"] = pool.submit(refit, source, g.triangles, g.spheres, g.parallelograms, cache.max_sah_ratio, build)
                started["build"].add_done_callback(lambda _: no_build_peak.set())

        def bvh_made() -> None:
            if "build" in started:
                # a Geometry, or a sequence frame's PreparedGeometry (built or refit); the future held the builder's input
                started["made"] = started.pop("build").result()
                mark("BVH ready")
                trim_heap()

        def geometry_ready(sb: SceneBuffers) -> None:
            # The per-triangle arrays the device holds are not kept twice: the compiled scene's
            # (u, v)s become views of the device's arrays now, its triangles once the BVH has
            # read them. The triangles' device array is made after the BVH (SceneBuffers): the
            # builder's working memory, the preparation's peak, is freed by then; a fetched BVH has
            # no such peak: its array is made while the blob is checked, and the BVH taken after.
            cs.tri_uvs = sb.uvs_view
            if started["cached"] is None:
                no_build_peak.wait()
                if started["build"].done():
                    bvh_made()

        programs = ThreadPoolExecutor(1, thread_name_prefix="clfarm-programs")
        try:
            self.compiled = cs = compile_scene(scene, assets, on_geometry=start_geometry)
            mark("scene compiled")
            # the film's and the integrator's programs build while the scene buffers are made (worker/program_prebuild.py)
            programs.submit(program_prebuild.prebuild, self.device, scene, cs)
            trim_heap()  # the mesh load's temporaries, before the scene buffers (worker/heap_trim.py)
            self.scene_buffers = SceneBuffers(self.device, cs, before_triangles=geometry_ready)
            mark("scene buffers uploaded")
            bvh_made()  # (a fetched one still checked while the triangles' array was made)
            cached = started["cached"]
            self.bvh_built = cached is None
            self.bvh_refit = False
            self.bvh_seconds = 0.0
            prepared: resident_geometry.PreparedGeometry | None = None
            if cached is not None:
                self.geometry, self.device_geometry = cached.geometry, cached.device
            elif started["cache"] is not None:
                made: resident_geometry.PreparedGeometry = started.pop("made")
                self.geometry, prepared = made.geometry, made
                self.bvh_refit = made.refit is not None
                self.bvh_built = not self.bvh_refit
                self.bvh_seconds = made.seconds
            else:
                self.geometry = started.pop("made")
                self.bvh_seconds = self.geometry.build_seconds
        finally:
            pool.shutdown(wait=True)
            programs.shutdown(wait=False)  # (the renderer's own builds below wait for it, behind Device.program's lock)
        cs.triangles = self.scene_buffers.triangles_view
        # (the photon tracer's bounds, if it reads them, from the device's copy: the builder's input can go)
        self.geometry.bounds_from(cs.triangles, cs.spheres)
        if prepared is not None:
            # a refit tree on a device of its own memory: only its changed ranges are written
            self.device_geometry = resident_geometry.upload(prepared, self.device, cs.alpha_masks)
            item = resident_geometry.ResidentGeometry(
                self.geometry, self.device_geometry, started["topology"], prepared.sah, prepared.built_sah, prepared.refits
            )
            started["cache"].put(started["key"], item, refit=self.bvh_refit)
        elif cached is None:
            # the host BVH arrays are aligned (worker/bvh_sharing.py): the buffers are made over
            # them, no copy; the BVH lets go of them as it goes
            self.device_geometry = self.geometry.upload(self.device, cs.alpha_masks, drop_host=True)
        trim_heap()  # what the BVH build or fetch and the uploads freed
        mark("BVH uploaded")
        self.max_tile = scene.film.tile_size
        # PoCL spends ~0.7 ms per enqueue: passes get at least MIN_PASS_ITEMS samples
        # (32 spp for a 32x32 tile, ~12 ms of the path tracer on one core here), which
        # still stop within ~20 ms of a cancel.
        tile_pixels = self.max_tile * self.max_tile
        self.samples_per_pass = max(self.samples_per_pass, -(-MIN_PASS_ITEMS // tile_pixels))
        step("programs", 2, len(PREPARE_STEPS))
        self._tile_resources()
        self.photon_tracer: PhotonTracer | None = None
        self.photon_source = photon_source
        self._photon_passes_loaded: set[int] = set()
        if scene.integrator.type == "photon":
            from .integrators.photon import PhotonTracer

            self.photon_tracer = PhotonTracer(
                self.device, scene, self.device_geometry.kernel_args, self.scene_buffers.kernel_args, self.geometry.bounds
            )
            if self.photon_source is None:
                self.photon_source = self.trace_pass
        self.device.queue.finish()
        self.prepare_seconds = time.perf_counter() - t0
        mark("renderer ready")

    def with_camera(self, scene: Scene) -> SceneRenderer:
        """This resident scene rendered as ``scene``, which differs from this renderer's scene only in
        its camera and its integrator's seed (worker/frame_renderers.py `camera_only` decides, exactly):
        a sequence frame of a camera-only animation. Every device buffer (geometry, BVH, materials,
        lights, textures) is shared, and so are the film and sample buffers (the film settings are equal;
        a worker renders one tile at a time: a renderer's tiles never overlap the other's); only the
        integrator is made again, over the new camera's arguments and seed (its program from the device's
        cache). Its tiles are bit-identical to a fresh ``SceneRenderer(scene)``'s: the same kernels over
        the same buffers and arguments. ``prepare_seconds``: what this took."""
        import dataclasses

        from .scene_compile import camera_vectors

        if not self.can_lane:
            raise ValueError("photon mapping prepares every frame (its photons follow the seed)")
        t0 = time.perf_counter()
        other = copy.copy(self)
        other.scene = scene
        other.compiled = dataclasses.replace(self.compiled, camera=camera_vectors(scene, None))
        return other._with_new_integrator(t0)

    def with_scene_buffers(self, scene: Scene) -> SceneRenderer:
        """This resident geometry rendered as ``scene``, whose shapes' geometry is this renderer's and whose
        materials, lights, camera or seed may differ (worker/frame_renderers.py `shading_only` decides, from the
        scenes' parts): a sequence frame of a material- or light-only animation. The scene is compiled again
        (the materials' records, the lights, their alias table and lane tables follow from all of it), and
        `SceneBuffers.updated` uploads only the buffers whose bytes changed (``scene_buffers.changed``); the
        geometry core's buffers (BVH, primitives), the film and sample buffers are shared, as in `with_camera`,
        and the integrator is made again over the new arguments (its program from the device's cache). The
        compiled geometry is compared, exactly, with this renderer's: `GeometryChanged` where it differs (the
        frame then needs its own BVH). Its tiles are bit-identical to a fresh ``SceneRenderer(scene)``'s: the
        same kernels over the same bytes. ``prepare_seconds``: what this took."""
        from .scene_device import GeometryChanged, changed_geometry

        if not self.can_lane:
            raise ValueError("photon mapping prepares every frame (its photon map follows the lights)")
        t0 = time.perf_counter()
        cs = compile_scene(scene, self.assets)
        changed = changed_geometry(self.compiled, cs)
        if changed:
            raise GeometryChanged(f"the frame's {', '.join(changed)} differ from the resident geometry's")
        cs.triangles = self.compiled.triangles  # (the same bytes, compared: the device's view)
        other = copy.copy(self)
        other.scene = scene
        other.scene_buffers = sb = SceneBuffers.updated(self.device, cs, self.scene_buffers, self.compiled)
        # One copy of each per-triangle array, as in __init__: the compiled scene's are views of the device's arrays
        # (the previous frame's where a buffer was shared).
        cs.tri_uvs = sb.uvs_view
        for part in ("tri_info", "tri_ng", "tri_normals"):  # (the normals' buffer is theirs alone without tangents)
            held = sb.by_name[part].host_array
            if held.shape == getattr(cs, part).shape and held.dtype == getattr(cs, part).dtype:
                setattr(cs, part, held)
        other.compiled = cs
        return other._with_new_integrator(t0)

    def _integrator(self):
        """The integrator over this renderer's scene, compiled scene, geometry and scene buffers."""
        return make_integrator(
            self.device,
            self.scene,
            self.compiled,
            self.device_geometry.kernel_args,
            self.scene_buffers.kernel_args,
            self.assets,
            bounds=lambda: self.geometry.bounds,  # (made on first use: GeometryBuffers.bounds)
        )

    def _with_new_integrator(self, t0: float) -> SceneRenderer:
        """This copy (`with_camera`, `with_scene_buffers`) with its integrator made over its own scene, compiled
        scene and buffers (no BVH of its own: built/refit False), ``prepare_seconds`` counted from ``t0``."""
        self.bvh_built = self.bvh_refit = False
        self.bvh_seconds = 0.0
        self.integrator = self._integrator()
        self.device.queue.finish()
        self.prepare_seconds = time.perf_counter() - t0
        return self

    def _tile_resources(self) -> None:
        """What a renderer of tiles owns on its queue: the film, sample buffers and integrator."""
        self.film = TileFilm(self.device, self.scene.film, self.max_tile)
        self.samples = SampleBuffers(self.device, self.max_tile * self.max_tile * self.samples_per_pass)
        self.integrator = self._integrator()

    def device_bytes(self) -> int:
        """Bytes of the resident scene's device buffers (geometry and scene data)."""
        import pyopencl as cl

        seen: dict[int, int] = {}
        for holder in (self.device_geometry, self.scene_buffers):
            for value in vars(holder).values():
                values = value.values() if isinstance(value, dict) else value if isinstance(value, (list, tuple)) else [value]
                for v in values:
                    if isinstance(v, cl.MemoryObject):
                        seen[id(v)] = int(v.size)
        return sum(seen.values())

    @property
    def can_lane(self) -> bool:
        """Whether `lane` may be used (photon mapping keeps its passes on one queue)."""
        return self.photon_tracer is None

    def lane(self) -> SceneRenderer:
        """Another renderer of this resident scene's tiles, on its own command queue
        (the geometry, scene buffers and compiled programs are shared, read-only)."""
        import pyopencl as cl

        if not self.can_lane:
            raise ValueError("photon mapping renders on one lane")
        other = copy.copy(self)
        other.device = copy.copy(self.device)  # same context and program cache, own queue
        other.device.queue = cl.CommandQueue(self.device.ctx)
        other._tile_resources()
        return other

    # -- photon mapping ------------------------------------------------------------------
    def _tracer(self) -> PhotonTracer:
        if self.photon_tracer is None:
            raise RuntimeError(f"photon passes of a scene rendered by the {self.scene.integrator.type!r} integrator")
        return self.photon_tracer

    def trace_photons(self, pass_index: int, chunk: int) -> np.ndarray:
        """The photons that photon task `chunk` of pass `pass_index` stores."""
        tracer = self._tracer()
        photon0, count = tracer.integ.chunks()[chunk]
        return tracer.trace(pass_index, photon0, count)

    def trace_pass(self, pass_index: int) -> np.ndarray:
        import numpy as np

        n_chunks = len(self._tracer().integ.chunks())
        return np.concatenate([self.trace_photons(pass_index, c) for c in range(n_chunks)])

    def _use_photon_pass(self, pass_index: int) -> None:
        from .integrators.photon import PhotonGatherer

        gatherer = self.integrator
        if not isinstance(gatherer, PhotonGatherer) or self.photon_source is None:
            raise RuntimeError("photon passes need the photon gatherer and a photon source")
        if pass_index not in self._photon_passes_loaded:
            gatherer.load_pass(pass_index, self.photon_source(pass_index))
            self._photon_passes_loaded.add(pass_index)
        gatherer.use_pass(pass_index)

    def render_tile(
        self,
        tile: Tile,
        should_stop: Callable[[], bool] | None = None,
        on_pass: Callable[[int, int], None] | None = None,
        samples: tuple[int, int] | None = None,
    ) -> TileResult:
        """Samples [first, end) of every pixel of the tile (``samples``; default [0, spp)).

        A refine (service/refine.py) renders [old spp, new spp) and adds the result to the
        stored sums: the samples are keyed by their index, so the sum is the full render's.
        With ``integrator.noise_threshold`` the tile samples adaptively
        (worker/adaptive_sampling.py) and ``samples`` must be the default."""
        if tile.width > self.max_tile or tile.height > self.max_tile:
            raise ValueError(f"tile {tile.index} is larger than the film's tile_size {self.max_tile}")
        t0 = time.perf_counter()
        first, end = samples if samples is not None else (0, self.scene.integrator.spp)
        if not 0 <= first <= end:
            raise ValueError(f"samples: [{first}, {end}) is not a range of sample indices")
        if getattr(self.scene.integrator, "noise_threshold", None) is not None:
            if (first, end) != (0, self.scene.integrator.spp):
                raise ValueError("samples: an adaptive render takes its own samples (no refine)")
            from .adaptive_sampling import render_adaptive

            return render_adaptive(self, tile, should_stop, on_pass)
        spp = end - first
        passes = self.photon_tracer.integ.passes if self.photon_tracer is not None else 1
        total = spp * passes
        region = splat_region(tile, self.scene.film)
        self.film.begin(tile, region)
        bdpt = self.integrator if isinstance(self.integrator, BidirectionalTracer) else None
        if bdpt is not None:
            bdpt.begin_tile()
        done = 0
        for p in range(passes):
            if self.photon_tracer is not None:
                self._use_photon_pass(p)
            pass_done = 0
            while pass_done < spp:
                if should_stop is not None and should_stop():
                    self.device.queue.finish()
                    raise RenderCancelled(f"tile {tile.index} stopped after {done} of {total} samples per pixel")
                n = min(self.samples_per_pass, spp - pass_done)
                self.integrator.launch(tile, first + pass_done, n, self.samples)
                self.film.splat(tile, region, self.samples, n)
                self.device.queue.finish()
                if bdpt is not None:
                    bdpt.collect()
                pass_done += n
                done += n
                if on_pass is not None:
                    on_pass(done, total)
        result = self.film.result(tile, region, samples=tile.pixels * total, seconds=time.perf_counter() - t0)
        result.sample_range = (first, end)
        if bdpt is not None:  # light tracing's splats, anywhere on the film (service.imaging.light_image)
            result.light = bdpt.light_image(total)
        return result


def render_frame(
    scene: Scene,
    assets: AssetSource | None = None,
    device: Device | None = None,
    progress: Callable[[int, int], None] | None = None,
    tile_size: int | None = None,
    lanes: int = LANES,
    timings: dict | None = None,
    bvh_share: BvhShare | None = None,
) -> tuple[Image, float]:
    """Render every tile in this process and assemble the frame: (image, seconds).
    ``lanes``: tiles in flight at once, each on its own queue and thread (the image
    is the same for any count). ``timings``, when given, gets ``prepare_seconds``
    (the scene made resident: meshes, BVH, uploads), ``prepare_cpu_seconds`` and ``device_bytes`` (the
    geometry's and scene's device buffers). ``bvh_share``: where the BVH may be fetched from
    instead of built, and is stored once built (worker/bvh_sharing.py)."""
    t0 = time.perf_counter()
    if tile_size is not None and tile_size != scene.film.tile_size:
        scene = scene.model_copy(update={"film": scene.film.model_copy(update={"tile_size": tile_size})})
    c0 = time.process_time()
    renderer = SceneRenderer(scene, assets, device, bvh_share=bvh_share)
    if timings is not None:
        timings["prepare_seconds"] = renderer.prepare_seconds
        timings["prepare_cpu_seconds"] = time.process_time() - c0  # every thread of the process
        timings["device_bytes"] = renderer.device_bytes()
    acc = FilmAccumulator(scene.film)
    tiles = tile_grid(scene.film)
    n_lanes = max(1, min(lanes, len(tiles))) if renderer.can_lane else 1
    if n_lanes == 1:
        for i, tile in enumerate(tiles):
            acc.add(renderer.render_tile(tile))
            if progress is not None:
                progress(i + 1, len(tiles))
        return acc.image(), time.perf_counter() - t0
    # Lane k renders tiles k, k + n, k + 2n, ... in that order, each on its own thread (one
    # single-thread pool per lane); this thread adds each tile to the frame as soon as it and
    # every tile before it are done: grid order, so the frame's float sums do not depend on the
    # lanes, while the lanes render (and `progress` hears every tile, not all at the end).
    pools = [ThreadPoolExecutor(1, thread_name_prefix=f"clfarm-lane{k}") for k in range(n_lanes)]
    try:
        # the first tile starts before the other lanes are made (their queues, films and sample
        # buffers: ~10 ms of this thread), which then take their tiles in the same order as before
        futures = [pools[0].submit(renderer.render_tile, tiles[0])]
        workers = [renderer] + [renderer.lane() for _ in range(n_lanes - 1)]
        mark("lanes ready")
        futures += [pools[i % n_lanes].submit(workers[i % n_lanes].render_tile, tile) for i, tile in enumerate(tiles) if i]
        for i, future in enumerate(futures):
            acc.add(future.result())
            if progress is not None:
                progress(i + 1, len(tiles))
    finally:
        for pool in pools:  # after a failed tile: the queued tiles are dropped, the ones in hand finish
            pool.shutdown(wait=True, cancel_futures=True)
    mark("lanes shut down")
    return acc.image(), time.perf_counter() - t0
