"""Emitters that move while the shutter is open, as next-event estimation samples them (kernels/lights/light.cl).

A moving emitting triangle, disk or sphere moves in the BVH as any moving shape does: K - 1 segment records
whose words (a start and its change over each segment, and the segment's float32 time interval) the
intersectors interpolate at a ray's time (worker/bvh/moving_triangles.py, disks.py, ellipsoids.py). Light
sampling must take its points from that same geometry at the sample's time, or light would come from where
the emitter is not (its frame position) and the moved emitter would shadow its own samples. So each moving
emitter gets the **same words** in the light motion table (`light_motion`): float4 rows after the light
records in the lights buffer (kernels/layout/lights.py: LIGHT's ``motion`` and ``segments``), per segment a
header (t_lo, t_hi, 1 / width, 0) and a triangle's v0, e1, e2 and their changes, a disk's c, a, b and theirs,
or a sphere's (c0, r0), (dc, r1). The light is flagged PRIM_FLAG_MOVING; still lights are untouched (their
records, rows and bits are those of a closed shutter).

The selection pmf is any fixed positive choice as long as the pdf uses it; a moving emitter's is built from its
power at its **mean area over the K steps** (a light that grows over the shutter is picked for its mean power),
and its sample's pdf uses its area at the sample's time (a turn's chord or a scale changes it).

A point, spot or directional light whose keyed state (position, axis, intensity or irradiance and its colour, a
spot's angles, a directional light's angular radius: worker/light_keys.py) changes over the shutter takes it at
the sample's time too: 3 rows per time step of the frame's step choice (K from the shapes' and the lights' own
curvature), linear between them (`point_light_steps`); it is picked for its mean power over the steps
(`mean_point_power`), so a light that is dark at frame k but flashes within the shutter is sampled.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from kernels.layout import lights as layout
from kernels.layout import scene_records
from service.scene import Scene

from .bvh.disks import Disks
from .bvh.ellipsoids import MovingSpheres, segment_interval
from .bvh.moving_triangles import MovingTriangles
from .light_keys import keyed_lights, light_states, record_order
from .motion_blur import ShutterSteps

log = logging.getLogger(__name__)

LIGHT_DTYPE = np.dtype(layout.LIGHT.numpy_dtype())
LIGHT_FLOAT4S = layout.LIGHT.size // 16
SURFACE_ROWS = layout.MOTION_ROWS["LIGHT_MOTION_SURFACE_ROWS"]
SPHERE_ROWS = layout.MOTION_ROWS["LIGHT_MOTION_SPHERE_ROWS"]
PRIM_FLAG_MOVING = scene_records.PRIM_FLAGS["PRIM_FLAG_MOVING"]
_TRIANGLE, _DISK, _SPHERE, _POINT, _SPOT, _DIRECTIONAL = (
    layout.TYPES[f"LIGHT_{t}"] for t in ("TRIANGLE", "DISK", "SPHERE", "POINT", "SPOT", "DIRECTIONAL")
)


@dataclass
class LightMotion:
    """``rows`` (r, 4) float32: the light motion table (after the records in the lights buffer); ``mean_area``
    (n,) float64: each moving light's area averaged over the K steps (NaN for the still ones); ``keyed`` the record
    indices of the point, spot and directional lights whose state changes over the steps (their K states are in
    ``rows``, from the record's ``motion``) and ``keyed_states`` (m, K, 3, 4) float64 those states."""

    rows: np.ndarray
    mean_area: np.ndarray
    keyed: np.ndarray
    keyed_states: np.ndarray

    @classmethod
    def none(cls, n: int) -> LightMotion:
        return cls(np.zeros((0, 4), np.float32), np.full(n, np.nan), np.zeros(0, np.int64), np.zeros((0, 2, 3, 4)))


def _intervals(times: np.ndarray) -> np.ndarray:
    """(K - 1, 3) float32: each segment's (t_lo, t_hi, 1 / width), the BVH records' own (`segment_interval`)."""
    return np.stack([segment_interval(np.asarray(times, np.float64), j) for j in range(len(times) - 1)])


def _surface_block(geometry: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(m, K - 1, SURFACE_ROWS, 4) float32 rows of m moving surfaces whose three vectors (a triangle's v0, e1, e2,
    a disk's c, a, b) at the K steps are ``geometry`` (K, m, 3, 3) float64: per segment the header, the start and
    its change, as MOVING_TRIANGLE and MOVING_DISK records hold them (float64 differences rounded once)."""
    start, change = geometry[:-1], geometry[1:] - geometry[:-1]  # (K - 1, m, 3, 3)
    block = np.zeros((geometry.shape[1], len(times) - 1, SURFACE_ROWS, 4), np.float32)
    block[:, :, 0, :3] = _intervals(times)[None]
    block[:, :, 1:4, :3] = np.transpose(start, (1, 0, 2, 3))
    block[:, :, 4:7, :3] = np.transpose(change, (1, 0, 2, 3))
    return block


def _lookup(keys: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(which of ``wanted`` are among ``keys``, their positions in ``keys``)."""
    keys = np.asarray(keys, np.int64)
    if not len(keys) or not len(wanted):
        return np.zeros(len(wanted), bool), np.zeros(0, np.int64)
    order = np.argsort(keys, kind="stable")
    at = np.minimum(np.searchsorted(keys[order], wanted), len(keys) - 1)
    found = keys[order][at] == wanted
    return found, order[at[found]]


def light_motion(
    lights: np.ndarray, triangles: MovingTriangles, disks: Disks, spheres: MovingSpheres, point_steps: PointLightSteps | None = None
) -> LightMotion:
    """The light motion table of the emitting triangles, disks and spheres of ``lights`` (the records,
    (n, LIGHT_FLOAT4S, 4) float32, updated in place: ``motion``, ``segments`` and PRIM_FLAG_MOVING of the moving
    ones) that the frame's moving ``triangles``, ``disks`` and ``spheres`` move, from the same arrays the BVH's
    segment records are made of; and of the point and spot lights that move over ``point_steps``
    (`point_light_steps`)."""
    n = len(lights)
    rec = lights.reshape(n, -1).view(LIGHT_DTYPE)[:, 0] if n else np.zeros(0, LIGHT_DTYPE)
    out = LightMotion.none(n)
    blocks: list[np.ndarray] = []
    next_row = n * LIGHT_FLOAT4S
    kind = rec["type"].astype(np.int64) if n else np.zeros(0, np.int64)
    index = rec["index"].astype(np.int64) if n else np.zeros(0, np.int64)

    def place(which: np.ndarray, block: np.ndarray, area: np.ndarray) -> None:
        nonlocal next_row
        m, segs, rows = block.shape[:3]
        rec["motion"][which] = next_row + rows * segs * np.arange(m)
        rec["segments"][which] = segs
        rec["flags"][which] = (rec["flags"][which].astype(np.int64) | PRIM_FLAG_MOVING).astype(np.float32)
        out.mean_area[which] = area
        blocks.append(block.reshape(-1, 4))
        next_row += m * segs * rows

    def place_keys(which: np.ndarray, block: np.ndarray) -> None:  # (m, K, rows, 4): K keys, not K - 1 segments
        nonlocal next_row
        m, keys, rows = block.shape[:3]
        rec["motion"][which] = next_row + rows * keys * np.arange(m)
        rec["segments"][which] = keys - 1
        rec["flags"][which] = (rec["flags"][which].astype(np.int64) | PRIM_FLAG_MOVING).astype(np.float32)
        blocks.append(block.reshape(-1, 4))
        next_row += m * keys * rows

    tri = np.nonzero(kind == _TRIANGLE)[0]
    found, at = _lookup(triangles.index, index[tri])
    if found.any():
        v = np.asarray(triangles.steps, np.float32)[:, at].astype(np.float64)  # (K, m, 3, 3): the device's vertices
        edges = np.stack([v[:, :, 0], v[:, :, 1] - v[:, :, 0], v[:, :, 2] - v[:, :, 0]], 2)
        area = 0.5 * np.linalg.norm(np.cross(edges[:, :, 1], edges[:, :, 2]), axis=2).mean(0)
        place(tri[found], _surface_block(edges, triangles.times), area)

    dsk = np.nonzero(kind == _DISK)[0]
    if len(disks) and disks.n_moving() and len(dsk):
        assert disks.motion is not None and disks.times is not None and disks.moving is not None
        moving = np.asarray(disks.moving, bool)
        ids = np.asarray(disks.triangles, np.int64)[moving, 0]
        found, at = _lookup(ids, index[dsk])
        if found.any():
            cab = np.asarray(disks.motion, np.float64)[:, moving][:, at]  # (K, m, 3, 3): c, a, b
            area = np.pi * np.linalg.norm(np.cross(cab[:, :, 1], cab[:, :, 2]), axis=2).mean(0)
            place(dsk[found], _surface_block(cab, disks.times), area)

    sph = np.nonzero(kind == _SPHERE)[0]
    found, at = _lookup(spheres.index, index[sph])
    if found.any():
        mapped = np.zeros(len(spheres), bool) if spheres.mapped is None else np.asarray(spheres.mapped, bool)
        if mapped[at].any():  # (the contract refuses a moving emitting ellipsoid: it has no area sampling)
            log.warning("%d moving emitting ellipsoids are sampled at the frame", int(mapped[at].sum()))
            found[np.nonzero(found)[0][mapped[at]]] = False
            at = at[~mapped[at]]
    if found.any():
        c, r = np.asarray(spheres.centres, np.float64)[:, at], np.asarray(spheres.radii, np.float64)[:, at]
        block = np.zeros((len(at), len(spheres.times) - 1, SPHERE_ROWS, 4), np.float32)
        block[:, :, 0, :3] = _intervals(spheres.times)[None]
        block[:, :, 1, :3] = np.transpose(c[:-1], (1, 0, 2))
        block[:, :, 1, 3] = r[:-1].T
        block[:, :, 2, :3] = np.transpose(c[1:] - c[:-1], (1, 0, 2))
        block[:, :, 2, 3] = r[1:].T
        place(sph[found], block, (4.0 * np.pi * r * r).mean(0))

    if point_steps is not None:
        out.keyed, out.keyed_states = _place_point_lights(rec, kind, point_steps, place_keys)

    if blocks:
        out.rows = np.concatenate(blocks).astype(np.float32)
    return out


@dataclass
class PointLightSteps:
    """The keyed point, spot and directional lights at the frame's K time steps: ``order`` their positions among
    those lights' records (points, spots, directionals: scene_compile._lights' order), ``states`` (K, m, 3, 4)
    float64 their `light_keys.light_states`."""

    order: np.ndarray
    states: np.ndarray


def point_light_steps(scene: Scene, steps: ShutterSteps | None) -> PointLightSteps | None:
    """The keyed point, spot and directional lights' states at the shutter's K time steps (`PointLightSteps`), or
    None where the shutter is closed or no track animates one. The same step choice as the shapes' (``steps``:
    worker.motion_blur.shutter_steps, which reads the lights' curvature too); their tracks' own values."""
    if steps is None:
        return None
    keyed = keyed_lights(scene)
    if not keyed:
        return None
    order = record_order(scene)
    return PointLightSteps(np.array([order.index(i) for i in keyed], np.int64), light_states(scene, steps.times, keyed))


def _place_point_lights(rec: np.ndarray, kind: np.ndarray, steps: PointLightSteps, place) -> tuple[np.ndarray, np.ndarray]:
    """The point, spot and directional lights whose state changes over the steps ``steps``: K rows of their states
    each (kernels/lights/light.cl: light_moving_point_light, linear between steps). Returns their record indices
    and their states (m, K, 3, 4)."""
    which = np.nonzero((kind == _POINT) | (kind == _SPOT) | (kind == _DIRECTIONAL))[0][steps.order]
    moves = np.any(steps.states != steps.states[:1], axis=(0, 2, 3))
    states = np.transpose(steps.states[:, moves], (1, 0, 2, 3))  # (m, K, 3, 4)
    if moves.any():
        place(which[moves], states.astype(np.float32))
    return which[moves], states
