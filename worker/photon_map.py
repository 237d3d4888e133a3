"""Photons and the hashed grid the gather kernel searches (kernels/integrators/photon_gather.cl).

A photon is (position, surface normal, incoming direction, power). The grid has cells of edge
2·r_max, so a query sphere of radius r_max overlaps at most the 2×2×2 block of
cells nearest its centre; cells are hashed (the same hash as the kernel) into
a power-of-two table and the photons sorted by bucket, so the device sees one
(start, end) range per bucket. Different cells that share a bucket only cost
distance tests: the kernel rejects photons farther than r_max.

Photon lists travel as ``.npy`` bytes of a structured array (`PHOTON_DTYPE`):
one per photon task on the farm, concatenated per pass. The format is defined once,
in `service.protocol.photons`; this module uses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The wire format is the control plane's (service.protocol.photons): the API validates and joins what workers send.
from service.protocol.photons import PHOTON_DTYPE, photons_from_bytes, photons_to_bytes

__all__ = ["PHOTON_DTYPE", "PhotonGrid", "build_grid", "cell_hash", "photons_from_bytes", "photons_to_bytes", "radius_for_pass"]


def cell_hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, mask: int) -> np.ndarray:
    u = lambda a: a.astype(np.int32).view(np.uint32)
    h = (u(ix) * np.uint32(73856093)) ^ (u(iy) * np.uint32(19349663)) ^ (u(iz) * np.uint32(83492791))
    return h & np.uint32(mask)


@dataclass
class PhotonGrid:
    pos: np.ndarray  # (n, 4) float32, sorted by bucket
    dir: np.ndarray  # (n, 4) float32
    power: np.ndarray  # (n, 4) float32
    cells: np.ndarray  # (buckets, 2) int32: [start, end) per bucket
    mask: int
    origin: np.ndarray  # (3,) float32
    inv_cell: float
    r_max: float

    @property
    def grid_arg(self) -> np.ndarray:
        return np.array([*self.origin, self.inv_cell], np.float32)


def build_grid(photons: np.ndarray, r_max: float) -> PhotonGrid:
    n = len(photons)
    buckets = 1 << max(4, int(np.ceil(np.log2(max(n, 1)))) + 1)
    cell = 2.0 * r_max
    pos = photons["pos"].astype(np.float32) if n else np.zeros((0, 3), np.float32)
    origin = (pos.min(axis=0) - cell) if n else np.zeros(3, np.float32)
    idx = np.floor((pos - origin) / cell).astype(np.int64)
    h = cell_hash(idx[:, 0], idx[:, 1], idx[:, 2], buckets - 1) if n else np.zeros(0, np.uint32)
    order = np.argsort(h, kind="stable")
    hs = h[order]
    starts = np.searchsorted(hs, np.arange(buckets, dtype=np.uint32), side="left")
    ends = np.searchsorted(hs, np.arange(buckets, dtype=np.uint32), side="right")

    def four(a):
        out = np.zeros((n, 4), np.float32)
        out[:, :3] = a[order]
        return out

    pos4 = four(photons["pos"])
    pos4[:, 3] = photons["normal"][order].view(np.float32)
    return PhotonGrid(
        pos=pos4,
        dir=four(photons["dir"]),
        power=four(photons["power"]),
        cells=np.stack([starts, ends], axis=1).astype(np.int32),
        mask=buckets - 1,
        origin=origin.astype(np.float32),
        inv_cell=float(1.0 / cell),
        r_max=float(r_max),
    )


def radius_for_pass(r1: float, pass_index: int, alpha: float) -> float:
    """Progressive radius: r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1), i = 1, 2, ... (pass_index from 0).

    The SPPM update r' = r sqrt((N + alpha M) / (N + M)) with one photon map per
    pass (N = passes so far, M = 1), as Knaus & Zwicker's probabilistic
    progressive photon mapping: each pass is an independent estimate with a
    shrinking radius, and their average converges.
    """
    r2 = r1 * r1
    for i in range(1, pass_index + 1):
        r2 *= (i + alpha) / (i + 1)
    return float(np.sqrt(r2))
