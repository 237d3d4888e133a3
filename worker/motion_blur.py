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
same bits with the shutter open or closed. What else might move over the shutter (the
camera, meshes, ellipsoids, emitters) the contract refuses (`timeline.shutter_problems`).
"""

from __future__ import annotations

import numpy as np

from service.scene import Scene
from service.scene.shapes import Sphere
from service.scene.timeline import scene_at_time, shutter_open

from .bvh.ellipsoids import MovingSpheres


def moving_spheres(scene: Scene) -> MovingSpheres:
    """The spheres of the scene (indices among its spheres, in shape order) that move while the shutter is open."""
    if not shutter_open(scene) or scene.animation is None or not scene.animation.tracks:
        return MovingSpheres.none()
    shutter = scene.camera.shutter
    assert shutter is not None
    k = scene.animation.start
    at_open, at_close = scene_at_time(scene, k + shutter.open), scene_at_time(scene, k + shutter.close)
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
