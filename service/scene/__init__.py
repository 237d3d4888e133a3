"""The scene contract: pydantic models of everything a job describes, and their validation.

The API, the CLI and the worker all stand on this package; it imports nothing
else of ours. Start at `scene.Scene`; each part has its own module whose
docstring is its manual.
"""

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
