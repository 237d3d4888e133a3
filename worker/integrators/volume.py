"""Host driver of volume compositing (kernels/integrators/volume.cl).

The constructor loads the density grid (once per scene: `SceneRenderer`
builds the integrator once), samples the transfer function into a table,
works out the world → voxel mapping and the occupancy of 4³-cell blocks
(empty-space skipping: blocks where the transfer function gives opacity 0
everywhere are stepped over) and uploads them; the program is built
once per process. `launch` enqueues one sample pass of a tile, like the path
tracer's.

Voxel-centre coordinates: voxel (i, j, k)'s centre is at (i, j, k) and the
grid's box [min, max] maps to [−0.5, n − 0.5] per axis, so
``p = A · x_world + b`` with ``A = diag(n / (max − min)) · M⁻¹`` (M the
volume's object-to-world transform).
"""

from __future__ import annotations

import numpy as np

import kernels
from service.scene import Scene
from service.scene.integrator import VolumeIntegrator
from service.scene.tiles import Tile
from service.scene.volume import TRANSFER_TABLE_SIZE, Volume
from service.scene.volumefile import load_grid
from service.settings import get_settings

from ..assets import AssetSource
from ..device import Device, KernelLauncher
from ..film import SampleBuffers
from ..zero_copy import aligned, aligned_empty, read_only_buffer
from .kernel_binding import N_TILE_ARGS, camera_args, scene_build_options, tile_args

BUILD_OPTIONS = ("-cl-mad-enable",)


def load_volume_grid(volume: Volume, assets: AssetSource | None, max_voxels: int | None = None) -> np.ndarray:
    """The density grid the volume names, float32 [z, y, x] (before density_scale), converted a slab at a
    time into an aligned array that a device buffer is made over as it is (`read_only_buffer`); a raw or
    .npy file is mapped, each slab's pages let go once converted, so the peak is the float grid and a
    slab (a float32 512³ grid's bytes beside it took the peak to 2x the grid); the mapping is let go on return."""
    assets = assets or AssetSource()
    # raw and .npy grids are read from a mapping of the file (no bytes object beside the float grid)
    mapped = volume.format in ("raw", "npy")
    data = assets.source_view(volume.file, volume.asset) if mapped else assets.source_bytes(volume.file, volume.asset)
    if max_voxels is None:
        max_voxels = get_settings().limits.max_volume_voxels
    return load_grid(data, volume, max_voxels, into=lambda shape: aligned_empty(shape, np.float32))


def transfer_table(volume: Volume, n: int = TRANSFER_TABLE_SIZE) -> tuple[np.ndarray, float, float]:
    """(n, 4) rgba table of the transfer function at n even densities in [d0, d1], and (d0, d1)."""
    pts = volume.control_points()
    d0, d1 = float(pts[0, 0]), float(pts[-1, 0])
    d = np.linspace(d0, d1, n)
    table = np.stack([np.interp(d, pts[:, 0], pts[:, c]) for c in range(1, 5)], axis=1)
    return table.astype(np.float32), d0, d1


def world_to_voxel(volume: Volume, dims_xyz: tuple[int, int, int]) -> np.ndarray:
    """3×4 [A | b]: world point → voxel-centre coordinates (x, y, z)."""
    lo = np.asarray(volume.bounds.min, np.float64)
    hi = np.asarray(volume.bounds.max, np.float64)
    n = np.asarray(dims_xyz, np.float64)
    inv = np.linalg.inv(volume.matrix())
    s = n / (hi - lo)
    a = s[:, None] * inv[:3, :3]
    b = s * (inv[:3, 3] - lo) - 0.5
    return np.column_stack([a, b])


BLOCK = 4  # cells per block edge of the occupancy grid (VOLUME_BLOCK in grid_trilinear.cl)


def block_density_range(grid: np.ndarray, block: int = BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """Per block of cells [b·block, (b+1)·block) per axis: min and max of the voxels its trilinear samples read.

    A sample whose clamped position has cell c reads voxels c and c + 1 (clamped), so block b
    reads voxels [b·block, (b+1)·block] ∩ grid; grid is [z, y, x], the result (bz, by, bx).
    """
    lo, hi = grid, grid
    for axis in range(3):
        n = grid.shape[axis]
        nb = -(-n // block)
        idx = np.minimum(np.arange(nb)[:, None] * block + np.arange(block + 1)[None, :], n - 1)  # (nb, block + 1)
        lo = np.take(lo, idx, axis=axis).min(axis=axis + 1)
        hi = np.take(hi, idx, axis=axis).max(axis=axis + 1)
    return lo, hi


OCCUPANCY_SLAB_BLOCKS = 4
"""Block layers (along z) `occupancy` takes at once: its temporaries are ~2.5x such a slab of the grid
(4 MiB of a 512² float32 layer each), not 2.5x the grid (1.3 GiB for 512³: a worker's peak)."""


def occupancy(grid: np.ndarray, density_scale: float, table: np.ndarray, d0: float, d1: float) -> np.ndarray:
    """uint8 (bz, by, bx): 0 where every sample in the block has opacity 0 through the table; a slab of
    `OCCUPANCY_SLAB_BLOCKS` block layers at a time (a slab's voxels and the layer after it, what its
    blocks' samples read)."""
    nz = grid.shape[0]
    layers = []
    for b0 in range(0, -(-nz // BLOCK), OCCUPANCY_SLAB_BLOCKS):
        b1 = min(b0 + OCCUPANCY_SLAB_BLOCKS, -(-nz // BLOCK))
        slab = grid[b0 * BLOCK : min(b1 * BLOCK, nz - 1) + 1]
        layers.append(_slab_occupancy(slab, b1 - b0, density_scale, table, d0, d1))
    return np.concatenate(layers)


def _slab_occupancy(slab: np.ndarray, n_layers: int, density_scale: float, table: np.ndarray, d0: float, d1: float) -> np.ndarray:
    lo, hi = block_density_range(slab)
    lo, hi = lo[:n_layers], hi[:n_layers]  # (a slab ending on the next layer's first voxel has one block more)
    n = len(table)
    scale = (n - 1) / (d1 - d0)
    # the table entries a lookup of a density in [lo, hi] interpolates, one more each side for rounding
    i0 = np.clip(np.floor((density_scale * lo.astype(np.float64) - d0) * scale) - 1, 0, n - 1).astype(np.int64)
    i1 = np.clip(np.floor((density_scale * hi.astype(np.float64) - d0) * scale) + 2, 0, n - 1).astype(np.int64)
    visible = np.concatenate([[0], np.cumsum(table[:, 3] > 0.0)])
    return ((visible[i1 + 1] - visible[i0]) > 0).astype(np.uint8)


def point_light_records(scene: Scene) -> np.ndarray:
    """(2 per light, 4) float32: (position, 0), (intensity, 0) of each point light."""
    lights = scene.point_lights()
    rec = np.zeros((max(1, 2 * len(lights)), 4), np.float32)
    for i, light in enumerate(lights):
        rec[2 * i, :3] = light.position
        rec[2 * i + 1, :3] = light.intensity
    return rec


class VolumeCompositor:
    def __init__(
        self,
        device: Device,
        scene: Scene,
        geometry_args: list,
        scene_args: list,
        camera: dict,
        assets: AssetSource | None = None,
        grid: np.ndarray | None = None,
        skip_empty: bool = True,
    ):
        import pyopencl as cl

        self.device = device
        self.scene = scene
        vol, integ = scene.volume, scene.integrator
        if vol is None:
            raise ValueError("volume: the volume integrator needs a volume block")
        if not isinstance(integ, VolumeIntegrator):
            raise ValueError(f"integrator: the volume compositor needs the volume integrator, not {integ.type!r}")
        self.grid = aligned(grid if grid is not None else load_volume_grid(vol, assets), np.float32)
        nz, ny, nx = self.grid.shape
        if self.grid.size >= 2**31:
            raise ValueError(f"volume: {nx}x{ny}x{nz} voxels exceed what the kernel indexes (2^31)")
        self.dims = (nx, ny, nz)
        self.table, d0, d1 = transfer_table(vol)
        self.w2v = world_to_voxel(vol, self.dims).astype(np.float32)
        mf = cl.mem_flags
        ro = mf.READ_ONLY | mf.COPY_HOST_PTR
        self.grid_buf = read_only_buffer(device.ctx, self.grid)  # over the grid itself: no second copy on a CPU device
        self.table_buf = cl.Buffer(device.ctx, ro, hostbuf=self.table)
        self.occupancy = occupancy(self.grid, vol.density_scale, self.table, d0, d1)
        self.occ_buf = cl.Buffer(device.ctx, ro, hostbuf=np.ascontiguousarray(self.occupancy))
        bz, by, bx = self.occupancy.shape
        lights = point_light_records(scene)
        self.lights_buf = cl.Buffer(device.ctx, ro, hostbuf=lights)
        program = device.program(kernels.source("integrators/volume.cl"), BUILD_OPTIONS + scene_build_options(geometry_args, scene_args))
        self.kernel = cl.Kernel(program, "volume_render")
        film = scene.film
        f32, i32 = np.float32, np.int32
        shade = vol.shading
        shade_params = np.array([shade.ambient, shade.kd, shade.ks, shade.exponent] if shade else [0.0, 0.0, 0.0, 1.0], np.float32)
        self.fixed_args = [
            *geometry_args,
            *scene_args,
            *camera_args(camera, film, device.ctx),
        ]
        self.settings_args = [
            np.uint32(integ.seed),
            i32(1 if integ.jitter else 0),
            self.grid_buf,
            np.array([nx, ny, nz, 0], np.int32),
            self.w2v[0].copy(),
            self.w2v[1].copy(),
            self.w2v[2].copy(),
            self.table_buf,
            i32(len(self.table)),
            f32(d0),
            f32((len(self.table) - 1) / (d1 - d0)),
            f32(vol.density_scale),
            f32(vol.step),
            f32(1.0 / vol.reference_step),
            f32(vol.early_termination),
            i32(1 if shade else 0),
            shade_params,
            self.lights_buf,
            i32(len(scene.point_lights())),
            self.occ_buf,
            np.array([bx, by, bz, 0], np.int32),
            i32(1 if skip_empty else 0),
            i32(1 if vol.shadows else 0),
        ]
        self.launcher = KernelLauncher(self.kernel, self.fixed_args, N_TILE_ARGS, self.settings_args)

    def launch(self, tile: Tile, sample0: int, n_samples: int, out: SampleBuffers) -> None:
        n = tile.pixels * n_samples
        if n > out.capacity:
            raise ValueError("sample pass larger than the sample buffers")
        self.launcher.launch(self.device, n, tile_args(tile, sample0, n_samples), out.args)
