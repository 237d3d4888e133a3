"""Spectral inputs: blackbody white, constant reflectance, the published sRGB matrix, spectra in the contract, EXR chromaticities."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, spectra, validate_scene
from tests.scenes import scene

# IEC 61966-2-1 (sRGB), XYZ → linear RGB, as published to four decimals
PUBLISHED_SRGB = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]])


def test_xyz_to_rgb_matrix_is_the_published_srgb_matrix():
    np.testing.assert_allclose(spectra.xyz_to_rgb_matrix(), PUBLISHED_SRGB, atol=6e-4)


def test_blackbody_6504k_normalised_is_near_white():
    """6504 K lies 0.003 in xy from D65 (0.3135, 0.3237 vs 0.3127, 0.3290): within 5 % of (1, 1, 1) per channel."""
    rgb = np.array(spectra.blackbody_rgb(6504.0))
    np.testing.assert_allclose(rgb, 1.0, atol=0.05)
    lum = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
    assert abs(lum - 1.0) < 1e-3  # normalised to luminance 1
    warm, cool = spectra.blackbody_rgb(3000.0), spectra.blackbody_rgb(12000.0)
    assert warm[0] > warm[1] > warm[2] and cool[2] > cool[1] > cool[0]


def test_constant_reflectance_of_one_is_white_and_of_half_is_grey():
    assert spectra.reflectance_spectrum_rgb([[380, 1.0], [780, 1.0]]) == pytest.approx((1.0, 1.0, 1.0), abs=1e-12)
    assert spectra.reflectance_spectrum_rgb([[380, 0.5], [780, 0.5]]) == pytest.approx((0.5, 0.5, 0.5), abs=1e-12)


def test_saturated_reflectance_is_clamped_into_the_unit_cube():
    rgb = spectra.reflectance_spectrum_rgb([[400, 0], [519, 0], [520, 1], [530, 1], [531, 0], [700, 0]])
    assert min(rgb) >= 0.0 and max(rgb) <= 1.0 and rgb[1] > rgb[0]


def test_the_contract_turns_spectra_into_rgb_everywhere():
    d = scene(
        [
            {
                "type": "sphere",
                "emission": {"blackbody": 6504, "scale": 3},
                "material": {"type": "diffuse", "reflectance": {"spectrum": [[380, 1], [780, 1]]}},
            }
        ],
        lights=[{"type": "point", "position": [0, 2, 0], "intensity": {"spectrum": [[300, 2], [1000, 2]]}}],
        materials={"m": {"type": "blinn_phong", "kd": {"spectrum": [[380, 0.5], [780, 0.5]]}, "ks": 0.1}},
    )
    s = validate_scene(d)
    assert s.shapes[0].emission == pytest.approx(tuple(3 * np.array(spectra.blackbody_rgb(6504))))
    assert s.shapes[0].material.reflectance == pytest.approx((1.0, 1.0, 1.0))
    assert s.materials["m"].kd == pytest.approx((0.5, 0.5, 0.5))
    assert 0.2126 * s.lights[0].intensity[0] + 0.7152 * s.lights[0].intensity[1] + 0.0722 * s.lights[0].intensity[2] == pytest.approx(
        2, rel=1e-3
    )
    assert isinstance(s.shapes[0].emission, tuple)  # downstream sees RGB only


@pytest.mark.parametrize(
    "value, message",
    [
        ({"spectrum": [[400, 1.5], [700, 1]]}, r"shapes\[0\]\.material\.reflectance\.spectrum\[0\]\[1\]: 1\.5 must be in \[0, 1\]"),
        ({"spectrum": [[500, 1], [400, 1]]}, r"spectrum\[1\]\[0\]: wavelengths must increase"),
        ({"spectrum": [[100, 1], [400, 1]]}, r"spectrum\[0\]\[0\]: 100 nm is outside"),
    ],
)
def test_bad_reflectance_spectra_name_the_field(value, message):
    with pytest.raises(SceneError, match=message):
        validate_scene(scene([{"type": "sphere", "material": {"type": "diffuse", "reflectance": value}}]))


def test_bad_blackbody_names_the_field():
    with pytest.raises(SceneError, match=r"shapes\[0\]\.emission.*blackbody: 5 must be in"):
        validate_scene(scene([{"type": "sphere", "emission": {"blackbody": 5}}]))


def test_chromaticities_are_read_back_from_the_exr(tmp_path):
    from service.imaging.assemble import Image
    from service.imaging.exr import frame_metadata, read_exr, write_exr

    s = validate_scene(scene([{"type": "sphere"}]))
    h = w = 2
    image = Image(
        rgba=np.ones((h, w, 4), np.float32),
        depth=np.zeros((h, w), np.float32),
        normal=np.zeros((h, w, 3), np.float32),
        albedo=np.zeros((h, w, 3), np.float32),
        x0=0,
        y0=0,
        full_width=w,
        full_height=h,
        coverage=np.ones((h, w), np.float32),
    )
    write_exr(tmp_path / "f.exr", image, frame_metadata(s, 0.0, "test"))
    _, attrs = read_exr(tmp_path / "f.exr")
    np.testing.assert_allclose(attrs["chromaticities"], [0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290], atol=1e-6)
    assert "sRGB" in attrs["clfarm:colorspace"]


def _brute_force_xyz(pairs, light=None, step=0.002):
    """∫S·light·(x̄, ȳ, z̄)dλ on a 0.002 nm grid (the tables interpolated linearly), S 0 outside its samples."""
    lam, cmfs, d65 = spectra._tables()
    a = np.asarray(pairs, np.float64)
    grid = np.arange(a[0, 0], a[-1, 0] + step / 2, step)
    w = np.stack([np.interp(grid, lam, cmfs[:, i] * (d65 if light == "d65" else 1.0)) for i in range(3)], 1)
    return (np.interp(grid, a[:, 0], a[:, 1])[:, None] * w).sum(axis=0) * step


def test_a_sampled_spectrum_ends_where_its_samples_do():
    """A spectrum of 1 over 450-650 nm, where z̄ is 1.7 at 450: against a 0.002 nm brute force. Before, the plain 1 nm
    sum counted half a nanometre past each end: blue 2.6 % high (bench/scene_fuzz.py round 9)."""
    lam, cmfs, _ = spectra._tables()
    m = spectra.xyz_to_rgb_matrix()
    for pairs in ([[450, 1.0], [650, 1.0]], [[450, 0.9], [550, 0.1], [650, 0.9]], [[420.5, 0.3], [680.25, 2.0]]):
        want = m @ (_brute_force_xyz(pairs) / np.trapezoid(cmfs[:, 1], lam))
        np.testing.assert_allclose(spectra.emission_spectrum_rgb(pairs), want, rtol=2e-4)


def test_a_reflectance_spectrum_zero_outside_its_samples_is_mitsubas_rule():
    """``zero_outside`` (the Mitsuba importer's): 0 past 450 and 650 nm, not the end values held; against the brute
    force under D65, and clfarm's own rule (held) stays bluer and redder."""
    lam, _, d65 = spectra._tables()
    m = spectra.xyz_to_rgb_matrix()
    pairs = [[450, 0.9], [550, 0.1], [650, 0.9]]
    white = m @ (np.stack([np.trapezoid(spectra._tables()[1][:, i] * d65, lam) for i in range(3)]))
    want = (m @ _brute_force_xyz(pairs, "d65")) / white
    got = np.array(spectra.reflectance_spectrum_rgb(pairs, zero_outside=True))
    np.testing.assert_allclose(got, want, rtol=5e-4)
    held = np.array(spectra.reflectance_spectrum_rgb(pairs))
    assert held[2] > 1.5 * got[2] and held[0] > 1.1 * got[0]
    assert spectra.reflectance_spectrum_rgb([[360, 1.0], [830, 1.0]], zero_outside=True) == pytest.approx((1.0, 1.0, 1.0), abs=1e-12)
