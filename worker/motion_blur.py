"""Motion blur: what moves while the camera's shutter is open, as the device intersects it.

A frame k with ``camera.shutter`` {open: a, close: b} (a < b) keeps its animation
tracks (`service.scene.timeline.scene_at`). The host evaluates the animation at K
evenly spaced **time steps** over the shutter, u_i = i / (K - 1) of it (`shutter_steps`;
K from ``camera.shutter.steps``, or chosen per frame by `auto_steps` from how far the
moving shapes' paths bend away from their chords, and by `light_steps` from the keyed lights'), and what moves goes linearly from
one step to the next: multi-segment linear motion blur, as Embree's. A moving sphere or
triangle becomes K - 1 **segment** primitives of the BVH, each over the union of its
boxes at its segment's two ends (much tighter than one box over the whole shutter) and
with its time interval [u_i, u_{i+1}): a ray whose time is outside it skips the segment
at once (kernels/geometry/ellipsoid_intersector.cl, moving_triangle_intersector.cl).
A sample's time comes from its own sampler key (kernels/integrators/path.cl:
PATH_TIME_DIM), so tiled == untiled holds; everything that does not move is untouched, so a
static scene renders the same bits with the shutter open or closed, and K = 2 the same
bits as the two-step motion blur before it. A camera that moves over the shutter gives
its look-at inputs at K keys of its own (`camera_motion`; kernels/camera/camera_motion.cl), 2 for
straight-line tracks (the two-step camera's bits): service/scene/shutter_keys.py picks them, from the camera's
own curvature, for the worker and the contract alike. A triangle shape (mesh,
rectangle, quad, box, any tessellated shape) whose transform differs over the shutter
moves its triangles rigidly with it: the frame's world triangles are carried to each step
by the step's transform times the inverse of the frame's (`moving_triangles`). A moving
ellipsoid (a sphere whose transform scales unevenly) is a moving sphere with its map A at
each step, linear between them (`moving_spheres`). A moving disk's centre and half-axes are
carried to each step as its bounding square's triangles would be, linear between them
(`moving_disks`); its square's triangles keep their motion rows for shading (`motion_table`).
An emitting triangle shape, disk or sphere moves so too, and light sampling takes its points from the same
segment words at the sample's time (worker/light_motion.py). A keyed point, spot or directional light takes its
state at the K steps (worker/light_keys.py), and its own curvature counts in the choice of K (`light_steps`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from service.scene import Scene, SceneError
from service.scene.camera import Camera
from service.scene.shapes import Disk, Sphere
from service.scene.shutter_keys import AUTO_MAX_STEPS, CHORD_TOLERANCE, PROBE_INTERVALS, camera_inputs, camera_keys, shutter_times
from service.scene.timeline import scene_at_time, scenes_at_times, shutter_open, targets_of, tracks_matrices
from service.settings import get_settings

from .bvh.disks import Disks
from .bvh.ellipsoids import MovingSpheres
from .bvh.moving_triangles import MovingTriangles
from .light_keys import keyed_lights, light_bend, light_states

# CHORD_TOLERANCE, AUTO_MAX_STEPS, PROBE_INTERVALS (service/scene/shutter_keys.py): the default steps' tolerance,
# cap and probe times, the moving shapes' (`auto_steps`) as the camera's keys'
log = logging.getLogger(__name__)


@dataclass
class ShutterSteps:
    """The frame's open shutter as the host evaluates it: ``times`` (K,) the steps' fractions u_i = i / (K - 1) of
    the shutter; ``ends`` the whole scene at the shutter's open and close (the camera's first and last keys);
    ``matrices`` {shape index: (K, 4, 4) its matrix at each step} for every shape that moves."""

    times: np.ndarray
    ends: tuple[Scene, Scene]
    matrices: dict[int, np.ndarray]

    def __len__(self) -> int:
        return len(self.times)


Ends = ShutterSteps | None


def _matrices_at(scene: Scene, moving: list[int], u: np.ndarray) -> dict[int, np.ndarray]:
    """{shape index: (len(u), 4, 4) its matrix at the fractions ``u`` of the shutter} of the ``moving`` shapes. Only a
    shape's transform moves it (`ShapeBase.matrix`: the composition of its transform), so its transform track's
    values are its matrices (one matrix step each), without evaluating (or validating) the rest of the scene: each
    track once, vectorised over the times (`timeline.tracks_matrices`)."""
    assert scene.animation is not None
    targets, _ = targets_of(scene)
    ts = shutter_times(scene, u)
    wanted = set(moving)
    chosen = [
        (target.owner[1], track)
        for track, target in zip(scene.animation.tracks, targets, strict=True)
        if target.field == "transform" and len(target.owner) == 2 and target.owner[0] == "shapes" and target.owner[1] in wanted
    ]
    return dict(zip([i for i, _ in chosen], tracks_matrices([t for _, t in chosen], ts), strict=True))


def shutter_steps(scene: Scene, triangles: np.ndarray | None = None, shape_of_triangle: np.ndarray | None = None) -> Ends:
    """The frame's shutter steps (`ShutterSteps`), or None when the shutter is closed or nothing is animated.
    K is ``camera.shutter.steps`` or, unset, the larger of `auto_steps` (which reads the moving shapes' sizes: the
    frame's ``triangles`` and the shape of each, ``shape_of_triangle``; without them it sizes triangle shapes as a
    unit) and `light_steps` (the keyed lights' own curvature).
    The ends re-validate every animated object (a 100k-vertex mesh: ~0.1 s), once per compile."""
    if not shutter_open(scene) or scene.animation is None or not scene.animation.tracks:
        return None
    shutter = scene.camera.shutter
    assert shutter is not None
    at_open, at_close = scenes_at_times(scene, shutter_times(scene, np.array([0.0, 1.0])))
    moving = [
        i for i, (s0, s1) in enumerate(zip(at_open.shapes, at_close.shapes, strict=True)) if not np.array_equal(s0.matrix(), s1.matrix())
    ]
    # a shape back where it was at the close (a swing, a full turn) moves in between: its transform track's values
    # over the shutter say so; the probes (every transform track once, at the PROBE_INTERVALS + 1 times) serve both
    # this and `auto_steps`
    moved = set(moving)
    animated = [i for i in range(len(scene.shapes)) if i not in moved]
    probes = _matrices_at(scene, moving + animated, np.linspace(0.0, 1.0, PROBE_INTERVALS + 1))
    for i in animated:
        m = probes.get(i)
        if m is not None and not np.all(m == m[0]):
            moving.append(i)
    k = shutter.steps or max(auto_steps(scene, moving, triangles, shape_of_triangle, probes), light_steps(scene, triangles))
    u = np.linspace(0.0, 1.0, k)
    matrices = _matrices_at(scene, moving, u)
    for i in moving:  # the ends exactly as the scene gives them (a track's value and the validated shape agree)
        if i not in matrices:
            matrices[i] = np.zeros((k, 4, 4)) if k == 2 else _slow_matrices(scene, i, u)
        matrices[i][0], matrices[i][-1] = at_open.shapes[i].matrix(), at_close.shapes[i].matrix()
    return ShutterSteps(u, (at_open, at_close), matrices)


def _slow_matrices(scene: Scene, i: int, u: np.ndarray) -> np.ndarray:
    """Shape i's matrix at the fractions ``u``, by evaluating the whole scene (a transform animated otherwise than by
    one track on the shape's ``transform``)."""
    return np.array([scene_at_time(scene, float(t)).shapes[i].matrix() for t in shutter_times(scene, u)])


def shutter_ends(scene: Scene) -> Ends:
    """`shutter_steps` without the frame's triangles (kept for callers that only need the ends)."""
    return shutter_steps(scene)


def _owner_boxes(triangles: np.ndarray | None, owner: np.ndarray | None) -> dict[int, tuple[np.ndarray, np.ndarray]] | None:
    """{shape index: (lo, hi) float64, its triangles' box} of the frame's ``triangles`` by their shapes ``owner``, in one
    pass (a mask per moving shape would read all the triangles once per shape); None without them."""
    if triangles is None or owner is None:
        return None
    own = np.asarray(owner)
    points = np.asarray(triangles)
    if not len(own):
        return {}
    order = np.argsort(own, kind="stable")
    shapes, first = np.unique(own[order], return_index=True)
    corners = points[order].reshape(len(order), -1, 3)
    lo = np.minimum.reduceat(corners.min(1), first, axis=0).astype(np.float64)
    hi = np.maximum.reduceat(corners.max(1), first, axis=0).astype(np.float64)
    return {int(si): (lo[j], hi[j]) for j, si in enumerate(shapes)}


def _object_corners(
    scene: Scene, i: int, triangles: np.ndarray | None, owner: np.ndarray | None, boxes: dict | None = None
) -> tuple[np.ndarray, float] | None:
    """(the 8 corners of shape i's box in its object space, the box's world diagonal at frame k), or None when the
    shape has no triangles in the frame. A sphere: centre ± radius; a triangle shape: its frame's triangles' box
    (without them: the unit cube); ``boxes``: `_owner_boxes` of them, if already made."""
    shape = scene.shapes[i]
    if isinstance(shape, Sphere):
        lo, hi = np.asarray(shape.center) - shape.radius, np.asarray(shape.center) + shape.radius
        corners = np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)])
        world = _affine(shape.matrix(), corners)
        return corners, float(np.linalg.norm(world.max(0) - world.min(0)))
    boxes = _owner_boxes(triangles, owner) if boxes is None else boxes
    if boxes is not None:
        if i not in boxes:
            return None
        lo, hi = boxes[i]
    else:
        lo, hi = -np.ones(3), np.ones(3)
        world = _affine(shape.matrix(), np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)]))
        lo, hi = world.min(0), world.max(0)
    world = np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)])
    return _affine(np.linalg.inv(shape.matrix()), world), float(np.linalg.norm(hi - lo))


def auto_steps(
    scene: Scene,
    moving: list[int],
    triangles: np.ndarray | None = None,
    owner: np.ndarray | None = None,
    probes: dict[int, np.ndarray] | None = None,
) -> int:
    """The fewest time steps K (2..AUTO_MAX_STEPS) for which the chords between them stay within CHORD_TOLERANCE of
    each moving shape's size from its path. The chord of a path p(u) over a segment of length h is off by at most
    h² max|p''| / 8, and the farthest point of a shape from its chord is a corner of its box (the error is affine in
    the point), so K - 1 = ceil(sqrt(max|p''| / (8 tol size))) with p'' the second differences of the box's corners
    sampled at PROBE_INTERVALS + 1 times: 2 for a translation or a linear scale, ~11 θ + 1 for a turn of θ radians.
    ``probes``: {shape index: (PROBE_INTERVALS + 1, 4, 4)} its matrices at those times, if already evaluated."""
    if not moving:
        return 2
    matrices = probes if probes is not None else _matrices_at(scene, moving, np.linspace(0.0, 1.0, PROBE_INTERVALS + 1))
    need = 1
    boxes = _owner_boxes(triangles, owner)
    for i in moving:
        box = _object_corners(scene, i, triangles, owner, boxes)
        m = matrices.get(i)
        if box is None or m is None:
            continue
        corners, size = box
        path = np.einsum("kij,cj->kci", m[:, :3, :3], corners) + m[:, None, :3, 3]  # (times, corners, 3)
        bend = np.linalg.norm(path[2:] - 2 * path[1:-1] + path[:-2], axis=2).max() * PROBE_INTERVALS**2
        if size > 0 and bend > 0:
            need = max(need, int(np.ceil(np.sqrt(bend / (8 * CHORD_TOLERANCE * size)) - 1e-9)))
    return int(min(max(need + 1, 2), AUTO_MAX_STEPS))


def light_steps(scene: Scene, triangles: np.ndarray | None = None) -> int:
    """The fewest time steps K (2..AUTO_MAX_STEPS) for which the chords between them stay within CHORD_TOLERANCE of
    each keyed point, spot and directional light's path (worker/light_keys.py `light_bend`: its position relative
    to the frame's geometry's size, its axis and angles in radians, its intensity relative to its peak), by the
    shapes' rule (`auto_steps`) from its states at PROBE_INTERVALS + 1 times: a light on a quarter circle of radius
    r over a scene of size s needs about 1 + sqrt(0.31 r / (10⁻³ s)) steps, a linear track 2."""
    keyed = keyed_lights(scene)
    if not keyed:
        return 2
    probes = light_states(scene, np.linspace(0.0, 1.0, PROBE_INTERVALS + 1), keyed)
    bend = light_bend(probes, _geometry_size(scene, triangles), PROBE_INTERVALS)
    need = float(bend.max())
    k = int(np.ceil(np.sqrt(need / (8 * CHORD_TOLERANCE)) - 1e-9)) + 1 if need > 0 else 2
    return int(min(max(k, 2), AUTO_MAX_STEPS))


def _geometry_size(scene: Scene, triangles: np.ndarray | None) -> float:
    """The diagonal of the frame's geometry's box: its ``triangles`` and its spheres (without the triangles: each
    triangle shape's unit cube under its matrix, `_object_corners`' stand-in)."""
    boxes = []
    for i, shape in enumerate(scene.shapes):
        if isinstance(shape, Sphere) or triangles is None:
            corners = _object_corners(scene, i, None, None)
            if corners is not None:
                world = _affine(shape.matrix(), corners[0])
                boxes += [world.min(0), world.max(0)]
    if triangles is not None and len(triangles):
        t = np.asarray(triangles).reshape(-1, 3)
        boxes += [t.min(0).astype(np.float64), t.max(0).astype(np.float64)]
    if not boxes:
        return 1.0
    points = np.array(boxes)
    return float(np.linalg.norm(points.max(0) - points.min(0)))


def _ends(scene: Scene, ends: Ends | Literal[False]) -> Ends:
    """``ends`` if given (False: not evaluated yet)."""
    if ends is False:
        return shutter_steps(scene)
    return ends


def moving_spheres(scene: Scene, ends: Ends | Literal[False] = False) -> MovingSpheres:
    """The spheres of the scene (indices among its spheres, in shape order) that move while the shutter is open,
    their centres and radii at every step, and the maps A = M_step r (x = c + A u) of those that are ellipsoids at
    some step (a transform that scales unevenly: kernels/geometry/ellipsoid_intersector.cl intersects them at the
    ray's time). ``ends``: `shutter_steps(scene)` if already evaluated."""
    steps = _ends(scene, ends)
    if steps is None:
        return MovingSpheres.none()
    index, centres, radii, maps, mapped = [], [], [], [], []
    n = 0
    for si, shape in enumerate(scene.shapes):
        if not isinstance(shape, Sphere):
            continue
        m = steps.matrices.get(si)
        if m is not None:
            index.append(n)
            centres.append(np.einsum("kij,j->ki", m[:, :3, :3], np.asarray(shape.center, np.float64)) + m[:, :3, 3])
            s = np.linalg.svd(m[:, :3, :3], compute_uv=False)  # (K, 3)
            radii.append(shape.radius * s.max(axis=1))
            maps.append(m[:, :3, :3] * shape.radius)
            mapped.append(bool(np.any(s.max(axis=1) - s.min(axis=1) > 1e-6 * s.max(axis=1))))  # as Sphere.is_ellipsoid
        n += 1
    if not index:
        return MovingSpheres.none()
    ellipsoids = np.asarray(mapped, bool)
    return MovingSpheres(
        np.asarray(index, np.int64),
        np.stack(centres, 1),
        np.stack(radii, 1),
        np.asarray(steps.times, np.float64),
        maps=np.stack(maps, 1) if ellipsoids.any() else None,
        mapped=ellipsoids if ellipsoids.any() else None,
    )


def moving_triangles(
    scene: Scene, triangles: np.ndarray, shape_of_triangle: np.ndarray | None, ends: Ends | Literal[False] = False
) -> MovingTriangles:
    """The triangles (indices into the compiled frame's ``triangles``, whose shapes ``shape_of_triangle`` names)
    whose shape's transform changes over the shutter, with their vertices at every step: the frame's world
    vertices carried by M_step M_frame^-1 (float64), so a tessellated or flipped shape moves exactly the triangles
    the frame renders. ``ends``: `shutter_steps(scene)` if already evaluated."""
    steps = _ends(scene, ends) if shape_of_triangle is not None else None
    if steps is None or shape_of_triangle is None:
        return MovingTriangles.none()
    owner = np.asarray(shape_of_triangle)
    mine_of = {
        si: np.nonzero(owner == si)[0]
        for si, shape in enumerate(scene.shapes)
        if not isinstance(shape, (Sphere, Disk)) and si in steps.matrices  # (a disk moves as one: `moving_disks`)
    }
    _check_segments(sum(len(mine) for mine in mine_of.values()), len(steps.times))
    index, verts = [], []
    for si, mine in mine_of.items():
        m, shape = steps.matrices[si], scene.shapes[si]
        if not len(mine):
            continue
        to_frame = np.linalg.inv(shape.matrix())
        world = np.asarray(triangles, np.float64)[mine].reshape(-1, 3)
        index.append(mine)
        verts.append(np.stack([_affine(mk @ to_frame, world).reshape(-1, 3, 3) for mk in m]))
    if not index:
        return MovingTriangles.none()
    return MovingTriangles(np.concatenate(index).astype(np.int64), np.concatenate(verts, axis=1), np.asarray(steps.times, np.float64))


def moving_disks(scene: Scene, disks: Disks, shape_of_triangle: np.ndarray | None, ends: Ends | Literal[False] = False) -> Disks:
    """``disks`` (the compiled frame's; their triangles' shapes ``shape_of_triangle`` names) with the motion of those
    whose shape's transform changes over the shutter: the frame's world centre and half-axes carried by
    M_step M_frame^-1 (float64) to every step, as `moving_triangles` carries a triangle shape's vertices (so a
    flipped disk's exchanged axes move with it). ``ends``: `shutter_steps(scene)` if already evaluated."""
    steps = _ends(scene, ends) if shape_of_triangle is not None and len(disks) else None
    if steps is None or shape_of_triangle is None:
        return disks
    shape_of = np.asarray(shape_of_triangle)[np.asarray(disks.triangles, np.int64)[:, 0]]
    moving = np.array([int(si) in steps.matrices for si in shape_of], bool)
    if not moving.any():
        return disks
    _check_segments(int(moving.sum()), len(steps.times))
    frame = np.stack([disks.centre, disks.a, disks.b], axis=1).astype(np.float64)  # (k, 3, 3): c, a, b
    motion = np.repeat(frame[None], len(steps.times), axis=0)
    for i in np.nonzero(moving)[0]:
        shape = scene.shapes[int(shape_of[i])]
        to_frame = np.linalg.inv(shape.matrix())
        for k, mk in enumerate(steps.matrices[int(shape_of[i])]):
            carry = mk @ to_frame
            motion[k, i, 0] = carry[:3, :3] @ frame[i, 0] + carry[:3, 3]
            motion[k, i, 1:] = frame[i, 1:] @ carry[:3, :3].T  # the axes: the linear part only
    return Disks(disks.triangles, disks.centre, disks.a, disks.b, moving=moving, times=np.asarray(steps.times, np.float64), motion=motion)


def _check_segments(n_moving: int, k: int) -> None:
    """Each moving triangle is K - 1 segment primitives of the BVH (and K vertex sets in memory): together
    they are held to max_triangles, as the scene's triangles are, before any of them is made."""
    limit = get_settings().limits.max_triangles
    if n_moving * (k - 1) > limit:
        raise SceneError(
            [
                f"camera.shutter.steps: {k} time steps make {n_moving * (k - 1)} segments of {n_moving} moving "
                f"triangles, beyond the limit max_triangles={limit}; give fewer steps"
            ]
        )


def motion_table(scene: Scene, steps: Ends, shape_of_triangle: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """The moving triangle shapes' motion rows for shading at a ray's time (kernels/scene/scene_data.cl:
    surface_at_time), and each triangle's first row among them (-1: it does not move), or None when none moves.
    A shape's rows are (K, 3, 4): at each step the columns a, b, c of the linear part L of M_step M_frame^-1 (w of
    the first: K - 1). Between steps L is interpolated as the vertices are, so cof(L) = [b×c, c×a, a×b] turns
    the frame's geometric normal into the normal of the triangle the ray hit (cross(L e1, L e2) = cof(L)
    cross(e1, e2)), and the frame's shading normals likewise (renormalised: a rigid turn is followed up to the
    chord of its rotations). Translation does not turn normals: only the 3x3 part is kept."""
    if steps is None or shape_of_triangle is None:
        return np.zeros((0, 3, 4), np.float32), None
    owner = np.asarray(shape_of_triangle)
    rows = np.full(len(owner), -1, np.int32)
    tables = []
    first = 0
    for si, shape in enumerate(scene.shapes):
        m = steps.matrices.get(si)
        if isinstance(shape, Sphere) or m is None:
            continue
        mine = owner == si
        if not np.any(mine):
            continue
        linear = (m @ np.linalg.inv(shape.matrix()))[:, :3, :3]  # (K, 3, 3)
        table = np.zeros((len(m), 3, 4), np.float64)
        table[:, :, :3] = np.transpose(linear, (0, 2, 1))  # row q of a step: column q of L
        table[0, 0, 3] = len(m) - 1
        rows[mine] = first
        tables.append(table)
        first += 3 * len(m)
    if not tables:
        return np.zeros((0, 3, 4), np.float32), None
    return np.concatenate(tables).astype(np.float32), rows


def _affine(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """transform_points(m, p) by columns: element-wise, where a (n, 3) @ (3, 3) product goes through BLAS, whose
    threads made it ~10x slower on a loaded machine (0.5 s for 300k points)."""
    return p[:, 0:1] * m[:3, 0] + p[:, 1:2] * m[:3, 1] + p[:, 2:3] * m[:3, 2] + m[:3, 3]


def camera_motion(scene: Scene, ends: Ends | Literal[False] = False) -> dict:
    """The camera's motion over the open shutter (CAMERA_PARAMS' cam_moving and cam_keys, without the ``cam_``
    prefix): ``moving`` its number of keys K (0 when the shutter is closed or the camera holds still, so that a
    still camera runs the kernels' static camera path) and ``keys`` (4 K, 4) float32, its look-at inputs at the
    times i / (K - 1) of the shutter: the keys `service.scene.shutter_keys.camera_keys` picks, the same the
    contract checked (``ends``: `shutter_steps(scene)` if already evaluated; None: nothing moves).

    A scene that passed validation always has renderable keys. One that bypassed it (a keys' problem: a camera
    in between that its model refuses, a chord through a degenerate camera) is guarded: the camera takes the
    shutter's two ends, as the two-key camera did, and the worker logs why."""
    still = {"moving": np.int32(0), "keys": np.zeros((1, 4), np.float32)}
    both = _ends(scene, ends)
    if both is None:
        return still
    aspect = scene.film.width / scene.film.height
    picked = camera_keys(scene)
    cameras: list[Camera] = list(picked.cameras)
    if picked.problem:
        c0, c1 = both.ends[0].camera, both.ends[1].camera
        log.warning("camera keys at frame %d: %s; the camera takes the shutter's two ends", picked.frame, picked.problem)
        if c0.model_dump(exclude={"shutter"}) == c1.model_dump(exclude={"shutter"}):
            return still
        cameras = [c0, c1]
    if not cameras:
        return still
    keys = np.concatenate([camera_inputs(c, aspect) for c in cameras]).astype(np.float32)
    return {"moving": np.int32(len(cameras)), "keys": keys}
