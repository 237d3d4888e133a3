"""An orthographic camera's rays are parallel, so a pixel's texture footprint is a pixel wide at every distance:
moving the camera back along its axis leaves the image as it is. bench/scene_fuzz.py round 5 found the kernels
giving it the pinhole's spread times the distance (a coarser mip level the farther the camera: textures blurred,
8×8 blocks up to 15× Mitsuba's noise).

The closed form: a diffuse quad with a texel-sized checker image (bilinear), lit by a constant environment of
radiance 1 at max_depth 2, seen face-on by an orthographic camera whose film spans the image texel for pixel. A
pixel averages the bilinear texture over itself: its own texel weighs (3/4)² + (1/4)² = 0.625 (the diagonal
neighbours share its colour), the others 0.375, at level 0. Near or far, the same image (the bug, at 40 units:
both checks the grey mean)."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio

from tests.scenes import scene
from tests.test_lights_closed_form import render
from worker.assets import AssetSource

N = 16  # texels (and pixels) across


def _checks(path) -> np.ndarray:
    y, x = np.mgrid[0:N, 0:N]
    img = np.where(((x + y) % 2 == 0)[..., None], [0.8, 0.6, 0.4], [0.1, 0.2, 0.3]).astype(np.float32)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(N, N, 3, oiio.FLOAT))
    out.write_image(img)
    out.close()
    return img


def _image(tmp_path, distance: float) -> np.ndarray:
    tex = {"type": "image", "file": "checks.exr", "filter": "bilinear"}
    quad = {"type": "rectangle", "material": {"type": "diffuse", "reflectance": tex}}
    cam = {"type": "orthographic", "eye": [0, 0, distance], "target": [0, 0, 0], "up": [0, 1, 0], "film_width": 2.0}
    d = scene(
        [quad], lights=[{"type": "environment", "radiance": [1.0, 1.0, 1.0]}], cam=cam, width=N, height=N, spp=64, max_depth=2, tile_size=N
    )
    return render(d, AssetSource(base_dir=tmp_path))[..., :3]


def test_an_orthographic_cameras_texture_footprint_does_not_grow_with_distance(tmp_path):
    checks = _checks(tmp_path / "checks.exr")
    near, far = _image(tmp_path, 1.5), _image(tmp_path, 40.0)
    a, b = checks[0, 0], checks[0, 1]
    want = sorted([(0.625 * a + 0.375 * b).tolist(), (0.625 * b + 0.375 * a).tolist()])
    on = (np.indices((N, N)).sum(0) % 2) == 0
    for img in (near, far):  # (the rows may run either way up: the two checks' levels, sorted)
        np.testing.assert_allclose(sorted([img[on].mean(0).tolist(), img[~on].mean(0).tolist()]), want, rtol=0.01)
    np.testing.assert_allclose(far, near, rtol=0.02, atol=0.005)
