"""Scene → flat arrays for the device (the layouts of kernels/scene/scene_data.cl).

Everything becomes world space here, once per job: meshes are loaded and
transformed (points by M, normals by the inverse transpose of M, winding
swapped when M mirrors), rectangles / quads / boxes become triangle pairs
(listed in `parallelograms` where a pair is a parallelogram the intersector can
take as one primitive: worker/geometry.py),
spheres get world centres and radii, materials become four float4 each, and
every emitting triangle or sphere, every point, spot and directional light and
the environment becomes a light whose selection probability is half in proportion
to its power, half even over the emitters (`selection_weights`; kernels/layout/lights.py: LIGHT). An environment image becomes
the ENVMAP buffer (`envmap_buffer`: its radiance times scale, rotation and
worker/envmap_distribution.py's sampling arrays); the camera, CAMERA_PARAMS
(`camera_vectors`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from kernels.layout import cameras, lanes, lights, materials, scene_records
from service.scene import Scene
from service.scene.materials import (
    BlinnPhong,
    Conductor,
    Dielectric,
    Diffuse,
    GltfPbr,
    Mirror,
    Phong,
    Plastic,
    RoughConductor,
    RoughDielectric,
    RoughPlastic,
    ThinDielectric,
    TwoSided,
)
from service.scene.shapes import Box, Disk, Mesh, Quad, Rectangle, Sphere, Terrain
from service.scene.terrainfile import load_points
from service.scene.timeline import shutter_mean_radiance
from service.scene.transforms import transform_normals, transform_points

from .alpha_masks import alpha_mask_buffer
from .assets import AssetSource
from .bvh.disks import Disks
from .bvh.ellipsoids import Ellipsoids, MovingSpheres
from .bvh.moving_triangles import MovingTriangles
from .fresnel_diffuse import diffuse_fresnel_reflectance
from .geometry import find_parallelograms
from .light_keys import mean_power
from .light_motion import light_motion, point_light_steps
from .motion_blur import Ends, camera_motion, motion_table, moving_disks, moving_spheres, moving_triangles, shutter_steps
from .rough_coat_transmittance import RES as ROUGH_COAT_RES
from .rough_coat_transmittance import RoughCoat, rough_plastic_coat
from .row_halves import in_halves
from .surface_maps import link_maps, maps_record, needs_tangents, surface_of
from .tangents import transform_tangents, vertex_tangents
from .tessellation import needs_tessellation, tessellate_shape
from .tessellation.terrain import tessellate_terrain
from .texture_atlas import TextureAtlas
from .zero_copy import aligned_empty, aligned_zeros, is_aligned

try:  # the geometric normals in C (setup.py builds it; `triangle_normals` falls back to numpy)
    from . import _triangle_normals  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - a source tree without the built extension
    _triangle_normals = None

try:  # the alias table's loop in C (worker/bvh/_refit.c); the same loop in Python without it
    from .bvh._refit import alias_fill as _compiled_alias_fill
except ImportError:  # (not built, or an extension built before it had alias_fill)
    _compiled_alias_fill = None  # type: ignore[assignment]

# The device codes and records (kernels/layout/): the contract names types, the worker codes them.
LIGHT_TRIANGLE, LIGHT_SPHERE, LIGHT_POINT, LIGHT_ENVIRONMENT, LIGHT_SPOT, LIGHT_DIRECTIONAL, LIGHT_DISK = (
    lights.TYPES[f"LIGHT_{t}"] for t in ("TRIANGLE", "SPHERE", "POINT", "ENVIRONMENT", "SPOT", "DIRECTIONAL", "DISK")
)
CAMERA_CODES = cameras.TYPES.values
PRIM_FLAG_EMIT_TWO_SIDED, PRIM_FLAG_FLIPPED, PRIM_FLAG_TEXTURED, PRIM_FLAG_BACK_MATERIAL = (
    scene_records.PRIM_FLAGS[f"PRIM_FLAG_{f}"] for f in ("EMIT_TWO_SIDED", "FLIPPED", "TEXTURED", "BACK_MATERIAL")
)
PRIM_FLAG_ELLIPSOID = scene_records.PRIM_FLAGS["PRIM_FLAG_ELLIPSOID"]
PRIM_FLAG_VERTEX_COLOR = scene_records.PRIM_FLAGS["PRIM_FLAG_VERTEX_COLOR"]
PRIM_FLAG_DISK = scene_records.PRIM_FLAGS["PRIM_FLAG_DISK"]
PRIM_FLAG_MOVING = scene_records.PRIM_FLAGS["PRIM_FLAG_MOVING"]
MAT_FLAG_TWO_SIDED = materials.FLAGS["MAT_FLAG_TWO_SIDED"]
MAT_FLAG_F82 = materials.FLAGS["MAT_FLAG_F82"]
MAT_FLAG_NONLINEAR = materials.FLAGS["MAT_FLAG_NONLINEAR"]
MAT_FLAG_BECKMANN = materials.FLAGS["MAT_FLAG_BECKMANN"]
MATERIAL_CODES = materials.MATERIAL_CODES
MATERIAL_DTYPE = np.dtype(materials.MATERIAL.numpy_dtype())
LIGHT_DTYPE = np.dtype(lights.LIGHT.numpy_dtype())
LIGHT_FLOAT4S = lights.LIGHT.size // 16
ENVMAP_DTYPE = np.dtype(lights.ENVMAP.numpy_dtype())
_UV, _UV_PER_WORLD = scene_records.TRI_UV.word("uv"), scene_records.TRI_UV.word("uv_per_world")
_TANGENTS = scene_records.TRI_UV.word("tangents")
_COLORS = scene_records.TRI_UV.word("colors")
_MOTION = scene_records.TRI_UV.word("motion")
# Per-triangle float64 work in chunks of this many triangles (triangle_normals, the uv records):
# a million-triangle scene's temporaries stay a few MB instead of ~150 MB at once.
CHUNK_TRIANGLES = 1 << 15

_BOX_QUADS = np.array(
    [
        [(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)],  # -x
        [(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)],  # +x
        [(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)],  # -y
        [(0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)],  # +y
        [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)],  # -z
        [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)],  # +z
    ],
    dtype=np.float64,
)  # each face counter-clockwise seen from outside
_RECT = np.array([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], dtype=np.float64)
_QUAD_TRIS = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
_QUAD_UVS = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], dtype=np.float64)[_QUAD_TRIS]  # (u, v) of the corners in order


@dataclass
class CompiledScene:
    triangles: np.ndarray  # (n, 3, 3) float32 world-space vertices
    tri_normals: np.ndarray  # (n, 3, 4) float32, w = 1 where shading normals exist
    tri_info: np.ndarray  # (n, 4) int32: material, light, emission, flags
    spheres: np.ndarray  # (m, 4) float32: centre, radius
    sphere_info: np.ndarray  # (m, 4) int32
    materials: np.ndarray  # (k, 4, 4) float32
    emissions: np.ndarray  # (e, 4) float32
    lights: np.ndarray  # (l, LIGHT_FLOAT4S, 4) float32
    light_cdf: np.ndarray  # (l,) float32: inclusive cumulative selection probability
    light_table: np.ndarray  # (l, 2) float32: alias table (keep probability, alias index as int bits)
    # (n, 4) float32: unit geometric normal, w = 1 where shading normals exist (`tri_ng`), or the future of it
    tri_ng_made: np.ndarray | Future[np.ndarray]
    tri_uvs: np.ndarray  # (n, 3, 2) float32: texture coordinates of the vertices
    textures: TextureAtlas  # texels, tex_info, tex_levels (kernels/textures/texture_lookup.cl)
    lane_tables: np.ndarray  # (LANE_TABLE_ROWS, LANE_TABLE_W) float32: lights and materials by field
    env_light: int  # index in lights, or -1
    envmap: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # the environment image buffer (lights.ENVMAP)
    camera: dict = field(default_factory=dict)
    shape_of_triangle: np.ndarray | None = None  # (n,) int32: which scene shape made each triangle
    # (k, 2) int32: triangle pairs (a, b) of rectangles, quads and box faces that are
    # parallelograms (a = (p0, p1, p2), b = (p0, p2, p3)): GeometryBuffers.build's input
    parallelograms: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    # surface maps (worker/surface_maps.py): the maps records after the materials in the
    # materials buffer; the triangles' vertex tangents (n, 3, 4) where a material needs them,
    # -1 in tangent_rows for the others; the geometry core's alpha masks (worker/alpha_masks.py)
    material_maps: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4), np.float32))
    # the rough plastics' coat tables (worker/rough_coat_transmittance.py), ROUGH_COAT_RES floats each, after
    # the maps records in the materials buffer (kernels/layout/materials.py: rough_plastic's p1)
    coat_tables: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4), np.float32))
    tri_tangents: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 4), np.float32))
    tangent_rows: np.ndarray | None = None
    # (n, 3, 4) float32: the vertices' colours of every triangle (zeros where a mesh has none), or (0, 3, 4)
    tri_colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 4), np.float32))
    alpha_masks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    # motion blur (worker/motion_blur.py: motion_table): the moving triangle shapes' motion rows (r, 3, 4), after the
    # colours' in tri_normals, and each triangle's first row among them (-1: still), or None when none moves
    tri_motion: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 4), np.float32))
    motion_rows: np.ndarray | None = None
    # (r, 4) float32: the light motion table of the emitters that move over the shutter (worker/light_motion.py),
    # after the records in the lights buffer (`light_buffer`)
    light_motion: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))

    @property
    def has_motion(self) -> bool:
        """Whether a triangle or an emitter moves while the shutter is open: programs need -DSCENE_MOTION (its
        normals at the ray's time: kernels/scene/scene_data.cl surface_at_time; a moving light sampled at the
        sample's time: kernels/lights/light.cl)."""
        return self.motion_rows is not None or bool(len(self.light_motion))

    @property
    def light_buffer(self) -> np.ndarray:
        """The lights buffer (float4 rows): the records, then the light motion table."""
        if not len(self.light_motion):
            return self.lights
        return np.concatenate([self.lights.reshape(-1, 4), self.light_motion]).astype(np.float32)

    @property
    def has_surface_maps(self) -> bool:
        """Whether a material has maps or an emitter a texture: programs need -DSCENE_MAPS."""
        return bool(len(self.material_maps)) or bool(len(self.emissions) and np.any(self.emissions[:, 3] > 0))

    @property
    def has_beckmann(self) -> bool:
        """Whether a material uses the Beckmann distribution: programs for the others are built with
        -DMICROFACET_GGX_ONLY (kernels/bsdfs/microfacet.cl), the GGX code they had before it."""
        flags = self.materials[:, 0, 1].astype(np.int64) if len(self.materials) else np.zeros(0, np.int64)
        return bool(np.any(flags & MAT_FLAG_BECKMANN))

    @property
    def tri_normals_and_tangents(self) -> np.ndarray:
        """tri_normals, then the vertex tangents' rows (TRI_UV.tangents indexes them), then the
        vertex colours' (TRI_UV.colors), then the moving shapes' motion rows (TRI_UV.motion)."""
        if not len(self.tri_tangents) and not len(self.tri_colors) and not len(self.tri_motion):
            return self.tri_normals
        return np.concatenate([self.tri_normals, self.tri_tangents, self.tri_colors, self.tri_motion]).astype(np.float32)

    # the spheres that are ellipsoids (a non-uniform transform) and their maps x = c + A u:
    # GeometryBuffers.build's `ellipsoids` (worker/bvh/ellipsoids.py)
    ellipsoids: Ellipsoids = field(default_factory=Ellipsoids.none)
    # the spheres that move while the shutter is open (worker/motion_blur.py): GeometryBuffers.build's `moving_spheres`
    moving_spheres: MovingSpheres = field(default_factory=MovingSpheres.none)
    # the triangles that move while the shutter is open, and their ends (worker/motion_blur.py): GeometryBuffers.build's
    # `moving_triangles`
    moving_triangles: MovingTriangles = field(default_factory=MovingTriangles.none)
    # the disks (worker/bvh/disks.py): their bounding squares' triangles, centres and half-axes: GeometryBuffers.build's `disks`
    disks: Disks = field(default_factory=Disks.none)

    @property
    def tri_ng(self) -> np.ndarray:
        """(n, 4) float32: each triangle's unit geometric normal, w = 1 where it has shading normals
        (`triangle_normals`). compile_scene makes them on a thread of their own and returns
        without waiting: the first use waits (SceneBuffers makes the (u, v) records first, beside them)."""
        if isinstance(self.tri_ng_made, Future):
            self.tri_ng_made = self.tri_ng_made.result()
        return self.tri_ng_made

    @tri_ng.setter
    def tri_ng(self, value: np.ndarray) -> None:  # (a renderer swaps in the device's view of them: worker/render.py)
        self.tri_ng_made = value

    @property
    def n_lights(self) -> int:
        return int(self.lights.shape[0])

    @property
    def tri_uv_records(self) -> np.ndarray:
        """(n, TRI_UV.words) float32 of kernels/scene/scene_data.cl: the vertices' (u, v), then the
        (u, v) units per world unit, sqrt(uv area / area) (0 for a degenerate triangle), then the
        rows of the tangents, colours and motion (int bits, -1: none)."""
        n = len(self.tri_uvs)
        rec = aligned_zeros((n, scene_records.TRI_UV.words), np.float32)
        rows = np.asarray(self.tangent_rows, np.int32) if self.tangent_rows is not None else np.full(n, -1, np.int32)
        colors = np.full(n, -1, np.int32)
        if len(self.tri_colors):  # their rows follow the normals' and the tangents'
            colors = (3 * (n + len(self.tri_tangents)) + 3 * np.arange(n)).astype(np.int32)
        motion = np.full(n, -1, np.int32)
        if self.motion_rows is not None:  # their rows follow the colours'
            base = 3 * (n + len(self.tri_tangents) + len(self.tri_colors))
            motion = np.where(self.motion_rows >= 0, base + self.motion_rows, -1).astype(np.int32)
        # A chunk at a time, every field of its records while they are in the cache (one pass over the
        # records, not one per field: ~1/3 of the time on 1.3M triangles), the float64 temporaries of a
        # chunk only. A chunk whose (u, v)s are all zero bits (a mesh without them) leaves its (u, v) and
        # uv_per_world words the zeros they are (its (u, v) areas are all 0: uv_per_world is 0).
        words = rec.view(np.int32)
        for at in range(0, n, CHUNK_TRIANGLES):
            chunk = slice(at, at + CHUNK_TRIANGLES)
            uv = self.tri_uvs[chunk]
            if uv.view(np.uint32).any():
                rec[chunk, _UV : _UV + 6] = uv.reshape(-1, 6)
                _uv_per_world(uv, self.triangles[chunk], rec[chunk])
            words[chunk, _TANGENTS] = rows[chunk]
            words[chunk, _COLORS] = colors[chunk]
            words[chunk, _MOTION] = motion[chunk]
        return rec


def _uv_per_world(uv: np.ndarray, triangles: np.ndarray, rec: np.ndarray) -> None:
    """TRI_UV.uv_per_world of these triangles into their records: sqrt(uv area / world area)."""
    # float64 component by component (as triangle_normals); the world areas only where
    # the (u, v) area is not 0: elsewhere the ratio is 0 (a mesh without uvs: everywhere)
    du1u, du1v = uv[:, 1, 0].astype(np.float64) - uv[:, 0, 0], uv[:, 1, 1].astype(np.float64) - uv[:, 0, 1]
    du2u, du2v = uv[:, 2, 0].astype(np.float64) - uv[:, 0, 0], uv[:, 2, 1].astype(np.float64) - uv[:, 0, 1]
    uv_area = 0.5 * np.abs(du1u * du2v - du1v * du2u)
    some = np.flatnonzero(uv_area > 0)
    if len(some):
        p = triangles[some].astype(np.float64)
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            rec[some, _UV_PER_WORLD] = np.where(area > 0, np.sqrt(uv_area[some] / area), 0.0)


def _rgb_or_texture(value) -> tuple:
    """An RGB field's record value: a texture's is the texture's business (p1 holds its index)."""
    return value if isinstance(value, tuple) else (0.0, 0.0, 0.0)


def material_record(m, coat: RoughCoat | None = None) -> np.ndarray:
    """The (4, 4) float32 record of kernels/layout/materials.py: MATERIAL. coat: a rough_plastic's
    rough coat (worker/rough_coat_transmittance.py), whose internal reflectance the record takes;
    link_coat_tables points its coat field at the coat's table. None: the smooth coat's (the kernel's 1 - F)."""
    if isinstance(m, TwoSided):  # the wrapped material's record, shaded from both sides
        rec = material_record(m.bsdf, coat)
        rec[0, 1] = float(int(rec[0, 1]) | MAT_FLAG_TWO_SIDED)
        return rec
    rec = np.zeros((), MATERIAL_DTYPE)
    rec["type"] = MATERIAL_CODES[m.type]
    if isinstance(m, (RoughConductor, RoughDielectric, RoughPlastic, GltfPbr, ThinDielectric)):
        _microfacet_record(m, rec, coat)
    elif isinstance(m, Plastic):
        _plastic_record(m, rec)
    elif isinstance(m, Diffuse):
        rec["flags"] = MAT_FLAG_TWO_SIDED if m.two_sided else 0
        rec["c0"] = _rgb_or_texture(m.reflectance)
    elif isinstance(m, BlinnPhong):
        rec["flags"] = MAT_FLAG_TWO_SIDED if m.two_sided else 0
        rec["p0"] = m.exponent
        rec["c0"] = _rgb_or_texture(m.kd)
        rec["c1"] = m.ks
    elif isinstance(m, Phong):
        rec["flags"] = MAT_FLAG_TWO_SIDED if m.two_sided else 0
        rec["p0"] = m.exponent
        rec["c0"], rec["c1"], rec["c2"] = m.kd, m.ks, m.ambient
    elif isinstance(m, Mirror):
        rec["flags"] = MAT_FLAG_TWO_SIDED if m.two_sided else 0
        rec["c0"] = m.reflectance
    elif isinstance(m, Conductor):
        rec["flags"] = MAT_FLAG_TWO_SIDED if m.two_sided else 0
        rec["c0"] = m.eta
        rec["c1"] = m.k
        rec["c2"] = m.tint
    elif isinstance(m, Dielectric):
        rec["flags"] = MAT_FLAG_TWO_SIDED
        rec["p0"] = m.ior
        rec["c0"] = m.tint
    else:  # pragma: no cover - the contract admits no other type
        raise ValueError(f"unknown material type {m.type}")
    return rec.reshape(1).view(np.float32).reshape(4, 4).copy()


def _microfacet_record(m, rec: np.ndarray, coat: RoughCoat | None = None) -> None:
    """The microfacet-era types' fields (kernels/layout/materials.py's table); one-sided but the dielectrics."""
    if isinstance(m, RoughConductor):
        rec["p0"], rec["p1"] = m.alphas()
        if m.base_color is not None:
            rec["flags"] = MAT_FLAG_F82
            rec["c0"], rec["c1"] = m.base_color, m.f82_tint
        else:
            rec["c0"], rec["c1"] = m.index()
        rec["c2"] = m.specular_reflectance
    elif isinstance(m, RoughDielectric):
        rec["flags"] = MAT_FLAG_TWO_SIDED
        rec["p0"] = m.eta()
        rec["c0"], rec["c1"] = m.specular_reflectance, m.specular_transmittance
        rec["c2"] = (*m.alphas(), 0.0)
    elif isinstance(m, ThinDielectric):
        rec["flags"] = MAT_FLAG_TWO_SIDED
        rec["p0"] = m.eta()
        rec["c0"], rec["c1"] = m.specular_reflectance, m.specular_transmittance
    elif isinstance(m, RoughPlastic):
        eta = m.eta()
        # the coat seen from inside: the rough coat's internal reflectance (Mitsuba's roughplastic's
        # m_internal_reflectance), or the smooth coat's diffuse Fresnel reflectance (its plastic's m_fdr_int)
        fdr = coat.internal_reflectance if coat is not None else diffuse_fresnel_reflectance(1.0 / eta)
        rho = np.asarray(_rgb_or_texture(m.diffuse_reflectance), np.float64)
        if not m.nonlinear:
            # the device sums rho / (1 - F_dr rho); Mitsuba's linear mode is rho / (1 - F_dr): the albedo
            # rho' with rho' / (1 - F_dr rho') = rho / (1 - F_dr) is rho / (1 - F_dr + F_dr rho)
            # (a texture's texels: kernels/scene/scene_data.cl, plastic_texel_albedo, by the flag)
            rho = rho / (1.0 - fdr + fdr * rho)
        rec["flags"] = MAT_FLAG_NONLINEAR if m.nonlinear else 0
        rec["p0"] = eta
        rec["c0"], rec["c1"] = tuple(rho), m.specular_reflectance
        rec["c2"] = (*m.alphas(), fdr)
    else:
        rec["p0"], rec["p1"] = m.metallic, m.roughness
        rec["c0"] = m.base_color
    if isinstance(m, (RoughConductor, RoughDielectric, RoughPlastic)) and m.distribution == "beckmann":
        rec["flags"] = int(rec["flags"]) | MAT_FLAG_BECKMANN


def plastic_specular_weight(specular_reflectance, rho_mean: float) -> float:
    """Mitsuba's specular_sampling_weight of a plastic: mean(ks) / (mean(rho) + mean(ks)), channel means
    (a texture's: the mean of its texels); 0 where both are 0 (kernels/bsdfs/plastic.cl)."""
    s = float(np.mean(specular_reflectance))
    return s / (rho_mean + s) if rho_mean + s > 0.0 else 0.0


def _plastic_record(m: Plastic, rec: np.ndarray) -> None:
    """The smooth plastic's fields (kernels/layout/materials.py); one-sided. A textured
    diffuse_reflectance's sampling weight is set once its texels are known (compile_scene)."""
    eta = m.eta()
    rho = _rgb_or_texture(m.diffuse_reflectance)
    rec["flags"] = MAT_FLAG_NONLINEAR if m.nonlinear else 0
    rec["p0"] = eta
    rec["c0"], rec["c1"] = rho, m.specular_reflectance
    rec["c2"] = (plastic_specular_weight(m.specular_reflectance, float(np.mean(rho))), diffuse_fresnel_reflectance(1.0 / eta), 0.0)


def _coat_index(coats: list[RoughCoat], coat: RoughCoat) -> int:
    """coat's number among coats, added if new (rough_coat caches, so equal coats are one object)."""
    for i, c in enumerate(coats):
        if c is coat:
            return i
    coats.append(coat)
    return len(coats) - 1


def link_coat_tables(records: list[np.ndarray], coat_of: list[int], first_record: int) -> None:
    """Point each rough plastic's record (coat_of[i] >= 0: its coat table's number) at its table:
    coat = the table's float index in the materials buffer, whose tables start at record first_record."""
    per_record = ROUGH_COAT_RES // 16  # a table fills whole 16-float records
    for i, k in enumerate(coat_of):
        if k >= 0:
            records[i][3, 3] = float(16 * (first_record + per_record * k))  # MATERIAL's coat


# Lane tables (kernels/layout/lanes.py): the lights and materials of scenes with at
# most LANE_TABLE_W of them, one row per field and one column per light or material.
LANE_TABLE_W = lanes.LANE_TABLE_W
LT_LIGHT_TYPE, LT_LIGHT_INDEX, LT_LIGHT_FLAGS, LT_LIGHT_PMF = (lanes.ROWS[f"LT_LIGHT_{f}"] for f in ("TYPE", "INDEX", "FLAGS", "PMF"))
LT_LIGHT_LE, LT_LIGHT_AREA, LT_LIGHT_P = lanes.ROWS["LT_LIGHT_LE"], lanes.ROWS["LT_LIGHT_AREA"], lanes.ROWS["LT_LIGHT_P"]
LT_LIGHT_E1, LT_LIGHT_E2, LT_LIGHT_N = lanes.ROWS["LT_LIGHT_E1"], lanes.ROWS["LT_LIGHT_E2"], lanes.ROWS["LT_LIGHT_N"]
LT_ALIAS_KEEP, LT_ALIAS_INDEX, LT_MAT = lanes.ROWS["LT_ALIAS_KEEP"], lanes.ROWS["LT_ALIAS_INDEX"], lanes.ROWS["LT_MAT"]
LANE_TABLE_ROWS = lanes.ROWS["LANE_TABLE_ROWS"]


def lane_tables(
    triangles: np.ndarray, spheres: np.ndarray, lights: np.ndarray, light_table: np.ndarray, materials: np.ndarray
) -> np.ndarray:
    t = np.zeros((LANE_TABLE_ROWS, LANE_TABLE_W), np.float32)
    n = min(len(lights), LANE_TABLE_W)
    if n:
        rec = np.ascontiguousarray(lights[:n], np.float32).reshape(n, -1).view(LIGHT_DTYPE)[:, 0]
        for row, name in ((LT_LIGHT_TYPE, "type"), (LT_LIGHT_INDEX, "index"), (LT_LIGHT_FLAGS, "flags"), (LT_LIGHT_PMF, "pmf")):
            t[row, :n] = rec[name]
        t[LT_LIGHT_LE : LT_LIGHT_LE + 3, :n] = rec["le"].T
        t[LT_LIGHT_AREA, :n] = rec["area"]
        t[LT_LIGHT_P : LT_LIGHT_P + 3, :n] = rec["position"].T
        tri = np.isin(rec["type"], (LIGHT_TRIANGLE, LIGHT_DISK))  # a disk's: its triangle A's (light.cl: light_disk_point)
        if tri.any():
            v = triangles[rec["index"][tri].astype(np.int64)].astype(np.float64)
            e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
            nrm = np.cross(e1, e2)
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
            cols = np.nonzero(tri)[0]
            t[LT_LIGHT_P : LT_LIGHT_P + 3, cols] = v[:, 0].T
            t[LT_LIGHT_E1 : LT_LIGHT_E1 + 3, cols] = e1.T
            t[LT_LIGHT_E2 : LT_LIGHT_E2 + 3, cols] = e2.T
            t[LT_LIGHT_N : LT_LIGHT_N + 3, cols] = nrm.T
        sph = rec["type"] == LIGHT_SPHERE
        if sph.any():
            c = spheres[rec["index"][sph].astype(np.int64)]
            cols = np.nonzero(sph)[0]
            t[LT_LIGHT_P : LT_LIGHT_P + 3, cols] = c[:, :3].T
            t[LT_LIGHT_E1, cols] = c[:, 3]
        t[LT_ALIAS_KEEP, :n] = light_table[:n, 0]
        t[LT_ALIAS_INDEX, :n] = light_table[:n, 1]
    m = min(len(materials), LANE_TABLE_W)
    mat = np.ascontiguousarray(materials[:m], np.float32).reshape(m, -1).view(MATERIAL_DTYPE)[:, 0]
    for name in ("type", "flags", "p0", "p1", "c0", "c1", "c2", "coat"):
        row = lanes.ROWS[f"LT_MAT_{name.upper()}"]
        t[row : row + (3 if name[0] == "c" else 1), :m] = mat[name].T
    return t


def triangle_normals(triangles: np.ndarray, tri_normals: np.ndarray) -> np.ndarray:
    """(n, 4) float32: each triangle's unit geometric normal (the side its winding faces), w = 1
    where it has shading normals. Degenerate triangles get (0, 0, 1). In C where the extension
    is built (worker/_triangle_normals.c: the same double arithmetic, the same bits, ~6x faster),
    else `triangle_normals_numpy`."""
    if _triangle_normals is not None:
        out = aligned_empty((len(triangles), 4), np.float32)
        _triangle_normals.fill(np.ascontiguousarray(triangles, np.float32), np.ascontiguousarray(tri_normals, np.float32), out)
        return out
    return triangle_normals_numpy(triangles, tri_normals)


def triangle_normals_numpy(triangles: np.ndarray, tri_normals: np.ndarray) -> np.ndarray:
    """`triangle_normals` in numpy (what the C extension computes, and where it is not built)."""
    out = aligned_zeros((len(triangles), 4), np.float32)
    # CHUNK_TRIANGLES at a time: the float64 temporaries (~110 bytes a triangle) stay a few MB
    for at in range(0, len(triangles), CHUNK_TRIANGLES):
        t, o = triangles[at : at + CHUNK_TRIANGLES], out[at : at + CHUNK_TRIANGLES]
        # float64 component by component: the same values as np.cross and np.linalg.norm, in a
        # third of their time on a million triangles (no (n, 3) temporaries to stride over)
        v0 = t[:, 0].astype(np.float64)
        e1, e2 = t[:, 1] - v0, t[:, 2] - v0
        x = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
        y = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
        z = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        length = np.sqrt(x * x + y * y + z * z)
        ok = length > 0
        inv = np.divide(1.0, length, out=np.zeros_like(length), where=ok)
        o[:, 0], o[:, 1], o[:, 2] = x * inv, y * inv, np.where(ok, z * inv, 1.0)
        o[:, 3] = tri_normals[at : at + CHUNK_TRIANGLES, 0, 3]
    return out


def alias_table(pmf: np.ndarray) -> np.ndarray:
    """Walker's alias table of a pmf (Vose's construction), as kernels/lights/light.cl reads it:
    row i = (probability of keeping i, alias index as int32 bits). Column i is picked with
    probability 1/n, so light j is selected with probability (keep_j + sum of (1 - keep_i)
    over the columns i whose alias is j) / n = pmf_j. An all-zero pmf gives all-zero rows
    (every light has pmf 0 and is never sampled). The loop runs in C (worker/bvh/_refit.c:
    alias_fill; 400k emitting triangles took 1.1 s in Python), step for step the Python one
    (_alias_fill_python, used without the extension), so both give the same bits."""
    n = len(pmf)
    table = np.zeros((n, 2), np.float32)
    alias = np.arange(n, dtype=np.int32)
    keep = np.ones(n, np.float64)
    total = float(np.sum(pmf)) if n else 0.0
    if n == 0 or total <= 0.0:
        table[:, 1] = alias.view(np.float32)
        return table
    scaled = np.asarray(pmf, np.float64) * (n / total)
    (_alias_fill_python if _compiled_alias_fill is None else _compiled_alias_fill)(scaled, keep, alias)
    table[:, 0] = keep
    table[:, 1] = alias.view(np.float32)
    return table


def _alias_fill_python(scaled: np.ndarray, keep: np.ndarray, alias: np.ndarray) -> None:
    """Vose's loop over ``scaled`` (pmf * n / total, consumed): sets ``keep`` and ``alias`` of the
    columns it pairs and of the leftovers (the C alias_fill does exactly these steps)."""
    n = len(scaled)
    small = [i for i in range(n) if scaled[i] < 1.0]
    large = [i for i in range(n) if scaled[i] >= 1.0]
    while small and large:
        s, g = small.pop(), large.pop()
        keep[s] = scaled[s]
        alias[s] = g
        scaled[g] = (scaled[g] + scaled[s]) - 1.0
        (small if scaled[g] < 1.0 else large).append(g)
    for i in small + large:  # rounding leftovers: keep themselves
        keep[i] = 1.0
        alias[i] = i


def luminance(rgb) -> float:
    return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]


_BOX_FACES = (4 * np.arange(len(_BOX_QUADS)))[:, None, None] + _QUAD_TRIS[None]  # (6, 2, 3) corner rows


def face_corners(rows: np.ndarray, faces: np.ndarray, aligned: bool = False) -> np.ndarray:
    """(n, 3, ...) the rows of each face's corners: ``rows[faces]``, the same values (and the same
    IndexError on an index out of range), gathered by np.take: ~3x faster than fancy indexing on
    a million triangles (0.06 instead of 0.18 s for a 1.3M mesh's float32 corners here).
    ``aligned``: into a new ALIGN-aligned array (worker/zero_copy.py), which `_joined` then takes
    as it is when it is a scene's only chunk: no copy of a mesh's triangles (~47 MB on 1.3M)."""
    if not aligned:
        return np.take(rows, faces, axis=0)
    out = aligned_empty((*faces.shape, *rows.shape[1:]), rows.dtype)
    _gather_into(out, rows, faces)
    return out


def _gather_into(out: np.ndarray, rows: np.ndarray, faces: np.ndarray) -> None:
    """``out[:] = rows[faces]`` (`face_corners`'s values and IndexError), with no temporary."""
    # np.take into ``out`` copies through a temporary unless it may wrap: the range is checked
    # here instead (fancy indexing's: -len <= i < len; a negative index counts from the end)
    if faces.size and (int(faces.max()) >= len(rows) or int(faces.min()) < -len(rows)):
        raise IndexError(f"a face's index is out of bounds for {len(rows)} rows")

    # in two halves at once (worker/row_halves.py): the other core is idle while the world transform's
    # gathers run (a copy of rows: the same bits)
    def gather(part: slice) -> None:
        np.take(rows, faces[part], axis=0, out=out[part], mode="wrap")

    in_halves(len(faces), gather)


@dataclass
class Corners:
    """A chunk for `_joined`: ``rows[faces]`` (`face_corners`), gathered straight into the joined
    array, not into an array of its own that the join copies (the triangles of a mesh among other
    shapes: 47 MB on the 1.3M statue). Until then it holds the (v, ...) rows and (n, 3) faces,
    less than the (n, 3, ...) corners would take (a mesh has about half as many vertices as triangles)."""

    rows: np.ndarray
    faces: np.ndarray

    def __len__(self) -> int:
        return len(self.faces)


def _shape_mesh(shape, assets: AssetSource, scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Object space, indexed: (v, 3) vertices, (n, 3) faces, optional (v, 3) vertex normals, and the
    (n, 3, 2) (u, v) of each triangle's corners (None: a mesh without them, all zeros). Indexed so that the world transform runs once per
    vertex, not three times per triangle (a mesh has about half as many vertices as triangles)."""
    if isinstance(shape, Terrain) and shape.points is None:  # a CSV or .npy of the points, checked as the API checks it
        from service.settings import get_settings

        limits = get_settings().limits
        assert shape.format is not None  # the contract fills it in from the file's suffix
        points = load_points(assets.source_bytes(shape.file, shape.asset), shape.format, limits.max_triangles, limits.max_coordinate)
        tv, tf, tn, tuv = tessellate_terrain(points)
        return tv, tf, tn, face_corners(tuv, tf)
    if needs_tessellation(shape):  # smooth shapes, terrains, quads and subdivision: worker/tessellation
        tv, tf, tn, tuv = tessellate_shape(shape, scene)
        return tv, tf, tn, face_corners(tuv, tf)
    if isinstance(shape, Mesh):
        n: np.ndarray | None
        uv: np.ndarray | None
        if shape.vertices is not None:
            v = np.asarray(shape.vertices, np.float64)
            f = np.asarray(shape.indices, np.int64)
            n = np.asarray(shape.normals, np.float64) if shape.normals is not None else None
            uv = np.asarray(shape.uvs, np.float64) if shape.uvs is not None else None
        else:
            assert shape.format is not None  # the contract fills it in from the file's suffix
            mesh = assets.mesh(shape.file, shape.asset, shape.format)  # (prefetched by render --in-process)
            v, f, n, uv = mesh.vertices, mesh.faces, mesh.normals, mesh.uvs
        # (None: zero rows, that `_joined` leaves the zeros of a fresh array, never written)
        return v, f, n, (face_corners(uv, f) if uv is not None else None)
    if isinstance(shape, Rectangle):
        return _RECT, _QUAD_TRIS, None, _QUAD_UVS
    if isinstance(shape, Quad):
        return np.asarray(shape.vertices, np.float64), _QUAD_TRIS, None, _QUAD_UVS
    if isinstance(shape, Box):
        lo, hi = np.asarray(shape.min), np.asarray(shape.max)
        corners = lo + _BOX_QUADS * (hi - lo)
        return corners.reshape(-1, 3), _BOX_FACES.reshape(-1, 3), None, np.tile(_QUAD_UVS, (len(_BOX_QUADS), 1, 1))
    raise TypeError(type(shape))


# A disk's bounding square as triangles A = (c - a - b, c + a - b, c + a + b), B = (c - a - b, c + a + b, c - a + b)
# (worker/bvh/disks.py), each corner's (u, v) its local (x, y); turned over (flip_normals, or a mirroring transform):
# a and b exchange roles (the square mirrored about its diagonal), which turns the winding and keeps the (x, y).
_DISK_XY = np.array([[(-1, -1), (1, -1), (1, 1)], [(-1, -1), (1, 1), (-1, 1)]], np.float64)


def _disk_square(shape: Disk) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(the two triangles (2, 3, 3) float32 world space, their corners' (u, v) (2, 3, 2) float32 = local (x, y),
    (c, a, b) of triangle A's frame)."""
    c, a, b = shape.world_axes()
    uv = _DISK_XY  # the corners' coordinates in the frame (a, b), and their local (x, y)
    if (np.linalg.det(shape.matrix()[:3, :3]) < 0) != shape.flip_normals:
        a, b, uv = b, a, _DISK_XY[..., ::-1]
    world = c + _DISK_XY[..., :1] * a + _DISK_XY[..., 1:] * b
    return world.astype(np.float32), np.ascontiguousarray(uv, np.float32), (c, a, b)


def _disks(parts: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]) -> Disks:
    if not parts:
        return Disks.none()
    first = np.asarray([p[0] for p in parts], np.int64)
    return Disks(np.stack([first, first + 1], 1), *(np.asarray([p[k] for p in parts], np.float64) for k in (1, 2, 3)))


def _file_vertex_colors(shape: Mesh, assets: AssetSource, n_vertices: int) -> np.ndarray:
    """(n, 3) linear RGB of a PLY mesh's vertices (vertex_colors: true), in the file's vertex order (the mesh's)."""
    from service.scene.plycolors import ply_vertex_colors

    return ply_vertex_colors(assets.source_bytes(shape.file, shape.asset), n_vertices)


@dataclass
class Rows:
    """A chunk for `_joined`: ``n`` rows that are all ``value`` (a shape's material and flags, its
    number), written straight into the joined array: no array of its own to copy."""

    n: int
    value: object


def _joined(chunks: list, row_shape: tuple, dtype) -> np.ndarray:
    """np.concatenate(chunks) into a new aligned array (worker/zero_copy.py: a device buffer
    can be made over it without a copy); the list is emptied as its chunks are copied. A chunk
    may be an int instead: that many rows of zeros, never written (their pages take no RAM:
    `aligned_zeros`), `Rows`: rows of one value, or `Corners`: gathered into place."""
    if len(chunks) == 1 and isinstance(chunks[0], np.ndarray):  # a scene of one shape: its array, when already as wanted
        only = chunks[0]
        if only.dtype == dtype and only.shape[1:] == row_shape and is_aligned(only):
            return chunks.pop()
    if any(isinstance(c, Corners) and (c.rows.dtype != dtype or c.rows.shape[1:] != row_shape[1:]) for c in chunks):
        raise TypeError("a Corners chunk's rows are not the joined array's type")
    rows = [c if isinstance(c, int) else c.n if isinstance(c, Rows) else len(c) for c in chunks]
    make = aligned_zeros if any(isinstance(c, int) for c in chunks) else aligned_empty
    out = make((sum(rows), *row_shape), dtype)
    at = 0
    while chunks:
        c = chunks.pop(0)
        n = c if isinstance(c, int) else c.n if isinstance(c, Rows) else len(c)
        if isinstance(c, Rows):
            out[at : at + n] = c.value
        elif isinstance(c, Corners):
            _gather_into(out[at : at + n], c.rows, c.faces)
        elif not isinstance(c, int):
            out[at : at + n] = c
        at += n
    return out


@dataclass
class GeometryInput:
    """What the BVH is built from, handed to `compile_scene`'s ``on_geometry`` as soon as it is
    known (the CompiledScene fields of the same names)."""

    triangles: np.ndarray
    spheres: np.ndarray
    parallelograms: np.ndarray
    ellipsoids: Ellipsoids
    moving_spheres: MovingSpheres
    moving_triangles: MovingTriangles
    alpha_masks: np.ndarray
    disks: Disks = field(default_factory=Disks.none)


def compile_scene(
    scene: Scene,
    assets: AssetSource | None = None,
    max_texture_texels: int | None = None,
    on_geometry: Callable[[GeometryInput], None] | None = None,
) -> CompiledScene:
    """The scene's device arrays. ``on_geometry`` hears the geometry as soon as it is in world
    space, before the shading data (normals, lights, lane tables) are made: a caller can build
    the BVH on another thread meanwhile (worker/render.py does)."""
    assets = assets or AssetSource()
    scene = shutter_mean_radiance(scene)  # keyed emitters' radiance over an open shutter: its mean there
    if max_texture_texels is None:
        from service.settings import get_settings

        max_texture_texels = get_settings().limits.max_texture_texels
    # -- materials: named ones first, then the implicit default, then inline ones --------
    records: list[np.ndarray] = []
    textured: list[bool] = []
    models: list = []  # the material of each record
    maps: list[np.ndarray] = []  # worker/surface_maps.py: the maps records
    maps_of: list[int] = []  # each record's maps record, or -1
    named: dict[str, int] = {}
    atlas = TextureAtlas()

    coats: list[RoughCoat] = []  # the rough plastics' coat tables, one per distinct coat
    coat_of: list[int] = []  # each record's coat table, or -1
    with_back: set[int] = set()  # the records followed by their back face's (PRIM_FLAG_BACK_MATERIAL)

    def add_record(m, where: str) -> int:
        """The index of material m's record (a two_sided with a back: the front's; the back's is the next)."""
        if isinstance(m, TwoSided) and m.back is not None:
            front = add_face_record(m.model_copy(update={"back": None}), where)
            add_face_record(TwoSided(bsdf=m.back), f"{where}.back")  # shaded as its front: the frame turned to the viewer
            with_back.add(front)
            return front
        return add_face_record(m, where)

    def add_face_record(m, where: str) -> int:
        inner, inner_where = (m.bsdf, f"{where}.bsdf") if isinstance(m, TwoSided) else (m, where)
        coat = rough_plastic_coat(inner) if isinstance(inner, RoughPlastic) else None
        rec = material_record(m, coat)
        coat_of.append(-1 if coat is None else _coat_index(coats, coat))
        textures = inner.textures() if hasattr(inner, "textures") else {}
        for field_name, texture in textures.items():  # at most one: reflectance, kd or diffuse_reflectance
            index = atlas.add(texture, assets, max_texture_texels, f"{inner_where}.{field_name}")
            rec[0, 3] = 1 + index
            if isinstance(inner, Plastic):  # c2.x: the sampling weight from the texture's mean (Mitsuba's)
                rec[3, 0] = plastic_specular_weight(inner.specular_reflectance, atlas.mean(index))
        mrec = maps_record(m, atlas, assets, max_texture_texels, where)
        maps_of.append(-1 if mrec is None else len(maps))
        if mrec is not None:
            maps.append(mrec)
        records.append(rec)
        models.append(m)
        textured.append(bool(textures) or mrec is not None)  # maps are looked up at the hit's (u, v)
        return len(records) - 1

    for name, m in scene.materials.items():
        named[name] = add_record(m, f"materials.{name}")

    def material_index(shape, si: int) -> int:
        m = shape.material
        if isinstance(m, str):
            if m not in named:  # only "default" can be missing (validated)
                named[m] = add_record(Diffuse(), "materials.default")
            return named[m]
        return add_record(m, f"shapes[{si}].material")

    tri_chunks: list[np.ndarray | Corners] = []
    uv_chunks: list[np.ndarray | int] = []  # an int: that many zero rows (a mesh without (u, v)s)
    info_chunks: list[np.ndarray | Rows] = []
    owner_chunks: list[np.ndarray | Rows] = []
    nrm_chunks: list[np.ndarray | int] = []
    tan_chunks: list[np.ndarray | None] = []  # per triangle shape: its vertex tangents, where its material needs them
    col_chunks: list[np.ndarray | None] = []  # per triangle shape: its vertex colours (a mesh's `colors`), or None
    pair_chunks: list[np.ndarray] = []  # candidate parallelograms: each quad's two triangles
    n_tris = 0
    spheres: list[tuple[float, ...]] = []
    sphere_info: list[tuple[int, int, int, int]] = []
    ell_index: list[int] = []
    ell_centre: list[np.ndarray] = []
    ell_matrix: list[np.ndarray] = []
    emissions: list[tuple[float, float, float]] = []
    emission_textures: list[float] = []  # per emission: texture index + 1, or 0
    disk_parts: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []  # (triangle A's id, c, a, b) per disk
    for si, shape in enumerate(scene.shapes):
        mat = material_index(shape, si)
        emission = -1
        flags = PRIM_FLAG_EMIT_TWO_SIDED if shape.emission_two_sided else 0
        flags |= PRIM_FLAG_TEXTURED if textured[mat] or (mat in with_back and textured[mat + 1]) else 0
        flags |= PRIM_FLAG_BACK_MATERIAL if mat in with_back else 0
        if shape.is_emitter() and shape.emission is not None:
            emission = len(emissions)
            emissions.append(shape.emission)
            tex = 0.0
            if shape.emission_texture is not None:  # looked up at the hit's (u, v): kernels/scene/surface_maps.cl
                tex = 1.0 + atlas.add(shape.emission_texture, assets, max_texture_texels, f"shapes[{si}].emission_texture")
                flags |= PRIM_FLAG_TEXTURED
            emission_textures.append(tex)
        if isinstance(shape, Sphere):
            c, r = shape.world_center_radius()  # an ellipsoid's bounding sphere: bounds and uv scale
            flags |= PRIM_FLAG_FLIPPED if shape.flip_normals else 0
            if shape.is_ellipsoid():
                ce, a = shape.ellipsoid_map()
                ell_index.append(len(spheres))
                ell_centre.append(ce)
                ell_matrix.append(a)
                flags |= PRIM_FLAG_ELLIPSOID
            spheres.append((*c, r))
            sphere_info.append((mat, -1, emission, flags))
            continue
        if isinstance(shape, Disk):
            world32, disk_uvs, parts = _disk_square(shape)
            disk_parts.append((n_tris, *parts))
            n_tris += 2
            tri_chunks.append(world32)
            tan_chunks.append(None)  # (the contract refuses normal maps on disks)
            nrm_chunks.append(2)  # (zero rows)
            uv_chunks.append(disk_uvs)
            col_chunks.append(None)
            info_chunks.append(np.array([(mat, -1, emission, flags | PRIM_FLAG_DISK)] * 2, np.int32))
            owner_chunks.append(np.full(2, si, np.int32))
            continue
        verts, faces, vnrms, corners_uv = _shape_mesh(shape, assets, scene)
        uvs: np.ndarray | None = corners_uv
        matrix = shape.matrix()
        given_tangents = None
        if isinstance(shape, Mesh) and shape.tangents is not None and not needs_tessellation(shape):
            vertex_tangents_in = np.asarray(shape.tangents, np.float64)  # (an inline mesh's: JSON lists)
            given_tangents = transform_tangents(matrix, face_corners(vertex_tangents_in, faces).reshape(-1, 4)).reshape(-1, 3, 4)
        colors = None
        if isinstance(shape, Mesh) and shape.colors is not None:  # the contract admits them with indices only
            colors = np.asarray(shape.colors, np.float64)[np.asarray(shape.indices, np.int64)]
        elif isinstance(shape, Mesh) and shape.vertex_colors:  # a PLY file's own (service/scene/plycolors.py)
            colors = face_corners(_file_vertex_colors(shape, assets, len(verts)), faces)
        # A mirroring transform reverses the winding; swap to keep the front side where M sends it.
        flip = (np.linalg.det(matrix[:3, :3]) < 0) != shape.flip_normals
        if flip:
            faces = faces[:, [0, 2, 1]]
            uvs = uvs[:, [0, 2, 1]] if uvs is not None else None
            if given_tangents is not None:
                given_tangents = given_tangents[:, [0, 2, 1]]
            if colors is not None:
                colors = colors[:, [0, 2, 1]]
        # Per vertex, then gathered per corner: the same values as transforming every corner
        # (each row's product is its own), a third of the arithmetic and no (n, 3, 3) float64 copy.
        world_v = transform_points(matrix, verts)
        # (gathered into the joined triangles: `_joined`)
        corners = Corners(world_v.astype(np.float32), faces)
        nrm4: np.ndarray | int = len(faces)  # without shading normals: zero rows, never written (_joined)
        normals = None
        if vnrms is not None:
            nrm4 = np.zeros((len(faces), 3, 4), np.float32)
            normals = face_corners(transform_normals(matrix, vnrms), faces)
            if shape.flip_normals:
                normals = -normals
            nrm4[..., :3] = normals
            nrm4[..., 3] = 1.0
        world = corners  # (n, 3, 3) float32 once joined
        if isinstance(shape, (Rectangle, Quad, Box)):
            # _QUAD_TRIS: (p0, p1, p2), (p0, p2, p3); swapped winding: (p0, p2, p1), (p0, p3, p2),
            # the same form with the triangles' roles exchanged
            j = n_tris + 2 * np.arange(len(world) // 2)
            pair_chunks.append(np.stack([j + 1, j] if flip else [j, j + 1], 1))
        n_tris += len(world)
        tri_chunks.append(corners)
        tangents = None
        if needs_tangents(models[mat]) or (mat in with_back and needs_tangents(models[mat + 1])):
            corner_uvs = uvs if uvs is not None else np.zeros((len(faces), 3, 2), np.float32)
            tangents = given_tangents if given_tangents is not None else vertex_tangents(face_corners(world_v, faces), normals, corner_uvs)
            if getattr(surface_of(models[mat]), "normal_bitangent", "uv") == "cross":  # B = N x T: w = +1 everywhere
                tangents = tangents.copy()
                tangents[..., 3] = 1.0
        tan_chunks.append(tangents)
        nrm_chunks.append(nrm4)
        uv_chunks.append(len(faces) if uvs is None else np.asarray(uvs, np.float32))
        col_chunks.append(colors)
        # rows of one value each, written once: into the joined array (`_joined`)
        info_chunks.append(Rows(len(world), (mat, -1, emission, flags | (PRIM_FLAG_VERTEX_COLOR if colors is not None else 0))))
        owner_chunks.append(Rows(len(world), si))
        del world, corners, world_v, nrm4, normals, uvs, verts, faces, vnrms  # the chunks hold what is kept

    # each joined array's chunks let go before the next is joined: a mesh scene's peak memory
    chunk_lengths = [len(c) for c in tri_chunks]
    triangles = _joined(tri_chunks, (3, 3), np.float32)
    tri_normals = _joined(nrm_chunks, (3, 4), np.float32)
    tri_uvs = _joined(uv_chunks, (3, 2), np.float32)
    tri_info = _joined(info_chunks, (4,), np.int32)
    owner = _joined(owner_chunks, (), np.int32)
    # The geometric normals (float64 arithmetic, ~0.07 CPU-s on 1.3M triangles) on a thread of their own:
    # numpy lets go of the GIL in its loops, so they overlap the rest of this function and what its
    # caller does before it uses them (`CompiledScene.tri_ng` waits: SceneBuffers makes the (u, v) records first).
    normals_pool = ThreadPoolExecutor(1, thread_name_prefix="clfarm-normals")
    tri_ng = normals_pool.submit(triangle_normals, triangles, tri_normals)
    normals_pool.shutdown(wait=False)
    pairs = find_parallelograms(triangles, np.concatenate(pair_chunks)) if pair_chunks else np.zeros((0, 2), np.int32)
    spheres_a = np.asarray(spheres, np.float32).reshape(-1, 4)
    sphere_info_a = np.asarray(sphere_info, np.int32).reshape(-1, 4)
    emissions_a = np.zeros((len(emissions), 4), np.float32)
    if emissions:
        emissions_a[:, :3] = emissions
        emissions_a[:, 3] = emission_textures

    ends = shutter_steps(scene, triangles, owner)  # the scene at the shutter's time steps, once: motion blur's inputs
    moving = moving_spheres(scene, ends)
    if len(moving):  # their normals come with the hit (at the ray's time), as an ellipsoid's
        sphere_info_a[moving.index, 3] |= PRIM_FLAG_ELLIPSOID
    still = ~np.isin(np.asarray(ell_index, np.int64), moving.index)  # a moving ellipsoid is one of the moving spheres
    ellipsoids = Ellipsoids(
        np.asarray(ell_index, np.int64)[still],
        np.asarray(ell_centre).reshape(-1, 3)[still],
        np.asarray(ell_matrix).reshape(-1, 3, 3)[still],
    )
    # every asset is read before the BVH starts: a bad one fails the scene without a build to wait for
    envmap = environment_image(scene, assets, max_texture_texels)
    alpha_masks = alpha_mask_buffer(models, tri_info[:, 0], tri_uvs, spheres_a, sphere_info_a[:, 0], assets)
    moving_tris = moving_triangles(scene, triangles, owner, ends)
    tri_motion, motion_rows = motion_table(scene, ends, owner)
    if motion_rows is not None:  # their normals are turned to the ray's time (kernels/scene/scene_data.cl)
        tri_info[motion_rows >= 0, 3] |= PRIM_FLAG_MOVING
    disks = moving_disks(scene, _disks(disk_parts), owner, ends)  # (a moving disk's segments: worker/bvh/disks.py)
    if on_geometry is not None:  # the BVH can start: what follows is shading data
        on_geometry(GeometryInput(triangles, spheres_a, pairs, ellipsoids, moving, moving_tris, alpha_masks, disks))
    lights, power, emitters = _lights(scene, triangles, tri_info, spheres_a, sphere_info_a, emissions_a, envmap, disks)
    # emitters that move over the shutter: their geometry at the steps, for light sampling at a sample's time
    moved = light_motion(lights, moving_tris, disks, moving, point_light_steps(scene, ends))
    mean = np.isfinite(moved.mean_area)
    if mean.any():  # picked for their power at their mean area over the steps
        frame_area = lights[mean, 1, 3].astype(np.float64)
        power[mean] = np.where(frame_area > 0, power[mean] * moved.mean_area[mean] / np.where(frame_area > 0, frame_area, 1.0), power[mean])
    if len(moved.keyed):  # and keyed point lights for their mean power over the steps (dark at k, lit in the shutter)
        power[moved.keyed] = mean_power(lights[moved.keyed, 0, 0], moved.keyed_states, _scene_radius(triangles, spheres_a))
    # (one pass in numpy: a Python loop over the records took 0.5 s for 400k emitting triangles)
    found = np.nonzero(np.trunc(lights[:, 0, 0]) == LIGHT_ENVIRONMENT)[0]
    env = int(found[-1]) if len(found) else -1
    power = selection_weights(power, emitters)
    total = float(power.sum())
    if len(lights) and total > 0.0:
        pmf = power / total
        cdf = np.cumsum(pmf)
        cdf[-1] = 1.0 + 1e-6  # every u in [0, 1) selects some light
        lights[:, 0, 3] = pmf
    else:
        cdf = np.zeros(len(lights))
    link_maps(records, maps_of)
    link_coat_tables(records, coat_of, len(records) + len(maps))
    materials_a = np.asarray(records, np.float32).reshape(-1, 4, 4) if records else np.zeros((1, 4, 4), np.float32)
    tri_tangents, tangent_rows = np.zeros((0, 3, 4), np.float32), None
    if any(t is not None for t in tan_chunks):
        tri_tangents = np.concatenate([t if t is not None else np.zeros((n, 3, 4)) for t, n in zip(tan_chunks, chunk_lengths, strict=True)])
        needed = np.concatenate([np.full(n, t is not None) for t, n in zip(tan_chunks, chunk_lengths, strict=True)])
        # rows of tri_normals_and_tangents: the tangents follow the 3 normals per triangle
        tangent_rows = np.where(needed, 3 * len(triangles) + 3 * np.arange(len(triangles)), -1).astype(np.int32)
    tri_colors = np.zeros((0, 3, 4), np.float32)
    if any(c is not None for c in col_chunks):
        tri_colors = np.zeros((len(triangles), 3, 4), np.float32)
        chunks = [c if c is not None else np.zeros((n, 3, 3)) for c, n in zip(col_chunks, chunk_lengths, strict=True)]
        tri_colors[:, :, :3] = np.concatenate(chunks)
    light_table = alias_table(lights[:, 0, 3] if len(lights) and total > 0.0 else np.zeros(len(lights)))
    return CompiledScene(
        tri_colors=tri_colors,
        triangles=triangles,
        tri_normals=tri_normals,
        tri_info=tri_info,
        spheres=spheres_a,
        sphere_info=sphere_info_a,
        materials=materials_a,
        emissions=emissions_a,
        lights=lights,
        light_cdf=cdf.astype(np.float32),
        light_table=light_table,
        tri_ng_made=tri_ng,  # (not waited for: `CompiledScene.tri_ng`)
        tri_uvs=tri_uvs,
        textures=atlas.finish(),
        lane_tables=lane_tables(triangles, spheres_a, lights, light_table, materials_a),
        env_light=env,
        envmap=envmap,
        camera=camera_vectors(scene, ends),
        shape_of_triangle=owner,
        parallelograms=pairs,
        material_maps=np.asarray(maps, np.float32).reshape(-1, 4, 4),
        coat_tables=np.asarray([c.table for c in coats], np.float32).reshape(-1, 4, 4),
        tri_tangents=tri_tangents.astype(np.float32),
        tangent_rows=tangent_rows,
        alpha_masks=alpha_masks,
        moving_spheres=moving,
        moving_triangles=moving_tris,
        tri_motion=tri_motion,
        motion_rows=motion_rows,
        light_motion=moved.rows,
        ellipsoids=ellipsoids,
        disks=disks,
    )


def environment_image(scene: Scene, assets: AssetSource, max_texels: int) -> np.ndarray:
    """The environment image buffer (kernels/layout/lights.py: ENVMAP, then its arrays), or an
    empty one: the radiance times scale, and worker/envmap_distribution.py's sampling arrays.

    The image is decoded straight into the buffer's radiance (`load_texture`'s ``into``), read from
    the scene's file or the asset cache's file where there is one (no copy of the file's bytes),
    scaled in place, and its distribution written into the buffer's other arrays a band at a time:
    at the max_texture_texels limit (64 Mi texels, a 1.25 GiB buffer) the worker's peak was ~5x the
    buffer (a scaled copy, float64 luminance and CDFs of the whole image, a concatenated copy)."""
    env = scene.environment()
    if env is None or not env.has_image:
        return np.zeros(0, np.float32)
    from service.scene.texturefile import load_texture

    from .texture_atlas import TextureLimitError

    where = next(w for w, _, _ in scene.environment_images())
    path = assets.source_path(env.file, env.asset)
    data = path if path is not None else assets.file_bytes(env.file) if env.file else assets.asset_bytes(str(env.asset))
    made: list[np.ndarray] = []

    def into(height: int, width: int) -> np.ndarray:
        made.append(envmap_empty(height, width))
        return envmap_views(made[0])[0]

    try:
        radiance = load_texture(data, str(env.format), "linear", max_texels=max_texels, clamp=False, into=into)
    except ValueError as e:
        raise TextureLimitError(f"{where}: {e}") from None
    del data
    radiance *= np.float32(env.scale)
    return envmap_fill(made[0], env.rotation_matrix())


def envmap_empty(height: int, width: int) -> np.ndarray:
    """An ENVMAP buffer for a width × height image, its head written, its arrays not (aligned:
    worker/zero_copy.py's read_only_buffer makes the device buffer over it, no copy on a CPU device)."""
    n_head = ENVMAP_DTYPE.itemsize // 4
    h, w = height, width
    offsets = np.cumsum([n_head, h * w * 3, h * w, h + 1])
    buffer = aligned_empty(int(offsets[-1]) + h * (w + 1), np.float32)  # (the device reads it in place)
    buffer[:n_head] = 0  # (its padding too: field assignments leave that as it was)
    head = buffer[:n_head].view(ENVMAP_DTYPE)
    head["width"], head["height"] = w, h
    head["radiance"], head["pdf"], head["marginal"], head["conditional"] = offsets
    return buffer


def envmap_views(buffer: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The (H, W, 3) radiance, (H, W) pdf, (H + 1) marginal and (H, W + 1) conditional views of an ENVMAP buffer."""
    head = buffer[: ENVMAP_DTYPE.itemsize // 4].view(ENVMAP_DTYPE)[0]
    w, h = int(head["width"]), int(head["height"])
    rad, pdf, mar, con = (int(head[k]) for k in ("radiance", "pdf", "marginal", "conditional"))
    return (
        buffer[rad : rad + h * w * 3].reshape(h, w, 3),
        buffer[pdf : pdf + h * w].reshape(h, w),
        buffer[mar : mar + h + 1],
        buffer[con : con + h * (w + 1)].reshape(h, w + 1),
    )


def envmap_fill(buffer: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    """``buffer`` (`envmap_empty`, its radiance written) with its rotation and sampling arrays written."""
    from .envmap_distribution import fill

    head = buffer[: ENVMAP_DTYPE.itemsize // 4].view(ENVMAP_DTYPE)
    head["rows"] = np.asarray(to_world, np.float64).reshape(9)
    radiance, pdf, marginal, conditional = envmap_views(buffer)
    fill(radiance, pdf, marginal, conditional)
    return buffer


def envmap_buffer(radiance: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    """The ENVMAP buffer of an (H, W, 3) radiance image (row 0 the top) and its 3×3 rotation."""
    buffer = envmap_empty(radiance.shape[0], radiance.shape[1])
    envmap_views(buffer)[0][...] = radiance
    return envmap_fill(buffer, to_world)


def envmap_mean_radiance(buffer: np.ndarray) -> np.ndarray:
    """∫ L dω / 4π of an ENVMAP buffer's radiance (rgb), the texels weighted by the solid angle they cover
    (summed in float64 a band of rows at a time: a float64 copy of the whole image was 24 bytes a texel)."""
    rad = envmap_views(buffer)[0]
    h, w = rad.shape[0], rad.shape[1]
    step = max(1, (1 << 20) // w)
    total = np.zeros(3, np.float64)
    for y0 in range(0, h, step):
        band = rad[y0 : y0 + step].astype(np.float64)
        sin_theta = np.sin(np.pi * (np.arange(y0, y0 + band.shape[0]) + 0.5) / h)
        total += (band * sin_theta[:, None, None]).sum(axis=(0, 1))
    return total * (2.0 * math.pi * math.pi / (w * h)) / (4.0 * math.pi)


def _lights(scene, triangles, tri_info, spheres, sphere_info, emissions, envmap, disks=None):
    """Light records (kernels/layout/lights.py: LIGHT, as (n, LIGHT_FLOAT4S, 4) float32), their powers and
    the emitter each belongs to (`selection_weights`: the triangles of one emission record are one emitter, every
    other light is one of its own); fills the light column of tri_info / sphere_info."""
    recs, power, emitters = [], [], []
    emitting = tri_info[:, 2] >= 0
    disks = disks if disks is not None else Disks.none()
    emitting[disks.triangle_ids()] = False  # a disk is one light (below), not its square's two triangles
    emit_tris = np.nonzero(emitting)[0]
    if emit_tris.size:
        t = triangles[emit_tris].astype(np.float64)
        area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        le = emissions[tri_info[emit_tris, 2], :3].astype(np.float64)
        sides = np.where(tri_info[emit_tris, 3] & PRIM_FLAG_EMIT_TWO_SIDED, 2.0, 1.0)
        lum = 0.2126 * le[:, 0] + 0.7152 * le[:, 1] + 0.0722 * le[:, 2]
        rec = np.zeros(emit_tris.size, LIGHT_DTYPE)
        rec["type"] = LIGHT_TRIANGLE
        rec["index"] = emit_tris
        rec["flags"] = tri_info[emit_tris, 3]
        rec["le"] = le
        rec["area"] = area
        tri_info[emit_tris, 1] = np.arange(emit_tris.size, dtype=np.int32)
        recs.append(rec)
        power.append(lum * area * math.pi * sides)
        emitters.append(np.unique(tri_info[emit_tris, 2], return_inverse=True)[1].reshape(-1))
    base = sum(len(r) for r in recs)
    if len(disks):
        rec, lum_area = _disk_lights(disks, tri_info, emissions, base)
        if len(rec):
            recs.append(rec)
            power.append(lum_area * math.pi * np.where(rec["flags"].astype(np.int64) & PRIM_FLAG_EMIT_TWO_SIDED, 2.0, 1.0))
            base += len(rec)
    for i in np.nonzero(sphere_info[:, 2] >= 0)[0] if len(sphere_info) else []:
        r = float(spheres[i, 3])
        le = emissions[sphere_info[i, 2], :3]
        area = 4.0 * math.pi * r * r
        rec = np.zeros(1, LIGHT_DTYPE)
        rec["type"], rec["index"], rec["flags"] = LIGHT_SPHERE, i, sphere_info[i, 3]
        rec["le"] = le
        rec["area"] = area
        sphere_info[i, 1] = base
        base += 1
        recs.append(rec)
        sides = 2.0 if sphere_info[i, 3] & PRIM_FLAG_EMIT_TWO_SIDED else 1.0
        power.append(np.array([luminance(le) * area * math.pi * sides]))
    for light in scene.point_lights():
        rec = np.zeros(1, LIGHT_DTYPE)
        rec["type"] = LIGHT_POINT
        rec["le"] = light.intensity
        rec["position"] = light.position
        recs.append(rec)
        power.append(np.array([4.0 * math.pi * luminance(light.intensity)]))
    # the scene's bounding radius, for the directional lights' and the environment's power: made only
    # for those (a pass over every triangle: ~20 ms on 1.3M, on the preparation's critical path)
    radius = _scene_radius(triangles, spheres) if scene.directional_lights() or scene.environment() is not None else 0.0
    for light in scene.spot_lights():
        rec = np.zeros(1, LIGHT_DTYPE)
        rec["type"] = LIGHT_SPOT
        rec["le"] = light.intensity
        rec["position"] = light.position
        rec["direction"] = light.axis()
        cos_outer, cos_inner = math.cos(math.radians(light.cutoff_angle)), math.cos(math.radians(light.beam()))
        rec["cos_outer"], rec["cos_inner"] = cos_outer, cos_inner
        recs.append(rec)
        # the cone out to the middle of the falloff: about the solid angle the falloff integrates to
        power.append(np.array([2.0 * math.pi * (1.0 - 0.5 * (cos_outer + cos_inner)) * luminance(light.intensity)]))
    for light in scene.directional_lights():
        rec = np.zeros(1, LIGHT_DTYPE)
        rec["type"] = LIGHT_DIRECTIONAL
        rec["le"] = light.irradiance
        rec["direction"] = light.axis()
        rec["cos_outer"] = math.cos(math.radians(light.angular_radius))
        recs.append(rec)
        # the power through the scene's bounding disk
        power.append(np.array([math.pi * radius * radius * luminance(light.irradiance)]))
    env = scene.environment()
    env_radiance = envmap_mean_radiance(envmap) if len(envmap) else (env.radiance if env is not None else None)
    if env is not None and max(env_radiance) > 0.0:
        rec = np.zeros(1, LIGHT_DTYPE)
        rec["type"] = LIGHT_ENVIRONMENT
        rec["index"] = 1 if len(envmap) else 0
        rec["le"] = env.radiance if not len(envmap) else (0.0, 0.0, 0.0)
        recs.append(rec)
        # pbrt's estimate of an infinite light's power: 4 pi^2 R^2 L over the scene's bounding sphere
        # (L the mean radiance of an image)
        power.append(np.array([4.0 * math.pi * math.pi * radius * radius * luminance(env_radiance)]))
    if not recs:
        return np.zeros((0, LIGHT_FLOAT4S, 4), np.float32), np.zeros(0), np.zeros(0, np.int64)
    # every record after the triangles' is an emitter of its own
    first = int(emitters[0].max()) + 1 if emitters else 0
    n_rest = sum(len(r) for r in recs) - (len(emitters[0]) if emitters else 0)
    emitters.append(np.arange(first, first + n_rest, dtype=np.int64))
    # the records as the kernels index them: LIGHT_FLOAT4S float4 per light, joined as raw words (each
    # record was made by np.zeros, padding included: a structured concatenate and copy took 0.12 s for
    # 400k emitting triangles, for the same bytes)
    out = np.concatenate([r.view(np.float32).reshape(-1, LIGHT_FLOAT4S, 4) for r in recs])
    return out, np.concatenate(power), np.concatenate(emitters)


# the share of the selection spread evenly over the emitters (`selection_weights`)
EVEN_SHARE = 0.5


def selection_weights(power: np.ndarray, emitters: np.ndarray) -> np.ndarray:
    """The lights' selection weights (normalised by the caller into the pmf): half in proportion to their power, half
    spread evenly over the emitters (each emitter's half share over its lights by their power), a defensive mixture.

    By power alone a light of little power beside a strong one was picked so rarely that the region it lights was
    lit by rare large samples: a 2-7 degree spot beside a point light 20x stronger (bench/scene_fuzz.py 8032, 8040,
    8192, 9101: unbiased, blocks 3.5-4.6x the noise against Mitsuba, which picks its emitters uniformly). The mixture
    keeps every emitter's pmf at least EVEN_SHARE / emitters and the strongest one's at least (1 - EVEN_SHARE) x its
    power share, so its noise grows by at most 2x in variance; one emitter (a Cornell box's light, a mesh emitter of
    many triangles) keeps exactly the power pmf. Lights of no power stay at 0 (never picked)."""
    if not len(power):
        return power
    power = np.asarray(power, np.float64)
    total = float(power.sum())
    per_emitter = np.bincount(emitters, weights=power)
    lit = per_emitter > 0.0
    if total <= 0.0 or not np.isfinite(total) or lit.sum() <= 1:
        return power
    own = per_emitter[emitters]
    within = np.divide(power, own, out=np.zeros_like(power), where=own > 0.0)
    return (1.0 - EVEN_SHARE) * power / total + EVEN_SHARE * within / float(lit.sum())


def _disk_lights(disks: Disks, tri_info: np.ndarray, emissions: np.ndarray, base: int) -> tuple[np.ndarray, np.ndarray]:
    """The LIGHT_DISK records of the emitting disks (numbered from ``base``) and their luminance x area; sets
    both triangles' light column. A disk is sampled uniformly over its area (light.cl: light_disk_point)."""
    ids = np.asarray(disks.triangles, np.int64)
    emits = tri_info[ids[:, 0], 2] >= 0
    ids, area = ids[emits], disks.areas()[emits]
    rec = np.zeros(len(ids), LIGHT_DTYPE)
    le = emissions[tri_info[ids[:, 0], 2], :3].astype(np.float64)
    rec["type"], rec["index"], rec["flags"] = LIGHT_DISK, ids[:, 0], tri_info[ids[:, 0], 3]
    rec["le"], rec["area"] = le, area
    tri_info[ids[:, 0], 1] = tri_info[ids[:, 1], 1] = base + np.arange(len(ids), dtype=np.int32)
    return rec, (0.2126 * le[:, 0] + 0.7152 * le[:, 1] + 0.0722 * le[:, 2]) * area


def _scene_radius(triangles: np.ndarray, spheres: np.ndarray) -> float:
    """Half the diagonal of the scene's bounds (at least 1e-3)."""
    lo, hi = _bounds(triangles, spheres)
    return max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)


def _bounds(triangles: np.ndarray, spheres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    if len(triangles):  # per axis: a strided axis-0 reduction over (3n, 3) is 15x slower
        lo = np.minimum(lo, [triangles[..., k].min() for k in range(3)])
        hi = np.maximum(hi, [triangles[..., k].max() for k in range(3)])
    if len(spheres):
        lo = np.minimum(lo, (spheres[:, :3] - spheres[:, 3:]).min(0))
        hi = np.maximum(hi, (spheres[:, :3] + spheres[:, 3:]).max(0))
    if not np.all(np.isfinite(lo)):
        return np.zeros(3), np.zeros(3)
    return lo, hi


def camera_vectors(scene: Scene, ends: Ends | Literal[False] = False) -> dict:
    """The camera's kernel arguments (CAMERA_PARAMS; kernels/camera/camera.cl): the pinhole
    frame (right and up scaled by aspect tan(fov_y/2) and tan(fov_y/2), forward unit) for
    perspective and thin-lens cameras, the film's half extents in world units for an
    orthographic one; its type code and lens (aperture radius, focus distance, near clip); its motion over
    the shutter (``ends``: worker.motion_blur.shutter_steps(scene) if already evaluated)."""
    cam, film = scene.camera, scene.film
    right, up, back = cam.basis()
    aspect = film.width / film.height
    if cam.type == "orthographic":
        w, h = cam.film_size(aspect)
        sx, sy = 0.5 * w, 0.5 * h
    else:
        sy = cam.tan_half_fov(aspect)
        sx = sy * aspect

    def f4(v):
        return np.array([v[0], v[1], v[2], 0.0], np.float32)

    lens = (float(cam.aperture_radius or 0.0), cam.focus_depth(), 0.0, 0.0) if cam.type == "thin_lens" else (0.0, 0.0, 0.0, 0.0)
    lens = (lens[0], lens[1], float(cam.near), 0.0)  # primary rays start on the near plane (camera/camera.cl)
    return {
        "origin": f4(cam.eye),
        "right": f4(right * sx),
        "up": f4(up * sy),
        "forward": f4(-back),
        "type": CAMERA_CODES[f"CAMERA_{cam.type.upper()}"],
        "lens": np.array(lens, np.float32),
        "shift": np.array([2.0 * cam.shift[0], 2.0 * cam.shift[1], 0.0, 0.0], np.float32),  # screen units (camera/pinhole.cl)
        "motion": camera_motion(scene, ends),
    }
