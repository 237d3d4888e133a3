"""bench/cycles_scene.py builds our scene in Blender Cycles the way we render it (skipped
without bpy): the camera looks where ours does (the emitter is where the image puts it),
the emitter shows its radiance on its front side only, and what does not convert is
refused naming the field."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bench.cycles_scene import Unsupported, build_cycles, render_cycles  # noqa: E402
from bench.pathtrace import _read_exr  # noqa: E402


def _scene(tmp_path, emitter_rotation: float, material: dict | None = None) -> str:
    # a camera at +z looking down -z at an emitting square on the left half of the view
    d = {
        "camera": {"type": "perspective", "eye": [0, 0, 4], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40},
        "film": {"width": 16, "height": 16},
        "integrator": {"type": "path", "spp": 4, "max_depth": 3},
        "shapes": [
            {
                "type": "rectangle",
                "emission": [3.0, 2.0, 1.0],
                "material": material or {"type": "diffuse", "reflectance": [0, 0, 0]},
                "transform": [{"scale": 0.6}, {"rotate_x": emitter_rotation}, {"translate": [-0.7, 0, 0]}],
            }
        ],
    }
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(d))
    return str(path)


def test_the_emitter_is_where_ours_is_with_its_radiance_on_its_front_only(tmp_path):
    build_cycles(_scene(tmp_path, 0.0), 4)
    render_cycles(tmp_path / "front.exr")
    img = _read_exr(str(tmp_path / "front.exr"))
    left, right = img[6:10, 2:6], img[:, 10:]  # the square spans about columns 1-7, rows 5-11
    assert np.allclose(left, [3.0, 2.0, 1.0], rtol=0.02)  # its front faces the camera (+z)
    assert right.max() < 1e-3  # nothing else emits or is lit
    build_cycles(_scene(tmp_path, 180.0), 4)  # turned away: the camera sees its back
    render_cycles(tmp_path / "back.exr")
    assert _read_exr(str(tmp_path / "back.exr")).max() < 1e-3


def test_what_does_not_convert_is_refused_naming_the_field(tmp_path):
    with pytest.raises(Unsupported, match=r"shapes\[0\]\.material\.type"):
        build_cycles(_scene(tmp_path, 0.0, {"type": "rough_plastic"}), 4)


@pytest.mark.parametrize("axis", ["y", "x", "larger", "diagonal"])
def test_the_cycles_camera_spans_our_fov_on_a_landscape_film(tmp_path, axis):
    """Cycles' view frame has our tangents on both axes, whichever axis fov spans (a 2:1 film: AUTO would put the
    angle on the width where our default fov_axis y puts it on the height)."""
    from service.scene import validate_scene

    path = _scene(tmp_path, 0.0)
    d = json.loads(open(path).read())
    d["film"], d["camera"]["fov_axis"] = {"width": 32, "height": 16}, axis
    open(path, "w").write(json.dumps(d))
    build_cycles(path, 1)
    bs = bpy.context.scene
    frame = bs.camera.data.view_frame(scene=bs)
    tan_x = max(abs(v.x) for v in frame) / abs(frame[0].z)
    tan_y = max(abs(v.y) for v in frame) / abs(frame[0].z)
    ty = validate_scene(json.dumps(d)).camera.tan_half_fov(2.0)
    assert tan_y == pytest.approx(ty, rel=1e-5) and tan_x == pytest.approx(2.0 * ty, rel=1e-5)
