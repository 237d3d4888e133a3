"""A compiled scene made resident on the device: its buffers, uploaded once per job.

The buffers are made over the arrays themselves (worker/zero_copy.py: no second
copy on a CPU device); `SceneBuffers.kernel_args` is the SCENE_DATA_PARAMS argument list
(kernels/layout/kernel_args.py), bound by name; the geometry core's own
buffers (BVH, primitives) come from worker.geometry.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kernels.layout import scene_records
from kernels.layout.kernel_args import SCENE_DATA_PARAMS

from .device import Device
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
    copy), made after it never does."""

    def __init__(self, device: Device, cs: CompiledScene, before_triangles: Callable[[SceneBuffers], object] | None = None):
        uv_records = cs.tri_uv_records
        # the compiled scene's (u, v)s and triangles as views of these arrays (SceneRenderer
        # swaps them in: one copy of each per-triangle array in memory)
        self.uvs_view = uv_records[:, _UV : _UV + 6].reshape(-1, 3, 2)
        spheres = cs.spheres if len(cs.spheres) else np.zeros((0, 4), np.float32)
        buffers = {
            "tri_normals": (cs.tri_normals_and_tangents, np.float32),
            "tri_info": (cs.tri_info, np.int32),
            "spheres": (spheres, np.float32),
            "sphere_info": (cs.sphere_info, np.int32),
            "materials": (np.concatenate([cs.materials, cs.material_maps, cs.coat_tables]), np.float32),
            "emissions": (cs.emissions, np.float32),
            "lights": (cs.light_buffer, np.float32),
            "light_table": (cs.light_table, np.float32),
            "tri_ng": (cs.tri_ng, np.float32),
            "tables": (cs.lane_tables, np.float32),
            "tri_uvs": (uv_records, np.float32),
            "texels": (cs.textures.texels, np.float32),
            "tex_info": (cs.textures.info, np.float32),
            "tex_levels": (cs.textures.levels, np.float32),
            "envmap": (cs.envmap, np.float32),
        }
        # one at a time, each array dropped once its buffer holds it (tri_uv_records is made here)
        values: dict = {"tri_verts": None}  # (made last, listed first as before)
        for name in list(buffers):
            array, dtype = buffers.pop(name)
            values[name] = _buffer(device, array, dtype)
            del array
        if before_triangles is not None:
            before_triangles(self)
        tri_verts = aligned_zeros((len(cs.triangles), 3, 4), np.float32)
        for k in range(3):  # axis by axis: one long strided copy each, ~1.5x faster than rows of 3 floats
            tri_verts[..., k] = cs.triangles[..., k]
        self.triangles_view = tri_verts[..., :3]
        values["tri_verts"] = _buffer(device, tri_verts, np.float32)
        self.buffers = list(values.values())
        values.update(n_lights=np.int32(cs.n_lights), env_light=np.int32(cs.env_light), n_materials=np.int32(len(cs.materials)))
        self.kernel_args = SceneArgs(SCENE_DATA_PARAMS.bind(values))
        self.kernel_args.build_options = scene_options(cs)
        self.nbytes = sum(b.size for b in self.buffers)
