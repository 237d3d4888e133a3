"""Host drivers of the device integrators (kernels/integrators/*.cl).

Every integrator takes the same resident scene (geometry, scene data, camera)
and writes the same per-sample outputs (worker.film.SampleBuffers), so the
film, tiling, EXR and farm code are shared. `make_integrator` picks one by the
scene's ``integrator.type``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from service.scene.tiles import Tile

from ..film import SampleBuffers

if TYPE_CHECKING:
    from ..geometry import GeometryArgs


class DeviceIntegrator(Protocol):
    def launch(self, tile: Tile, sample0: int, n_samples: int, out: SampleBuffers) -> None:
        """Enqueue samples [sample0, sample0 + n_samples) of every pixel of the tile."""


def make_integrator(device, scene, compiled, geometry_args: GeometryArgs, scene_args: list, assets=None, bounds=None) -> DeviceIntegrator:
    """``bounds``: the geometry's (2, 3) world AABB, or a function that makes it (called only by the
    integrators that read it: the photon gatherer; on 1.3M triangles it is a ~20 ms pass)."""
    kind = scene.integrator.type
    if kind == "path":
        from .path import PathTracer

        return PathTracer(device, scene, geometry_args, scene_args, compiled.camera)
    if kind == "photon":
        from .photon import PhotonGatherer

        return PhotonGatherer(device, scene, geometry_args, scene_args, compiled.camera, bounds() if callable(bounds) else bounds)
    if kind == "bdpt":
        from .bdpt import BidirectionalTracer

        return BidirectionalTracer(device, scene, geometry_args, scene_args, compiled.camera)
    if kind == "volume":
        from .volume import VolumeCompositor

        return VolumeCompositor(device, scene, geometry_args, scene_args, compiled.camera, assets)
    raise ValueError(f"integrator.type {kind!r} is not implemented by this worker")
