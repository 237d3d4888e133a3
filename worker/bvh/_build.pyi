"""Types of the compiled builder in _build.c (mypy cannot read a C extension)."""

from typing import Any

import numpy as np

def build(
    triangles: np.ndarray,
    spheres: np.ndarray,
    packet_width: int = 8,
    max_leaf: int = 8,
    bins: int = 16,
    max_depth: int = 38,
    packet_cost: float = 1.0,
    pairs: np.ndarray | None = None,
    small_tree: int = 0,
    threads: int = 1,
    sphere_boxes: np.ndarray | None = None,
) -> dict[str, Any]:
    """``nodes`` and ``prims`` (bytearray of float32), ``root`` and the build's counters (int)."""
