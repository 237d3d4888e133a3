"""Pearson's chi-square goodness-of-fit test of a sampling routine, in the style of
Mitsuba's ``chi2.py``.

The domain is cut into cells; the samples are histogrammed; the expected count
of each cell is N times the integral of the routine's own pdf over the cell
(Gauss-Legendre quadrature of the device pdf); cells expecting fewer than 5
samples are pooled into one; the statistic's p-value is compared with a
significance level corrected for the number of tests run (Šidák).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

SIGNIFICANCE = 0.01
N_TESTS = 24  # an upper bound on the chi-square tests in the suite, for the Šidák correction


def corrected_alpha(alpha: float = SIGNIFICANCE, n_tests: int = N_TESTS) -> float:
    return 1.0 - (1.0 - alpha) ** (1.0 / n_tests)


@dataclass
class Chi2Result:
    statistic: float
    dof: int
    p_value: float
    pooled: int
    alpha: float

    @property
    def passed(self) -> bool:
        return self.p_value > self.alpha

    def __str__(self) -> str:
        return f"chi2={self.statistic:.1f} dof={self.dof} p={self.p_value:.3g} (alpha={self.alpha:.3g}, pooled {self.pooled} cells)"


def chi2_test(observed: np.ndarray, expected: np.ndarray, min_expected: float = 5.0) -> Chi2Result:
    observed = observed.ravel().astype(np.float64)
    expected = expected.ravel().astype(np.float64)
    order = np.argsort(expected)
    obs, exp = observed[order], expected[order]
    # Observations where the pdf says "impossible" are an outright failure.
    impossible = (exp <= 0.0) & (obs > 0.0)
    if np.any(impossible):
        return Chi2Result(np.inf, 1, 0.0, 0, corrected_alpha())
    keep = exp >= min_expected
    pooled_obs, pooled_exp = obs[~keep].sum(), exp[~keep].sum()
    obs_k, exp_k = list(obs[keep]), list(exp[keep])
    if pooled_exp > 0.0:
        if pooled_exp < min_expected and obs_k:
            # Too little to stand alone: merge into the smallest kept cell.
            obs_k[0] += pooled_obs
            exp_k[0] += pooled_exp
        else:
            obs_k.append(pooled_obs)
            exp_k.append(pooled_exp)
    o, e = np.asarray(obs_k), np.asarray(exp_k)
    statistic = float(np.sum((o - e) ** 2 / e))
    dof = max(len(o) - 1, 1)
    return Chi2Result(statistic, dof, float(stats.chi2.sf(statistic, dof)), int((~keep).sum()), corrected_alpha())


def gauss_legendre_cells(lo: np.ndarray, hi: np.ndarray, res: tuple[int, int], order: int = 6):
    """Quadrature nodes and weights covering a (res0 x res1) grid of cells over [lo, hi].

    Returns (nodes (res0, res1, order^2, 2), weights (res0, res1, order^2)) such that
    Σ weights · f(nodes) over the last axis is ∫ f over each cell.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    edges0 = np.linspace(lo[0], hi[0], res[0] + 1)
    edges1 = np.linspace(lo[1], hi[1], res[1] + 1)
    a0, b0 = edges0[:-1, None], edges0[1:, None]
    a1, b1 = edges1[:-1, None], edges1[1:, None]
    n0 = 0.5 * (b0 - a0) * x[None, :] + 0.5 * (b0 + a0)  # (res0, order)
    n1 = 0.5 * (b1 - a1) * x[None, :] + 0.5 * (b1 + a1)
    w0 = 0.5 * (b0 - a0) * w[None, :]
    w1 = 0.5 * (b1 - a1) * w[None, :]
    nodes = np.empty((res[0], res[1], order, order, 2))
    nodes[..., 0] = n0[:, None, :, None]
    nodes[..., 1] = n1[None, :, None, :]
    weights = w0[:, None, :, None] * w1[None, :, None, :]
    return nodes.reshape(res[0], res[1], order * order, 2), weights.reshape(res[0], res[1], order * order)


def spherical_to_dir(cos_theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.clip(1.0 - cos_theta**2, 0.0, None))
    return np.stack([s * np.cos(phi), s * np.sin(phi), cos_theta], axis=-1)


def dir_to_spherical(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.clip(d[..., 2], -1.0, 1.0), np.mod(np.arctan2(d[..., 1], d[..., 0]), 2.0 * np.pi)


class SphericalDomain:
    """Directions, parameterised by (cos θ, φ) ∈ [-1, 1] × [0, 2π): cells of equal solid angle."""

    lo = np.array([-1.0, 0.0])
    hi = np.array([1.0, 2.0 * np.pi])

    def __init__(self, res=(40, 80)):
        self.res = res

    def histogram(self, dirs: np.ndarray) -> np.ndarray:
        ok = np.all(np.isfinite(dirs), axis=-1) & (np.linalg.norm(dirs, axis=-1) > 0.5)
        c, p = dir_to_spherical(dirs[ok])
        h, _, _ = np.histogram2d(c, p, bins=self.res, range=[[-1, 1], [0, 2 * np.pi]])
        return h

    def quadrature(self, order=6):
        nodes, weights = gauss_legendre_cells(self.lo, self.hi, self.res, order)
        points = spherical_to_dir(nodes[..., 0], nodes[..., 1])  # dω = dcosθ dφ
        return points, weights


class PlanarDomain:
    """Points of the square [lo, hi]^2."""

    def __init__(self, lo=(-1.0, -1.0), hi=(1.0, 1.0), res=(40, 40)):
        self.lo, self.hi, self.res = np.asarray(lo, float), np.asarray(hi, float), res

    def histogram(self, points: np.ndarray) -> np.ndarray:
        h, _, _ = np.histogram2d(points[:, 0], points[:, 1], bins=self.res, range=[[self.lo[0], self.hi[0]], [self.lo[1], self.hi[1]]])
        return h

    def quadrature(self, order=6):
        return gauss_legendre_cells(self.lo, self.hi, self.res, order)
