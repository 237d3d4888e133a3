"""Rendering a scene on this process's device: `SceneRenderer` and `render_frame`.

A `SceneRenderer` makes one scene resident: meshes are loaded and put in
world space, the BVH is built and every buffer is uploaded once, in the
constructor; `render_tile` then only launches kernels. A tile is rendered in
sample passes (``samples_per_pass`` samples per pixel each) so that a worker
can check for cancellation and renew its lease between passes.

Photon mapping adds photon passes: `trace_photons(pass, chunk)` runs one photon
task, and the gather needs each pass's photons, which `photon_source(pass)`
supplies (on the farm: fetched from the API; in-process: traced here, chunk by
chunk, exactly as the farm's photon tasks split them).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from service.imaging.assemble import FilmAccumulator, Image
from service.protocol.tile_result import TileResult
from service.scene import Scene
from service.scene.tiles import Tile, splat_region, tile_grid
from service.settings import get_settings

from .assets import AssetSource
from .device import Device, default_device

if TYPE_CHECKING:
    import numpy as np

    from .integrators.photon import PhotonTracer
from .film import SampleBuffers, TileFilm
from .geometry import GeometryBuffers
from .integrators import make_integrator
from .scene_compile import compile_scene
from .scene_device import SceneBuffers

MIN_PASS_ITEMS = 32768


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
    ):
        t0 = time.perf_counter()
        self.scene = scene
        self.device = device or default_device()
        self.samples_per_pass = samples_per_pass or get_settings().samples_per_pass
        self.compiled = compile_scene(scene, assets)
        cs = self.compiled
        self.geometry = GeometryBuffers.build(cs.triangles, cs.spheres, parallelograms=cs.parallelograms)
        self.device_geometry = self.geometry.upload(self.device)
        self.scene_buffers = SceneBuffers(self.device, cs)
        self.max_tile = scene.film.tile_size
        # PoCL spends ~0.7 ms per enqueue: passes get at least MIN_PASS_ITEMS samples
        # (32 spp for a 32x32 tile, ~12 ms of the path tracer on one core here), which
        # still stop within ~20 ms of a cancel.
        tile_pixels = self.max_tile * self.max_tile
        self.samples_per_pass = max(self.samples_per_pass, -(-MIN_PASS_ITEMS // tile_pixels))
        self.film = TileFilm(self.device, scene.film, self.max_tile)
        self.samples = SampleBuffers(self.device, tile_pixels * self.samples_per_pass)
        self.integrator = make_integrator(
            self.device,
            scene,
            cs,
            self.device_geometry.kernel_args,
            self.scene_buffers.kernel_args,
            assets,
            bounds=self.geometry.bounds,
        )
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
    ) -> TileResult:
        if tile.width > self.max_tile or tile.height > self.max_tile:
            raise ValueError(f"tile {tile.index} is larger than the film's tile_size {self.max_tile}")
        t0 = time.perf_counter()
        spp = self.scene.integrator.spp
        passes = self.photon_tracer.integ.passes if self.photon_tracer is not None else 1
        total = spp * passes
        region = splat_region(tile, self.scene.film)
        self.film.begin(tile, region)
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
                self.integrator.launch(tile, pass_done, n, self.samples)
                self.film.splat(tile, region, self.samples, n)
                self.device.queue.finish()
                pass_done += n
                done += n
                if on_pass is not None:
                    on_pass(done, total)
        return self.film.result(tile, region, samples=tile.pixels * total, seconds=time.perf_counter() - t0)


def render_frame(
    scene: Scene,
    assets: AssetSource | None = None,
    device: Device | None = None,
    progress: Callable[[int, int], None] | None = None,
    tile_size: int | None = None,
) -> tuple[Image, float]:
    """Render every tile in this process and assemble the frame: (image, seconds)."""
    t0 = time.perf_counter()
    if tile_size is not None and tile_size != scene.film.tile_size:
        scene = scene.model_copy(update={"film": scene.film.model_copy(update={"tile_size": tile_size})})
    renderer = SceneRenderer(scene, assets, device)
    acc = FilmAccumulator(scene.film)
    tiles = tile_grid(scene.film)
    for i, tile in enumerate(tiles):
        acc.add(renderer.render_tile(tile))
        if progress is not None:
            progress(i + 1, len(tiles))
    return acc.image(), time.perf_counter() - t0
