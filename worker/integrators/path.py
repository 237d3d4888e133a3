"""Host driver of the path tracer (kernels/integrators/path.cl).

The program is built once per process; `launch` enqueues one sample pass of
a tile. Each work-item traces ``lanes`` paths at once (one per SIMD lane,
`default_lanes`: 8 or 16) and owns ``lanes × ROUNDS`` consecutive samples of
the pass, which its lanes take in turn as their paths end; a pass of
``tile.pixels × n_samples`` samples has ``ceil(samples / (lanes × ROUNDS))``
work-items, padded to the kernel's own local size (LOCAL_SIZE: small, so that a
pass still has several work-groups per thread).

Ray queries go through the packet traversal (kernels/integrators/packet_trace.cl)
on scenes of at most ``PACKET_MAX_PRIMS`` primitives (packets won up to ~250
triangles by 1.2-1.3x, lost from ~1000 on), and through the geometry
core's per-ray traversal, one lane at a time, on larger ones. Primitives are
counted as the BVH holds them: a parallelogram (two triangles of a rectangle,
quad or box face, tested at once) counts once.
"""

from __future__ import annotations

import functools
from pathlib import Path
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
LANES = 8  # paths per work-item (one per SIMD lane) where the CPU has no AVX-512: see default_lanes
LOCAL_SIZE = 8
# Samples per lane of a work-item: a work-item's last paths run with its other lanes idle, a
# tail that more rounds make a smaller share. 32 against 16 (2026-12-18, AVX2, 8 lanes, one
# process rendering with each in turn, 6 rounds): Cornell box 1.031, statue 100k diffuse 1.034,
# terrain 100k gold 1.032 (medians); the radiance within 4e-6 (the shadow rays' sums in another
# order: a queue flushes at other bounces). docs/benchmarks.md.
ROUNDS = 32
PACKET_MAX_PRIMS = 512  # measured crossover: ~700-900 triangles of a terrain scene


@functools.cache
def default_lanes() -> int:
    """Paths per work-item, one per SIMD lane of the path kernel's state vectors: 16 where
    the CPU (PoCL compiles for the host's) has AVX-512, one register per path value, else
    ``LANES`` (8: AVX2 holds 8 floats a register, 16 take two).

    Measured: on the AVX-512 machine of the first version of the kernel 8 lanes ran at
    0.8x of 16 (bench/pathtrace.py); on the AVX2 machine of 2026-12-17, interleaved A/B,
    8 against 16 gave the Cornell box 1.15-1.65x and the 100k-1.3M triangle bench scenes
    1.07-1.26x samples per CPU-second, the same images (docs/benchmarks.md)."""
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text()
    except OSError:
        return LANES
    return 16 if " avx512f" in cpuinfo else LANES


def path_program(device: Device, scene_options: tuple[str, ...], lanes: int = 0, prelude: str = ""):
    """The path tracer's program (built once per process and text: `Device.program`) for a scene
    whose argument lists ask for ``scene_options`` (kernel_binding.scene_build_options)."""
    text = kernels.source("integrators/path.cl", f"#define LANES {lanes or default_lanes()}\n{prelude}")
    return device.program(text, BUILD_OPTIONS + scene_options)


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
        self.lanes = lanes or default_lanes()
        program = path_program(device, scene_build_options(geometry_args, scene_args), self.lanes, prelude)
        self.kernel = cl.Kernel(program, "path_trace")
        self.fixed_args = [
            *geometry_args,
            *scene_args,
            *camera_args(camera, film, device.ctx),
        ]
        self.settings_args = PATH_SETTINGS_PARAMS.bind(
            {
                "seed": np.uint32(integ.seed),
                "sampler_kind": np.uint32(SAMPLER_KIND[getattr(integ, "sampler", "sobol")]),
                "max_depth": np.int32(integ.max_depth),
                "rr_depth": np.int32(integ.rr_depth),
                "rounds": np.int32(ROUNDS),
                "packet_mode": np.int32(self.packet_mode),
                "hide_emitters": np.int32(integ.hide_emitters),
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
