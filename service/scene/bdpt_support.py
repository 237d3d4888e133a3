"""What the bidirectional path tracer (integrator.type bdpt) does not draw, by field.

Light tracing connects light vertices to the camera through the pinhole's
importance, and light subpaths start on lights of finite extent: so bdpt takes
the perspective camera only, and no directional or environment light. The
kernel's connections assume BSDFs that reflect only, or delta ones: the scene's
material check refuses the rough dielectric and the smooth plastic (BDPT_REFUSED_MATERIALS) by field:
bdpt marks a vertex delta by its material, where plastic is delta in one lobe and smooth
in the other (pbrt's connectible-but-specular vertex, which this kernel does not keep).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .lights import DirectionalLight, EnvironmentLight

BDPT_REFUSED_MATERIALS = ("rough_dielectric", "plastic")
"""Material types bdpt refuses: rough_dielectric transmits through a non-delta lobe (no reverse density
there); plastic mixes a delta lobe with a smooth one."""

if TYPE_CHECKING:
    from .scene import Scene


def bdpt_problems(scene: Scene) -> list[tuple[tuple, str]]:
    """(location, message) of each part of a bdpt scene that bdpt cannot draw; [] for other integrators."""
    if scene.integrator.type != "bdpt":
        return []
    out: list[tuple[tuple, str]] = []
    if scene.camera.type != "perspective":
        out.append((("camera.type",), f"integrator.type bdpt: {scene.camera.type} cameras are not supported (use perspective)"))
    for i, light in enumerate(scene.lights):
        if isinstance(light, DirectionalLight):
            out.append(((f"lights[{i}]",), "integrator.type bdpt: directional lights are not supported"))
        elif isinstance(light, EnvironmentLight) and not light.has_image:  # images: scene.unsupported_lights
            out.append(((f"lights[{i}]",), "integrator.type bdpt: environment lights are not supported"))
    return out
