"""``python -m kernels.layout``: rewrite worker/bvh/bvh_layout.h from the declaration (run from the repository root)."""

from pathlib import Path

from . import C_HEADER_PATH, c_header

path = Path(__file__).resolve().parents[2] / C_HEADER_PATH
path.write_text(c_header())
print(f"wrote {path}")
