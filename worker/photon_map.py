"""Photons and the cell table the gather kernel searches (kernels/integrators/photon_gather.cl).

A photon is (position, surface normal, incoming direction, power). The photons of a
pass are sorted into a uniform grid of cells of edge ``r_max / split`` (split chosen
per map from its density, `cell_split`; docs/photon-mapping.md); the photons
of one cell are contiguous on the device (sorted by cell, rows of cells next to each
other; positions as planes of x, y, z and normal bits, which the gather tests 8 at a
time), and a compact open-addressing hash table maps a cell's packed coordinates
(`cell_key`) to its photon range, both in one slot. Only non-empty cells are in the
table, and a lookup compares the whole key, so a cell is never confused with another
that shares its hash.

The gather visits the ``(2 reach + 1)^3`` cells (reach = ceil(split)) that can hold a
photon within ``r_max``, slab by slab and row by row, nearest side first, tests a cell's
photons 8 at a time (`LANES`), and skips a cell whose box is beyond the search radius,
which falls to the k-th nearest's distance bin once k photons are kept: it only opens
the few cells around the k-nearest radius, not the whole sphere of radius ``r_max``
(which, with a dense map, holds many times k photons). The photons it finds
are exactly the k nearest within ``r_max`` of the brute-force search, whatever the
cell size.

Photon lists travel as ``.npy`` bytes of a structured array (`PHOTON_DTYPE`):
one per photon task on the farm, concatenated per pass. The format is defined once,
in `service.protocol.photons`; this module uses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The wire format is the control plane's (service.protocol.photons): the API validates and joins what workers send.
from service.protocol.photons import PHOTON_DTYPE, photons_from_bytes, photons_to_bytes

__all__ = [
    "CELL_SPLIT",
    "cell_split",
    "PHOTON_DTYPE",
    "PhotonGrid",
    "build_grid",
    "cell_hash",
    "photons_from_bytes",
    "photons_to_bytes",
    "radius_for_pass",
]

# Cells per r_max along an axis, or None: chosen per map by `cell_split`. Finer cells
# fit the k-nearest sphere more tightly (fewer photons distance-tested) but cost more
# table lookups, which only pays where the k nearest lie well inside r_max.
CELL_SPLIT: float | None = None


def cell_split(pos: np.ndarray, r_max: float, k: int) -> float:
    """Cells per r_max for a map: 2 where a cell of edge r_max holds k photons or more on
    average (the k nearest are much closer than r_max), 1 down to k/8, else 1/2 (cells of
    2 r_max: a query opens about 7). Measured with bench/photon.py (k = 50, the histogram
    search): the Cornell box with 1M photons emitted (112 per cell) 2.8x a path sample with
    2 (2.9x with 1.5, 4.3x with 3); with 200k (22 per cell) 2.0x with 1, 2.4x with 1.5,
    2.85x with 2; the caustic example (2 per cell) 1.6x with 1/2.
    The occupancy is estimated on at most 65536 of the photons (it can only come out high:
    a subsample leaves cells out)."""
    n = len(pos)
    if n == 0:
        return 1.0
    sample = pos[:: max(1, n // 65536)]
    cells = np.unique(np.floor((sample - sample.min(axis=0)) / r_max).astype(np.int64), axis=0)
    occupancy = n / len(cells)
    return 2.0 if occupancy >= k else 1.0 if occupancy >= k / 8 else 0.5


EMPTY = -1  # both key words of an unused table slot (no cell's key: coordinates are below 2^21)
KEY_BITS = 21  # bits per axis of a cell's packed key (photon_cell_key in photon_gather.cl)
MAX_REACH = 8  # cells per r_max at most (PHOTON_MAX_REACH in photon_gather.cl: its per-axis tables)


def cell_hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, mask: int) -> np.ndarray:
    """The table slot a cell probes first (photon_cell_hash in the kernel)."""
    u = lambda a: np.asarray(a).astype(np.int32).view(np.uint32)
    h = (u(ix) * np.uint32(73856093)) ^ (u(iy) * np.uint32(19349663)) ^ (u(iz) * np.uint32(83492791))
    return h & np.uint32(mask)


def cell_key(cells: np.ndarray) -> np.ndarray:
    """(n,) uint64: a cell's coordinates (each in [0, 2^KEY_BITS)) packed x | y << 21 | z << 42,
    the key a table slot holds (one 64-bit compare finds the cell)."""
    c = cells.astype(np.uint64)
    return c[:, 0] | (c[:, 1] << np.uint64(KEY_BITS)) | (c[:, 2] << np.uint64(2 * KEY_BITS))


# Photons the gather tests at once (PHOTON_LANES in photon_gather.cl): each position plane
# is padded by as many entries past the last photon, so a vector load stays in the buffer.
LANES = 8


@dataclass
class PhotonGrid:
    pos: np.ndarray  # (4, n + LANES) float32 planes, sorted by cell: x, y, z, normal (octahedral bits)
    dir_power: np.ndarray  # (n, 2, 4) float32: direction the photon came from, power (one cache line apart at most)
    table: np.ndarray  # (slots, 4) int32: cell key (2 words, `cell_key`; EMPTY: unused slot), first photon, end
    starts: np.ndarray  # (cells + 1,) int32: photons of the c-th cell (in order) are [starts[c], starts[c + 1])
    reach: int  # cells visited on each side of the query's along each axis: ceil(split)
    mask: int  # slots - 1
    origin: np.ndarray  # (3,) float32
    inv_cell: float
    r_max: float
    split: float

    @property
    def count(self) -> int:
        return self.pos.shape[1] - LANES

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) float32: the photon positions, in the grid's (cell) order."""
        return self.pos[:3, : self.count].T

    @property
    def grid_arg(self) -> np.ndarray:
        return np.array([*self.origin, self.inv_cell], np.float32)


def _cell_order(idx: np.ndarray) -> np.ndarray:
    """The permutation sorting cells (rows of idx, non-negative) by z, then y, then x."""
    span = idx.max(axis=0).astype(np.float64) + 1 if len(idx) else np.ones(3)
    if float(np.prod(span)) < 2.0**62:
        nx, ny = int(span[0]), int(span[1])
        key = (idx[:, 2] * ny + idx[:, 1]) * nx + idx[:, 0]
        return np.argsort(key, kind="stable")
    return np.lexsort((idx[:, 0], idx[:, 1], idx[:, 2]))


def _hash_table(cells: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, int]:
    """Open addressing with linear probing, at most half full: (table, mask). A slot is
    (key low word, key high word, first photon, end): a probe's one load has the range."""
    n = len(cells)
    slots = 1 << max(4, int(np.ceil(np.log2(max(2 * n, 1)))))
    mask = slots - 1
    table = np.full((slots, 4), EMPTY, np.int32)
    entries = np.empty((n, 4), np.int32)
    entries[:, :2] = cell_key(cells).view(np.int32).reshape(n, 2)
    entries[:, 2], entries[:, 3] = starts[:-1], starts[1:]
    used = np.zeros(slots, bool)
    pending = np.arange(n)
    slot = cell_hash(cells[:, 0], cells[:, 1], cells[:, 2], mask).astype(np.int64)
    while len(pending):
        free = ~used[slot]
        # of the pending cells that found a free slot, the first per slot takes it
        cand = np.flatnonzero(free)
        _, first = np.unique(slot[cand], return_index=True)
        won = cand[first]
        table[slot[won]] = entries[pending[won]]
        used[slot[won]] = True
        lost = np.ones(len(pending), bool)
        lost[won] = False
        pending, slot = pending[lost], (slot[lost] + 1) & mask
    return table, mask


def build_grid(photons: np.ndarray, r_max: float, split: float | None = None, k: int = 50) -> PhotonGrid:
    """Sort a pass's photons into cells of edge r_max / split and build the cell table.

    split: cells per r_max; default CELL_SPLIT, or when that is None `cell_split` for the
    photons and k (the photons of the estimate)."""
    n = len(photons)
    pos = photons["pos"].astype(np.float32)
    if split is None:
        split = CELL_SPLIT if CELL_SPLIT is not None else cell_split(pos, r_max, k)
    if not 0 < split <= MAX_REACH:
        raise ValueError(f"split: cells per r_max must be in (0, {MAX_REACH}], not {split}")
    # Coarser cells where a coordinate would not fit its key (exact still: only slower).
    span = float(np.ptp(pos, axis=0).max()) if n else 0.0
    split = min(split, (2**KEY_BITS - 4 * MAX_REACH) * r_max / span) if span > 0 else split
    cell = r_max / split
    origin = (pos.min(axis=0) - cell).astype(np.float32) if n else np.zeros(3, np.float32)
    # The same float32 arithmetic as the kernel's cell of a query point.
    inv_cell = np.float32(1.0 / cell)
    idx = np.floor((pos - origin) * inv_cell).astype(np.int64)
    order = _cell_order(idx)
    sidx = idx[order]
    new = np.ones(n, bool)
    if n:
        new[1:] = np.any(sidx[1:] != sidx[:-1], axis=1)
    first = np.flatnonzero(new)
    cells = sidx[first].astype(np.int32)
    starts = np.append(first, n).astype(np.int32)
    table, mask = _hash_table(cells, starts)

    def four(a: np.ndarray) -> np.ndarray:
        out = np.zeros((n, 4), np.float32)
        out[:, :3] = a[order]
        return out

    planes = np.zeros((4, n + LANES), np.float32)
    planes[:3, :n] = pos[order].T
    planes[3, :n] = photons["normal"][order].view(np.float32)
    return PhotonGrid(
        pos=planes,
        dir_power=np.stack([four(photons["dir"]), four(photons["power"])], axis=1),
        table=table,
        starts=starts,
        reach=int(np.ceil(split)),
        mask=mask,
        origin=origin,
        inv_cell=float(inv_cell),
        r_max=float(r_max),
        split=split,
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
