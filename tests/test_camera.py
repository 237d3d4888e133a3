"""The camera: the view and OpenGL projection matrices, and the device's primary rays.

The view matrix is checked against its definition (eye ↦ origin, gaze ↦ −z,
up ↦ +y) and the projection against the OpenGL NDC mapping (the frustum's
corners at the near plane ↦ (±1, ±1, −1), the far plane ↦ z = 1, w_c = −z_e); the kernel's
rays for the film corners and centre must equal the rays Mitsuba 3 generates
for the same camera (../shared/reference/cornell-box.json, independent).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import kernels
from service.scene import Camera, validate_scene
from worker.scene_compile import camera_vectors

# A copy of ../shared/reference/cornell-box.json (Mitsuba 3's description of its Cornell box).
REFERENCE = Path(__file__).with_name("data") / "cornell-box-reference.json"
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "cornell-box.json"

KERNEL = r"""
#include "camera/pinhole.cl"
__kernel void rays(float4 o, float4 r, float4 u, float4 f, int w, int h, int n,
                   __global const float2* film, __global float4* dirs) {
    int i = get_global_id(0);
    if (i >= n) return;
    Camera c = camera_make(o, r, u, f, w, h);
    Ray ray = camera_ray(&c, film[i]);
    dirs[i] = (float4)(ray.d, 0.0f);
}
"""


def test_view_matrix_maps_the_frame():
    cam = Camera(eye=(1.0, 2.0, 3.0), target=(-2.0, 0.5, 1.0), up=(0.0, 1.0, 0.0), fov=50.0)
    v = cam.view_matrix()
    eye = np.array([*cam.eye, 1.0])
    np.testing.assert_allclose(v @ eye, [0, 0, 0, 1], atol=1e-12)
    g = np.subtract(cam.target, cam.eye)
    g /= np.linalg.norm(g)
    np.testing.assert_allclose(v[:3, :3] @ g, [0, 0, -1], atol=1e-12)
    # up goes to the +y half of the y-z plane
    t = v[:3, :3] @ np.asarray(cam.up)
    assert abs(t[0]) < 1e-12 and t[1] > 0
    np.testing.assert_allclose(v[:3, :3] @ v[:3, :3].T, np.eye(3), atol=1e-12)


def test_projection_matrix_is_the_opengl_ndc_map():
    cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov=60.0, near=0.5, far=20.0)
    aspect = 1.5
    p = cam.projection_matrix(aspect)
    t = cam.near * math.tan(math.radians(30.0))
    r = aspect * t
    for point, ndc in [((r, t, -cam.near), (1, 1, -1)), ((-r, -t, -cam.near), (-1, -1, -1))]:
        c = p @ np.array([*point, 1.0])
        np.testing.assert_allclose(c[:3] / c[3], ndc, atol=1e-12)
    far = p @ np.array([0.0, 0.0, -cam.far, 1.0])
    assert far[2] / far[3] == pytest.approx(1.0)
    assert (p @ np.array([0, 0, -2.0, 1.0]))[3] == pytest.approx(2.0)  # w_c = -z_e


def test_camera_validation():
    from service.scene import SceneError

    with pytest.raises(SceneError, match=r"camera.up: must not be parallel"):
        validate_scene(
            {
                "camera": {"eye": [0, 0, 0], "target": [0, 1, 0], "up": [0, 1, 0], "fov": 40},
                "film": {"width": 4, "height": 4},
                "lights": [{"type": "environment", "radiance": 1}],
            }
        )


def test_kernel_rays_equal_mitsuba_rays(device):
    import pyopencl as cl
    import pyopencl.array as cla

    ref = json.loads(REFERENCE.read_text())["camera"]["sample_ray_from_mitsuba"]
    scene = validate_scene(json.loads(EXAMPLE.read_text()))
    cv = camera_vectors(scene)
    w, h = scene.film.width, scene.film.height
    uvs = [tuple(float(x) for x in key.split("=")[1].split(",")) for key in ref]
    film = np.array([(u * w, v * h) for u, v in uvs], np.float32)
    film_buf = cla.to_device(device.queue, film.view(cl.cltypes.float2).ravel())
    out = cla.empty(device.queue, len(film), cl.cltypes.float4)
    kernel = cl.Kernel(device.program(kernels.source_from_text(KERNEL)), "rays")
    kernel(
        device.queue,
        (device.global_size(len(film)),),
        (device.local_size,),
        cv["origin"],
        cv["right"],
        cv["up"],
        cv["forward"],
        np.int32(w),
        np.int32(h),
        np.int32(len(film)),
        film_buf.data,
        out.data,
    )
    got = out.get()
    got = np.stack([got["x"], got["y"], got["z"]], -1)
    want = np.array([ref[k]["d"] for k in ref])
    np.testing.assert_allclose(got, want, atol=2e-6)
    origin = np.array(scene.camera.eye)
    for k in ref:  # Mitsuba starts rays on the near plane; they lie on our rays from the eye
        o = np.array(ref[k]["o"])
        d = np.array(ref[k]["d"])
        np.testing.assert_allclose(np.cross(o - origin, d), 0.0, atol=1e-6)
