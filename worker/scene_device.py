"""A compiled scene made resident on the device: its buffers, uploaded once per job.

The buffers are made over the arrays themselves (worker/zero_copy.py: no second
copy on a CPU device); `SceneBuffers.kernel_args` is the SCENE_DATA_PARAMS argument list
(kernels/layout/kernel_args.py), bound by name; the geometry core's own
buffers (BVH, primitives) come from worker.geometry.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from kernels.layout import scene_records
from kernels.layout.kernel_args import SCENE_DATA_PARAMS

from .device import Device
from .row_halves import in_halves
from .scene_compile import CompiledScene
from .zero_copy import aligned_zeros, read_only_buffer


def _buffer(device: Device, array: np.ndarray, dtype) -> object:
    # over the array itself (worker/zero_copy.py): on PoCL the host array is the device's memory
    return read_only_buffer(device.ctx, array, dtype)


_UV = scene_records.TRI_UV.word("uv")


def scene_options(cs: CompiledScene) -> tuple[str, ...]:
    """The compiler defines of programs that read this scene's data (`SceneArgs.build_options`),
    known as soon as the scene is compiled (worker/program_prebuild.py builds them early)."""
    maps = ("-DSCENE_MAPS",) if cs.has_surface_maps else ()
    motion = ("-DSCENE_MOTION",) if cs.has_motion else ()
    return maps + motion + (() if cs.has_beckmann else ("-DMICROFACET_GGX_ONLY",))


class SceneArgs(list):
    """The SCENE_DATA_PARAMS values (a list), with ``build_options``: -DSCENE_MAPS where a
    material has surface maps (kernels/scene/scene_data.cl: material_apply_maps), -DMICROFACET_GGX_ONLY
    where no material is Beckmann (kernels/bsdfs/microfacet.cl), -DSCENE_MOTION where a triangle or an emitter moves while the
    shutter is open (kernels/scene/scene_data.cl: surface_at_time)."""

    build_options: tuple[str, ...] = ()


class SceneBuffers:
    """``before_triangles(self)``: called once every other buffer is made (``uvs_view`` set),
    before the triangles' own (n, 3, 4) array is: SceneRenderer waits there for the BVH. A
    mesh scene's preparation peaks while the BVH builder runs (its working memory is ~135
    bytes a triangle: 175 MB on 1.3M triangles); the triangles' device array made during the
    build held the triangles twice through that peak (the builder's (n, 3, 3) input and this
    copy), made after it never does.

    `SceneBuffers.updated` makes a frame's buffers from the previous frame's, uploading only the
    arrays that changed (a material- or light-only animation: the materials, lights, alias table and
    lane tables)."""

    def __init__(self, device: Device, cs: CompiledScene, before_triangles: Callable[[SceneBuffers], object] | None = None):
        uv_records = cs.tri_uv_records
        # the compiled scene's (u, v)s and triangles as views of these arrays (SceneRenderer
        # swaps them in: one copy of each per-triangle array in memory)
        self.uvs_view = uv_records[:, _UV : _UV + 6].reshape(-1, 3, 2)
        # the geometric normals (compile_scene makes them on a thread of their own: ~60-90 CPU-ms
        # on 1.3M triangles) are waited for last, after the triangles' rows: not before the rest
        buffers = _buffer_arrays(cs, uv_records, normals=False)
        del uv_records
        # one at a time, each array dropped once its buffer holds it (tri_uv_records is made here)
        values: dict = {"tri_verts": None}  # (made last, listed first as before)
        for name in list(buffers):
            array, dtype = buffers.pop(name)
            values[name] = _buffer(device, array, dtype) if array is not None else None
            del array
        if before_triangles is not None:
            before_triangles(self)
        tri_verts = _vertex_rows(cs.triangles)
        self.triangles_view = tri_verts[..., :3]
        values["tri_verts"] = _buffer(device, tri_verts, np.float32)
        values["tri_ng"] = _buffer(device, cs.tri_ng, np.float32)
        self.changed: tuple[str, ...] = tuple(values)  # every buffer was uploaded
        self._bind(values, cs)

    @classmethod
    def updated(cls, device: Device, cs: CompiledScene, previous: SceneBuffers, previous_cs: CompiledScene) -> SceneBuffers:
        """``cs``'s buffers, sharing ``previous``'s (made from ``previous_cs``) wherever its array is the same, byte
        for byte (a sequence frame whose materials or lights changed: worker/render.py
        `SceneRenderer.with_scene_buffers`); ``changed`` names the buffers uploaded. The kernels then read exactly
        what ``SceneBuffers(device, cs)`` would hold. The (u, v) records are made only where what they are made of
        (`UV_RECORD_PARTS`) differs; the triangles are not compared where they are ``previous``'s own view."""
        self = cls.__new__(cls)
        same_uvs = all(same_contents(getattr(previous_cs, part), getattr(cs, part)) for part in UV_RECORD_PARTS)
        buffers = _buffer_arrays(cs, None if same_uvs else cs.tri_uv_records)
        values: dict = {}
        if cs.triangles is previous.triangles_view or same_contents(previous.triangles_view, cs.triangles):
            values["tri_verts"], self.triangles_view = previous.by_name["tri_verts"], previous.triangles_view
        else:
            tri_verts = _vertex_rows(cs.triangles)
            values["tri_verts"], self.triangles_view = _buffer(device, tri_verts, np.float32), tri_verts[..., :3]
        for name in list(buffers):
            array, dtype = buffers.pop(name)
            old = previous.by_name[name]
            values[name] = old if array is None or _same_bytes(old.host_array, array, dtype) else _buffer(device, array, dtype)
            del array
        uvs = values["tri_uvs"].host_array
        self.uvs_view = uvs[:, _UV : _UV + 6].reshape(-1, 3, 2)
        self.changed = tuple(name for name, buf in values.items() if buf is not previous.by_name[name])
        self._bind(values, cs)
        return self

    def _bind(self, values: dict, cs: CompiledScene) -> None:
        self.by_name = dict(values)  # each buffer by its SCENE_DATA_PARAMS name (`updated` compares them)
        self.buffers = list(values.values())
        values.update(n_lights=np.int32(cs.n_lights), env_light=np.int32(cs.env_light), n_materials=np.int32(len(cs.materials)))
        self.kernel_args = SceneArgs(SCENE_DATA_PARAMS.bind(values))
        self.kernel_args.build_options = scene_options(cs)
        self.nbytes = sum(b.size for b in self.buffers)


# What CompiledScene.tri_uv_records is made of (the per-triangle (u, v), their units per world unit, the rows of the
# tangents, colours and motion that follow the normals).
UV_RECORD_PARTS = ("tri_uvs", "triangles", "tangent_rows", "tri_tangents", "tri_colors", "motion_rows")


def _buffer_arrays(cs: CompiledScene, uv_records: np.ndarray | None, normals: bool = True) -> dict[str, tuple[np.ndarray | None, type]]:
    """Every buffer's array and element type but the triangles' (`_vertex_rows`), by SCENE_DATA_PARAMS name
    (``uv_records`` None: the (u, v) records' array is not made; ``normals`` False: nor the geometric
    normals', not waited for here: `CompiledScene.tri_ng`)."""
    spheres = cs.spheres if len(cs.spheres) else np.zeros((0, 4), np.float32)
    return {
        "tri_normals": (cs.tri_normals_and_tangents, np.float32),
        "tri_info": (cs.tri_info, np.int32),
        "spheres": (spheres, np.float32),
        "sphere_info": (cs.sphere_info, np.int32),
        "materials": (np.concatenate([cs.materials, cs.material_maps, cs.coat_tables]), np.float32),
        "emissions": (cs.emissions, np.float32),
        "lights": (cs.light_buffer, np.float32),
        "light_table": (cs.light_table, np.float32),
        "tri_ng": (cs.tri_ng if normals else None, np.float32),
        "tables": (cs.lane_tables, np.float32),
        "tri_uvs": (uv_records, np.float32),
        "texels": (cs.textures.texels, np.float32),
        "tex_info": (cs.textures.info, np.float32),
        "tex_levels": (cs.textures.levels, np.float32),
        "envmap": (cs.envmap, np.float32),
    }


def _vertex_rows(triangles: np.ndarray) -> np.ndarray:
    """The (n, 3, 4) float32 vertex rows of the device's triangles (w unused)."""
    tri_verts = aligned_zeros((len(triangles), 3, 4), np.float32)

    def copy(rows: slice) -> None:
        for k in range(3):  # axis by axis: one long strided copy each, ~1.5x faster than rows of 3 floats
            tri_verts[rows, :, k] = triangles[rows, :, k]

    # in two halves at once (worker/row_halves.py): made once the BVH is ready, when the other core is idle
    in_halves(len(triangles), copy)
    return tri_verts


def _same_bytes(held: np.ndarray, array: np.ndarray, dtype) -> bool:
    """Whether a buffer holding ``held`` (`read_only_buffer`'s array) holds what one made over ``array`` would:
    the same shape and bits (not the same values: 0.0 and -0.0 differ, and so do two NaNs' payloads)."""
    new = np.asarray(array, dtype)
    if new.size == 0:
        new = np.zeros(4, new.dtype)  # (read_only_buffer's stand-in for an empty array)
    if new.shape != held.shape or new.dtype != held.dtype:
        return False
    bits = np.dtype(f"u{new.dtype.itemsize}")
    return bool(np.array_equal(held.view(bits), new.view(bits)))


def same_contents(a, b) -> bool:
    """Exact equality of two compiled scenes' parts: arrays by shape, type and bits, dataclasses (the geometry's
    records: worker/bvh) field by field, anything else by ``==``."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)) or a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.dtype.kind in "fiub" and a.dtype.itemsize in (1, 2, 4, 8):
            bits = np.dtype(f"u{a.dtype.itemsize}")
            return bool(np.array_equal(a.view(bits), b.view(bits)))
        return bool(np.array_equal(a, b))
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(same_contents(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return bool(a == b)


# What the geometry core's buffers (BVH, primitives: worker.geometry) are made from: a frame whose compiled scene has
# them all the same (`same_contents`) renders over the previous frame's (SceneRenderer.with_scene_buffers).
GEOMETRY_PARTS = ("triangles", "spheres", "parallelograms", "alpha_masks", "ellipsoids", "moving_spheres", "moving_triangles", "disks")


class GeometryChanged(ValueError):
    """A frame's compiled geometry differs from the resident one's (it needs its own BVH)."""


def changed_geometry(previous: CompiledScene, cs: CompiledScene) -> list[str]:
    """The `GEOMETRY_PARTS` that differ between the two compiled scenes."""
    return [part for part in GEOMETRY_PARTS if not same_contents(getattr(previous, part), getattr(cs, part))]
