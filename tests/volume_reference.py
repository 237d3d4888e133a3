"""An independent numpy ray marcher for the volume tests, and a way to run the device's.

Written from the contract's definitions (service/scene/volume.py), not from
the kernel: float64 throughout, rays from the pinhole mapping of the camera
contract, the box test in object space, trilinear sampling by
``scipy.ndimage.map_coordinates`` (order 1, mode ``nearest`` = clamp to edge),
the transfer function by ``np.interp`` on the control points, and Porter & Duff's
(1984) *back-to-front* "over" compositing ``C ← (1 − α_i) C + C_i`` from the background
forward, where the device composites front to back.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.ndimage import map_coordinates

from service.scene import validate_scene
from service.scene.tiles import whole_window
from service.scene.transforms import compose


def volume_scene(
    grid_file="grid.npy", *, width=24, height=20, spp=1, jitter=False, seed=0, cam=None, shapes=(), lights=(), materials=None, **volume
):
    v = {
        "file": grid_file,
        "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]},
        "step": 0.05,
        "transfer": {"points": [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]},
    }
    v.update(volume)
    return {
        "name": "volume-test",
        "camera": cam or {"eye": [0.3, 0.4, 3.5], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40.0},
        "film": {"width": width, "height": height, "tile_size": max(width, height, 4), "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "volume", "spp": spp, "seed": seed, "jitter": jitter},
        "materials": materials or {},
        "shapes": list(shapes),
        "lights": list(lights),
        "volume": v,
    }


def device_samples(d: dict, grid: np.ndarray, folder: Path, spp: int | None = None, skip_empty: bool = True) -> dict:
    """Run the device integrator over the whole film once; per-sample outputs (spp, h, w, ...)."""
    import pyopencl as cl

    from worker.assets import AssetSource
    from worker.render import SceneRenderer

    np.save(Path(folder) / d["volume"]["file"], grid)
    scene = validate_scene(d)
    spp = spp or scene.integrator.spp
    r = SceneRenderer(scene, AssetSource(folder), samples_per_pass=spp)
    tile = whole_window(scene.film)
    integrator = r.integrator
    if not skip_empty:
        from worker.integrators.volume import VolumeCompositor

        integrator = VolumeCompositor(
            r.device, scene, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, r.compiled.camera, grid=grid, skip_empty=False
        )
    integrator.launch(tile, 0, spp, r.samples)
    n = tile.pixels * spp
    out = {}
    for name, width in (("radiance", 4), ("film", 2), ("aov0", 4), ("aov1", 4)):
        a = np.empty((n, width), np.float32)
        cl.enqueue_copy(r.device.queue, a, getattr(r.samples, name), is_blocking=True)
        out[name] = a.reshape(spp, tile.height, tile.width, width).astype(np.float64)
    out["scene"] = scene
    return out


def camera_rays(scene, film_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World origin and unit directions of the rays through film positions (pixels)."""
    cam, film = scene.camera, scene.film
    right, up, back = cam.basis()
    t = cam.tan_half_fov()
    aspect = film.width / film.height
    sx = 2.0 * film_xy[..., 0] / film.width - 1.0
    sy = 1.0 - 2.0 * film_xy[..., 1] / film.height
    d = -back + sx[..., None] * (t * aspect) * right + sy[..., None] * t * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(np.asarray(cam.eye, np.float64), d.shape), d


def slab(o, d, lo, hi):
    """Entry and exit parameters of rays o + t d with the box [lo, hi] (nan-free)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(np.abs(d) > 1e-300, d, 1e-300)
    ta, tb = (lo - o) * inv, (hi - o) * inv
    return np.minimum(ta, tb).max(-1), np.maximum(ta, tb).min(-1)


def transfer(points: np.ndarray, dens: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(dens, points[:, 0], points[:, c]) for c in range(1, 5)], axis=-1)


class Marcher:
    """The contract's volume, marched in numpy (midpoint samples: jitter off)."""

    def __init__(self, scene, grid: np.ndarray):
        self.scene = scene
        self.vol = scene.volume
        self.grid = np.asarray(grid, np.float64)
        nz, ny, nx = grid.shape
        self.n = np.array([nx, ny, nz], np.float64)
        self.m = compose(self.vol.transform)
        self.lo = np.asarray(self.vol.bounds.min, np.float64)
        self.hi = np.asarray(self.vol.bounds.max, np.float64)
        self.points = self.vol.control_points()

    def to_object(self, x):
        return np.linalg.solve(self.m[:3, :3], (x - self.m[:3, 3]).T).T

    def voxel(self, x_world):
        """Voxel-centre coordinates (x, y, z) of world points."""
        return (self.to_object(x_world) - self.lo) / (self.hi - self.lo) * self.n - 0.5

    def density(self, pv):
        coords = [pv[:, 2], pv[:, 1], pv[:, 0]]  # grid[z, y, x]
        return self.vol.density_scale * map_coordinates(self.grid, coords, order=1, mode="nearest")

    def normal(self, x_world, v):
        """-grad d (world), facing v; v where the gradient vanishes."""
        # The voxel map is affine, p = J x + c, so grad_world = J^T grad_voxel.
        origin = self.voxel(np.zeros((1, 3)))[0]
        J = np.stack([self.voxel(e[None])[0] - origin for e in np.eye(3)], axis=1)
        pv = self.voxel(x_world)
        # central differences of the grid value (before density_scale), one voxel either side
        gv = np.stack([(self.density(pv + e) - self.density(pv - e)) / 2.0 for e in np.eye(3)], axis=1)
        gw = (gv / self.vol.density_scale) @ J
        ln = np.linalg.norm(gw, axis=1, keepdims=True)
        n = np.where(ln > 0, -gw / np.where(ln > 0, ln, 1.0), v)
        flip = (n * v).sum(1) < 0
        n[flip] = -n[flip]
        return n

    def shade(self, rgb, x, n, v):
        sh = self.vol.shading
        out = sh.ambient * rgb
        lights = self.scene.point_lights()
        srcs = [(v, np.ones((len(x), 1)))] if not lights else []
        for light in lights:
            dl = np.asarray(light.position) - x
            d2 = (dl * dl).sum(1, keepdims=True)
            srcs.append((dl / np.sqrt(d2), np.asarray(light.intensity)[None] / d2))
        for l, E in srcs:
            nl = (n * l).sum(1, keepdims=True)
            h = l + v
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            nh = np.maximum((n * h).sum(1, keepdims=True), 0.0)
            term = E * (sh.kd * nl * rgb + sh.ks * nh**sh.exponent)
            out = out + np.where(nl > 0, term, 0.0)
        return out

    def ray(self, o, d, t_end=math.inf, background=(0.0, 0.0, 0.0), termination=1.0):
        """(rgb, alpha) of one ray, composited back to front; termination < 1 stops front to back."""
        oo, do = self.to_object(o[None])[0], np.linalg.solve(self.m[:3, :3], d)
        t0, t1 = slab(oo, do, self.lo, self.hi)
        t0, t1 = max(t0, 0.0), min(t1, t_end)
        bg = np.asarray(background, np.float64)
        if not t1 > t0:
            return bg, 0.0
        step = self.vol.step
        n_seg = int(math.ceil((t1 - t0) / step))
        ts = t0 + step * np.arange(n_seg)
        length = np.minimum(step, t1 - ts)
        t = ts + 0.5 * length
        x = o[None] + t[:, None] * d[None]
        rgba = transfer(self.points, self.density(self.voxel(x)))
        alpha = 1.0 - (1.0 - rgba[:, 3]) ** (length / self.vol.reference_step)
        col = rgba[:, :3]
        if self.vol.shading is not None:
            v = np.broadcast_to(-d, x.shape)
            col = self.shade(col, x, self.normal(x, v), v)
        if termination < 1.0:
            # front to back with early termination (only for the termination bound's own check)
            C, A = np.zeros(3), 0.0
            for i in range(n_seg):
                C += (1 - A) * alpha[i] * col[i]
                A += (1 - A) * alpha[i]
                if A >= termination:
                    return C, A
            return C + (1 - A) * bg, A
        # back-to-front "over" (Porter & Duff 1984): C_dst <- (1 - alpha_src) C_dst + C_src, from the back
        C, T = bg.copy(), 1.0
        for i in range(n_seg - 1, -1, -1):
            C = (1.0 - alpha[i]) * C + alpha[i] * col[i]
            T *= 1.0 - alpha[i]
        return C, 1.0 - T
