"""Each exact mapping of the importers onto clfarm's materials, lights and cameras: the imported JSON's
fields, exact values; two renders against hand-written clfarm scenes, bit for bit; the refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from gltf_builder import quad_builder

from service.importers import FolderSource, ImportRefused, Options, import_bytes
from service.importers.mitsuba_plugins import mitsuba_blackbody_luminance
from service.scene import Limits, validate_scene
from service.scene.spectra import blackbody_rgb, emission_spectrum_rgb, planck, reflectance_spectrum_rgb


def _xml(body: str, tmp_path, **options):
    text = f'<scene version="3.0.0">\n{body}\n</scene>'
    return import_bytes("mitsuba", text.encode(), "s.xml", FolderSource(tmp_path), Limits(), Options(**options))


def _gltf(doc: dict, tmp_path, **options):
    return import_bytes("gltf", json.dumps(doc).encode(), "m.gltf", FolderSource(tmp_path), options=Options(**options))


# -- Mitsuba BSDFs ---------------------------------------------------------------------------------
def test_mitsuba_rough_bsdfs_map_field_for_field(tmp_path):
    body = """<bsdf type="roughconductor" id="cu"><string name="distribution" value="ggx"/><string name="material" value="Cu"/>
<float name="alpha" value="0.25"/><rgb name="specular_reflectance" value="0.9, 0.8, 0.7"/></bsdf>
<bsdf type="roughconductor" id="etak"><string name="distribution" value="ggx"/><rgb name="eta" value="0.2, 0.9, 1.1"/>
<rgb name="k" value="3.9, 2.4, 2.1"/><float name="alpha_u" value="0.05"/><float name="alpha_v" value="0.3"/></bsdf>
<bsdf type="roughconductor" id="none"><string name="distribution" value="ggx"/></bsdf>
<bsdf type="roughdielectric" id="glass"><string name="distribution" value="ggx"/><float name="alpha" value="0.1"/>
<string name="int_ior" value="water"/><float name="ext_ior" value="1.0"/></bsdf>
<bsdf type="thindielectric" id="pane"><float name="int_ior" value="1.6"/><rgb name="specular_transmittance" value="0.5"/></bsdf>
<bsdf type="roughplastic" id="plastic"><string name="distribution" value="ggx"/><float name="alpha" value="0.3"/>
<rgb name="diffuse_reflectance" value="0.1, 0.2, 0.3"/><boolean name="nonlinear" value="true"/></bsdf>
<bsdf type="twosided" id="both"><bsdf type="roughconductor"><string name="distribution" value="ggx"/>
<string name="material" value="Ag"/></bsdf></bsdf>
<emitter type="constant"/>"""
    r = _xml(body, tmp_path)
    m = r.scene["materials"]
    assert m["cu"] == {"type": "rough_conductor", "alpha": 0.25, "material": "Cu", "specular_reflectance": [0.9, 0.8, 0.7]}
    assert m["etak"] == {
        "type": "rough_conductor",
        "alpha_u": 0.05,
        "alpha_v": 0.3,
        "eta": [0.2, 0.9, 1.1],
        "k": [3.9, 2.4, 2.1],
        "specular_reflectance": [1.0, 1.0, 1.0],
    }
    # Mitsuba's material "none" (its default): F = 1 at every angle
    assert m["none"] == {"type": "rough_conductor", "alpha": 0.1, "base_color": [1.0, 1.0, 1.0], "specular_reflectance": [1.0, 1.0, 1.0]}
    assert m["glass"] == {
        "type": "rough_dielectric",
        "alpha": 0.1,
        "int_ior": 1.333,
        "ext_ior": 1.0,
        "specular_reflectance": [1.0, 1.0, 1.0],
        "specular_transmittance": [1.0, 1.0, 1.0],
    }
    assert m["pane"] == {
        "type": "thin_dielectric",
        "int_ior": 1.6,
        "ext_ior": 1.000277,
        "specular_reflectance": [1.0, 1.0, 1.0],
        "specular_transmittance": [0.5, 0.5, 0.5],
    }
    assert m["plastic"] == {
        "type": "rough_plastic",
        "alpha": 0.3,
        "diffuse_reflectance": [0.1, 0.2, 0.3],
        "specular_reflectance": [1.0, 1.0, 1.0],
        "int_ior": 1.49,
        "ext_ior": 1.000277,
        "nonlinear": True,
    }
    assert m["both"] == {
        "type": "two_sided",
        "bsdf": {"type": "rough_conductor", "alpha": 0.1, "material": "Ag", "specular_reflectance": [1.0, 1.0, 1.0]},
    }
    # ggx given: exact, no other warning (the scalar-alpha rough plastic is exact: its coat tabulated as Mitsuba's)
    assert all("anisotropic" in x or "no sensor" in x for x in r.warnings)
    assert not any('id="plastic"' in x for x in r.warnings)
    assert any("anisotropic" in x and 'id="etak"' in x for x in r.warnings)
    validate_scene(r.scene)


PLASTICS = """<bsdf type="plastic" id="smooth"><rgb name="diffuse_reflectance" value="0.1, 0.2, 0.3"/>
<float name="int_ior" value="1.6"/><boolean name="nonlinear" value="true"/></bsdf>
<bsdf type="plastic" id="tex"><texture type="checkerboard" name="diffuse_reflectance">
<rgb name="color0" value="0.9, 0.1, 0.1"/><rgb name="color1" value="0.1, 0.1, 0.9"/></texture></bsdf>
<bsdf type="roughplastic" id="roughtex"><string name="distribution" value="ggx"/><float name="alpha" value="0.2"/>
<texture type="checkerboard" name="diffuse_reflectance"><rgb name="color0" value="0.8"/><rgb name="color1" value="0.2"/></texture></bsdf>
<bsdf type="twosided" id="both"><bsdf type="plastic"/></bsdf>
<bsdf type="roughplastic" id="flat"><string name="distribution" value="ggx"/><float name="alpha" value="0"/></bsdf>
<emitter type="constant"/>"""


def test_mitsuba_plastics_map_exactly(tmp_path):
    """plastic is clfarm's plastic (no warning); a textured diffuse_reflectance stays a texture (no stand-in)."""
    r = _xml(PLASTICS, tmp_path)
    m = r.scene["materials"]
    coat = {"specular_reflectance": [1.0, 1.0, 1.0], "ext_ior": 1.000277}
    assert m["smooth"] == {"type": "plastic", "diffuse_reflectance": [0.1, 0.2, 0.3], "int_ior": 1.6, "nonlinear": True, **coat}
    assert m["tex"]["type"] == "plastic" and m["tex"]["diffuse_reflectance"]["type"] == "checkerboard"
    assert m["tex"]["diffuse_reflectance"]["color0"] == [0.9, 0.1, 0.1]
    assert m["roughtex"]["type"] == "rough_plastic" and m["roughtex"]["alpha"] == 0.2
    assert m["roughtex"]["diffuse_reflectance"]["type"] == "checkerboard"
    assert m["both"] == {"type": "two_sided", "bsdf": {"type": "plastic", "diffuse_reflectance": [0.5] * 3, "int_ior": 1.49, **coat}}
    assert m["flat"]["type"] == "plastic"  # alpha 0: the smooth plastic, with a warning
    for ident in ("smooth", "tex", "both"):
        assert not any(f'id="{ident}"' in w for w in r.warnings), r.warnings
    assert not any("blinn_phong" in w for w in r.warnings)
    assert any('id="flat"' in w and "rendered as the smooth plastic" in w for w in r.warnings)
    validate_scene(r.scene)


def test_mitsuba_distribution_is_kept_and_smooth_alpha_warns(tmp_path):
    body = """<bsdf type="roughconductor" id="a"><float name="alpha" value="0"/></bsdf>
<bsdf type="roughconductor" id="b"><float name="alpha" value="0.2"/><boolean name="sample_visible" value="false"/></bsdf>
<bsdf type="roughdielectric" id="c"><string name="distribution" value="GGX"/><float name="alpha" value="0.2"/></bsdf>
<bsdf type="roughplastic" id="d"><string name="distribution" value="beckmann"/><float name="alpha" value="0.3"/></bsdf>
<emitter type="constant"/>"""
    r = _xml(body, tmp_path)
    m = r.scene["materials"]
    assert m["a"] == {"type": "mirror", "reflectance": [1.0, 1.0, 1.0], "two_sided": False}  # one-sided, as Mitsuba's
    assert any("alpha below 1e-4: rendered as the smooth conductor" in w for w in r.warnings)
    # Mitsuba's default is beckmann; ggx (any case, as Mitsuba reads it) is clfarm's default; sample_visible: no warning
    assert m["b"]["distribution"] == "beckmann" and m["b"]["alpha"] == 0.2
    assert "distribution" not in m["c"] and m["c"]["type"] == "rough_dielectric"
    assert m["d"]["distribution"] == "beckmann" and m["d"]["type"] == "rough_plastic"
    assert not any("distribution" in w or "sample_visible" in w or "line 3" in w or "line 4" in w for w in r.warnings), r.warnings
    validate_scene(r.scene)
    with pytest.raises(ImportRefused, match=r"roughconductor.*distribution 'phong' must be"):
        _xml('<shape type="sphere"><bsdf type="roughconductor"><string name="distribution" value="phong"/></bsdf></shape>', tmp_path)


def test_mitsuba_spectra_and_blackbody_become_rgb(tmp_path):
    body = """<shape type="sphere"><bsdf type="diffuse"><spectrum name="reflectance" value="400:0.2, 550:0.5, 700:0.9"/></bsdf>
<emitter type="area"><spectrum name="radiance" type="blackbody"><float name="temperature" value="3000"/></spectrum></emitter></shape>
<emitter type="point"><spectrum name="intensity" value="450:2, 650:4"/></emitter>"""
    r = _xml(body, tmp_path)
    sphere = r.scene["shapes"][0]
    want = reflectance_spectrum_rgb([[400, 0.2], [550, 0.5], [700, 0.9]], zero_outside=True)  # Mitsuba's rule (next test)
    assert sphere["material"]["reflectance"] == pytest.approx(list(want))
    lam = np.arange(360.0, 831.0)
    y = float(planck(lam, 3000.0) * 1e-9 @ _ybar(lam)) / _ybar(lam).sum()  # Mitsuba's per-nm Planck radiance, its luminance
    assert mitsuba_blackbody_luminance(3000.0) == pytest.approx(y, rel=1e-12)
    assert sphere["emission"] == pytest.approx(list(blackbody_rgb(3000.0, y)))
    assert r.scene["lights"][0]["intensity"] == pytest.approx(list(emission_spectrum_rgb([[450, 2], [650, 4]])))
    assert sum("spectrum of" in w for w in r.warnings) == 3
    with pytest.raises(ImportRefused, match="blackbody needs a temperature"):
        _xml('<emitter type="point"><spectrum name="intensity" type="blackbody"/></emitter>', tmp_path)
    with pytest.raises(ImportRefused, match="not a wavelength:value pair"):
        _xml('<emitter type="point"><spectrum name="intensity" value="450:2, 650"/></emitter>', tmp_path)
    with pytest.raises(ImportRefused, match=r"spectrum\[1\]\[0\]"):  # spectra's own check, named
        _xml('<emitter type="point"><spectrum name="intensity" value="450:2, 1650:1"/></emitter>', tmp_path)
    with pytest.raises(ImportRefused, match="complex index"):
        _xml('<bsdf type="conductor" id="c"><spectrum name="eta" value="450:2, 650:1"/></bsdf>', tmp_path)


def test_a_mitsuba_reflectance_spectrum_is_zero_outside_its_samples(tmp_path):
    """Mitsuba 3 takes a sampled spectrum as 0 outside its samples (bench/scene_fuzz.py round 9, 9001 and 9032: a
    450-650 nm reflectance, 0.9 at both ends, rendered 1.04 of Mitsuba's blue with the end values held). Against a
    0.01 nm brute force under D65 (0 past the ends), and against Mitsuba's own RGB of it where Mitsuba is installed."""
    from service.scene.spectra import _tables, xyz_to_rgb_matrix

    pairs = [[450, 0.9], [550, 0.1], [650, 0.9]]
    body = """<bsdf type="diffuse" id="d"><spectrum name="reflectance" value="450:0.9, 550:0.1, 650:0.9"/></bsdf>
<shape type="sphere"><ref id="d"/></shape><emitter type="constant"/>"""
    got = np.array(_xml(body, tmp_path).scene["materials"]["d"]["reflectance"])
    lam, cmfs, d65 = _tables()
    grid = np.arange(450.0, 650.005, 0.01)
    w = np.stack([np.interp(grid, lam, cmfs[:, i] * d65) for i in range(3)], 1)
    m = xyz_to_rgb_matrix()
    want = (m @ (np.interp(grid, *np.array(pairs).T)[:, None] * w).sum(axis=0) * 0.01) / (m @ (d65 @ cmfs))
    np.testing.assert_allclose(got, want, rtol=2e-3)
    assert got[2] < 0.5  # held ends: 0.88
    try:
        import mitsuba as mi
    except ImportError:
        return
    mi.set_variant("scalar_rgb")
    theirs = mi.traverse(mi.load_string(f'<scene version="3.0.0">{body.split(chr(10))[0]}</scene>'))["d.reflectance.value"]
    np.testing.assert_allclose(got, np.array(theirs), rtol=8e-3)  # Mitsuba's own 1000-step sum: within 0.6 %


def test_a_one_number_spectrum_on_a_mitsuba_emitter_is_a_flat_spectrum_not_white(tmp_path):
    """Mitsuba 3.9.1's RGB variants read ``<spectrum name="intensity" value="v"/>`` on an emitter as a flat spectrum
    (illuminant E), whose linear sRGB is the published sRGB matrix times XYZ (1, 1, 1): (1.2048, 0.9484, 0.9087) v;
    a float or an rgb stays white, and a reflectance's one-number spectrum its grey (bench/scene_fuzz.py round 9, 9013:
    a point light's value 199 rendered white, 0.85 / 1.07 / 1.11 of Mitsuba's means). Against that closed form, and
    Mitsuba's own value where installed."""
    body = """<emitter type="point"><spectrum name="intensity" value="2"/></emitter>
<emitter type="point"><float name="intensity" value="2"/></emitter>
<emitter type="constant"><spectrum name="radiance" value="0.5"/></emitter>
<shape type="sphere"><bsdf type="diffuse"><spectrum name="reflectance" value="0.5"/></bsdf>
<emitter type="area"><spectrum name="radiance" value="3"/></emitter></shape>"""
    r = _xml(body, tmp_path)
    e_white = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]]) @ np.ones(3)
    spectral, plain, sky = r.scene["lights"]
    np.testing.assert_allclose(spectral["intensity"], 2 * e_white, rtol=1e-3)
    assert plain["intensity"] == [2.0, 2.0, 2.0]
    np.testing.assert_allclose(sky["radiance"], 0.5 * e_white, rtol=1e-3)
    sphere = r.scene["shapes"][0]
    np.testing.assert_allclose(sphere["emission"], 3 * e_white, rtol=1e-3)
    assert sphere["material"]["reflectance"] == [0.5, 0.5, 0.5]
    try:
        import mitsuba as mi
    except ImportError:
        return
    mi.set_variant("scalar_rgb")
    p = mi.traverse(
        mi.load_string('<scene version="3.0.0"><emitter type="point" id="p"><spectrum name="intensity" value="2"/></emitter></scene>')
    )
    np.testing.assert_allclose(spectral["intensity"], np.array(p["p.intensity.value"]), rtol=5e-4)


def _ybar(lam):
    from service.scene.spectra import _tables

    wl, cmfs, _ = _tables()
    assert np.array_equal(wl, lam)
    return cmfs[:, 1]


# -- Mitsuba emitters and sensors ---------------------------------------------------------------------
def test_mitsuba_spot_directional_thinlens_orthographic(tmp_path):
    body = """<emitter type="spot"><transform name="to_world"><lookat origin="0,3,0" target="0,0,0" up="0,0,1"/></transform>
<float name="cutoff_angle" value="30"/><rgb name="intensity" value="5"/></emitter>
<emitter type="directional"><vector name="direction" value="0, -2, 0"/><rgb name="irradiance" value="3"/></emitter>
<sensor type="thinlens" id="lens"><float name="fov" value="35"/><string name="fov_axis" value="smaller"/>
<float name="aperture_radius" value="0.05"/><float name="focus_distance" value="4.5"/>
<transform name="to_world"><lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform></sensor>
<sensor type="orthographic" id="ortho"><transform name="to_world"><scale value="1.5"/>
<lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform></sensor>"""
    r = _xml(body, tmp_path)
    spot, sun = r.scene["lights"]
    assert spot["position"] == [0.0, 3.0, 0.0] and spot["direction"] == pytest.approx([0.0, -1.0, 0.0])
    assert (spot["cutoff_angle"], spot["beam_width"], spot["intensity"]) == (30.0, 22.5, [5.0, 5.0, 5.0])  # Mitsuba's ¾ default
    assert sun == {"type": "directional", "direction": [0.0, -1.0, 0.0], "irradiance": [3.0, 3.0, 3.0]}
    cam = r.scene["camera"]
    assert cam["type"] == "thin_lens" and (cam["fov"], cam["fov_axis"]) == (35.0, "smaller")
    assert (cam["aperture_radius"], cam["focus_distance"]) == (0.05, 4.5)
    assert not any(k in w for w in r.warnings for k in ("spot", "directional", "thinlens"))  # exact: no warning
    ortho = _xml(body, tmp_path, camera="ortho").scene["camera"]
    assert ortho["type"] == "orthographic" and ortho["scale"] == pytest.approx(1.5) and ortho["eye"] == pytest.approx([0, 0, 5])
    validate_scene(r.scene)
    with pytest.raises(ImportRefused, match="needs aperture_radius"):
        _xml('<sensor type="thinlens"><float name="fov" value="30"/></sensor>', tmp_path)
    with pytest.raises(ImportRefused, match="needs focus_distance > 0"):  # Mitsuba's default 0 focuses nowhere
        _xml('<sensor type="thinlens"><float name="fov" value="30"/><float name="aperture_radius" value="0.1"/></sensor>', tmp_path)


def test_mitsuba_scene_renders_as_the_hand_written_clfarm_scene_bit_for_bit(tmp_path):
    from farm_fixtures import render_in_process

    body = """<bsdf type="twosided" id="pl"><bsdf type="roughplastic"><string name="distribution" value="ggx"/>
<float name="alpha" value="0.2"/><rgb name="diffuse_reflectance" value="0.6, 0.3, 0.1"/></bsdf></bsdf>
<shape type="sphere"><float name="radius" value="0.8"/><bsdf type="roughconductor"><string name="distribution" value="ggx"/>
<string name="material" value="Au"/><float name="alpha" value="0.3"/></bsdf></shape>
<shape type="rectangle"><transform name="to_world"><matrix value="3 0 0 0  0 0 3 -0.8  0 -3 0 0  0 0 0 1"/></transform>
<ref id="pl"/></shape>
<emitter type="spot"><transform name="to_world"><lookat origin="0,3,0" target="0,0,0" up="0,0,1"/></transform>
<rgb name="intensity" value="20"/></emitter>
<sensor type="thinlens"><float name="fov" value="40"/><float name="aperture_radius" value="0.02"/><float name="focus_distance" value="4"/>
<transform name="to_world"><lookat origin="0,0.5,4" target="0,0,0" up="0,1,0"/></transform>
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="12"/><rfilter type="box"/></film>
<sampler type="independent"><integer name="sample_count" value="4"/></sampler></sensor>"""
    r = _xml(body, tmp_path)
    m = np.eye(4)
    m[:3, :3] = np.array([[3, 0, 0], [0, 0, 3], [0, -3, 0]])
    m[1, 3] = -0.8
    eye, target = np.array([0.0, 0.5, 4.0]), np.zeros(3)
    g = (target - eye) / np.linalg.norm(target - eye)
    left = np.cross([0, 1, 0], g)
    left /= np.linalg.norm(left)
    up = np.cross(g, left)
    by_hand = {
        "name": "s.xml",
        "materials": {
            "pl": {
                "type": "two_sided",
                "bsdf": {
                    "type": "rough_plastic",
                    "alpha": 0.2,
                    "diffuse_reflectance": [0.6, 0.3, 0.1],
                    "int_ior": 1.49,
                    "ext_ior": 1.000277,
                },
            }
        },
        "shapes": [
            {
                "type": "sphere",
                "radius": 0.8,
                "center": [0, 0, 0],
                "transform": [{"matrix": np.eye(4).tolist()}],
                "material": {"type": "rough_conductor", "alpha": 0.3, "material": "Au"},
            },
            {"type": "rectangle", "transform": [{"matrix": m.tolist()}], "material": "pl"},
        ],
        "lights": [
            {"type": "spot", "position": [0, 3, 0], "direction": [0, -1, 0], "intensity": [20] * 3, "cutoff_angle": 20, "beam_width": 15}
        ],
        "camera": {
            "type": "thin_lens",
            "eye": eye.tolist(),
            "target": (eye + g).tolist(),
            "up": up.tolist(),
            "fov": 40,
            "fov_axis": "x",
            "aperture_radius": 0.02,
            "focus_distance": 4,
            "near": 0.01,
            "far": 10000,
        },
        "film": {"width": 16, "height": 12, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": 4, "seed": 0, "sampler": "independent", "max_depth": Limits().max_depth, "rr_depth": 5},
    }
    ours, theirs = validate_scene(r.scene), validate_scene(by_hand)
    assert ours.canonical_json() == theirs.canonical_json()
    a, b = render_in_process(r.scene), render_in_process(by_hand)
    assert np.array_equal(a.rgba, b.rgba) and a.rgba[..., :3].max() > 0


# -- glTF ------------------------------------------------------------------------------------------
def _material_doc(material: dict, prim_extra: dict | None = None) -> dict:
    b = quad_builder()
    d = b.doc([b.node(mesh=0)])
    d["materials"] = [material]
    d["meshes"][0]["primitives"][0].update(material=0, **(prim_extra or {}))
    return d


def test_gltf_materials_map_field_for_field(tmp_path):
    r = _gltf(
        _material_doc({"pbrMetallicRoughness": {"baseColorFactor": [0.2, 0.4, 0.6, 1], "metallicFactor": 0.7, "roughnessFactor": 0.0}}),
        tmp_path,
    )
    (mat,) = r.scene["materials"].values()
    assert mat == {"type": "gltf_pbr", "base_color": [0.2, 0.4, 0.6], "metallic": 0.7, "roughness": 0.01}
    assert any("roughnessFactor 0 raised to 0.01" in w for w in r.warnings)
    emissive = {
        "emissiveFactor": [1, 0.5, 0.25],
        "doubleSided": True,
        "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4}},
    }
    r = _gltf(_material_doc(emissive), tmp_path)
    (mat,) = r.scene["materials"].values()
    assert mat == {"type": "two_sided", "bsdf": {"type": "gltf_pbr", "base_color": [1.0, 1.0, 1.0], "metallic": 1.0, "roughness": 1.0}}
    shape = r.scene["shapes"][0]
    assert shape["emission"] == [4.0, 2.0, 1.0] and shape["emission_two_sided"] is True
    assert not any("doubleSided" in w for w in r.warnings)
    smooth_glass = {
        "pbrMetallicRoughness": {"baseColorFactor": [0.9, 1, 0.8, 1], "metallicFactor": 0, "roughnessFactor": 0},
        "extensions": {"KHR_materials_transmission": {"transmissionFactor": 1}, "KHR_materials_ior": {"ior": 1.45}},
    }
    r = _gltf(_material_doc(smooth_glass), tmp_path)
    (mat,) = r.scene["materials"].values()
    assert mat == {"type": "dielectric", "ior": 1.45, "tint": [0.9, 1.0, 0.8]}
    smooth_glass["pbrMetallicRoughness"]["roughnessFactor"] = 0.3
    (mat,) = _gltf(_material_doc(smooth_glass), tmp_path).scene["materials"].values()
    assert mat == {"type": "rough_dielectric", "roughness": 0.3, "ior": 1.45, "specular_transmittance": [0.9, 1.0, 0.8]}


def _textured_doc(tmp_path, material: dict, images: int, tangents=None) -> dict:
    """`_material_doc` with images t0.png.. (texture i = image i) and, given, a TANGENT accessor."""
    from gltf_builder import png_bytes

    d = _material_doc(material)
    for i in range(images):
        (tmp_path / f"t{i}.png").write_bytes(png_bytes(2, 2, (40 * i, 100, 200, 128)))
    d["images"] = [{"uri": f"t{i}.png"} for i in range(images)]
    d["textures"] = [{"source": i} for i in range(images)]
    if tangents is not None:
        d = _with_tangents(d, tangents)
    return d


def _with_tangents(d: dict, tangents) -> dict:
    import base64

    blob = bytearray(base64.b64decode(d["buffers"][0]["uri"].split(",", 1)[1]))
    data = np.asarray(tangents, dtype="<f4").tobytes()
    d["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
    blob += data
    d["buffers"][0] = {"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(bytes(blob)).decode()}
    d["accessors"].append({"bufferView": len(d["bufferViews"]) - 1, "componentType": 5126, "count": len(tangents), "type": "VEC4"})
    d["meshes"][0]["primitives"][0]["attributes"]["TANGENT"] = len(d["accessors"]) - 1
    return d


def _image(i: int, colour: bool) -> dict:
    return {"type": "image", "file": f"t{i}.png", "colorspace": "srgb" if colour else "linear"}


def test_gltf_surface_maps_map_field_for_field(tmp_path):
    material = {
        "doubleSided": True,
        "alphaMode": "MASK",
        "alphaCutoff": 0.3,
        "pbrMetallicRoughness": {
            "baseColorFactor": [0.5, 0.6, 0.7, 0.6],
            "metallicFactor": 0.8,
            "roughnessFactor": 0.4,
            "baseColorTexture": {"index": 0},
            "metallicRoughnessTexture": {"index": 1},
        },
        "normalTexture": {"index": 2, "scale": 0.5},
        "emissiveTexture": {"index": 3},
        "emissiveFactor": [1, 0.5, 0.25],
        "occlusionTexture": {"index": 1},
    }
    tangents = [[0, 2, 0, 1], [0, 1, 0, -1], [0, 1, 0, 1], [0, 1, 0, 1]]
    d = _textured_doc(tmp_path, material, 4, tangents)
    r = _gltf(d, tmp_path)
    (mat,) = r.scene["materials"].values()
    assert mat == {
        "type": "two_sided",
        "bsdf": {
            "type": "gltf_pbr",
            "base_color": [0.5, 0.6, 0.7],
            "metallic": 0.8,
            "roughness": 0.4,
            "base_color_texture": _image(0, True),
            "metallic_roughness_texture": _image(1, False),
            "normal_map": _image(2, False),
            "normal_scale": 0.5,
            "opacity": _image(0, False),  # the base colour texture's alpha, read linear
            "alpha_cutoff": 0.3 / 0.6,  # alpha_tex × 0.6 >= 0.3  <=>  alpha_tex >= 0.5
        },
    }
    (shape,) = r.scene["shapes"]
    assert shape["emission"] == [1.0, 0.5, 0.25] and shape["emission_texture"] == _image(3, True)
    assert shape["tangents"] == [[0.0, 1.0, 0.0, 1.0], [0.0, 1.0, 0.0, -1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0]]
    w = "\n".join(r.warnings)
    assert "occlusionTexture: dropped" in w
    for exact in ("normalTexture", "metallicRoughnessTexture", "emissiveTexture", "alphaMode", "baseColorFactor", "doubleSided"):
        assert exact not in w, w
    validate_scene(r.scene)
    # a mirroring node: tangents turn with the matrix and w flips (the bitangent w·(N × T) keeps its direction)
    d["nodes"][0]["scale"] = [-1, 1, 1]
    (shape,) = _gltf(d, tmp_path).scene["shapes"]
    assert shape["tangents"][1] == [0.0, 1.0, 0.0, 1.0] and shape["tangents"][0] == [0.0, 1.0, 0.0, -1.0]
    # without a normal map the tangents are not carried
    del d["materials"][0]["normalTexture"]
    assert "tangents" not in _gltf(d, tmp_path).scene["shapes"][0]


@pytest.mark.parametrize(
    ("mode", "cutoff", "alpha", "textured", "opacity", "scene_cutoff"),
    [
        ("MASK", 0.5, 0.4, False, "cut", None),  # the constant alpha 0.4 < 0.5: cut out everywhere
        ("MASK", 0.5, 0.6, False, None, None),  # 0.6 >= 0.5: opaque
        ("MASK", 0.5, 0.4, True, "cut", None),  # alpha_tex would have to exceed 1
        ("MASK", 0.0, 1.0, True, None, None),  # alpha >= 0 always: opaque
        ("MASK", 0.25, 1.0, True, "tex", 0.25),
        ("BLEND", None, 0.8, True, "tex", 0.5 / 0.8),  # BLEND: a mask at glTF's default cutoff
        ("OPAQUE", 0.7, 0.1, True, None, None),  # the cutoff is ignored unless MASK
    ],
)
def test_gltf_alpha_modes(tmp_path, mode, cutoff, alpha, textured, opacity, scene_cutoff):
    from service.importers.gltf_materials import CUT_OUT

    pbr: dict = {"baseColorFactor": [1, 1, 1, alpha]}
    if textured:
        pbr["baseColorTexture"] = {"index": 0}
    material = {"alphaMode": mode, "pbrMetallicRoughness": pbr, **({"alphaCutoff": cutoff} if cutoff is not None else {})}
    r = _gltf(_textured_doc(tmp_path, material, 1), tmp_path)
    (mat,) = r.scene["materials"].values()
    expect = {"cut": CUT_OUT, "tex": _image(0, False), None: None}[opacity]
    assert mat.get("opacity") == expect and mat.get("alpha_cutoff") == scene_cutoff
    assert ("alphaMode BLEND: rendered as MASK with alphaCutoff 0.5" in "\n".join(r.warnings)) == (mode == "BLEND")
    validate_scene(r.scene)


def test_gltf_texture_transforms_and_kept_warnings(tmp_path):
    shift = {"KHR_texture_transform": {"offset": [0.5, 0.0], "scale": [2.0, 2.0]}}
    material = {
        "normalTexture": {"index": 0, "scale": -1.0},
        "pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "extensions": shift}, "metallicRoughnessTexture": {"index": 1}},
        "extensions": {"KHR_materials_transmission": {"transmissionFactor": 1, "transmissionTexture": {"index": 1}}},
    }
    d = _textured_doc(tmp_path, material, 2)
    colours = len(d["accessors"])
    d["accessors"].append(dict(d["accessors"][1]))  # the normals' VEC3 floats, read as colours
    d["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = colours
    r = _gltf(d, tmp_path)
    w = "\n".join(r.warnings)
    assert "normalTexture.scale: -1 outside clfarm's [0, 100]; the normal map is dropped" in w
    assert "baseColorTexture: dropped on a transmissive material" in w and "metallicRoughnessTexture: dropped on a transmissive" in w
    assert "transmissionTexture: dropped" in w
    # the metallic-roughness texture has no transform, the base colour's is baked: a warning names the former
    assert "metallicRoughnessTexture: KHR_texture_transform ((0.0, 0.0), 0.0, (1.0, 1.0)) differs" in w
    assert r.scene["shapes"][0]["uvs"][0] == [0.5, -1.0]  # glTF (0, 1) -> (0.5, 2) -> v-up (0.5, -1)
    assert "COLOR_0: vertex colours dropped on materials[0] (rough_dielectric takes none)" in w
    (mat,) = r.scene["materials"].values()
    assert mat["type"] == "rough_dielectric" and "normal_map" not in mat
    validate_scene(r.scene)
    # the same transform on every texture: exact, no warning; a normal map on a dielectric is kept
    material["pbrMetallicRoughness"]["metallicRoughnessTexture"]["extensions"] = shift
    material["normalTexture"] = {"index": 0, "extensions": shift}
    r = _gltf(_textured_doc(tmp_path, material, 2), tmp_path)
    assert not any("differs" in x for x in r.warnings)
    (mat,) = r.scene["materials"].values()
    assert mat["normal_map"] == _image(0, False) and r.scene["shapes"][0]["uvs"][0] == [0.5, -1.0]
    material["normalTexture"]["extensions"] = {"KHR_texture_transform": {"offset": "x"}}
    with pytest.raises(ImportRefused, match=r"materials\[0\].normalTexture.extensions.KHR_texture_transform"):
        _gltf(_textured_doc(tmp_path, material, 2), tmp_path)


def test_gltf_spot_cone_edges_and_refusals(tmp_path):
    b = quad_builder()
    d = b.doc([])
    spot = {"type": "spot", "intensity": 683, "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.6}}
    d["extensions"] = {"KHR_lights_punctual": {"lights": [spot]}}
    d["nodes"] = [
        {"mesh": 0},
        {"rotation": [-math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)], "extensions": {"KHR_lights_punctual": {"light": 0}}},
    ]
    d["scenes"] = [{"nodes": [0, 1]}]
    (light,) = _gltf(d, tmp_path).scene["lights"]
    assert light["cutoff_angle"] == pytest.approx(math.degrees(0.6)) and light["beam_width"] == pytest.approx(math.degrees(0.2))
    np.testing.assert_allclose(light["direction"], [0, -1, 0], atol=1e-12)
    spot["spot"]["innerConeAngle"] = 0.7
    with pytest.raises(ImportRefused, match=r"lights\[0\].spot.innerConeAngle"):
        _gltf(d, tmp_path)
    spot["spot"] = {"outerConeAngle": 2.0}
    with pytest.raises(ImportRefused, match=r"lights\[0\].spot.outerConeAngle"):
        _gltf(d, tmp_path)


def _render(scene: dict, folder) -> np.ndarray:
    from worker.assets import AssetSource
    from worker.render import render_frame

    image, _ = render_frame(validate_scene(scene), AssetSource(folder))
    return image.rgba


def test_gltf_normal_map_tangents_render_as_clfarm_documents_them(tmp_path):
    """glTF's TANGENT passed unchanged is clfarm's tangent frame: a normal map tilted toward the image's up
    (glTF's +Y, clfarm's +v) renders bit for bit as the hand-written clfarm scene with the tangents
    docs/surface-maps.md describes (xyz along +u, w·(N × T) along +v), as with the MikkTSpace
    tangents clfarm derives from the mesh itself, and it turns the surface toward a light on that side.
    The base colour texture's alpha cuts out the quad's left half (MASK), in both."""
    from gltf_builder import png_bytes

    tilt = math.radians(40.0)
    green = round((math.sin(tilt) + 1.0) / 2.0 * 255.0)
    blue = round((math.cos(tilt) + 1.0) / 2.0 * 255.0)
    (tmp_path / "up.png").write_bytes(png_bytes(2, 2, (128, green, blue)))
    (tmp_path / "down.png").write_bytes(png_bytes(2, 2, (128, 255 - green, blue)))
    (tmp_path / "half.png").write_bytes(png_bytes(rgb=np.array([[[255, 255, 255, 0], [255, 255, 255, 255]]] * 2, dtype=np.uint8)))
    material = {
        "name": "bumpy",
        "doubleSided": True,
        "alphaMode": "MASK",
        "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 0.6, "baseColorTexture": {"index": 1}},
        "normalTexture": {"index": 0},
    }
    d = _textured_doc(tmp_path, material, 0, tangents=[[1, 0, 0, 1]] * 4)  # the quad: u along +x, the image's up along +y
    d["images"] = [{"uri": "up.png"}, {"uri": "half.png"}]
    d["samplers"] = [{"magFilter": 9728, "minFilter": 9728}]
    d["textures"] = [{"source": 0}, {"source": 1, "sampler": 0}]
    d["cameras"] = [{"type": "orthographic", "orthographic": {"xmag": 0.5, "ymag": 0.5, "znear": 0.01, "zfar": 10}}]
    d["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 683.0}]}}
    light = {"translation": [0.5, 3, 1], "extensions": {"KHR_lights_punctual": {"light": 0}}}
    d["nodes"] += [{"camera": 0, "translation": [0.5, 0.5, 1]}, light]
    d["scenes"][0]["nodes"] += [1, 2]
    r = _gltf(d, tmp_path, spp=4, resolution=(16, 16))
    assert not any(k in w for w in r.warnings for k in ("normalTexture", "alphaMode", "TANGENT")), r.warnings
    half = {"type": "image", "file": "half.png", "filter": "nearest"}
    quad = {
        "type": "mesh",
        "name": "nodes[0] meshes[0].primitives[0]",
        "material": "bumpy",
        "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
        "indices": [[0, 1, 2], [0, 2, 3]],
        "normals": [[0, 0, 1]] * 4,
        "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]],
        "tangents": [[1, 0, 0, 1]] * 4,  # ∂p/∂u, and w = +1: N × T = +y = ∂p/∂v
    }
    pbr = {
        "type": "gltf_pbr",
        "base_color": [1, 1, 1],
        "metallic": 0,
        "roughness": 0.6,
        "base_color_texture": dict(half, colorspace="srgb"),
        "normal_map": {"type": "image", "file": "up.png", "colorspace": "linear"},
        "opacity": dict(half, colorspace="linear"),
        "alpha_cutoff": 0.5,
    }
    by_hand = {
        "name": "m.gltf",
        "camera": {
            "type": "orthographic",
            "eye": [0.5, 0.5, 1],
            "target": [0.5, 0.5, 0],
            "up": [0, 1, 0],
            "film_height": 1.0,
            "near": 0.01,
            "far": 10.0,
        },
        "film": {"width": 16, "height": 16},
        "integrator": {"type": "path", "spp": 4, "max_depth": 8},
        "materials": {"bumpy": {"type": "two_sided", "bsdf": pbr}},
        "shapes": [quad],
        "lights": [{"type": "point", "position": [0.5, 3, 1], "intensity": [1, 1, 1]}],
    }
    assert validate_scene(r.scene).canonical_json() == validate_scene(by_hand).canonical_json()
    ours, theirs = _render(r.scene, tmp_path), _render(by_hand, tmp_path)
    assert np.array_equal(ours, theirs)
    del quad["tangents"]  # clfarm's own MikkTSpace-convention tangents of the mesh: the same frame
    mikk = _render(by_hand, tmp_path)
    assert np.array_equal(mikk, theirs)  # on a flat quad worker/tangents.py gives exactly ∂p/∂u, w = +1
    pbr["normal_map"]["file"] = "down.png"  # tilted toward -v, away from the light
    away = _render(by_hand, tmp_path)
    # the mask: the left half (alpha 0) is cut out (columns clear of the film filter's reach across u = 0.5)
    right, left = ours[:, 10:, :3], ours[:, :6]
    assert np.all(left == 0.0) and np.all(right > 0.0)
    assert right.mean() > 0.01 and right.mean() > 1.5 * away[:, 10:, :3].mean()


MAPPED_RECTANGLE = """<bsdf type="mask" id="nm"><texture name="opacity" type="bitmap"><string name="filename" value="half.png"/>
<string name="filter_type" value="nearest"/></texture>
<bsdf type="normalmap"><texture name="normalmap" type="bitmap"><string name="filename" value="up.png"/>
<boolean name="raw" value="true"/><string name="filter_type" value="nearest"/></texture>
<bsdf type="roughconductor"><string name="distribution" value="ggx"/><string name="material" value="Al"/>
<texture name="alpha" type="bitmap"><string name="filename" value="rough.png"/><string name="filter_type" value="nearest"/></texture>
</bsdf></bsdf></bsdf>
<shape type="rectangle"><ref id="nm"/></shape>
<emitter type="point"><point name="position" x="0" y="3" z="2"/><rgb name="intensity" value="10"/></emitter>
<sensor type="orthographic"><transform name="to_world"><lookat origin="0,0,3" target="0,0,0" up="0,1,0"/></transform>
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/><rfilter type="box"/></film>
<sampler type="independent"><integer name="sample_count" value="4"/></sampler></sensor>"""


def test_mitsuba_maps_render_as_the_hand_written_clfarm_scene_bit_for_bit(tmp_path):
    """normalmap + a bitmap alpha + mask on a rectangle: the import renders bit for bit as the clfarm scene
    written by hand with normal_map, roughness_texture (√α, made here), opacity and the rectangle's mesh
    with Mitsuba's frame as tangents."""
    from gltf_builder import png_bytes

    tilt = math.radians(30.0)
    (tmp_path / "up.png").write_bytes(png_bytes(2, 2, (128, round((math.sin(tilt) + 1) * 127.5), round((math.cos(tilt) + 1) * 127.5))))
    (tmp_path / "half.png").write_bytes(png_bytes(rgb=np.array([[[0] * 3, [255] * 3]] * 2, dtype=np.uint8)))
    rough = np.array([[40, 90], [160, 220]], dtype=np.uint8)
    (tmp_path / "rough.png").write_bytes(png_bytes(rgb=np.repeat(rough[..., None], 3, axis=2)))
    r = _xml(MAPPED_RECTANGLE, tmp_path)
    for name, entry in r.files.items():
        if entry.data is not None:
            (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / name).write_bytes(entry.data)
    c = rough / 255.0
    alpha = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)  # Mitsuba decodes a non-raw 8-bit bitmap
    _write_exr(tmp_path / "hand.exr", np.sqrt(alpha).astype(np.float32))
    nearest = {"type": "image", "filter": "nearest", "colorspace": "linear"}
    by_hand = {
        key: r.scene[key] for key in ("name", "camera", "film", "integrator", "lights")
    }  # those mappings are checked above; the maps are the point here
    by_hand["materials"] = {
        "nm": {
            "type": "rough_conductor",
            "material": "Al",
            "roughness_texture": dict(nearest, file="hand.exr"),
            "normal_map": dict(nearest, file="up.png"),
            "opacity": dict(nearest, file="half.png"),
            "alpha_cutoff": 0.5,
        }
    }
    by_hand["shapes"] = [
        {
            "type": "mesh",
            "material": "nm",
            "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
            "indices": [[0, 1, 2], [0, 2, 3]],
            "normals": [[0, 0, 1]] * 4,
            "uvs": [[0, 1], [1, 1], [1, 0], [0, 0]],  # Mitsuba's rectangle: row 0 of the image at y = -1
            "tangents": [[1, 0, 0, 1]] * 4,  # Mitsuba's frame: x along dp/du, y along N × dp/du = +y
        }
    ]
    ours, theirs = _render(r.scene, tmp_path), _render(by_hand, tmp_path)
    assert np.array_equal(ours, theirs)
    assert np.all(ours[:, :6] == 0.0) and ours[:, 10:, :3].mean() > 0.0  # the mask's black half is cut out


def _write_exr(path, values: np.ndarray) -> None:
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(values.shape[1], values.shape[0], 1, oiio.FLOAT))
    out.write_image(np.ascontiguousarray(values[..., None]))
    out.close()
