"""Generate the example volumes (deterministic; numpy only).

    python examples/volumes/make_volumes.py [--out examples/volumes]

* ``shells.npy``  64³ float32: three nested spherical density shells, the outer
                  two cut by windows (a cos 5θ · cos 5φ pattern) so the inner
                  ones show through. Used by examples/volume-shells.json.
* ``head.raw``    96³ uint8 (x fastest): a CT-like head phantom, the 3-D
                  Shepp–Logan ellipsoids (Kak & Slaney's table) painted with
                  CT-like densities (bone, brain, CSF, lesions), smoothed
                  (σ = 1 voxel), with 1 % noise from a seeded RNG.
                  Used by examples/volume-head.json (raw: dims [96, 96, 96], uint8).

Both files are committed, so the examples render out of the box; running
this script reproduces them byte for byte.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def centres(n: int) -> np.ndarray:
    """Voxel-centre coordinates in [-1, 1] (the examples' bounds)."""
    return (np.arange(n) + 0.5) / n * 2.0 - 1.0


def shells(n: int = 64) -> np.ndarray:
    z, y, x = np.meshgrid(centres(n), centres(n), centres(n), indexing="ij")
    r = np.sqrt(x * x + y * y + z * z)
    theta = np.arccos(np.clip(y / np.maximum(r, 1e-9), -1.0, 1.0))
    phi = np.arctan2(z, x)
    windows = np.clip(1.5 * np.cos(5 * theta) * np.cos(5 * phi) + 0.5, 0.0, 1.0)

    def shell(radius, width):
        return np.exp(-0.5 * ((r - radius) / width) ** 2)

    d = 1.0 * shell(0.25, 0.05) + 0.6 * shell(0.55, 0.04) * windows + 0.35 * shell(0.85, 0.035) * (1.0 - windows)
    return d.astype(np.float32)


# (density, a, b, c, x0, y0, z0, phi degrees): the ellipsoids of the 3-D Shepp-Logan phantom
# (Kak & Slaney), painted in order with CT-like densities instead of added: bone 1, brain 0.4,
# CSF (ventricles) 0.25, hypodense lesions 0.12; the skull is thickened to span a few voxels.
HEAD_ELLIPSOIDS = [
    (1.00, 0.6900, 0.920, 0.810, 0.00, 0.0000, 0.00, 0.0),  # skull
    (0.40, 0.6400, 0.850, 0.755, 0.00, -0.0184, 0.00, 0.0),  # brain (Shepp-Logan: 0.6624 0.874 0.78)
    (0.25, 0.1100, 0.310, 0.220, 0.22, 0.0000, 0.00, -18.0),  # ventricles
    (0.25, 0.1600, 0.410, 0.280, -0.22, 0.0000, 0.00, 18.0),
    (0.12, 0.2100, 0.250, 0.410, 0.00, 0.3500, -0.15, 0.0),  # lesions
    (0.12, 0.0460, 0.046, 0.050, 0.00, 0.1000, 0.25, 0.0),
    (0.12, 0.0460, 0.046, 0.050, 0.00, -0.1000, 0.25, 0.0),
    (0.12, 0.0460, 0.023, 0.050, -0.08, -0.6050, 0.00, 0.0),
    (0.12, 0.0230, 0.023, 0.020, 0.00, -0.6060, 0.00, 0.0),
    (0.12, 0.0230, 0.046, 0.020, 0.06, -0.6050, 0.00, 0.0),
]


def _blur(d: np.ndarray, sigma_vox: float) -> np.ndarray:
    radius = int(np.ceil(3 * sigma_vox))
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_vox) ** 2)
    k /= k.sum()
    for axis in range(3):
        pad = [(0, 0)] * 3
        pad[axis] = (radius, radius)
        p = np.pad(d, pad, mode="edge")
        d = np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), axis, p)
    return d


def head(n: int = 96, seed: int = 7) -> np.ndarray:
    z, y, x = np.meshgrid(centres(n), centres(n), centres(n), indexing="ij")
    d = np.zeros((n, n, n))
    for rho, a, b, c, x0, y0, z0, phi in HEAD_ELLIPSOIDS:
        t = np.radians(phi)
        xr = (x - x0) * np.cos(t) + (y - y0) * np.sin(t)
        yr = -(x - x0) * np.sin(t) + (y - y0) * np.cos(t)
        d[((xr / a) ** 2 + (yr / b) ** 2 + ((z - z0) / c) ** 2) <= 1.0] = rho
    d = _blur(d, 1.0)
    rng = np.random.default_rng(seed)
    d += 0.01 * rng.standard_normal(d.shape)
    return np.clip(np.rint(d * 255.0), 0, 255).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    np.save(args.out / "shells.npy", shells())
    (args.out / "head.raw").write_bytes(head().tobytes())
    print(f"wrote {args.out / 'shells.npy'} and {args.out / 'head.raw'}")


if __name__ == "__main__":
    main()
