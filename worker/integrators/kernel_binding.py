"""The argument values of the shared kernel argument lists (kernels/layout/kernel_args.py),
bound by name: the camera and film size, and a tile's sample pass."""

from __future__ import annotations

import numpy as np

from kernels.layout.kernel_args import CAMERA_PARAMS, TILE_PARAMS

from ..zero_copy import read_only_buffer

N_TILE_ARGS = len(TILE_PARAMS.params)


def camera_args(camera: dict, film, ctx) -> list:
    """CAMERA_PARAMS of worker.scene_compile.camera_vectors' ``camera`` and the film; the moving camera's keys
    (worker.motion_blur.camera_motion: a few float4 rows) in a buffer of context ``ctx`` (over the rows
    themselves: worker/zero_copy.py)."""
    values = {f"cam_{k}": camera[k] for k in ("origin", "right", "up", "forward", "lens", "shift")}
    values["cam_type"] = np.int32(camera["type"])
    motion = camera["motion"]
    values["cam_moving"] = motion["moving"]
    values["cam_keys"] = read_only_buffer(ctx, motion["keys"], np.float32)
    return CAMERA_PARAMS.bind({**values, "film_w": np.int32(film.width), "film_h": np.int32(film.height)})


def scene_build_options(*arg_lists) -> tuple[str, ...]:
    """The compiler defines a scene's argument lists ask for (their ``build_options``:
    -DGEOM_ALPHA_MASKS, -DSCENE_MAPS, -DMICROFACET_GGX_ONLY), so that a scene without masks,
    maps or Beckmann materials runs the programs it ran before they existed."""
    return tuple(o for args in arg_lists for o in getattr(args, "build_options", ()))


def tile_args(tile, sample0: int, n_samples: int) -> list:
    """TILE_PARAMS of a sample pass of ``n_samples`` per pixel from ``sample0`` over ``tile``."""
    return TILE_PARAMS.bind(
        {"tile_x0": tile.x0, "tile_y0": tile.y0, "tile_w": tile.width, "tile_h": tile.height, "sample0": sample0, "n_samples": n_samples}
    )
