"""Generated benchmark meshes (fixed seeds, no downloads).

`terrain_with_rocks(n)` is about ``n`` triangles: a fractal heightfield over
[-1, 1]^2 (about 60 % of the triangles) with a handful of displaced, closed
"rocks" (cube-spheres with noisy radii) standing on it and overlapping each
other. Rays leaving the ground hit the rocks from many sides, primary rays
across the terrain see several layers in depth, so the depth complexity is
that of a real scene rather than a single convex blob.
"""

from __future__ import annotations

import numpy as np


def _waves(rng: np.random.Generator, n: int, dim: int, base_freq: float, gain: float = 0.55):
    """Random sum-of-sines 'noise': frequencies double per octave, amplitudes fall by `gain`."""
    k = rng.normal(size=(n, dim))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    octave = np.repeat(np.arange(n // 4 + 1), 4)[:n]
    freq = base_freq * 2.0**octave * rng.uniform(0.8, 1.25, n)
    amp = gain**octave * rng.uniform(0.5, 1.0, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    return k * freq[:, None], amp / amp.sum(), phase


def _noise(p: np.ndarray, waves) -> np.ndarray:
    k, amp, phase = waves
    return np.sin(p @ k.T + phase) @ amp


def _grid_triangles(idx: np.ndarray) -> np.ndarray:
    """Two triangles per cell of a (rows, cols) vertex-index grid, counter-clockwise seen from +normal."""
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def terrain(n_triangles: int, rng: np.random.Generator) -> np.ndarray:
    g = max(2, int(round(np.sqrt(n_triangles / 2.0))) + 1)
    x = np.linspace(-1.0, 1.0, g)
    X, Y = np.meshgrid(x, x, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel()], 1)
    h = 0.18 * _noise(P, _waves(rng, 28, 2, 1.5)) + 0.02 * _noise(P, _waves(rng, 16, 2, 40.0))
    V = np.stack([X.ravel(), Y.ravel(), h], 1)
    faces = _grid_triangles(np.arange(g * g).reshape(g, g))
    return V[faces]


def rock(n_triangles: int, center, radius: float, rng: np.random.Generator) -> np.ndarray:
    """A closed cube-sphere with a noisy radius (no degenerate triangles, no poles)."""
    s = max(1, int(round(np.sqrt(n_triangles / 12.0))))
    u = np.linspace(-1.0, 1.0, s + 1)
    U, W = np.meshgrid(u, u, indexing="ij")
    verts, faces, base = [], [], 0
    one = np.ones_like(U)
    for axis in range(3):
        for sign in (1.0, -1.0):
            cols = [None, None, None]
            cols[axis] = sign * one
            o1, o2 = [a for a in range(3) if a != axis]
            # keep the winding outward: swap the in-plane axes on the negative faces
            cols[o1], cols[o2] = (U, W) if sign > 0 else (W, U)
            P = np.stack([c.ravel() for c in cols], 1)
            verts.append(P)
            faces.append(_grid_triangles(np.arange((s + 1) ** 2).reshape(s + 1, s + 1)) + base)
            base += (s + 1) ** 2
    V = np.concatenate(verts)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    r = radius * (1.0 + 0.25 * _noise(V, _waves(rng, 24, 3, 2.0)))
    V = V * r[:, None] + np.asarray(center)[None, :]
    return V[np.concatenate(faces)]


def terrain_with_rocks(n_triangles: int = 1_000_000, seed: int = 7, n_rocks: int = 7) -> np.ndarray:
    """(n, 3, 3) float32 triangles, about n_triangles of them, deterministic for a seed."""
    rng = np.random.default_rng(seed)
    parts = [terrain(int(n_triangles * 0.6), rng)]
    per_rock = int(n_triangles * 0.4 / n_rocks)
    for i in range(n_rocks):
        ang = 2 * np.pi * i / n_rocks + rng.uniform(-0.3, 0.3)
        dist = rng.uniform(0.15, 0.7)
        radius = rng.uniform(0.12, 0.3)
        center = (dist * np.cos(ang), dist * np.sin(ang), radius * 0.6)
        parts.append(rock(per_rock, center, radius, rng))
    return np.concatenate(parts).astype(np.float32)
