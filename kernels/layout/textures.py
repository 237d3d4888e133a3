"""The texture records of kernels/textures/texture_lookup.cl (packed by worker/texture_atlas.py).

`TEXTURE`: two float4 per texture: the level-0 image (texel offset, width,
height, flags: `TEX_FLAG_NEAREST` and the number of mip levels at
TEX_LEVELS_SHIFT, as int bits), the (u, v) scale and the first level's row in
tex_levels. `TEX_LEVEL`: one float4 per mip level: texel offset, width, height.
"""

from __future__ import annotations

from .records import Constants, packed

FLAGS = Constants({"TEX_FLAG_NEAREST": 1, "TEX_LEVELS_SHIFT": 8, "TEX_LEVELS_MASK": 255}, "texture flags")

TEXTURE = packed(
    "TextureRecord",
    "TEX_REC",
    [
        ("offset", "int", 1),
        ("width", "int", 1),
        ("height", "int", 1),
        ("flags", "int", 1),
        ("scale", "float", 2),
        ("first_level", "int", 1),
        ("pad", "int", 1),
    ],
)
TEX_LEVEL = packed("TexLevelRecord", "TEX_LEVEL", [("offset", "int", 1), ("width", "int", 1), ("height", "int", 1), ("pad", "int", 1)])

FAMILY = (FLAGS, TEXTURE, TEX_LEVEL)
