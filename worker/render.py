"""Rendering a scene on this process's device: `SceneRenderer` and `render_frame`.

A `SceneRenderer` makes one scene resident: meshes are loaded and put in
world space, the BVH is built and every buffer is uploaded once, in the
constructor; `render_tile` then only launches kernels. A tile is rendered in
sample passes (``samples_per_pass`` samples per pixel each) so that a worker
can check for cancellation and renew its lease between passes.
"""

from __future__ import annotations

import time
from typing import Callable

from service.imaging.assemble import FilmAccumulator, Image
from service.protocol.tile_result import TileResult
from service.scene import Scene
from service.scene.tiles import Tile, splat_region, tile_grid
from service.settings import get_settings

from .assets import AssetSource
from .device import Device, default_device
from .film import SampleBuffers, TileFilm
from .geometry import GeometryBuffers
from .integrators import make_integrator
from .scene_compile import compile_scene
from .scene_device import SceneBuffers


class RenderCancelled(Exception):
    """should_stop() returned True between two sample passes."""


class SceneRenderer:
    def __init__(
        self,
        scene: Scene,
        assets: AssetSource | None = None,
        device: Device | None = None,
        samples_per_pass: int | None = None,
    ):
        t0 = time.perf_counter()
        self.scene = scene
        self.device = device or default_device()
        self.samples_per_pass = samples_per_pass or get_settings().samples_per_pass
        self.compiled = compile_scene(scene, assets)
        cs = self.compiled
        self.geometry = GeometryBuffers.build(cs.triangles, cs.spheres)
        self.device_geometry = self.geometry.upload(self.device)
        self.scene_buffers = SceneBuffers(self.device, cs)
        self.max_tile = scene.film.tile_size
        self.film = TileFilm(self.device, scene.film, self.max_tile)
        self.samples = SampleBuffers(self.device, self.max_tile * self.max_tile * self.samples_per_pass)
        self.integrator = make_integrator(
            self.device, scene, cs, self.device_geometry.kernel_args, self.scene_buffers.kernel_args, assets
        )
        self.device.queue.finish()
        self.prepare_seconds = time.perf_counter() - t0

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
        region = splat_region(tile, self.scene.film)
        self.film.begin(tile, region)
        done = 0
        while done < spp:
            if should_stop is not None and should_stop():
                self.device.queue.finish()
                raise RenderCancelled(f"tile {tile.index} stopped after {done} of {spp} samples per pixel")
            n = min(self.samples_per_pass, spp - done)
            self.integrator.launch(tile, done, n, self.samples)
            self.film.splat(tile, region, self.samples, n)
            self.device.queue.finish()
            done += n
            if on_pass is not None:
                on_pass(done, spp)
        return self.film.result(tile, region, samples=tile.pixels * spp, seconds=time.perf_counter() - t0)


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
