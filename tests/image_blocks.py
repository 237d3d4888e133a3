"""Block means of an image, for comparisons with a reference renderer's image: per-pixel noise
averages out in a k x k block, so block errors measure bias (tests/test_cornell_reference.py and
the other Mitsuba comparisons)."""

from __future__ import annotations

import numpy as np


def blocks(a: np.ndarray, k: int) -> np.ndarray:
    """(h // k, w // k, c) means of the k x k blocks of an (h, w, c) image (a ragged edge is left out)."""
    h, w, c = a.shape
    return a[: h // k * k, : w // k * k].reshape(h // k, k, w // k, k, c).mean(axis=(1, 3))


def block_errors(ours: np.ndarray, ref: np.ndarray, k: int = 16) -> np.ndarray:
    """Relative errors of the k x k block means, softened by 0.05 in the denominator so that the
    darkest channels (0.01-0.04) do not dominate (the Cornell test's measure)."""
    bo, br = blocks(ours, k), blocks(ref, k)
    return np.abs(bo - br) / (br + 0.05)


def assert_means_agree(name: str, ours: np.ndarray, ref: np.ndarray, rtol: float = 5e-3) -> None:
    """Every channel's mean within rtol of the reference's."""
    np.testing.assert_allclose(ours.mean(axis=(0, 1)), ref.mean(axis=(0, 1)), rtol=rtol, err_msg=name)


def assert_blocks_agree(name: str, ours: np.ndarray, ref: np.ndarray, mean_tol: float, max_tol: float, k: int = 16) -> None:
    """The mean and the worst of `block_errors` below their bounds."""
    rel = block_errors(ours, ref, k)
    assert rel.mean() < mean_tol, f"{name}: mean relative error of {k}x{k} blocks: {rel.mean():.4f}"
    assert rel.max() < max_tol, f"{name}: worst {k}x{k} block: {rel.max():.4f}"
