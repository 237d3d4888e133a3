"""The argument lists that kernels share, bound by name on the host.

Each `Params` emits ``#define {NAME}`` (the parameter declarations a kernel
puts in its signature) and ``#define {NAME}_ARGS`` (the same names, to pass
them on); the host builds its argument list with `Params.bind`, which takes
the values by name and fails naming any that is missing or unknown.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    name: str
    decl: str  # OpenCL type and qualifiers, e.g. "__global const float4* restrict"

    @property
    def is_buffer(self) -> bool:
        return "*" in self.decl


@dataclass(frozen=True)
class Params:
    macro: str
    prefix: str  # of the kernel-side parameter names
    params: tuple[Param, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def bind(self, values: dict) -> list:
        """The values in parameter order."""
        missing = [n for n in self.names if n not in values]
        extra = [n for n in values if n not in self.names]
        if missing or extra:
            raise KeyError(f"{self.macro}: missing {missing}, unknown {extra}")
        return [values[n] for n in self.names]

    def opencl(self) -> str:
        decls = ", ".join(f"{p.decl} {self.prefix}{p.name}" for p in self.params)
        names = ", ".join(f"{self.prefix}{p.name}" for p in self.params)
        return f"#define {self.macro} {decls}\n#define {self.macro}_ARGS {names}"


def _buffers(decl: str, *names: str) -> tuple[Param, ...]:
    return tuple(Param(n, f"__global const {decl}* restrict") for n in names)


GEOMETRY_PARAMS = Params(
    "GEOMETRY_PARAMS",
    "geom_",
    # masks: the alpha masks (kernels/layout/alpha_masks.py), read only by programs built with -DGEOM_ALPHA_MASKS
    (*_buffers("float", "nodes", "prims", "masks"), Param("root", "int"), Param("n_triangles", "int"), Param("n_spheres", "int")),
)

SCENE_DATA_PARAMS = Params(
    "SCENE_DATA_PARAMS",
    "sd_",
    (
        *_buffers("float4", "tri_verts", "tri_normals"),
        *_buffers("int4", "tri_info"),
        *_buffers("float4", "spheres"),
        *_buffers("int4", "sphere_info"),
        *_buffers("float4", "materials", "emissions", "lights"),
        *_buffers("float2", "light_table"),
        *_buffers("float4", "tri_ng"),
        *_buffers("float", "tables", "tri_uvs"),
        *_buffers("float4", "texels", "tex_info", "tex_levels"),
        *_buffers("float", "envmap"),
        Param("n_lights", "int"),
        Param("env_light", "int"),
        Param("n_materials", "int"),
    ),
)

CAMERA_PARAMS = Params(
    "CAMERA_PARAMS",
    "",
    (
        *(Param(f"cam_{v}", "float4") for v in ("origin", "right", "up", "forward")),
        Param("film_w", "int"),
        Param("film_h", "int"),
        Param("cam_type", "int"),  # a CAMERA_* code (kernels/layout/cameras.py)
        Param("cam_lens", "float4"),  # (thin lens: aperture radius, thin lens: focus distance, near clip, 0)
        # (shift_x, shift_y, 0, 0): the film's shift (service/scene/camera.py Camera.shift) in screen units, twice
        # the scene's (kernels/camera/pinhole.cl; a moving camera's: cam_keys' 4th row of each key)
        Param("cam_shift", "float4"),
        # a camera that moves while the shutter is open (kernels/camera/camera_motion.cl): cam_moving is its
        # number of keys K >= 2 over the shutter (0: it holds still, and cam_keys is unused); cam_keys has 4
        # rows per key, at the times i / (K - 1) of the shutter: the eye (w: the vertical half-angle in
        # radians, or an orthographic film's half height), the target (w: aperture radius), the up hint
        # (w: focus distance) and the film's shift (xy, screen units)
        Param("cam_moving", "int"),
        Param("cam_keys", "__global const float4* restrict"),
    ),
)

# the per-launch integers of a tile's sample pass (worker/device.py: KernelLauncher's varying ones)
TILE_PARAMS = Params("TILE_PARAMS", "", tuple(Param(n, "int") for n in ("tile_x0", "tile_y0", "tile_w", "tile_h", "sample0", "n_samples")))

# the per-sample outputs of an integrator's pass (worker/film.py: SampleBuffers; read by
# kernels/film/splat.cl): radiance rgb + coverage, film position in pixels, AOV 0 (depth,
# normal xyz), AOV 1 (albedo rgb, and 1; the volume integrator: the segments marched)
SAMPLE_PARAMS = Params(
    "SAMPLE_PARAMS",
    "out_",
    (
        Param("radiance", "__global float4* restrict"),
        Param("film", "__global float2* restrict"),
        Param("aov0", "__global float4* restrict"),
        Param("aov1", "__global float4* restrict"),
    ),
)

# the path tracer's settings (kernels/integrators/path.cl: path_trace; worker/integrators/path.py)
PATH_SETTINGS_PARAMS = Params(
    "PATH_SETTINGS_PARAMS",
    "",
    (
        Param("seed", "uint"),
        Param("sampler_kind", "uint"),
        Param("max_depth", "int"),
        Param("rr_depth", "int"),
        Param("rounds", "int"),
        Param("packet_mode", "int"),
        Param("hide_emitters", "int"),  # 1: camera rays see no emitter (the scene's integrator.hide_emitters)
    ),
)

FAMILY = (GEOMETRY_PARAMS, SCENE_DATA_PARAMS, CAMERA_PARAMS, TILE_PARAMS, SAMPLE_PARAMS, PATH_SETTINGS_PARAMS)


def opencl() -> str:
    """All the argument-list macros, and CAMERA_TILE_PARAMS: the camera's, then the tile's."""
    return "\n".join([p.opencl() for p in FAMILY] + ["#define CAMERA_TILE_PARAMS CAMERA_PARAMS, TILE_PARAMS"])
