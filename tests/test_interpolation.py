"""Each interpolation mode against its closed form, at and between keys (service/scene/interpolation.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from service.scene import interpolation as ip

RNG = np.random.default_rng(14)
TIMES = np.array([1.0, 2.5, 4.0, 7.0, 8.0, 12.0])
VALUES = RNG.normal(size=(len(TIMES), 3))


@pytest.mark.parametrize("mode", ip.MODES)
def test_every_mode_gives_each_keys_value_bit_for_bit_and_holds_outside_the_keys(mode):
    kw = {"in_tangents": 0.3 * VALUES, "out_tangents": -VALUES} if mode == "hermite" else {}
    one = {k: v[:1] for k, v in kw.items()}
    out = ip.interpolate(mode, TIMES, VALUES, TIMES, **kw)
    assert np.array_equal(out, VALUES)
    assert np.array_equal(ip.interpolate(mode, TIMES, VALUES, [-5.0, 0.999], **kw)[0], VALUES[0])
    assert np.array_equal(ip.interpolate(mode, TIMES, VALUES, [12.001, 99.0], **kw), np.stack([VALUES[-1]] * 2))
    assert np.array_equal(ip.interpolate(mode, [3.0], VALUES[:1], [0.0, 3.0, 9.0], **one), np.stack([VALUES[0]] * 3))


def test_step_holds_the_last_key_at_or_before_t():
    ts = np.array([1.0, 2.4999, 2.5, 3.9, 7.5, 11.99])
    expected = VALUES[[0, 0, 1, 1, 3, 4]]
    assert np.array_equal(ip.step(TIMES, VALUES, ts), expected)


def test_linear_is_the_closed_form_between_keys():
    ts = np.array([1.75, 3.25, 5.5, 7.9, 10.0])
    i = np.searchsorted(TIMES, ts) - 1
    u = (ts - TIMES[i]) / (TIMES[i + 1] - TIMES[i])
    expected = VALUES[i] * (1 - u[:, None]) + VALUES[i + 1] * u[:, None]
    np.testing.assert_allclose(ip.linear(TIMES, VALUES, ts), expected, rtol=0, atol=1e-14)
    # Exact in binary: halfway between 0 and 1 is 0.5.
    assert ip.linear([0.0, 4.0], [[0.0], [1.0]], [2.0])[0, 0] == 0.5


def test_natural_cubic_matches_the_hand_solved_spline_through_three_keys():
    # Keys (0, 0), (1, 1), (2, 0): 4·M1 = 6·(−1 − 1), M1 = −3; on [0, 1] S(x) = 1.5x − 0.5x³.
    x = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(ip.natural_cubic([0, 1, 2], [[0], [1], [0]], x)[:, 0], 1.5 * x - 0.5 * x**3, atol=1e-14)
    np.testing.assert_allclose(ip.natural_cubic([0, 1, 2], [[0], [1], [0]], 2 - x)[:, 0], 1.5 * x - 0.5 * x**3, atol=1e-14)


def test_natural_cubic_is_c2_with_zero_curvature_at_the_ends():
    a, b, c, d = ip.natural_cubic_coefficients(TIMES, VALUES)
    h = np.diff(TIMES)[:, None]
    value_end = a + b * h + c * h**2 + d * h**3  # each segment's value, slope and curvature at its right end
    slope_end = b + 2 * c * h + 3 * d * h**2
    curv_end = 2 * c + 6 * d * h
    np.testing.assert_allclose(value_end, VALUES[1:], atol=1e-12)
    np.testing.assert_allclose(slope_end[:-1], b[1:], atol=1e-12)  # S' continuous at inner keys
    np.testing.assert_allclose(curv_end[:-1], 2 * c[1:], atol=1e-12)  # S'' continuous at inner keys
    np.testing.assert_allclose(2 * c[0], 0.0, atol=1e-12)  # natural: S''(x_0) = 0
    np.testing.assert_allclose(curv_end[-1], 0.0, atol=1e-12)  # S''(x_n) = 0


def test_natural_cubic_equals_scipys_natural_spline_between_keys():
    ts = np.linspace(0.5, 12.5, 97)
    reference = CubicSpline(TIMES, VALUES, bc_type="natural")(np.clip(ts, TIMES[0], TIMES[-1]))
    np.testing.assert_allclose(ip.natural_cubic(TIMES, VALUES, ts), reference, rtol=1e-12, atol=1e-12)


def test_natural_cubic_reproduces_what_it_should_exactly():
    # A cubic is reproduced where it meets the natural end conditions: S'' = 0 at both ends makes
    # a single cubic's S'' (linear) vanish everywhere, so a line; and any piecewise cubic that is
    # C2 with S'' = 0 at the ends (a natural spline, here scipy's) is given back from its knots.
    ts = np.linspace(TIMES[0], TIMES[-1], 41)
    line = 3.0 * TIMES - 2.0
    np.testing.assert_allclose(ip.natural_cubic(TIMES, line, ts)[:, 0], 3.0 * ts - 2.0, atol=1e-12)
    # Two keys: the straight line between them.
    np.testing.assert_allclose(ip.natural_cubic([0, 2], [[1.0], [5.0]], [0.5, 1.0])[:, 0], [2.0, 3.0], atol=1e-15)
    knots = np.array([0.0, 1.0, 3.0, 4.0])
    spline = CubicSpline(knots, [0.0, 2.0, -1.0, 0.5], bc_type="natural")
    dense = np.linspace(0.0, 4.0, 33)
    np.testing.assert_allclose(ip.natural_cubic(knots, spline(knots), dense)[:, 0], spline(dense), atol=1e-12)


def test_catmull_rom_passes_the_keys_with_the_centred_difference_tangents():
    m = ip.catmull_rom_tangents(TIMES, VALUES)
    for k in range(1, len(TIMES) - 1):
        np.testing.assert_allclose(m[k], (VALUES[k + 1] - VALUES[k - 1]) / (TIMES[k + 1] - TIMES[k - 1]))
        eps = 1e-6
        left = (ip.catmull_rom(TIMES, VALUES, [TIMES[k]])[0] - ip.catmull_rom(TIMES, VALUES, [TIMES[k] - eps])[0]) / eps
        right = (ip.catmull_rom(TIMES, VALUES, [TIMES[k] + eps])[0] - ip.catmull_rom(TIMES, VALUES, [TIMES[k]])[0]) / eps
        np.testing.assert_allclose(left, m[k], atol=1e-4)  # C1: both sides have the key's tangent
        np.testing.assert_allclose(right, m[k], atol=1e-4)


def test_catmull_rom_on_uniform_keys_is_the_textbook_matrix_form():
    p = RNG.normal(size=(4, 2))
    u = np.linspace(0, 1, 9)
    # 0.5·[1 u u² u³]·[[0,2,0,0],[−1,0,1,0],[2,−5,4,−1],[−1,3,−3,1]]·P on the middle segment.
    basis = np.array([[0, 2, 0, 0], [-1, 0, 1, 0], [2, -5, 4, -1], [-1, 3, -3, 1]]) * 0.5
    expected = np.stack([np.array([1, t, t * t, t**3]) @ basis @ p for t in u])
    np.testing.assert_allclose(ip.catmull_rom([0, 1, 2, 3], p, 1 + u), expected, atol=1e-14)


def _random_quaternion() -> np.ndarray:
    q = RNG.normal(size=4)
    return q / np.linalg.norm(q)


def test_slerp_is_unit_length_and_the_closed_form_about_one_axis():
    half = math.radians(90) / 2
    q0, q1 = [0, 0, 0, 1], [0, 0, math.sin(half), math.cos(half)]  # 0° and 90° about z
    for u in np.linspace(0, 1, 11):
        q = ip.slerp(q0, q1, u)
        np.testing.assert_allclose(q, [0, 0, math.sin(u * half), math.cos(u * half)], atol=1e-14)
    for _ in range(50):
        a, b = _random_quaternion(), _random_quaternion()
        for u in (0.0, 0.3, 0.5, 0.9, 1.0):
            assert abs(np.linalg.norm(ip.slerp(a, b, u)) - 1.0) < 1e-14


def test_slerp_takes_the_shortest_path():
    for _ in range(50):
        a, b = _random_quaternion(), _random_quaternion()
        # q and −q are one rotation: the path does not depend on the sign, and it is the shorter arc.
        for u in (0.25, 0.5, 0.75):
            r1, r2 = ip.slerp(a, b, u), ip.slerp(a, -b, u)
            assert min(np.linalg.norm(r1 - r2), np.linalg.norm(r1 + r2)) < 1e-12
        ra, rb = Rotation.from_quat(a), Rotation.from_quat(b)
        total = (ra.inv() * rb).magnitude()  # the rotation angle between them, in [0, π]
        mid = Rotation.from_quat(ip.slerp(a, b, 0.5))
        np.testing.assert_allclose((ra.inv() * mid).magnitude(), total / 2, atol=1e-9)
        np.testing.assert_allclose((mid.inv() * rb).magnitude(), total / 2, atol=1e-9)


def test_quaternion_and_matrix_round_trip():
    for _ in range(50):
        q = _random_quaternion()
        r = ip.quaternion_matrix(q)
        np.testing.assert_allclose(r, Rotation.from_quat(q).as_matrix(), atol=1e-12)  # [x, y, z, w], scipy's order too
        back = ip.matrix_quaternion(r)
        assert min(np.linalg.norm(back - q), np.linalg.norm(back + q)) < 1e-12


def test_polar_decomposition_gives_back_the_matrix_and_a_rotation():
    for _ in range(20):
        m = np.eye(4)
        m[:3, :3] = Rotation.random(random_state=RNG.integers(1 << 30)).as_matrix() @ np.diag(RNG.uniform(0.2, 3, 3))
        m[:3, 3] = RNG.normal(size=3)
        if RNG.random() < 0.3:
            m[:3, 0] *= -1  # a mirror
        t, q, s = ip.polar_decomposition(m)
        np.testing.assert_allclose(ip.affine_matrix(t, q, s), m, atol=1e-12)
        np.testing.assert_allclose(s, s.T, atol=1e-12)


def test_slerp_keys_interpolates_rotations_between_keys_and_holds_under_step():
    qs = [Rotation.from_euler("y", a, degrees=True).as_quat() for a in (0, 90, 100)]
    out = ip.slerp_keys([0, 10, 20], qs, [5.0, 15.0, 25.0])
    angles = Rotation.from_quat(out).as_euler("yxz", degrees=True)[:, 0]
    np.testing.assert_allclose(angles, [45, 95, 100], atol=1e-9)
    held = ip.slerp_keys([0, 10, 20], qs, [5.0, 15.0], hold=True)
    np.testing.assert_allclose(Rotation.from_quat(held).as_euler("yxz", degrees=True)[:, 0], [0, 90], atol=1e-9)


def test_hermite_reproduces_a_cubic_from_its_values_and_derivatives():
    """A cubic sampled with its exact derivative as both tangents is the cubic itself, between and at the keys."""
    c = np.array([0.3, -1.2, 0.45, 0.07])  # f(t) = c0 + c1 t + c2 t² + c3 t³
    keys = np.array([0.0, 0.7, 2.0, 2.5])
    f = np.polynomial.polynomial.polyval(keys, c)[:, None]
    df = np.polynomial.polynomial.polyval(keys, np.polynomial.polynomial.polyder(c))[:, None]
    ts = np.linspace(0.0, 2.5, 41)
    got = ip.hermite(keys, f, df, df, ts)[:, 0]
    np.testing.assert_allclose(got, np.polynomial.polynomial.polyval(ts, c), rtol=0, atol=1e-12)


def test_hermite_with_broken_tangents_is_the_bezier_of_its_segment():
    """Distinct in- and out-tangents (glTF's CUBICSPLINE): each segment is the Bézier curve with control
    points p_i, p_i + h·b_i/3, p_{i+1} − h·a_{i+1}/3, p_{i+1} (de Casteljau, written independently)."""
    keys = np.array([1.0, 2.5, 4.0])
    p = RNG.normal(size=(3, 2))
    a, b = RNG.normal(size=(3, 2)), RNG.normal(size=(3, 2))
    for i, u in [(0, 0.25), (0, 0.5), (1, 0.1), (1, 0.9)]:
        h = keys[i + 1] - keys[i]
        ctrl = [p[i], p[i] + h * b[i] / 3, p[i + 1] - h * a[i + 1] / 3, p[i + 1]]
        while len(ctrl) > 1:
            ctrl = [(1 - u) * ctrl[k] + u * ctrl[k + 1] for k in range(len(ctrl) - 1)]
        t = keys[i] + u * h
        np.testing.assert_allclose(ip.interpolate("hermite", keys, p, [t], in_tangents=a, out_tangents=b)[0], ctrl[0], atol=1e-12)
    with pytest.raises(ValueError, match="in_tangent"):
        ip.interpolate("hermite", keys, p, [1.5])
