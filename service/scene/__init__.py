"""The scene contract: pydantic models of everything a job describes, and their validation.

The API, the CLI and the worker all stand on this package; it imports nothing
else of ours. Start at `scene.Scene`; each part has its own module whose
docstring is its manual.

The names below load with their module on first use (``from service.scene import Scene``
imports service/scene/scene.py then, and every model it is made of): importing one small part
(``service.scene.limits`` for the settings, ``service.scene.errors``) does not build the ~70
model classes (~0.07 s of every `clfarm` command's start-up, and numpy).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .camera import Camera
    from .errors import SceneError
    from .film import Crop, Film
    from .integrator import Integrator, PathIntegrator
    from .lights import EnvironmentLight, Light, PointLight
    from .limits import DEFAULT_LIMITS, Limits
    from .materials import BlinnPhong, Conductor, Dielectric, Diffuse, Material, Mirror
    from .scene import Scene, validate_scene
    from .shapes import Box, Disk, Mesh, Quad, Rectangle, Shape, Sphere
    from .tiles import Tile, tile_grid

# each name of the package's interface, and the module (of this package) that holds it
_HOMES = {
    "Camera": "camera",
    "SceneError": "errors",
    "Crop": "film",
    "Film": "film",
    "Integrator": "integrator",
    "PathIntegrator": "integrator",
    "EnvironmentLight": "lights",
    "Light": "lights",
    "PointLight": "lights",
    "DEFAULT_LIMITS": "limits",
    "Limits": "limits",
    "BlinnPhong": "materials",
    "Conductor": "materials",
    "Dielectric": "materials",
    "Diffuse": "materials",
    "Material": "materials",
    "Mirror": "materials",
    "Scene": "scene",
    "validate_scene": "scene",
    "Box": "shapes",
    "Disk": "shapes",
    "Mesh": "shapes",
    "Quad": "shapes",
    "Rectangle": "shapes",
    "Shape": "shapes",
    "Sphere": "shapes",
    "Tile": "tiles",
    "tile_grid": "tiles",
}

__all__ = [
    "Box",
    "BlinnPhong",
    "Camera",
    "Conductor",
    "Crop",
    "DEFAULT_LIMITS",
    "Dielectric",
    "Diffuse",
    "EnvironmentLight",
    "Film",
    "Integrator",
    "Light",
    "Limits",
    "Material",
    "Mesh",
    "Mirror",
    "PathIntegrator",
    "PointLight",
    "Quad",
    "Rectangle",
    "Disk",
    "Scene",
    "SceneError",
    "Shape",
    "Sphere",
    "Tile",
    "tile_grid",
    "validate_scene",
]


if not TYPE_CHECKING:  # (for mypy the names are the imports above: an unknown name stays an error)

    def __getattr__(name: str) -> Any:
        """A name of the interface, from its module (imported now if it was not)."""
        home = _HOMES.get(name)
        if home is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{home}", __name__), name)
        globals()[name] = value  # (found directly from now on)
        return value

    def __dir__() -> list[str]:
        return sorted(set(globals()) | set(_HOMES))
