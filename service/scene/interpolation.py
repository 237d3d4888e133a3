"""Interpolating keyframes: step, linear, natural cubic spline, Catmull-Rom, quaternion slerp.

Pure numpy, no scene types: every function takes the keys' times (frames,
strictly increasing) and their values (one row per key, any number of
components) and returns the value at a time ``t``. Before the first key a track
holds the first value, after the last key the last one (no extrapolation: a
camera does not fly off when the shot runs past its last key).

* ``step``         the value of the last key at or before ``t``.
* ``linear``       ``p_i + (p_{i+1} − p_i)·u`` with ``u = (t − t_i)/(t_{i+1} − t_i)``.
* ``natural_cubic`` the natural cubic spline (Burden & Faires, Numerical Analysis, §3.5): one cubic
  ``a_i + b_i(x − x_i) + c_i(x − x_i)² + d_i(x − x_i)³`` per segment, through
  every key, with the value, the first and the second derivative continuous at
  every inner key, and the natural end conditions ``S''(x_0) = S''(x_n) = 0``.
  The second derivatives ``M_i = S''(x_i)`` solve the tridiagonal system
  ``h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} = 6(Δ_i − Δ_{i−1})``
  (``h_i = x_{i+1} − x_i``, ``Δ_i = (y_{i+1} − y_i)/h_i``), solved by the Thomas
  algorithm; two keys give the straight line.
* ``catmull_rom``  a cubic Hermite segment between each pair of keys whose
  tangents are the centred differences ``m_i = (p_{i+1} − p_{i−1})/(t_{i+1} − t_{i−1})``
  (one-sided at the ends): through every key, the first derivative continuous,
  the second not (it is local: moving one key changes two segments only, where
  the natural spline moves everywhere).
* ``hermite``      a cubic Hermite segment between each pair of keys with the tangents the keys
  carry (glTF's CUBICSPLINE sampler): key i's ``out_tangent`` b_i leaves it, key i+1's
  ``in_tangent`` a_{i+1} arrives; with h = t_{i+1} − t_i,
  ``p(u) = (2u³ − 3u² + 1)p_i + (u³ − 2u² + u)·h·b_i + (−2u³ + 3u²)p_{i+1} + (u³ − u²)·h·a_{i+1}``
  (glTF 2.0 specification, appendix C). Tangents are in value units per frame. A rotation
  under ``hermite`` is this cubic on the quaternion's four components, normalised (glTF's rule), not a slerp.
* ``slerp``        ``q(u) = sin((1−u)θ)/sin θ · q_0 + sin(uθ)/sin θ · q_1`` with
  ``cos θ = q_0·q_1``, after negating ``q_1`` when the dot product is negative
  (``q`` and ``−q`` are the same rotation: this takes the short way round).
  The result is unit length. Quaternions are ``[x, y, z, w]`` (glTF's order).

Affine matrices are interpolated through their polar decomposition (Shoemake and
Duff, "Matrix animation and polar decomposition", 1992): ``M = T·R·S`` with a
rotation ``R`` (slerped as a quaternion) and a symmetric stretch ``S``
(interpolated component-wise), so that a rotating matrix does not shrink half
way as its entries' straight average would.
"""

from __future__ import annotations

import math

import numpy as np

MODES = ("step", "linear", "cubic", "catmull_rom", "hermite")


# -- locating t among the keys ------------------------------------------------------------------
def segments(times: np.ndarray, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(i, u) per time: ``t`` lies in [times[i], times[i+1]] at the fraction ``u`` ∈ [0, 1], clamped to the keys."""
    n = len(times)
    if n == 1:
        return np.zeros(len(ts), dtype=np.int64), np.zeros(len(ts))
    i = np.clip(np.searchsorted(times, ts, side="right") - 1, 0, n - 2)
    u = np.clip((ts - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)
    return i, u


def _rows(times, values) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(times, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    if x.ndim != 1 or len(x) != len(y) or len(x) == 0:
        raise ValueError("one value per key, and at least one key")
    if np.any(np.diff(x) <= 0):
        raise ValueError("key times must be strictly increasing")
    return x, y


def _at_keys(x: np.ndarray, y: np.ndarray, ts: np.ndarray, i: np.ndarray, u: np.ndarray, between: np.ndarray) -> np.ndarray:
    """``between`` where ``t`` is strictly between two keys, and the key's own value (bit for bit) where it is at or beyond one."""
    if len(x) == 1:
        return np.repeat(y[:1], len(ts), axis=0)
    out = np.where((u <= 0.0)[:, None], y[i], between)
    return np.where((u >= 1.0)[:, None], y[np.minimum(i + 1, len(x) - 1)], out)


# -- the scalar and vector modes: values at many times at once (rows: times, columns: components) --------
def step(times, values, ts) -> np.ndarray:
    x, y = _rows(times, values)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    return y[np.clip(np.searchsorted(x, ts, side="right") - 1, 0, len(x) - 1)].copy()


def linear(times, values, ts) -> np.ndarray:
    x, y = _rows(times, values)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    if len(x) == 1:
        return np.repeat(y[:1], len(ts), axis=0)
    i, u = segments(x, ts)
    return _at_keys(x, y, ts, i, u, y[i] + (y[i + 1] - y[i]) * u[:, None])


def natural_second_derivatives(times, values) -> np.ndarray:
    """``M_i = S''(x_i)`` of the natural cubic spline through the keys (rows: keys, columns: components)."""
    x, y = _rows(times, values)
    n = len(x)
    m = np.zeros_like(y)
    if n < 3:
        return m  # a line: no curvature anywhere
    h = np.diff(x)
    delta = np.diff(y, axis=0) / h[:, None]
    # Inner keys 1..n-2: h_{i-1} M_{i-1} + 2(h_{i-1}+h_i) M_i + h_i M_{i+1} = 6(Δ_i − Δ_{i-1}), M_0 = M_{n-1} = 0.
    sub = h[1:-1]  # row j's coefficient of M_j (j >= 1), i.e. h_j
    diag = 2.0 * (h[:-1] + h[1:])
    sup = h[1:-1]  # row j's coefficient of M_{j+2} (j <= k-2), i.e. h_{j+1}
    rhs = 6.0 * (delta[1:] - delta[:-1])
    # Thomas algorithm: forward elimination, back substitution (diagonally dominant, so stable).
    k = len(diag)
    c = np.zeros(k)
    d = np.zeros_like(rhs)
    c[0] = sup[0] / diag[0] if k > 1 else 0.0
    d[0] = rhs[0] / diag[0]
    for j in range(1, k):
        denom = diag[j] - sub[j - 1] * c[j - 1]
        c[j] = sup[j] / denom if j < k - 1 else 0.0
        d[j] = (rhs[j] - sub[j - 1] * d[j - 1]) / denom
    inner = np.zeros_like(rhs)
    inner[-1] = d[-1]
    for j in range(k - 2, -1, -1):
        inner[j] = d[j] - c[j] * inner[j + 1]
    m[1:-1] = inner
    return m


def natural_cubic_coefficients(times, values) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The coefficients (a_i, b_i, c_i, d_i) of every segment: S(x) = a + b(x−x_i) + c(x−x_i)² + d(x−x_i)³."""
    x, y = _rows(times, values)
    m = natural_second_derivatives(x, y)
    h = np.diff(x)[:, None]
    a = y[:-1]
    b = (y[1:] - y[:-1]) / h - h * (2.0 * m[:-1] + m[1:]) / 6.0
    c = m[:-1] / 2.0
    d = (m[1:] - m[:-1]) / (6.0 * h)
    return a, b, c, d


def natural_cubic(times, values, ts) -> np.ndarray:
    x, y = _rows(times, values)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    if len(x) == 1:
        return np.repeat(y[:1], len(ts), axis=0)
    i, u = segments(x, ts)
    a, b, c, d = natural_cubic_coefficients(x, y)
    s = np.clip(ts - x[i], 0.0, x[i + 1] - x[i])[:, None]
    return _at_keys(x, y, ts, i, u, a[i] + s * (b[i] + s * (c[i] + s * d[i])))


def catmull_rom_tangents(times, values) -> np.ndarray:
    """``m_i``: the centred difference across each inner key, the one-sided difference at the ends."""
    x, y = _rows(times, values)
    m = np.zeros_like(y)
    if len(x) < 2:
        return m
    m[0] = (y[1] - y[0]) / (x[1] - x[0])
    m[-1] = (y[-1] - y[-2]) / (x[-1] - x[-2])
    if len(x) > 2:
        m[1:-1] = (y[2:] - y[:-2]) / (x[2:] - x[:-2])[:, None]
    return m


def catmull_rom(times, values, ts) -> np.ndarray:
    x, y = _rows(times, values)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    if len(x) == 1:
        return np.repeat(y[:1], len(ts), axis=0)
    i, u = segments(x, ts)
    m = catmull_rom_tangents(x, y)
    h = (x[i + 1] - x[i])[:, None]
    uu = u[:, None]
    u2, u3 = uu * uu, uu * uu * uu
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + uu, -2 * u3 + 3 * u2, u3 - u2
    return _at_keys(x, y, ts, i, u, h00 * y[i] + h10 * h * m[i] + h01 * y[i + 1] + h11 * h * m[i + 1])


def hermite(times, values, in_tangents, out_tangents, ts) -> np.ndarray:
    """The cubic Hermite spline of the keys with their own in- and out-tangents (per unit of time)."""
    x, y = _rows(times, values)
    a = np.asarray(in_tangents, dtype=np.float64).reshape(y.shape)
    b = np.asarray(out_tangents, dtype=np.float64).reshape(y.shape)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    if len(x) == 1:
        return np.repeat(y[:1], len(ts), axis=0)
    i, u = segments(x, ts)
    h = (x[i + 1] - x[i])[:, None]
    uu = u[:, None]
    u2, u3 = uu * uu, uu * uu * uu
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + uu, -2 * u3 + 3 * u2, u3 - u2
    return _at_keys(x, y, ts, i, u, h00 * y[i] + h10 * h * b[i] + h01 * y[i + 1] + h11 * h * a[i + 1])


_MODES = {"step": step, "linear": linear, "cubic": natural_cubic, "catmull_rom": catmull_rom}


def interpolate(mode: str, times, values, ts, in_tangents=None, out_tangents=None) -> np.ndarray:
    """The keys' values at the times ``ts`` (one row each) under ``mode`` (one of `MODES`; ``hermite``
    takes the keys' tangents)."""
    if mode == "hermite":
        if in_tangents is None or out_tangents is None:
            raise ValueError("hermite interpolation needs every key's in_tangent and out_tangent")
        return hermite(times, values, in_tangents, out_tangents, ts)
    return _MODES[mode](times, values, ts)


# -- rotations ----------------------------------------------------------------------------------
def normalize_quaternion(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if not n > 1e-12:
        raise ValueError("a rotation quaternion must be non-zero")
    return q / n


def slerp(q0, q1, u: float) -> np.ndarray:
    """Spherical linear interpolation, shortest path, unit length; ``u`` in [0, 1]."""
    a, b = normalize_quaternion(q0), normalize_quaternion(q1)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 1.0 - 1e-12:
        out = a + (b - a) * u  # nearly the same rotation: the chord is the arc
    else:
        theta = math.acos(dot)
        s = math.sin(theta)
        out = (math.sin((1.0 - u) * theta) / s) * a + (math.sin(u * theta) / s) * b
    return out / np.linalg.norm(out)


def slerp_keys(times, quaternions, ts, hold: bool = False) -> np.ndarray:
    """The rotations at the times ``ts`` (one row each): slerp between the keys around each time
    (``hold``: the last key at or before it)."""
    x, q = _rows(times, quaternions)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    if hold or len(x) == 1:
        return np.array([normalize_quaternion(r) for r in step(x, q, ts)])
    i, u = segments(x, ts)
    return np.array([slerp(q[a], q[a + 1], b) for a, b in zip(i, u, strict=True)])


def quaternion_matrix(q) -> np.ndarray:
    """The 3×3 rotation of the unit quaternion ``[x, y, z, w]``."""
    x, y, z, w = normalize_quaternion(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quaternion(r) -> np.ndarray:
    """The unit quaternion ``[x, y, z, w]`` of a 3×3 rotation (Shepperd's method: the largest pivot)."""
    r = np.asarray(r, dtype=np.float64)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    return normalize_quaternion(q)


# -- affine matrices ----------------------------------------------------------------------------
def polar_decomposition(m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation, unit quaternion, symmetric stretch S) with ``M = T·R·S`` for an affine 4×4 ``m``.

    From the SVD ``A = U Σ Vᵀ`` of the upper 3×3: ``R = U Vᵀ``, ``S = V Σ Vᵀ``. A
    mirroring matrix (det < 0) keeps a proper rotation and puts the reflection
    into the stretch (``R → −R``, ``S → −S``).
    """
    m = np.asarray(m, dtype=np.float64)
    u, sigma, vt = np.linalg.svd(m[:3, :3])
    r = u @ vt
    s = vt.T @ np.diag(sigma) @ vt
    if np.linalg.det(r) < 0:
        r, s = -r, -s
    return m[:3, 3].copy(), matrix_quaternion(r), s


def affine_matrix(translate, quaternion, stretch) -> np.ndarray:
    """The 4×4 ``T·R·S``: stretch (or scale) first, then rotate, then translate."""
    out = np.eye(4)
    out[:3, :3] = quaternion_matrix(quaternion) @ np.asarray(stretch, dtype=np.float64)
    out[:3, 3] = translate
    return out


# -- many times at once (the shutter's probes: worker/motion_blur.py) ---------------------------------
def slerp_rows(times, quaternions, ts, hold: bool = False) -> np.ndarray:
    """`slerp_keys` vectorised over the times ``ts``: the same rotations (the same operations, to rounding), one row
    each, without a Python call per time."""
    x, q = _rows(times, quaternions)
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    norms = np.sqrt((q * q).sum(1))
    if not np.all(norms > 1e-12):
        raise ValueError("a rotation quaternion must be non-zero")
    q = q / norms[:, None]
    if hold or len(x) == 1:
        return q[np.clip(np.searchsorted(x, ts, side="right") - 1, 0, len(x) - 1)]
    i, u = segments(x, ts)
    return slerp_between(q[i], q[i + 1], u)


def slerp_between(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """`slerp` of unit quaternions a, b (..., n, 4) at the fractions u (n,), element by element."""
    dot = (a * b).sum(-1)
    b = np.where((dot < 0.0)[..., None], -b, b)
    dot = np.abs(dot)
    near = dot > 1.0 - 1e-12  # nearly the same rotation: the chord is the arc
    theta = np.arccos(np.where(near, 0.0, dot))
    s = np.where(near, 1.0, np.sin(theta))
    arc = (np.sin((1.0 - u) * theta) / s)[..., None] * a + (np.sin(u * theta) / s)[..., None] * b
    out = np.where(near[..., None], a + (b - a) * u[..., None], arc)
    return out / np.sqrt((out * out).sum(-1))[..., None]


def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """`quaternion_matrix` of each row of ``q`` (..., 4): (..., 3, 3)."""
    q = q / np.sqrt((q * q).sum(-1))[..., None]
    x, y, z, w = (q[..., c] for c in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
