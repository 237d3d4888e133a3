"""Motion blur: what moves while the camera's shutter is open, as the device intersects it.

A frame k with ``camera.shutter`` {open: a, close: b} (a < b) keeps its animation
tracks (`service.scene.timeline.scene_at`); the scene is evaluated at the shutter's
ends, k + a and k + b (`scene_at_time`), and a sphere whose transform differs there
moves linearly between them: its centre and radius at a sample's time u ∈ [0, 1)
over the shutter are interpolated on the device (kernels/geometry/ellipsoid_intersector.cl),
and the BVH bounds it by the union of its boxes at both ends (exact for linear motion:
bounds over the motion, as Embree's motion-blur BVHs). A sample's time comes from its
own sampler key (kernels/integrators/path.cl: PATH_TIME_DIM), so tiled == untiled
holds; everything that does not move is untouched, so a static scene renders the
same bits with the shutter open or closed. A camera that moves over the shutter gives its
look-at inputs at both ends (`camera_motion`); each sample rebuilds its frame at its own time
(kernels/camera/camera_motion.cl). A triangle shape (mesh, rectangle, quad, box, any tessellated
shape) whose transform differs between the shutter's ends moves its triangles rigidly with it: the
frame's world triangles are carried to each end by the end's transform times the inverse of the
frame's (`moving_triangles`), and each vertex moves linearly between its two ends on the device
(kernels/geometry/moving_triangle_intersector.cl: linear motion blur, exact for a translation or a
scale that change linearly, a rotation taken by its chord). What else might move over the shutter
(ellipsoids, emitters) the contract refuses (`timeline.shutter_problems`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from service.scene import Scene
from service.scene.camera import Camera
from service.scene.shapes import Sphere
from service.scene.timeline import scene_at_time, shutter_open

from .bvh.ellipsoids import MovingSpheres
from .bvh.moving_triangles import MovingTriangles

Ends = tuple[Scene, Scene] | None


def shutter_ends(scene: Scene) -> Ends:
    """The frame's scene at its shutter's open and close (`scene_at_time`), or None when the shutter is closed or
    nothing is animated. Each evaluation re-validates every animated object (a 100k-vertex mesh: ~0.1 s), so the
    compile evaluates them once and hands them to `moving_spheres`, `moving_triangles` and `camera_motion`."""
    if not shutter_open(scene) or scene.animation is None or not scene.animation.tracks:
        return None
    shutter = scene.camera.shutter
    assert shutter is not None
    k = scene.animation.start
    return scene_at_time(scene, k + shutter.open), scene_at_time(scene, k + shutter.close)


def _ends(scene: Scene, ends: Ends | Literal[False]) -> Ends:
    """``ends`` if given (False: not evaluated yet)."""
    if ends is False:
        return shutter_ends(scene)
    return ends


def moving_spheres(scene: Scene, ends: Ends | Literal[False] = False) -> MovingSpheres:
    """The spheres of the scene (indices among its spheres, in shape order) that move while the shutter is open.
    ``ends``: `shutter_ends(scene)` if already evaluated."""
    both = _ends(scene, ends)
    if both is None:
        return MovingSpheres.none()
    at_open, at_close = both
    index, c0, r0, c1, r1 = [], [], [], [], []
    n = 0
    for s0, s1 in zip(at_open.shapes, at_close.shapes, strict=True):
        if not isinstance(s0, Sphere) or not isinstance(s1, Sphere):
            continue
        if not np.array_equal(s0.matrix(), s1.matrix()):
            (a, ra), (b, rb) = s0.world_center_radius(), s1.world_center_radius()
            index.append(n)
            c0.append(a)
            r0.append(ra)
            c1.append(b)
            r1.append(rb)
        n += 1
    if not index:
        return MovingSpheres.none()
    return MovingSpheres(np.asarray(index, np.int64), np.asarray(c0), np.asarray(r0), np.asarray(c1), np.asarray(r1))


def moving_triangles(
    scene: Scene, triangles: np.ndarray, shape_of_triangle: np.ndarray | None, ends: Ends | Literal[False] = False
) -> MovingTriangles:
    """The triangles (indices into the compiled frame's ``triangles``, whose shapes ``shape_of_triangle`` names)
    whose shape's transform differs between the shutter's open and close, with their vertices at both ends: the
    frame's world vertices carried by M_end M_frame^-1 (float64), so a tessellated or flipped shape moves exactly
    the triangles the frame renders. ``ends``: `shutter_ends(scene)` if already evaluated."""
    both = _ends(scene, ends) if shape_of_triangle is not None else None
    if both is None or shape_of_triangle is None:
        return MovingTriangles.none()
    at_open, at_close = both
    owner = np.asarray(shape_of_triangle)
    index, v0, v1 = [], [], []
    for si, (shape, s0, s1) in enumerate(zip(scene.shapes, at_open.shapes, at_close.shapes, strict=True)):
        if isinstance(shape, Sphere):
            continue
        m0, m1 = s0.matrix(), s1.matrix()
        if np.array_equal(m0, m1):
            continue
        mine = np.nonzero(owner == si)[0]
        if not len(mine):
            continue
        to_frame = np.linalg.inv(shape.matrix())
        world = np.asarray(triangles, np.float64)[mine].reshape(-1, 3)
        index.append(mine)
        v0.append(_affine(m0 @ to_frame, world).reshape(-1, 3, 3))
        v1.append(_affine(m1 @ to_frame, world).reshape(-1, 3, 3))
    if not index:
        return MovingTriangles.none()
    return MovingTriangles(np.concatenate(index).astype(np.int64), np.concatenate(v0), np.concatenate(v1))


def _affine(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """transform_points(m, p) by columns: element-wise, where a (n, 3) @ (3, 3) product goes through BLAS, whose
    threads made it ~10x slower on a loaded machine (0.5 s for 300k points)."""
    return p[:, 0:1] * m[:3, 0] + p[:, 1:2] * m[:3, 1] + p[:, 2:3] * m[:3, 2] + m[:3, 3]


def _camera_end(cam: Camera, aspect: float) -> dict[str, np.ndarray]:
    """One end's look-at inputs (kernels/camera/camera_motion.cl): eye (w: the vertical half-angle, or an
    orthographic film's half height), target (w: aperture radius), up hint (w: focus distance)."""
    view = 0.5 * cam.film_size(aspect)[1] if cam.type == "orthographic" else float(np.arctan(cam.tan_half_fov(aspect)))
    thin = cam.type == "thin_lens"
    aperture, focus = (float(cam.aperture_radius or 0.0), cam.focus_depth()) if thin else (0.0, 0.0)
    return {
        "eye": np.array([*cam.eye, view], np.float32),
        "target": np.array([*cam.target, aperture], np.float32),
        "uphint": np.array([*cam.up, focus], np.float32),
    }


def camera_motion(scene: Scene, ends: Ends | Literal[False] = False) -> dict:
    """The camera's motion over the open shutter (CAMERA_PARAMS' cam_moving and its ends, by name without the
    ``cam_`` prefix): moving 0 and zero vectors when the shutter is closed or the camera holds still, so a
    still camera runs the kernels' static camera path. ``ends``: `shutter_ends(scene)` if already evaluated."""
    zero = np.zeros(4, np.float32)
    still = {"moving": np.int32(0), **{f"{v}{end}": zero for end in "01" for v in ("eye", "target", "uphint")}}
    both = _ends(scene, ends)
    if both is None:
        return still
    c0, c1 = both[0].camera, both[1].camera
    if c0.model_dump(exclude={"shutter"}) == c1.model_dump(exclude={"shutter"}):
        return still
    aspect = scene.film.width / scene.film.height
    inputs = {f"{v}{end}": x for end, cam in (("0", c0), ("1", c1)) for v, x in _camera_end(cam, aspect).items()}
    return {"moving": np.int32(1), **inputs}
