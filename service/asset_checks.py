"""What the API knows of the uploaded assets a scene names: each one read completely, as a worker reads it.

The scene contract cannot know whether an asset hash names a file that parses,
so the API reads every asset a job names before the job is accepted, with the
same loaders a worker uses (`service.scene.meshfile`, `terrainfile`, `volumefile`,
`texturefile`) and their bounds: a mesh must parse, hold triangles and keep its
vertices within ``max_coordinate``; a terrain's points file must hold few enough
points (counted before anything is parsed) of finite values; a grid must decode to its stated size
(compressed data inflated no further) and hold finite values, and never name
another file; an image must decode completely (a truncated PNG or JPEG is
refused) within ``max_texture_texels``. So nothing a worker would fail on
reaches one.

A fact is a count (a mesh's triangles, an image's texels) or the reason the
asset cannot be used. Assets are content-addressed and immutable, so facts are
cached per (sha256, how it is read) in a small LRU: a second job with the same
assets costs no second decode.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

from .scene import Scene
from .scene.limits import Limits
from .scene.meshfile import MeshFileError, load_mesh
from .scene.plycolors import ply_vertex_colors
from .scene.shapes import Mesh, Terrain
from .scene.terrainfile import TerrainFileError, load_points, terrain_triangles
from .scene.texturefile import texture_problem
from .scene.textures import ImageTexture
from .scene.volume import Volume
from .scene.volumefile import grid_problem
from .storage import Storage

CACHE_SIZE = 256


@dataclass(frozen=True)
class Fact:
    count: int = 0  # triangles of a mesh, texels of an image (0 for a grid)
    problem: str | None = None
    notes: tuple[str, ...] = ()  # warnings the asset's reader gave (an OBJ's ignored lines, concave polygons)


class AssetChecks:
    """Checks the assets a scene names against one farm's storage and limits."""

    def __init__(self, storage: Storage, limits: Limits):
        self.storage = storage
        self.limits = limits
        self._facts: OrderedDict[tuple, Fact] = OrderedDict()
        self._lock = threading.Lock()

    def problems(self, scene: Scene, may_use: Callable[[str], bool] | None = None, warnings: list[str] | None = None) -> list[str]:
        """What the scene contract cannot know: the assets it names exist here, may be used by the
        submitter (``may_use(sha256)``; None: any), and read as a worker reads them. What a mesh
        file's reader leaves out is appended to ``warnings`` (where given), naming the shape."""
        errors = [
            f"shapes[{i}].file: a farm scene names meshes and terrain points by asset sha256; upload the file (clfarm submit does) "
            "and set asset"
            for i, _ in scene.file_refs()
        ]
        if scene.volume_file_ref() is not None:
            errors.append(
                "volume.file: a farm scene names volume grids by asset sha256; upload the file (clfarm submit does) and set asset"
            )
        errors += [
            f"{where}.file: a farm scene names {'environment' if where.startswith('lights') else 'texture'} images by asset sha256; "
            "upload the file (clfarm submit does) and set asset"
            for where, _, _ in scene.texture_file_refs()
        ]
        triangles = scene.inline_triangle_count()
        for i, shape in enumerate(scene.shapes):
            if isinstance(shape, Mesh) and shape.asset:
                mesh_format = shape.format or "obj"
                fact = self._fact(
                    f"shapes[{i}].asset", shape.asset, ("mesh", mesh_format), errors, partial(self._mesh, fmt=mesh_format), may_use
                )
                triangles += fact.count if fact else 0
                if fact and warnings is not None:
                    warnings.extend(f"shapes[{i}].asset: {note}" for note in fact.notes)
                if fact and shape.vertex_colors:  # read as a worker reads them: a colour per vertex
                    self._fact(f"shapes[{i}].vertex_colors", shape.asset, ("mesh colours",), errors, self._mesh_colors, may_use)
            if isinstance(shape, Terrain) and shape.asset:
                fmt = shape.format or "csv"
                fact = self._fact(f"shapes[{i}].asset", shape.asset, ("terrain", fmt), errors, partial(self._terrain, fmt=fmt), may_use)
                triangles += fact.count if fact else 0
        vol = scene.volume
        if vol is not None and vol.asset:
            key = ("grid", vol.format, vol.dims, vol.dtype, vol.byte_order)
            self._fact("volume.asset", vol.asset, key, errors, partial(self._grid, volume=vol), may_use)
        texels, counted = 0, set()
        for where, _, texture in scene.textures():
            if isinstance(texture, ImageTexture) and texture.asset:
                image_format = texture.format or "png"
                fact = self._fact(
                    f"{where}.asset", texture.asset, ("image", image_format), errors, partial(self._image, fmt=image_format), may_use
                )
                if fact and (texture.asset, texture.colorspace) not in counted:  # decoded once per image, as workers do
                    counted.add((texture.asset, texture.colorspace))
                    texels += fact.count
        for where, _, light in scene.environment_images():  # decoded as HDR radiance: any float values
            if light.asset:
                env_format: str = light.format or "exr"
                fact = self._fact(
                    f"{where}.asset", light.asset, ("image", env_format), errors, partial(self._image, fmt=env_format), may_use
                )
                texels += fact.count if fact else 0
        limit = self.limits.max_triangles
        if triangles > limit and not errors:
            errors.append(f"shapes: {triangles} triangles exceed the limit max_triangles={limit}")
        texel_limit = self.limits.max_texture_texels
        if texels > texel_limit and not errors:
            errors.append(f"materials: the textures' {texels} texels exceed the limit max_texture_texels={texel_limit}")
        return errors

    # -- one asset ---------------------------------------------------------------------
    def _fact(
        self, where: str, sha: str, how: tuple, errors: list[str], read: Callable[[str], Fact], may_use: Callable[[str], bool] | None
    ) -> Fact | None:
        """The asset's fact (cached), or None with the reason appended to ``errors``."""
        # An asset the submitter may not use reads exactly as one that does not exist.
        if not self.storage.has_asset(sha) or (may_use is not None and not may_use(sha)):
            errors.append(f"{where}: unknown asset {sha} (upload it with POST /v1/assets)")
            return None
        key = (sha, *how)
        with self._lock:
            fact = self._facts.get(key)
            if fact is not None:
                self._facts.move_to_end(key)
        if fact is None:
            fact = read(sha)
            with self._lock:
                self._facts[key] = fact
                while len(self._facts) > CACHE_SIZE:
                    self._facts.popitem(last=False)
        if fact.problem is not None:
            errors.append(f"{where}: {fact.problem}")
            return None
        return fact

    def _bytes(self, sha: str) -> bytes:
        return self.storage.asset_bytes(sha)

    def _mesh(self, sha: str, fmt: str) -> Fact:
        try:
            mesh = load_mesh(self._bytes(sha), fmt, max_coordinate=self.limits.max_coordinate, max_triangles=self.limits.max_triangles)
        except MeshFileError as e:
            return Fact(problem=str(e))
        return Fact(count=int(mesh.faces.shape[0]), notes=mesh.warnings)

    def _mesh_colors(self, sha: str) -> Fact:
        data = self._bytes(sha)
        try:
            ply_vertex_colors(data, len(load_mesh(data, "ply").vertices))
        except MeshFileError as e:
            return Fact(problem=str(e))
        return Fact()

    def _terrain(self, sha: str, fmt: str) -> Fact:
        try:
            points = load_points(self._bytes(sha), fmt, self.limits.max_triangles, self.limits.max_coordinate)
        except TerrainFileError as e:
            return Fact(problem=str(e))
        return Fact(count=terrain_triangles(len(points)))

    def _grid(self, sha: str, volume: Volume) -> Fact:
        return Fact(problem=grid_problem(self._bytes(sha), volume, self.limits.max_volume_voxels))

    def _image(self, sha: str, fmt: str) -> Fact:
        # Read in place from storage: the file is decoded where it lies, not copied.
        texels, problem = texture_problem(self.storage.asset_path(sha), fmt, self.limits.max_texture_texels)
        return Fact(count=texels, problem=problem)
