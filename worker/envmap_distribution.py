"""The importance-sampling distribution of an equirectangular environment map.

A piecewise-constant 2-D density over the image's (u, v) ∈ [0, 1)², weighted by
luminance × sin θ (pbrt-v4 section 12.5.2 "Image Infinite Lights" with section
A.5 "Sampling Multidimensional Functions"; the
marginal density of rows, then the conditional density of the columns of a
row, each inverted through its CDF):

    f[j, i]   = luminance(texel j, i) · sin θ_j,   θ_j = π (j + 0.5) / H   (row j's centre)
    p(u, v)   = f[j, i] · W H / Σ f                                          (density over the unit square)
    p(ω)      = p(u, v) / (2 π² sin θ)                                        (solid angle: dω = 2π² sin θ du dv)

The sin θ weight makes the density proportional to the light a texel subtends
(rows near the poles cover less solid angle). Luminance uses the Rec. 709 / sRGB
weights of kernels/core/lanes.cl (v3_luminance); negative and non-finite texels
count as 0. A black image (Σ f = 0) falls back to uniform (u, v), so sampling
never divides by zero; a row of zero weight gets a uniform conditional CDF (it is
never chosen by the marginal).

The arrays are float32 for the device (kernels/lights/envmap.cl), built in
float64 a band of rows at a time (`fill`, straight into the device buffer's views) and
normalised so that every CDF starts at 0 and ends at exactly 1:
``marginal_cdf`` (H + 1), ``conditional_cdf`` (H, W + 1) and ``pdf`` (H, W),
the density p(u, v) of each texel. The image's row 0 is v = 0, the top (+Y, θ = 0:
the mapping of envmap.cl, Mitsuba 3's envmap convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)


@dataclass(frozen=True)
class EnvmapDistribution:
    width: int
    height: int
    marginal_cdf: np.ndarray  # float32 (H + 1,)
    conditional_cdf: np.ndarray  # float32 (H, W + 1)
    pdf: np.ndarray  # float32 (H, W): p(u, v) of each texel


def luminance(image: np.ndarray) -> np.ndarray:
    """Per-texel luminance of an (H, W) or (H, W, C ≥ 3) image (the first three channels are RGB), float64."""
    img = np.asarray(image, np.float64)
    if img.ndim == 2:
        lum = img
    elif img.ndim == 3 and img.shape[2] >= 3:
        lum = img[..., 0] * LUMINANCE_WEIGHTS[0] + img[..., 1] * LUMINANCE_WEIGHTS[1] + img[..., 2] * LUMINANCE_WEIGHTS[2]
    elif img.ndim == 3 and img.shape[2] == 1:
        lum = img[..., 0]
    else:
        raise ValueError(f"image: expected (H, W) or (H, W, C) with C = 1 or C >= 3, got shape {img.shape}")
    return np.where(np.isfinite(lum) & (lum > 0.0), lum, 0.0)


def sampling_weights(image: np.ndarray, first_row: int = 0, height: int | None = None) -> np.ndarray:
    """f[j, i] = luminance × sin θ_j (float64), the unnormalised density of texel (j, i). ``image`` may be a
    band of rows of a taller image: rows ``first_row`` on of an image ``height`` rows tall (θ is the whole
    image's)."""
    lum = luminance(image)
    h = lum.shape[0] if height is None else height
    sin_theta = np.sin(np.pi * (np.arange(first_row, first_row + lum.shape[0]) + 0.5) / h)
    return lum * sin_theta[:, None]


def _cdf(weights: np.ndarray) -> np.ndarray:
    """CDFs along the last axis, (..., n) -> (..., n + 1), from 0 to exactly 1; uniform where the total is 0."""
    c = np.concatenate([np.zeros(weights.shape[:-1] + (1,)), np.cumsum(weights, axis=-1)], axis=-1)
    total = c[..., -1:]
    n = weights.shape[-1]
    uniform = np.broadcast_to(np.arange(n + 1) / n, c.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(total > 0.0, c / np.where(total > 0.0, total, 1.0), uniform)
    c[..., -1] = 1.0
    return c


BAND_TEXELS = 1 << 20
"""Texels whose float64 temporaries (luminance, weights, CDF: ~40 bytes a texel) exist at once in `fill`."""


def fill(
    image: np.ndarray,
    pdf: np.ndarray,
    marginal_cdf: np.ndarray,
    conditional_cdf: np.ndarray,
    band_texels: int = BAND_TEXELS,
) -> None:
    """Write the distribution of ``image`` (H, W[, C]) into the float32 arrays ``pdf`` (H, W),
    ``marginal_cdf`` (H + 1) and ``conditional_cdf`` (H, W + 1) (views of a device buffer), a band of
    rows at a time: the float64 work (a whole-image luminance, weights, CDFs and pdf took ~8× the
    image's float32 size) exists for one band only, and the result does not depend on the band's
    size (each row's CDF is its own; the total is the sum of the row sums). Two passes: the
    conditional CDFs and the row sums, then the pdf (which needs the total)."""
    if image.ndim not in (2, 3):
        raise ValueError(f"image: expected (H, W) or (H, W, C), got shape {image.shape}")
    h, w = image.shape[0], image.shape[1]
    if h < 1 or w < 1:
        raise ValueError(f"image: must be at least 1×1, got {w}×{h}")
    step = max(1, band_texels // w)
    bands = [(y, min(y + step, h)) for y in range(0, h, step)]
    row_sums = np.empty(h, np.float64)
    for y0, y1 in bands:
        f = sampling_weights(image[y0:y1], y0, h)
        row_sums[y0:y1] = f.sum(axis=1)
        conditional_cdf[y0:y1] = _cdf(f)
    total = row_sums.sum()
    if not total > 0.0:  # black: uniform (u, v)
        row_sums[:] = w
        conditional_cdf[:] = np.arange(w + 1) / w
        conditional_cdf[:, -1] = 1.0
        pdf[:] = 1.0
    else:
        scale = w * h / total
        for y0, y1 in bands:
            pdf[y0:y1] = sampling_weights(image[y0:y1], y0, h) * scale
    marginal_cdf[:] = _cdf(row_sums)


def build(image: np.ndarray, band_texels: int = BAND_TEXELS) -> EnvmapDistribution:
    """The distribution of an equirectangular image (H, W[, C]); H, W >= 1 (`fill` into fresh arrays)."""
    h, w = (image.shape[0], image.shape[1]) if image.ndim >= 2 else (0, 0)
    pdf = np.empty((h, w), np.float32)
    marginal = np.empty(h + 1, np.float32)
    conditional = np.empty((h, w + 1), np.float32)
    fill(image, pdf, marginal, conditional, band_texels)
    return EnvmapDistribution(width=w, height=h, marginal_cdf=marginal, conditional_cdf=conditional, pdf=pdf)
