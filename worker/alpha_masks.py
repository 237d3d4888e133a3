"""The alpha-mask buffer of the geometry core (kernels/layout/alpha_masks.py; kernels/geometry/alpha_mask.cl).

`alpha_mask_buffer` packs, for a scene with at least one material with an
``opacity`` texture, one ALPHA_PRIM record per triangle and per sphere (the
triangle's (u, v) or the sphere's centre and radius, the opacity image or -1,
the cutoff), one ALPHA_IMAGE record per distinct opacity texture and its
texels. Scenes without masks get an empty array: no buffer is read and no
program is built for it (worker/geometry.py: alpha_mask_options).
"""

from __future__ import annotations

import numpy as np

from kernels.layout import alpha_masks as layout
from service.scene.textures import CheckerTexture, ImageTexture

from .assets import AssetSource
from .surface_maps import surface_of

_PRIM = np.dtype(layout.ALPHA_PRIM.numpy_dtype())
_IMAGE = np.dtype(layout.ALPHA_IMAGE.numpy_dtype())
ALPHA_FLAG_NEAREST = 1  # ALPHA_IMAGE.flags: the texel that holds (u, v), not the bilinear blend


def opacity_image(texture, assets: AssetSource | None) -> tuple[np.ndarray, tuple[float, float], bool]:
    """(opacity (h, w) float32, (u, v) scale, nearest) of an opacity texture."""
    if isinstance(texture, CheckerTexture):
        a, b = texture.color0[0], texture.color1[0]
        # row 0 is the top (v = 1): color0 at (u, v) = (0, 0), as worker/texture_atlas.py lays it out
        img = np.array([[b, a], [a, b]], np.float32)
        return img, (texture.scale[0] * texture.checks[0] / 2.0, texture.scale[1] * texture.checks[1] / 2.0), texture.filter == "nearest"
    if isinstance(texture, ImageTexture):
        from service.scene.texturefile import load_opacity

        assert texture.format is not None, "ImageTexture's validator fills in the format"
        data = (assets or AssetSource()).source_bytes(texture.file, texture.asset)
        return load_opacity(data, texture.format), texture.scale, texture.filter == "nearest"
    raise TypeError(type(texture))  # pragma: no cover - the contract admits no other type


def alpha_mask_buffer(
    material_models: list,
    tri_material: np.ndarray,
    tri_uvs: np.ndarray,
    spheres: np.ndarray,
    sphere_material: np.ndarray,
    assets: AssetSource | None,
) -> np.ndarray:
    """The masks buffer (float32 words), or an empty array when no material has an opacity texture.
    material_models: the material of each material record; tri_material / sphere_material: each
    primitive's material index."""
    masked = [surface_of(m).opacity if getattr(surface_of(m), "opacity", None) is not None else None for m in material_models]
    if all(t is None for t in masked):
        return np.zeros(0, np.float32)
    images: dict[str, int] = {}
    image_recs: list[np.ndarray] = []
    texel_chunks: list[np.ndarray] = []
    n_prims = len(tri_material) + len(spheres)
    header_words = n_prims * layout.ALPHA_PRIM.words
    mat_image = np.full(len(material_models), -1, np.int32)
    mat_cutoff = np.zeros(len(material_models), np.float32)
    for i, t in enumerate(masked):
        if t is None:
            continue
        key = t.model_dump_json()
        if key not in images:
            img, scale, nearest = opacity_image(t, assets)
            images[key] = len(image_recs)
            rec = np.zeros(1, _IMAGE)
            rec["width"], rec["height"], rec["scale"] = img.shape[1], img.shape[0], scale
            rec["flags"] = ALPHA_FLAG_NEAREST if nearest else 0
            image_recs.append(rec)
            texel_chunks.append(img.reshape(-1))
        mat_image[i] = images[key]
        mat_cutoff[i] = surface_of(material_models[i]).alpha_cutoff
    offset = header_words + len(image_recs) * layout.ALPHA_IMAGE.words
    for rec, texels in zip(image_recs, texel_chunks, strict=True):
        rec["offset"] = offset
        offset += len(texels)
    prims = np.zeros(n_prims, _PRIM)
    nt = len(tri_material)
    prims["uv"][:nt] = np.asarray(tri_uvs, np.float32).reshape(-1, 6)
    prims["uv"][nt:, :4] = np.asarray(spheres, np.float32).reshape(-1, 4)
    materials_of = np.concatenate([np.asarray(tri_material, np.int64), np.asarray(sphere_material, np.int64)])
    prims["image"] = mat_image[materials_of] if n_prims else []
    prims["cutoff"] = mat_cutoff[materials_of] if n_prims else []
    parts = [prims.view(np.float32).reshape(-1)] + [r.view(np.float32).reshape(-1) for r in image_recs] + texel_chunks
    return np.ascontiguousarray(np.concatenate(parts), np.float32)
