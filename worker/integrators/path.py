"""Host driver of the path tracer (kernels/integrators/path.cl).

The program is built once per process; `launch` enqueues one sample pass of
a tile. Each work-item traces ``LANES`` paths at once (one per SIMD lane) and
owns ``LANES × ROUNDS`` consecutive samples of the pass, which its lanes take in
turn as their paths end; a pass of ``tile.pixels × n_samples`` samples has
``ceil(samples / (LANES × ROUNDS))`` work-items, padded to the kernel's own local
size (LOCAL_SIZE: small, so that a pass still has several work-groups per thread).

Ray queries go through the packet traversal (kernels/integrators/packet_trace.cl)
on scenes of at most ``PACKET_MAX_PRIMS`` primitives (packets won up to ~250
triangles by 1.2-1.3x, lost from ~1000 on), and through the geometry
core's per-ray traversal, one lane at a time, on larger ones. Primitives are
counted as the BVH holds them: a parallelogram (two triangles of a rectangle,
quad or box face, tested at once) counts once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

import kernels
from kernels.layout.kernel_args import PATH_SETTINGS_PARAMS
from service.scene import Scene
from service.scene.integrator import PathIntegrator
from service.scene.tiles import Tile

from ..device import Device, KernelLauncher
from ..film import SampleBuffers
from .kernel_binding import N_TILE_ARGS, camera_args, scene_build_options, tile_args

if TYPE_CHECKING:
    from ..geometry import GeometryArgs

SAMPLER_KIND = {"sobol": 0, "independent": 1}
BUILD_OPTIONS = ("-cl-mad-enable",)
# Paths per work-item, one per SIMD lane. 8 (one AVX register per path value; 16 take
# two) against 16, interleaved A/B on this 2-core AVX2 machine: Cornell box (packet
# traversal) 1.15-1.65x, the 100k-1.3M triangle bench scenes (per-lane traversal)
# 1.07-1.26x samples per CPU-second, the same image (docs/benchmarks.md). The first
# version of the kernel measured 16 faster (8: 0.8x); the shading code has grown since.
# Not measured on an AVX-512 CPU, where 16 lanes fill one register.
LANES = 8
LOCAL_SIZE = 8
ROUNDS = 16
PACKET_MAX_PRIMS = 512  # measured crossover: ~700-900 triangles of a terrain scene


class PathTracer:
    def __init__(
        self,
        device: Device,
        scene: Scene,
        geometry_args: GeometryArgs,
        scene_args: list,
        camera: dict,
        n_prims: int | None = None,
        prelude: str = "",
        packet_mode: bool | None = None,
        lanes: int = 0,
    ):
        """prelude, packet_mode and lanes are for tests and experiments: source text put
        before the kernel's, forcing the packet traversal on or off, another lane count."""
        import pyopencl as cl

        self.device = device
        self.scene = scene
        integ = scene.integrator
        if not isinstance(integ, PathIntegrator):
            raise ValueError(f"integrator: the path tracer renders path scenes, not {integ.type}")
        film = scene.film
        if n_prims is None:
            n_prims = geometry_args.n_primitives  # worker.geometry.GeometryArgs
        self.packet_mode = int(n_prims <= PACKET_MAX_PRIMS if packet_mode is None else packet_mode)
        self.lanes = lanes or LANES
        program = device.program(
            kernels.source("integrators/path.cl", f"#define LANES {self.lanes}\n{prelude}"),
            BUILD_OPTIONS + scene_build_options(geometry_args, scene_args),
        )
        self.kernel = cl.Kernel(program, "path_trace")
        self.fixed_args = [
            *geometry_args,
            *scene_args,
            *camera_args(camera, film),
        ]
        self.settings_args = PATH_SETTINGS_PARAMS.bind(
            {
                "seed": np.uint32(integ.seed),
                "sampler_kind": np.uint32(SAMPLER_KIND[getattr(integ, "sampler", "sobol")]),
                "max_depth": np.int32(integ.max_depth),
                "rr_depth": np.int32(integ.rr_depth),
                "rounds": np.int32(ROUNDS),
                "packet_mode": np.int32(self.packet_mode),
            }
        )
        self.launcher = KernelLauncher(self.kernel, self.fixed_args, N_TILE_ARGS, self.settings_args)

    def launch(self, tile: Tile, sample0: int, n_samples: int, out: SampleBuffers) -> None:
        n = tile.pixels * n_samples
        if n > out.capacity:
            raise ValueError("sample pass larger than the sample buffers")
        per_item = self.lanes * ROUNDS
        items = -(-n // per_item)
        gsize = max(LOCAL_SIZE, -(-items // LOCAL_SIZE) * LOCAL_SIZE)
        self.launcher.launch(
            self.device,
            n,
            tile_args(tile, sample0, n_samples),
            out.args,
            gsize,
            LOCAL_SIZE,
        )
