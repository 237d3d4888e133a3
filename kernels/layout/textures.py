"""The texture records of kernels/textures/texture_lookup.cl (packed by worker/texture_atlas.py).

`TEXTURE`: three float4 per texture: the level-0 image (texel offset, width,
height, flags: `TEX_FLAG_NEAREST`, the number of mip levels at
TEX_LEVELS_SHIFT and the wrap mode of u and v (`TEX_WRAP_REPEAT`, `_CLAMP`,
`_MIRROR`) at TEX_WRAP_U_SHIFT / TEX_WRAP_V_SHIFT, as int bits), the (u, v)
scale and the first level's row in tex_levels, and the (u, v) offset.
`TEX_LEVEL`: one float4 per mip level: texel offset, width, height.
"""

from __future__ import annotations

from .records import Constants, packed

FLAGS = Constants(
    {
        "TEX_FLAG_NEAREST": 1,
        "TEX_WRAP_U_SHIFT": 1,
        "TEX_WRAP_V_SHIFT": 3,
        "TEX_WRAP_MASK": 3,
        "TEX_WRAP_REPEAT": 0,
        "TEX_WRAP_CLAMP": 1,
        "TEX_WRAP_MIRROR": 2,
        "TEX_LEVELS_SHIFT": 8,
        "TEX_LEVELS_MASK": 255,
    },
    "texture flags",
)
WRAP_CODES = {"repeat": 0, "clamp": 1, "mirror": 2}
"""The scene's wrap mode names (service/scene/textures.py) and their TEX_WRAP_* codes."""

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
        ("uv_offset", "float", 2),
        ("pad2", "int", 2),
    ],
)
TEX_LEVEL = packed("TexLevelRecord", "TEX_LEVEL", [("offset", "int", 1), ("width", "int", 1), ("height", "int", 1), ("pad", "int", 1)])

FAMILY = (FLAGS, TEXTURE, TEX_LEVEL)
