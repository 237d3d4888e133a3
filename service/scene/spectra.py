"""Colour from spectra: blackbodies and sampled spectra to the film's linear RGB (CIE 1931 XYZ; Wyszecki & Stiles, Color Science, §3.3).

The film's colour space is linear sRGB / Rec. 709: primaries R (0.64, 0.33),
G (0.30, 0.60), B (0.15, 0.06), white D65 (0.3127, 0.3290) — what the EXR's
``chromaticities`` attribute states (`service.imaging.exr`). A spectrum S(λ)
becomes CIE 1931 XYZ through the 2° standard observer's matching functions
x̄, ȳ, z̄ (360–830 nm at 1 nm, the tables of the ``colour-science`` package),
and XYZ becomes RGB by the matrix that maps each primary's chromaticity, and
D65 white to (1, 1, 1), `xyz_to_rgb_matrix` (the published sRGB matrix, to its
four decimals).

* **Emission** (a shape's ``emission``, a point light's ``intensity``, the
  environment's ``radiance``):
  ``{"blackbody": T, "scale": Y}``: Planck's law at T kelvin, normalised to
  luminance Y = 1 and times ``scale`` (so ``scale`` is the luminance, in the
  units of the RGB it replaces); ``{"spectrum": [[λ, v], ...], "scale": s}``:
  the samples interpolated linearly (0 outside them), XYZ = s·∫S·(x̄, ȳ, z̄)dλ / ∫ȳ dλ
  (a constant spectrum of 1 has Y = 1).
* **Reflectance** (every ``Albedo``: diffuse reflectance, Blinn-Phong kd and ks,
  mirror reflectance, tints, checker colours): ``{"spectrum": [[λ, ρ], ...]}``
  with 0 <= ρ <= 1, interpolated linearly (the end values held outside the
  samples; the Mitsuba importer's ``zero_outside``: 0 there, as Mitsuba 3 takes
  its spectra), lit by D65: XYZ = ∫ρ·D65·(x̄, ȳ, z̄)dλ / ∫D65·ȳ dλ, and the RGB
  divided by white's (so ρ = 1 everywhere is exactly (1, 1, 1)).

Both integrals are taken by the trapezoid rule on the table's 1 nm points and
the samples' own wavelengths (`_sampled_xyz`), so a spectrum's span ends where
its samples do.

The rule for colours outside the sRGB gamut: negative components become 0,
and a reflectance's components above 1 become 1 (clamped), so every RGB
downstream is what a plain RGB input could have been.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache

import numpy as np

# sRGB / Rec. 709 (IEC 61966-2-1) primaries and the D65 white point, CIE xy.
SRGB_PRIMARIES = ((0.64, 0.33), (0.30, 0.60), (0.15, 0.06))
D65_WHITE = (0.3127, 0.3290)

WAVELENGTH_RANGE = (300.0, 1000.0)  # nm: what a sampled spectrum may span
MAX_SAMPLES = 4096

_H, _C, _K = 6.62607015e-34, 299792458.0, 1.380649e-23  # Planck, light speed, Boltzmann (SI, exact)


@lru_cache(maxsize=1)
def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(wavelengths nm, CIE 1931 2° x̄ȳz̄ (n, 3), D65 relative SPD (n,)) on 360–830 nm at 1 nm."""
    with warnings.catch_warnings():  # colour warns about optional plotting packages on import
        warnings.simplefilter("ignore")
        import colour

        cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
        shape = colour.SpectralShape(360, 830, 1)
        cmfs = cmfs.copy().align(shape)
        d65 = colour.SDS_ILLUMINANTS["D65"].copy().align(shape)
    return np.asarray(cmfs.wavelengths, np.float64), np.asarray(cmfs.values, np.float64), np.asarray(d65.values, np.float64)


def _xyz(xy: tuple[float, float]) -> np.ndarray:
    x, y = xy
    return np.array([x / y, 1.0, (1.0 - x - y) / y])


@lru_cache(maxsize=1)
def xyz_to_rgb_matrix() -> np.ndarray:
    """The 3×3 XYZ → linear sRGB matrix from the primaries and D65 (white Y = 1 → RGB (1, 1, 1))."""
    p = np.stack([_xyz(c) for c in SRGB_PRIMARIES], 1)  # columns: the primaries' XYZ at Y = 1
    s = np.linalg.solve(p, _xyz(D65_WHITE))
    return np.linalg.inv(p * s)


def planck(wavelength_nm: np.ndarray, kelvin: float) -> np.ndarray:
    """Spectral radiance of a blackbody, W·sr⁻¹·m⁻²·m⁻¹ (Planck's law)."""
    lam = np.asarray(wavelength_nm, np.float64) * 1e-9
    with np.errstate(over="ignore"):
        return 2.0 * _H * _C**2 / lam**5 / np.expm1(_H * _C / (lam * _K * kelvin))


def _spectrum_xyz(weights: np.ndarray) -> np.ndarray:
    _, cmfs, _ = _tables()
    return weights @ cmfs  # 1 nm steps: the sum is the integral


def blackbody_rgb(kelvin: float, scale: float = 1.0) -> tuple[float, float, float]:
    """Linear sRGB of a blackbody at ``kelvin``, of luminance ``scale`` (negatives → 0)."""
    lam, _, _ = _tables()
    xyz = _spectrum_xyz(planck(lam, kelvin))
    return _clamp(scale * xyz_to_rgb_matrix() @ (xyz / xyz[1]), None)


def check_samples(samples, upper: float | None) -> np.ndarray:
    """The (λ, v) pairs as an array, or ValueError naming the entry: λ in WAVELENGTH_RANGE, increasing; 0 <= v (<= upper)."""
    a = np.asarray(samples, np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError("spectrum: give [wavelength nm, value] pairs")
    if not 2 <= len(a) <= MAX_SAMPLES:
        raise ValueError(f"spectrum: give 2 to {MAX_SAMPLES} pairs (got {len(a)})")
    for i, (lam, v) in enumerate(a):
        if not (math.isfinite(lam) and math.isfinite(v)):
            raise ValueError(f"spectrum[{i}]: must be finite numbers")
        if not WAVELENGTH_RANGE[0] <= lam <= WAVELENGTH_RANGE[1]:
            raise ValueError(f"spectrum[{i}][0]: {lam:g} nm is outside {WAVELENGTH_RANGE[0]:g}–{WAVELENGTH_RANGE[1]:g} nm")
        if i and lam <= a[i - 1, 0]:
            raise ValueError(f"spectrum[{i}][0]: wavelengths must increase")
        if v < 0.0 or (upper is not None and v > upper):
            bound = f"in [0, {upper:g}]" if upper is not None else ">= 0"
            raise ValueError(f"spectrum[{i}][1]: {v:g} must be {bound}")
    return a


def _sampled_xyz(a: np.ndarray, light: np.ndarray, zero_outside: bool) -> np.ndarray:
    """∫S·light·(x̄, ȳ, z̄)dλ of the linearly interpolated samples ``a``, by the trapezoid rule on the table's 1 nm
    points and the samples' own wavelengths, over the samples' span where S is 0 outside them (else the table's, the end
    values held). The table's plain 1 nm sum counted each end of a span as half a nanometre wider: a spectrum that
    ends where the matching functions are large came out 2.6 % too blue (450-650 nm; bench/scene_fuzz.py round 9)."""
    lam, cmfs, _ = _tables()
    lo, hi = (max(a[0, 0], lam[0]), min(a[-1, 0], lam[-1])) if zero_outside else (lam[0], lam[-1])
    if not lo < hi:
        return np.zeros(3)
    grid = np.union1d(lam[(lam > lo) & (lam < hi)], np.concatenate([[lo, hi], a[(a[:, 0] > lo) & (a[:, 0] < hi), 0]]))
    weights = np.stack([np.interp(grid, lam, cmfs[:, i] * light) for i in range(3)], axis=1)
    f = np.interp(grid, a[:, 0], a[:, 1])[:, None] * weights
    return (0.5 * (f[1:] + f[:-1]) * np.diff(grid)[:, None]).sum(axis=0)


def emission_spectrum_rgb(samples, scale: float = 1.0) -> tuple[float, float, float]:
    """Linear sRGB of sampled spectral radiance (0 outside the samples); a constant 1 has luminance 1."""
    a = check_samples(samples, None)
    lam, cmfs, _ = _tables()
    ones = np.ones_like(lam)
    luminance_of_one = _sampled_xyz(np.array([[lam[0], 1.0], [lam[-1], 1.0]]), ones, zero_outside=True)[1]
    xyz = _sampled_xyz(a, ones, zero_outside=True) / luminance_of_one
    return _clamp(scale * xyz_to_rgb_matrix() @ xyz, None)


def reflectance_spectrum_rgb(samples, zero_outside: bool = False) -> tuple[float, float, float]:
    """Linear sRGB of a reflectance spectrum under D65, white-balanced so 1 → (1, 1, 1); clamped to [0, 1].
    ``zero_outside``: the reflectance is 0 outside the samples (Mitsuba 3's rule for its sampled spectra), not the end
    values held (clfarm's)."""
    a = check_samples(samples, 1.0)
    lam, _, d65 = _tables()
    m = xyz_to_rgb_matrix()
    white = m @ _sampled_xyz(np.array([[lam[0], 1.0], [lam[-1], 1.0]]), d65, zero_outside=False)
    return _clamp((m @ _sampled_xyz(a, d65, zero_outside)) / white, 1.0)


def _clamp(rgb: np.ndarray, upper: float | None) -> tuple[float, float, float]:
    c = np.maximum(np.asarray(rgb, np.float64), 0.0)
    if upper is not None:
        c = np.minimum(c, upper)
    return (float(c[0]), float(c[1]), float(c[2]))
