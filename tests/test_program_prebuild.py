"""worker/program_prebuild.py: the programs it builds while a scene is made resident are the
ones the renderer's film and path tracer then ask for (so they build nothing themselves)."""

from __future__ import annotations

import pytest

from service.scene import validate_scene
from tests.test_tiling import make_scene
from worker.device import open_device
from worker.program_prebuild import prebuild
from worker.render import SceneRenderer
from worker.scene_compile import compile_scene


def _beckmann_box():
    d = make_scene(16).model_dump(mode="json", exclude_none=True)
    # a Beckmann conductor: the path tracer is built without -DMICROFACET_GGX_ONLY
    d["shapes"][0]["material"] = {"type": "rough_conductor", "alpha": 0.3, "distribution": "beckmann"}
    d["film"]["filter"] = {"type": "box"}  # another film program
    return validate_scene(d)


@pytest.mark.parametrize("make", [lambda: make_scene(16), _beckmann_box], ids=["ggx-gaussian", "beckmann-box"])
def test_the_prebuilt_programs_are_the_ones_the_renderer_uses(make):
    scene = make()
    device = open_device()  # a device of its own: an empty program cache
    prebuild(device, scene, compile_scene(scene))
    built = set(device._programs)
    assert len(built) == 2  # the film's and the path tracer's
    SceneRenderer(scene, device=device)
    assert set(device._programs) == built  # the film and the integrator found theirs built
