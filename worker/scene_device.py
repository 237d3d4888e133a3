"""A compiled scene made resident on the device: its buffers, uploaded once per job.

`SceneBuffers.kernel_args` is the SCENE_DATA_PARAMS argument list of
kernels/integrators/scene_data.cl, in order; the geometry core's own buffers
(BVH, primitives) come from worker.geometry.
"""

from __future__ import annotations

import numpy as np

from .device import Device
from .scene_compile import CompiledScene


def _buffer(device: Device, array: np.ndarray, dtype) -> object:
    import pyopencl as cl

    data = np.ascontiguousarray(array, dtype=dtype)
    if data.nbytes == 0:
        data = np.zeros(4, dtype=dtype)  # OpenCL forbids empty buffers; kernels never read it
    return cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=data)


class SceneBuffers:
    def __init__(self, device: Device, cs: CompiledScene):
        self.tri_verts = np.zeros((len(cs.triangles), 3, 4), np.float32)
        self.tri_verts[..., :3] = cs.triangles
        spheres = cs.spheres if len(cs.spheres) else np.zeros((0, 4), np.float32)
        self.buffers = [
            _buffer(device, self.tri_verts, np.float32),
            _buffer(device, cs.tri_normals, np.float32),
            _buffer(device, cs.tri_info, np.int32),
            _buffer(device, spheres, np.float32),
            _buffer(device, cs.sphere_info, np.int32),
            _buffer(device, cs.materials, np.float32),
            _buffer(device, cs.emissions, np.float32),
            _buffer(device, cs.lights, np.float32),
            _buffer(device, cs.light_table, np.float32),
            _buffer(device, cs.tri_ng, np.float32),
            _buffer(device, cs.lane_tables, np.float32),
            _buffer(device, cs.tri_uv_records, np.float32),
            _buffer(device, cs.textures.texels, np.float32),
            _buffer(device, cs.textures.info, np.float32),
            _buffer(device, cs.textures.levels, np.float32),
        ]
        self.kernel_args = self.buffers + [np.int32(cs.n_lights), np.int32(cs.env_light), np.int32(len(cs.materials))]
        self.nbytes = sum(b.size for b in self.buffers)
