"""Block means of an image, for comparisons with a reference renderer's image: per-pixel noise
averages out in a k x k block, so block errors measure bias (tests/test_cornell_reference.py and
the other Mitsuba comparisons)."""

from __future__ import annotations

import numpy as np


def blocks(a: np.ndarray, k: int) -> np.ndarray:
    """(h // k, w // k, c) means of the k x k blocks of an (h, w, c) image (a ragged edge is left out)."""
    h, w, c = a.shape
    return a[: h // k * k, : w // k * k].reshape(h // k, k, w // k, k, c).mean(axis=(1, 3))
