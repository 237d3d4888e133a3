"""Mitsuba 3 XML import: each plugin to the expected clfarm scene; the CLI and REST paths."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from farm_fixtures import api_farm
from gltf_builder import png_bytes
from test_cli import clfarm

from service.importers import FolderSource, Options, import_bytes, import_path
from service.importers.mitsuba_uv import ply_bytes
from service.scene import Limits, validate_scene
from service.scene.camera import Camera
from service.scene.meshfile import load_mesh

DATA = Path(__file__).parent / "data" / "import"


def _xml(body: str, tmp_path, **options):
    text = f'<scene version="3.0.0">\n{body}\n</scene>'
    (tmp_path / "s.xml").write_text(text)
    return import_bytes("mitsuba", text.encode(), "s.xml", FolderSource(tmp_path), Limits(), Options(**options))


def test_plugins_scene_imports_to_the_expected_clfarm_scene():
    result, _ = import_path(DATA / "plugins.xml", options=Options(defines={"spp": "8"}))
    s = result.scene
    validate_scene(s)
    assert s["integrator"] == {"type": "path", "max_depth": 6, "rr_depth": 5, "spp": 8, "seed": 0, "sampler": "independent"}
    assert s["film"] == {"width": 48, "height": 32, "filter": {"type": "tent", "radius": 1.0}}
    cam = s["camera"]
    assert cam["eye"] == [0.0, 1.0, 6.0]
    g = np.subtract(cam["target"], cam["eye"])
    np.testing.assert_allclose(g / np.linalg.norm(g), np.array([0, -0.5, -6]) / np.linalg.norm([0, -0.5, -6]))
    assert (cam["fov"], cam["fov_axis"]) == (40.0, "x")  # Mitsuba's fov along x, as clfarm's fov_axis x
    assert Camera.model_validate(cam).tan_half_fov(48 / 32) == pytest.approx(math.tan(math.radians(20)) * 32 / 48)
    assert s["materials"]["white"] == {"type": "diffuse", "reflectance": [0.7, 0.7, 0.7], "two_sided": True}
    gold = {"type": "rough_conductor", "distribution": "beckmann", "alpha": 0.2, "material": "Au", "specular_reflectance": [1.0, 1.0, 1.0]}
    assert s["materials"]["gold"] == gold  # Mitsuba's default distribution, kept
    rect, sphere, cube, disk = s["shapes"]
    assert rect["type"] == "rectangle" and rect["material"] == "white"
    np.testing.assert_allclose(rect["transform"][0]["matrix"], [[5, 0, 0, 0], [0, 0, 5, 0], [0, -5, 0, 0], [0, 0, 0, 1]], atol=1e-12)
    assert sphere["center"] == [-1.0, 0.7, 0.0] and sphere["radius"] == 0.7
    assert cube["type"] == "box" and cube["material"]["ior"] == pytest.approx(1.5046 / 1.000277)
    assert disk["type"] == "disk" and disk["emission"] == [4.0, 4.0, 4.0] and set(disk) == {"type", "transform", "emission", "material"}
    assert not any("disk" in w for w in result.warnings)  # Mitsuba's unit disk under to_world, exact: nothing approximated
    assert disk["material"] == {"type": "diffuse", "reflectance": [0.0, 0.0, 0.0], "two_sided": False}  # Mitsuba: black on an emitter
    assert s["lights"] == [{"type": "point", "position": [2.0, 3.0, 2.0], "intensity": [5.0, 5.0, 5.0]}]
    assert not any("line 25" in w for w in result.warnings)  # the roughconductor maps exactly, beckmann included


def test_default_bsdf_is_one_sided_diffuse_and_no_emitter_gets_white_environment(tmp_path):
    r = _xml('<shape type="rectangle"/>', tmp_path)
    assert r.scene["shapes"][0]["material"] == {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5], "two_sided": False}
    assert r.scene["lights"] == [{"type": "environment", "radiance": [1.0, 1.0, 1.0]}]
    assert any("no lights" in w for w in r.warnings) and any("no sensor" in w for w in r.warnings)
    validate_scene(r.scene)


@pytest.mark.parametrize(
    "axis,expect",
    [
        ("x", lambda t: 2 * math.atan(t * 50 / 100)),
        ("y", lambda t: 2 * math.atan(t)),
        ("diagonal", lambda t: 2 * math.atan(t * 50 / math.hypot(100, 50))),
    ],
)
def test_fov_axis_carries_over(tmp_path, axis, expect):
    r = _xml(
        f'<sensor type="perspective"><float name="fov" value="30"/><string name="fov_axis" value="{axis}"/>'
        '<film type="hdrfilm"><integer name="width" value="100"/><integer name="height" value="50"/></film></sensor>'
        '<emitter type="constant"/>',
        tmp_path,
    )
    cam = r.scene["camera"]
    assert (cam["fov"], cam["fov_axis"]) == (30.0, axis)
    assert 2 * math.atan(Camera.model_validate(cam).tan_half_fov(2.0)) == pytest.approx(expect(math.tan(math.radians(15))))


def test_filters_and_crop(tmp_path):
    body = (
        '<sensor type="perspective"><film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="64"/>'
        '<integer name="crop_offset_x" value="8"/><integer name="crop_width" value="16"/>'
        '<rfilter type="gaussian"><float name="stddev" value="0.25"/></rfilter></film></sensor><emitter type="constant"/>'
    )
    r = _xml(body, tmp_path)
    assert r.scene["film"]["filter"] == {"type": "gaussian", "sigma": 0.25, "radius": 1.0}  # Mitsuba's radius is 4 sigma
    assert r.scene["film"]["crop"] == {"x0": 8, "y0": 0, "x1": 24, "y1": 64}


def test_approximations_warn_and_name_the_element(tmp_path):
    body = """<bsdf type="roughplastic" id="p"><rgb name="diffuse_reflectance" value="0.5"/><float name="alpha_u" value="0.3"/>
<float name="alpha_v" value="0.1"/></bsdf>
<bsdf type="bumpmap" id="n"><bsdf type="diffuse"/></bsdf>
<bsdf type="plastic" id="t"/>
<shape type="cube"><ref id="p"/></shape>
<emitter type="sunsky"><vector name="sun_direction" x="0" y="1" z="0"/></emitter>
<integrator type="volpath"/>"""
    r = _xml(body, tmp_path)
    w = "\n".join(r.warnings)
    for needle in ("roughplastic", "bumpmap dropped", "sunsky", "volpath"):
        assert needle in w
    assert "s.xml line 2" in w  # the roughplastic's line (its anisotropic coat: the isotropic coat's table)
    assert r.scene["materials"]["p"]["type"] == "rough_plastic"
    # the smooth plastic is exact: clfarm's plastic, no warning
    assert r.scene["materials"]["t"] == {
        "type": "plastic",
        "diffuse_reflectance": [0.5] * 3,
        "specular_reflectance": [1.0] * 3,
        "int_ior": 1.49,
        "ext_ior": 1.000277,
    }
    assert 'id="t"' not in w
    (sun,) = r.scene["lights"]
    assert sun == {"type": "directional", "direction": [-0.0, -1.0, -0.0], "irradiance": [1.0, 1.0, 1.0], "angular_radius": 0.2667}
    validate_scene(r.scene)


def test_an_emitting_mesh_warns_that_mitsuba_emits_by_its_smooth_normals(tmp_path):
    """bench/scene_fuzz.py found a smooth emitting OBJ 0.8 % brighter than Mitsuba's (Mitsuba's area emitter tests the
    interpolated normal; with face_normals its render equals clfarm's): the importer says so; a rectangle is exact."""
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    area = '<emitter type="area"><rgb name="radiance" value="1"/></emitter>'
    r = _xml(f'<shape type="obj"><string name="filename" value="tri.obj"/>{area}</shape>', tmp_path)
    assert any("interpolated vertex normal" in w and "s.xml line 2" in w for w in r.warnings), r.warnings
    r = _xml(f'<shape type="rectangle">{area}</shape>', tmp_path)
    assert not any("interpolated vertex normal" in w for w in r.warnings)


def test_a_mesh_wound_against_its_normals_is_rewound_by_them_as_mitsuba_reads_it(tmp_path):
    """bench/scene_fuzz.py scene 4012: a UV sphere with every face's winding turned renders the same in Mitsuba (its
    side follows the vertex normals) and rendered inside out in clfarm (its side follows the winding). The importer
    renders a copy wound by the normals: every triangle's geometric normal on its normals' side, the surface and the
    uvs unchanged; a consistent mesh is used as it is. A PLY with a bitmap gets both rewrites."""
    tris = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvn 0 0 1\n"
    (tmp_path / "with.obj").write_text(tris + "f 1/1/1 2/2/1 3/3/1\nf 2/2/1 4/4/1 3/3/1\n")
    (tmp_path / "against.obj").write_text(tris + "f 1/1/1 3/3/1 2/2/1\nf 2/2/1 4/4/1 3/3/1\n")  # the first one turned

    def mesh_of(name: str, bsdf: str = ""):
        r = _xml(f'<shape type="{name[-3:]}"><string name="filename" value="{name}"/>{bsdf}</shape>', tmp_path)
        file = r.scene["shapes"][0]["file"]
        entry = r.files[file]
        data = entry.data if entry.data is not None else (tmp_path / name).read_bytes()
        return file, load_mesh(data, file[-3:])

    assert mesh_of("with.obj")[0] == "with.obj"
    file, mesh = mesh_of("against.obj")
    assert file.endswith("-rewound.ply")
    p = mesh.vertices[mesh.faces]
    assert (np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2] > 0).all()  # both now face +z, the normals' side
    original = load_mesh((tmp_path / "against.obj").read_bytes(), "obj")
    assert np.array_equal(np.sort(mesh.faces, axis=1), np.sort(original.faces, axis=1))  # the same triangles
    assert np.array_equal(mesh.uvs, original.uvs) and np.array_equal(mesh.vertices, original.vertices)
    ply = tmp_path / "against.ply"
    ply.write_bytes(ply_bytes(original))
    bitmap = '<bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="t.png"/></texture></bsdf>'
    (tmp_path / "t.png").write_bytes(png_bytes(2, 2, (128, 128, 128)))
    file, turned = mesh_of("against.ply", bitmap)
    assert file.endswith("-rewritten-v-turned.ply")
    assert np.array_equal(turned.faces, mesh.faces) and np.array_equal(turned.uvs[:, 1], 1.0 - original.uvs[:, 1])


def test_a_mesh_without_normals_gets_mitsubas_smoothed_normals(tmp_path):
    """Mitsuba smooths a mesh file without normals (bench/scene_fuzz.py 4006, 4014: clfarm shaded it flat, means up to
    20 % off): the importer renders a copy carrying Mitsuba's normals, the angle-weighted sum of the unit face normals
    at each vertex (against Mitsuba's own ``vertex_normals`` where it is installed, else that formula in a loop)."""
    obj = "v 0 0 1\nv 1 0 0\nv 0 1 0\nv -1 -0.5 0\nv 0.3 -1 0.2\nf 1 2 3\nf 1 3 4\nf 1 4 5\nf 1 5 2\n"  # a skew pyramid
    (tmp_path / "bare.obj").write_text(obj)
    r = _xml('<shape type="obj"><string name="filename" value="bare.obj"/></shape>', tmp_path)
    file = r.scene["shapes"][0]["file"]
    assert file.endswith("-smoothed.ply") and not any("no normals" in w for w in r.warnings)
    mesh = load_mesh(r.files[file].data, "ply")
    original = load_mesh(obj.encode(), "obj")
    assert np.array_equal(mesh.vertices, original.vertices) and np.array_equal(mesh.faces, original.faces)
    try:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        params = mi.traverse(mi.load_dict({"type": "obj", "filename": str(tmp_path / "bare.obj")}))
        assert np.allclose(np.array(params["vertex_positions"]).reshape(-1, 3), original.vertices)  # the same order
        expected = np.array(params["vertex_normals"]).reshape(-1, 3)
    except ImportError:
        expected = np.zeros((len(original.vertices), 3))
        for face in original.faces:
            q = original.vertices[face]
            n = np.cross(q[1] - q[0], q[2] - q[0])
            for i in range(3):
                a, b = q[(i + 1) % 3] - q[i], q[(i + 2) % 3] - q[i]
                expected[face[i]] += n / np.linalg.norm(n) * math.acos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
        expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(mesh.normals, expected, atol=1e-6)
    assert abs(mesh.normals[0] @ [0.0, 0.0, 1.0]) < 0.999  # the apex's normal is no face's: the weighting matters


def _angle_weighted_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mitsuba's Mesh::recompute_vertex_normals, written out as a loop (the brute force of mitsuba_normals)."""
    out = np.zeros((len(vertices), 3))
    for face in faces:
        q = vertices[face]
        n = np.cross(q[1] - q[0], q[2] - q[0])
        for i in range(3):
            a, b = q[(i + 1) % 3] - q[i], q[(i + 2) % 3] - q[i]
            out[face[i]] += n / np.linalg.norm(n) * math.acos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def test_a_mirrored_or_stretched_mesh_without_normals_is_smoothed_in_world_space_as_mitsuba_does(tmp_path):
    """Mitsuba smooths a normal-less mesh after its to_world (bench/scene_fuzz.py round 8, 8014: a normal-less OBJ under
    a mirroring scale, 1.08 of Mitsuba's mean, blocks 25x the noise): a mirror turns its normals inward (the
    world-space winding turns), a non-uniform scale tilts them (here by up to 0.032). The importer's copy carries them back
    into the file's space, so that clfarm's normals (the inverse transpose of to_world) are Mitsuba's world-space
    ones (Mitsuba's own vertex_normals where it is installed, else the angle-weighted loop on the world positions),
    and its triangles wound as clfarm's front (turned by the mirror) agree with them; flat (face_normals), the mirror
    flips the shape. A rotation with a uniform scale keeps the one shared copy."""
    obj = "v 0 0 1\nv 1 0 0\nv 0 1 0\nv -1 -0.5 0\nv 0.3 -1 0.2\nf 1 2 3\nf 1 3 4\nf 1 4 5\nf 1 5 2\n"  # a skew pyramid
    (tmp_path / "bare.obj").write_text(obj)
    original = load_mesh(obj.encode(), "obj")
    scale = (0.8, -0.6, 0.3)
    m = np.diag([*scale, 1.0])
    shape = (
        '<shape type="obj"><string name="filename" value="bare.obj"/>'
        f'<transform name="to_world"><scale x="{scale[0]}" y="{scale[1]}" z="{scale[2]}"/></transform>'
    )
    r = _xml(shape + "</shape>", tmp_path)
    imported = r.scene["shapes"][0]
    assert "flip_normals" not in imported and "-smoothed-" in imported["file"]
    mesh = load_mesh(r.files[imported["file"]].data, "ply")
    assert np.array_equal(mesh.vertices, original.vertices)
    world_p = original.vertices @ m[:3, :3].T
    try:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        params = mi.traverse(
            mi.load_dict({"type": "obj", "filename": str(tmp_path / "bare.obj"), "to_world": mi.ScalarTransform4f(m.tolist())})
        )
        assert np.allclose(np.array(params["vertex_positions"]).reshape(-1, 3), world_p, atol=1e-6)  # the same order
        expected = np.array(params["vertex_normals"]).reshape(-1, 3)
    except ImportError:
        expected = _angle_weighted_normals(world_p, original.faces)
    shaded = mesh.normals @ np.linalg.inv(m[:3, :3])  # clfarm's normal transform: the inverse transpose, per row
    shaded /= np.linalg.norm(shaded, axis=1, keepdims=True)
    np.testing.assert_allclose(shaded, expected, atol=1e-6)
    carried = _angle_weighted_normals(original.vertices, original.faces) @ np.linalg.inv(m[:3, :3])
    carried /= np.linalg.norm(carried, axis=1, keepdims=True)
    assert np.abs(carried + expected).max() < 0.5  # the old copy's normals: outward, Mitsuba's inward
    front = mesh.faces[:, [0, 2, 1]]  # clfarm turns a mirrored mesh's triangles (worker/scene_compile.py)
    q = world_p[front]
    ng = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    assert (np.einsum("ij,ij->i", ng, expected[front].sum(axis=1)) > 0).all()  # clfarm's front: Mitsuba's normals' side
    flat = _xml(shape + '<boolean name="face_normals" value="true"/></shape>', tmp_path).scene["shapes"][0]
    assert flat["flip_normals"] is True and flat["file"] == "bare.obj"  # unturned: the file's winding under the mirror
    turned = _xml(
        '<shape type="obj"><string name="filename" value="bare.obj"/><transform name="to_world"><scale value="2"/>'
        '<rotate x="1" angle="30"/></transform></shape>',
        tmp_path,
    ).scene["shapes"][0]
    assert turned["file"].endswith("-smoothed.ply")


def test_a_sphere_under_a_mirroring_to_world_faces_inward_as_mitsubas(tmp_path):
    """Mitsuba 3.9.1's sphere under a negative uniform scale faces inward (its si.n points into the sphere: a one-sided
    diffuse one is black from outside), where clfarm's front stays where to_world sends it, outside (round 8 of
    bench/scene_fuzz.py, probed: 1.10 of Mitsuba's mean): imported with flip_normals turned. Rendered alone under a
    white environment, the mirrored one-sided sphere is black (the back of a one-sided diffuse), the plain one its
    albedo (a convex diffuse object's closed form), as Mitsuba renders them where it is installed."""
    from worker.render import render_frame

    sensor = (
        '<sensor type="perspective"><float name="fov" value="20"/><transform name="to_world">'
        '<lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform><sampler type="independent">'
        '<integer name="sample_count" value="16"/></sampler><film type="hdrfilm"><integer name="width" value="8"/>'
        '<integer name="height" value="8"/><rfilter type="box"/></film></sensor><emitter type="constant"/><integrator type="path"/>'
    )
    centre = {}
    for scale in (0.8, -0.8):
        body = (
            f'{sensor}<shape type="sphere"><transform name="to_world"><scale value="{scale}"/></transform>'
            '<bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.4, 0.2"/></bsdf></shape>'
        )
        shape = _xml(body, tmp_path).scene["shapes"][0]
        assert shape.get("flip_normals", False) is (scale < 0)
        image, _ = render_frame(validate_scene(_xml(body, tmp_path).scene), None)
        centre[scale] = image.rgba[2:6, 2:6, :3].mean(axis=(0, 1))  # pixels well inside the sphere's disc
        try:
            import mitsuba as mi

            mi.set_variant("scalar_rgb")
            theirs = np.array(mi.render(mi.load_file(str(tmp_path / "s.xml"))))[2:6, 2:6, :3].mean(axis=(0, 1))
            np.testing.assert_allclose(centre[scale], theirs, atol=0.02)
        except ImportError:
            pass
    np.testing.assert_allclose(centre[0.8], [0.7, 0.4, 0.2], atol=0.02)
    np.testing.assert_allclose(centre[-0.8], 0.0, atol=1e-6)


def test_face_normals_warns_only_where_the_file_has_normals(tmp_path):
    """face_normals on an OBJ without normals is what clfarm renders (flat: bench/scene_fuzz.py 4015 and 4020 agree with
    Mitsuba), so it is quiet; on one with normals clfarm keeps them, which says so."""
    (tmp_path / "bare.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "smooth.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    face = '<boolean name="face_normals" value="true"/>'
    warned = lambda name: [
        w for w in _xml(f'<shape type="obj"><string name="filename" value="{name}"/>{face}</shape>', tmp_path).warnings if "normals" in w
    ]  # noqa: E731
    assert warned("bare.obj") == []
    assert len(warned("smooth.obj")) == 1 and "face_normals dropped" in warned("smooth.obj")[0]


def test_near_clip_carries_over_and_a_far_clip_warns(tmp_path):
    """near_clip is exact (the camera's rays start on the near plane: tests/test_camera_near_clip.py); clfarm does not
    cut rays at the far plane, so a far_clip that the scene reaches past says so (one beyond it is exact)."""
    lookat = '<transform name="to_world"><lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform>'
    r = _xml(f'<sensor type="perspective"><float name="near_clip" value="2.5"/>{lookat}</sensor>', tmp_path)
    assert r.scene["camera"]["near"] == 2.5 and not any("far_clip" in w for w in r.warnings)
    cube = '<shape type="cube"><transform name="to_world"><translate z="-60"/></transform></shape>'
    r = _xml(f'<sensor type="perspective"><float name="far_clip" value="50"/>{lookat}</sensor>{cube}', tmp_path)
    assert any("far_clip 50" in w for w in r.warnings)
    r = _xml(f'<sensor type="perspective"><float name="far_clip" value="80"/>{lookat}</sensor>{cube}', tmp_path)
    assert not any("far_clip" in w for w in r.warnings)


def test_obj_shape_file_is_copied_and_ids_choose_the_camera(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    body = """<sensor type="perspective" id="a"><transform name="to_world">
<lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform></sensor>
<sensor type="thinlens" id="b"><float name="focus_distance" value="9"/><float name="aperture_radius" value="0.1"/>
<transform name="to_world"><lookat origin="0,0,9" target="0,0,0" up="0,1,0"/></transform></sensor>
<shape type="obj"><string name="filename" value="meshes/tri.obj"/><boolean name="flip_normals" value="true"/></shape>"""
    r = _xml(body, tmp_path, camera="b")
    assert r.scene["camera"]["eye"] == [0.0, 0.0, 9.0] and r.scene["camera"]["type"] == "thin_lens"
    shape = r.scene["shapes"][0]
    assert shape["file"] == "meshes/tri.obj" and shape["flip_normals"] is True
    out = tmp_path / "out"
    res = clfarm("import", tmp_path / "s.xml", "-o", out / "scene.json", "--camera", "a", "--spp", "3")
    assert res.returncode == 0, res.stderr
    written = json.loads((out / "scene.json").read_text())
    assert written["camera"]["eye"] == [0.0, 0.0, 5.0] and written["integrator"]["spp"] == 3
    assert (out / "meshes" / "tri.obj").read_text().startswith("v 0 0 0")


def test_cli_render_in_process_takes_xml(tmp_path):
    r = clfarm("render", DATA / "plugins.xml", "-o", tmp_path / "x.exr", "--in-process", "--spp", "1", "--resolution", "16x8")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "x.exr").stat().st_size > 0
    # the importer's warnings are shown (plugins.xml imports exactly: a scene with a dropped bump map)
    (tmp_path / "bump.xml").write_text(
        '<scene version="3.0.0"><shape type="sphere"><bsdf type="bumpmap"><bsdf type="diffuse"/></bsdf></shape>'
        '<emitter type="constant"/></scene>'
    )
    r = clfarm("render", tmp_path / "bump.xml", "-o", tmp_path / "b.exr", "--in-process", "--spp", "1", "--resolution", "16x8")
    assert r.returncode == 0 and "bumpmap dropped" in r.stderr, r.stderr


def test_rest_import_converts_validates_and_stores_the_scene(api_farm, tmp_path):
    c = api_farm.client
    obj = c.upload_asset(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    xml = (
        b'<scene version="3.0.0">\n<default name="r" value="0.3"/>\n'
        b'<shape type="obj"><string name="filename" value="m/tri.obj"/>'
        b'<bsdf type="roughconductor"><string name="material" value="Cu"/>'
        b'<float name="alpha_u" value="0.1"/><float name="alpha_v" value="0.3"/></bsdf></shape>\n'
        b'<shape type="sphere"><float name="radius" value="$r"/></shape>\n</scene>'
    )
    sha = c.upload_asset(xml)
    body = {"import": {"format": "mitsuba", "asset": sha, "files": {"m/tri.obj": obj}}, "overrides": {"spp": 2, "resolution": "16x16"}}
    resp = c.http.post("/v1/jobs", json=body)
    assert resp.status_code == 201, resp.text
    assert any("roughconductor" in w for w in resp.json()["warnings"])
    job = resp.json()["id"]
    scene = c.http.get(f"/v1/jobs/{job}/scene").json()
    assert scene["shapes"][0]["asset"] == obj and scene["shapes"][0]["format"] == "obj"
    assert scene["shapes"][0]["material"]["distribution"] == "beckmann"
    assert scene["shapes"][1]["radius"] == 0.3 and scene["integrator"]["spp"] == 2 and scene["film"]["width"] == 16
    # a file the XML names but the request does not list: 422 naming the element
    bad = {"import": {"format": "mitsuba", "asset": sha, "files": {}}}
    resp = c.http.post("/v1/jobs", json=bad)
    assert resp.status_code == 422
    assert "m/tri.obj" in resp.text and "line 3" in resp.text


def _write_exr(path, img):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT))
    out.write_image(img)
    out.close()


def test_envmap_is_the_image_with_its_rotation_and_scale(tmp_path):
    img = np.zeros((8, 16, 3), dtype=np.float32)
    img[:4] = [2.0, 1.0, 0.5]
    _write_exr(tmp_path / "sky.exr", img)
    r = _xml(
        '<emitter type="envmap"><string name="filename" value="sky.exr"/><float name="scale" value="2"/>'
        '<transform name="to_world"><rotate y="1" angle="90"/><translate x="3"/></transform></emitter>',
        tmp_path,
    )
    (env,) = r.scene["lights"]
    assert env["file"] == "sky.exr" and env["scale"] == 2.0 and "sky.exr" in r.files
    np.testing.assert_allclose(env["rotation"][0]["matrix"], [[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]], atol=1e-12)
    assert not any("envmap" in w for w in r.warnings)  # exact: no warning
    validate_scene(r.scene)


def test_envmap_of_a_png_becomes_a_constant_environment_of_its_solid_angle_mean(tmp_path):
    from gltf_builder import png_bytes

    (tmp_path / "sky.png").write_bytes(png_bytes(16, 8, (255, 255, 255)))
    r = _xml('<emitter type="envmap"><string name="filename" value="sky.png"/><float name="scale" value="2"/></emitter>', tmp_path)
    (env,) = r.scene["lights"]
    np.testing.assert_allclose(env["radiance"], [2.0, 2.0, 2.0], rtol=1e-6)  # white (sRGB 1 = linear 1) times the scale
    assert any("envmap" in w and "not EXR or HDR" in w for w in r.warnings)


def test_focal_length_and_its_default(tmp_path):
    film = '<film type="hdrfilm"><integer name="width" value="100"/><integer name="height" value="100"/></film>'
    r = _xml(f'<sensor type="perspective"><string name="focal_length" value="18mm"/>{film}</sensor><emitter type="constant"/>', tmp_path)

    # Mitsuba 3.9.1's own x_fov of these sensors (mi.traverse): 80.718 and 34.022 degrees (square film: x = y)
    def x_fov(cam):
        return math.degrees(2 * math.atan(Camera.model_validate(cam).tan_half_fov(1.0)))

    assert x_fov(r.scene["camera"]) == pytest.approx(80.7182, abs=1e-3)
    r = _xml(f'<sensor type="perspective">{film}</sensor><emitter type="constant"/>', tmp_path)
    assert x_fov(r.scene["camera"]) == pytest.approx(34.02206, abs=1e-3)


def _grey_png(path, values) -> None:
    from gltf_builder import png_bytes

    v = np.asarray(values, dtype=np.uint8)
    path.write_bytes(png_bytes(rgb=np.repeat(v[..., None], 3, axis=2)))


def _srgb_decode(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _read_exr(data: bytes, tmp_path) -> np.ndarray:
    import OpenImageIO as oiio

    path = tmp_path / "read.exr"
    path.write_bytes(data)
    inp = oiio.ImageInput.open(str(path))
    px = inp.read_image(0, 0, 0, inp.spec().nchannels, oiio.FLOAT)
    inp.close()
    return np.asarray(px)


MAPS = """<bsdf type="roughconductor" id="rc"><string name="distribution" value="ggx"/><string name="material" value="Al"/>
<texture name="alpha" type="bitmap"><string name="filename" value="rough.png"/><string name="filter_type" value="nearest"/></texture></bsdf>
<bsdf type="roughplastic" id="rp"><string name="distribution" value="ggx"/>
<texture name="alpha" type="checkerboard"><float name="color0" value="0.04"/><float name="color1" value="0.25"/></texture></bsdf>
<bsdf type="normalmap" id="nm"><texture name="normalmap" type="bitmap"><string name="filename" value="normal.png"/>
<boolean name="raw" value="true"/></texture>
<bsdf type="twosided"><bsdf type="roughconductor"><string name="distribution" value="ggx"/><float name="alpha" value="0.2"/></bsdf>
</bsdf></bsdf>
<bsdf type="mask" id="mk"><texture name="opacity" type="bitmap"><string name="filename" value="mask.png"/></texture>
<bsdf type="diffuse"/></bsdf>
<bsdf type="mask" id="clear"><float name="opacity" value="0.3"/><bsdf type="diffuse"/></bsdf>
<emitter type="constant"/>"""


def test_surface_maps_map_field_for_field(tmp_path):
    from gltf_builder import png_bytes

    from service.importers.mitsuba_maps import CUT_OUT

    texels = [[0, 64], [128, 255]]
    _grey_png(tmp_path / "rough.png", texels)
    _grey_png(tmp_path / "mask.png", [[0, 255], [255, 0]])
    (tmp_path / "normal.png").write_bytes(png_bytes(2, 2, (128, 160, 230)))
    r = _xml(MAPS, tmp_path)
    m = r.scene["materials"]
    derived = "mitsuba-derived/rough-sqrt-alpha.exr"
    assert m["rc"] == {
        "type": "rough_conductor",
        "roughness_texture": {"type": "image", "file": derived, "scale": [1.0, 1.0], "colorspace": "linear", "filter": "nearest"},
        "material": "Al",
        "specular_reflectance": [1.0, 1.0, 1.0],
    }
    # the derived image: r = sqrt(alpha), alpha the sRGB-decoded texel (Mitsuba's non-raw bitmap), clamped to [1e-4, 1]
    expect = np.sqrt(np.clip(_srgb_decode(np.asarray(texels) / 255.0), 1e-4, 1.0)).astype(np.float32)
    assert np.array_equal(_read_exr(r.files[derived].data, tmp_path)[..., 0], expect)
    checks = m["rp"]["roughness_texture"]
    assert checks["type"] == "checkerboard" and checks["checks"] == [2, 2]
    # swapped: Mitsuba's one-channel eval_1 of a checkerboard returns color1 where eval returns color0
    assert checks["color0"] == pytest.approx([0.5] * 3) and checks["color1"] == pytest.approx([0.2] * 3)
    assert m["nm"] == {
        "type": "two_sided",
        "bsdf": {
            "type": "rough_conductor",
            "alpha": 0.2,
            "base_color": [1.0, 1.0, 1.0],
            "specular_reflectance": [1.0, 1.0, 1.0],
            "normal_map": {"type": "image", "file": "normal.png", "scale": [1.0, 1.0], "colorspace": "linear", "filter": "bilinear"},
            "normal_bitangent": "cross",  # Mitsuba's frame: N x dp/du whatever the uv layout
        },
    }
    mask = {"type": "image", "file": "mask.png", "scale": [1.0, 1.0], "colorspace": "linear", "filter": "bilinear"}
    assert m["mk"] == {"type": "diffuse", "reflectance": [0.5] * 3, "two_sided": False, "opacity": mask, "alpha_cutoff": 0.5}
    assert m["clear"] == {"type": "diffuse", "reflectance": [0.5] * 3, "two_sided": False, "opacity": CUT_OUT}
    # the roughplastic's textured alpha keeps the smooth coat's transmittance (Mitsuba's roughplastic tabulates a scalar alpha's)
    coat = [x for x in r.warnings if "smooth coat's Fresnel transmittance" in x]
    assert len(coat) == 1 and "line 4" in coat[0]
    w = "\n".join(x for x in r.warnings if x not in coat)
    assert "opacity cut out below 0.5" in w and "a constant opacity 0.3: rendered cut out" in w and "tangent frame" in w
    assert "textured" not in w and "dropped" not in w
    validate_scene(r.scene)
    # the same file also as a raw alpha: its own derived image, the texels as numbers (bench/scene_fuzz.py round 9, 9097:
    # both alphas read the first one's decoding)
    raw = MAPS.replace(
        '<bsdf type="roughplastic" id="rp">',
        (
            '<bsdf type="roughconductor" id="raw"><texture name="alpha" type="bitmap"><string name="filename" value="rough.png"/>'
            '<boolean name="raw" value="true"/><string name="filter_type" value="nearest"/></texture></bsdf>'
            '<bsdf type="roughplastic" id="rp">'
        ),
    )
    r = _xml(raw, tmp_path)
    srgb_file, raw_file = (r.scene["materials"][k]["roughness_texture"]["file"] for k in ("rc", "raw"))
    assert srgb_file == derived and raw_file != derived
    assert np.array_equal(_read_exr(r.files[derived].data, tmp_path)[..., 0], expect)
    as_numbers = np.sqrt(np.clip(np.asarray(texels) / 255.0, 1e-4, 1.0)).astype(np.float32)
    assert np.array_equal(_read_exr(r.files[raw_file].data, tmp_path)[..., 0], as_numbers)
    # a non-raw normal map is sRGB-decoded by Mitsuba: forced srgb here (clfarm's auto reads data linear)
    r = _xml(MAPS.replace('<boolean name="raw" value="true"/>', ""), tmp_path)
    assert r.scene["materials"]["nm"]["bsdf"]["normal_map"]["colorspace"] == "srgb"


def _clfarm_checker(tex: dict, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """clfarm's 2x2-check lookup (worker/texture_atlas.py: color0 at (0, 0)) at (su·u + ou, sv·v + ov)."""
    (su, sv), (ou, ov) = tex["scale"], tex.get("offset", [0.0, 0.0])
    x, y = np.mod(su * u + ou, 1.0) >= 0.5, np.mod(sv * v + ov, 1.0) >= 0.5
    return np.where((x == y)[:, None], np.asarray(tex["color0"]), np.asarray(tex["color1"]))


def _mitsuba_checker(u, v, colors, scale, translate, one_channel: bool = False) -> np.ndarray:
    """Mitsuba 3's checkerboard under to_uv = translate · scale, at (u, v): Mitsuba's own evaluation where it is
    installed, else its formula (src/textures/checkerboard.cpp: color0 where frac(x) > 1/2 and frac(y) > 1/2 agree).
    one_channel: its ``eval_1`` (what an alpha or a mask's opacity reads), which swaps the two colours, three times."""
    try:
        import mitsuba as mi
    except ImportError:
        x, y = scale[0] * u + translate[0], scale[1] * v + translate[1]
        same = (x - np.floor(x) > 0.5) == (y - np.floor(y) > 0.5)
        first, second = (colors[1], colors[0]) if one_channel else (colors[0], colors[1])
        return np.where(same[:, None], np.asarray(first), np.asarray(second))
    mi.set_variant("scalar_rgb")
    tex = mi.load_dict(
        {
            "type": "checkerboard",
            "color0": {"type": "rgb", "value": colors[0]},
            "color1": {"type": "rgb", "value": colors[1]},
            "to_uv": mi.ScalarTransform4f().translate([translate[0], translate[1], 0.0])
            @ mi.ScalarTransform4f().scale([scale[0], scale[1], 1.0]),
        }
    )
    out = []
    for a, b in zip(u, v, strict=True):
        si = mi.SurfaceInteraction3f()
        si.uv = mi.Point2f(a, b)
        out.append([tex.eval_1(si)] * 3 if one_channel else list(tex.eval(si)))
    return np.asarray(out)


@pytest.mark.parametrize("plugin", ["alpha", "opacity"])
def test_a_checkerboard_read_as_one_number_lies_where_mitsubas_eval_1_does(tmp_path, plugin):
    """A checkerboard alpha (roughconductor) or mask opacity: clfarm's checks at (u, v) hold what Mitsuba's eval_1
    returns there (as √α for an alpha), which is the swap of its eval (fuzz scene 3054: an unswapped alpha
    checkerboard was 1.71× Mitsuba's mean on its own)."""
    colors = ([0.09] * 3, [0.64] * 3)
    checker = (
        '<texture type="checkerboard" name="{}"><rgb name="color0" value="0.09"/><rgb name="color1" value="0.64"/>'
        '<transform name="to_uv"><scale x="3" y="2"/></transform></texture>'
    )
    if plugin == "alpha":
        body = f'<bsdf type="roughconductor" id="m">{checker.format("alpha")}</bsdf>'
    else:
        body = f'<bsdf type="mask" id="m">{checker.format("opacity")}<bsdf type="diffuse"/></bsdf>'
    m = _xml(body, tmp_path).scene["materials"]["m"]
    tex = m["roughness_texture"] if plugin == "alpha" else m["opacity"]
    rng = np.random.default_rng(7)
    u, v = rng.uniform(0.0, 1.0, 64), rng.uniform(0.0, 1.0, 64)
    ours = _clfarm_checker(tex, u, v)
    theirs = _mitsuba_checker(u, v, colors, (3.0, 2.0), (0.0, 0.0), one_channel=True)
    assert np.allclose(ours**2 if plugin == "alpha" else ours, theirs, atol=1e-6)


def test_a_shared_checkerboard_is_turned_for_the_obj_only(tmp_path):
    """Mitsuba reads an OBJ's vt as (u, 1 - v) and a PLY's uvs as they are; clfarm keeps both files' v. The OBJ gets
    a turned copy of the shared material, whose lookups at clfarm's v equal Mitsuba's own checkerboard at its v."""
    for name in ("uvquad.obj", "uvquad.ply"):
        (tmp_path / name).write_bytes((DATA / "mitsuba" / "meshes" / name).read_bytes())
    checker = (
        '<texture type="checkerboard" name="reflectance"><rgb name="color0" value="0.9, 0.6, 0.1"/>'
        '<rgb name="color1" value="0.1, 0.3, 0.8"/><transform name="to_uv"><scale x="1.3" y="2.7"/>'
        '<translate x="0.15" y="-0.4"/></transform></texture>'
    )
    body = f'<bsdf type="diffuse" id="c">{checker}</bsdf>' + "".join(
        f'<shape type="{kind}"><string name="filename" value="uvquad.{kind}"/><ref id="c"/></shape>' for kind in ("obj", "ply")
    )
    s = _xml(body + '<shape type="rectangle"><ref id="c"/></shape>', tmp_path).scene
    validate_scene(s)
    assert [shape["material"] for shape in s["shapes"]] == ["c-v-turned", "c", "c"]
    plain, turned = s["materials"]["c"]["reflectance"], s["materials"]["c-v-turned"]["reflectance"]
    rng = np.random.default_rng(1)
    u, v = rng.uniform(-0.5, 1.5, 400), rng.uniform(-0.5, 1.5, 400)
    theirs_arr = _mitsuba_checker(u, v, ([0.9, 0.6, 0.1], [0.1, 0.3, 0.8]), (1.3, 2.7), (0.15, -0.4))
    np.testing.assert_allclose(_clfarm_checker(plain, u, v), theirs_arr, atol=1e-6)  # the PLY's and the rectangle's v
    np.testing.assert_allclose(_clfarm_checker(turned, u, 1.0 - v), theirs_arr, atol=1e-6)  # the OBJ's v' = 1 - v
    assert not np.allclose(_clfarm_checker(plain, u, 1.0 - v), theirs_arr)  # the untouched material on the OBJ: wrong


def test_a_bitmap_turns_a_disks_and_a_plys_v_and_their_checkerboards_follow(tmp_path):
    """With a bitmap in its material a disk is mirrored (v turned) and a ply rewritten with v turned: their
    checkerboards read the turned copy; a disk without one keeps the original. A ply without uvs is refused."""
    from service.importers import ImportRefused
    from service.scene.meshfile import load_mesh

    _grey_png(tmp_path / "a.png", [[128, 128], [128, 128]])
    (tmp_path / "uvquad.ply").write_bytes((DATA / "mitsuba" / "meshes" / "uvquad.ply").read_bytes())
    (tmp_path / "quad.ply").write_bytes((DATA / "mitsuba" / "meshes" / "quad.ply").read_bytes())
    bsdfs = (
        '<bsdf type="roughplastic" id="rp"><texture type="bitmap" name="alpha"><string name="filename" value="a.png"/></texture>'
        '<texture type="checkerboard" name="diffuse_reflectance"><transform name="to_uv"><scale x="2" y="3"/></transform>'
        '</texture></bsdf><bsdf type="diffuse" id="c"><texture type="checkerboard" name="reflectance"/></bsdf>'
    )
    shapes = '<shape type="disk"><ref id="rp"/></shape><shape type="disk"><ref id="c"/></shape>'
    shapes += '<shape type="ply"><string name="filename" value="uvquad.ply"/><ref id="rp"/></shape>'
    r = _xml(bsdfs + shapes, tmp_path)
    validate_scene(r.scene)
    turned_disk, disk, ply = r.scene["shapes"]
    assert (turned_disk["material"], disk["material"], ply["material"]) == ("rp-v-turned", "c", "rp-v-turned")
    assert turned_disk["transform"][0]["matrix"][1][1] == -1.0 and disk["transform"][0]["matrix"][1][1] == 1.0
    plain, turned = r.scene["materials"]["rp"]["diffuse_reflectance"], r.scene["materials"]["rp-v-turned"]["diffuse_reflectance"]
    assert (turned["color0"], turned["color1"], turned["offset"]) == (plain["color1"], plain["color0"], [0.0, -3.0])
    original, rewritten = load_mesh(tmp_path / "uvquad.ply", "ply"), load_mesh(r.files[ply["file"]].data, "ply")
    assert ply["file"].endswith("-v-turned.ply")
    np.testing.assert_array_equal(rewritten.vertices, original.vertices)
    np.testing.assert_array_equal(rewritten.faces, original.faces)
    np.testing.assert_array_equal(rewritten.normals, original.normals)
    np.testing.assert_array_equal(rewritten.uvs, original.uvs * [1, -1] + [0, 1])
    with pytest.raises(ImportRefused, match=r"shape.*quad\.ply.*no texture coordinates"):
        _xml(bsdfs + '<shape type="ply"><string name="filename" value="quad.ply"/><ref id="rp"/></shape>', tmp_path)


def test_an_emitting_thin_dielectric_warns_that_mitsuba_drops_its_emission(tmp_path):
    # bench/scene_fuzz.py 5053: Mitsuba 3.9.1 shows an emitting thindielectric's emission at max_depth 1 only
    pane = '<shape type="rectangle"><bsdf type="thindielectric"/><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>'
    r = _xml(pane, tmp_path)
    assert [w for w in r.warnings if "area emitter on a thindielectric" in w and "line" in w]
    r = _xml(pane.replace('<bsdf type="thindielectric"/>', '<bsdf type="diffuse"/>'), tmp_path)
    assert not [w for w in r.warnings if "thindielectric" in w]


def test_a_bitmapped_or_anisotropic_cube_is_mitsubas_cube_mesh(tmp_path):
    # bench/scene_fuzz.py: bitmaps on cubes (4004, 4037: blocks 2.8x and 4.9x noise) and an anisotropic cube
    # (5058: 1.28 of Mitsuba's mean) lay differently on clfarm's box; as Mitsuba's own cube mesh they agree
    _grey_png(tmp_path / "t.png", [[40, 200], [120, 80]])
    bitmap = '<bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="t.png"/></texture></bsdf>'
    aniso = '<bsdf type="roughconductor"><float name="alpha_u" value="0.1"/><float name="alpha_v" value="0.4"/></bsdf>'
    checks = '<bsdf type="diffuse"><texture type="checkerboard" name="reflectance"/></bsdf>'
    shapes = [_xml(f'<shape type="cube">{b}</shape>', tmp_path).scene["shapes"][0] for b in (bitmap, aniso, checks)]
    assert [s["type"] for s in shapes] == ["mesh", "mesh", "box"]  # a checkerboard reads the box's (u, v) as Mitsuba's
    # round 8 (8181: blocks 14.8x): the anisotropy on a two-BSDF twosided's back face (a flipped cube shows it outside)
    plastic = '<bsdf type="roughplastic"><float name="alpha" value="0.2"/></bsdf>'
    back = _xml(f'<shape type="cube"><bsdf type="twosided">{plastic}{aniso}</bsdf></shape>', tmp_path).scene["shapes"][0]
    assert back["type"] == "mesh" and back["vertices"] == shapes[1]["vertices"] and back["uvs"] == shapes[1]["uvs"]
    both_iso = _xml(f'<shape type="cube"><bsdf type="twosided">{plastic}{checks}</bsdf></shape>', tmp_path).scene["shapes"][0]
    assert both_iso["type"] == "box"
    assert shapes[0]["vertices"] == shapes[1]["vertices"] and len(shapes[0]["indices"]) == 12
    assert shapes[0]["uvs"] == [[u, 1 - v] for u, v in shapes[1]["uvs"]]  # a bitmap's rows: v turned, as a rectangle's
    assert not [w for w in _xml(f'<shape type="cube">{bitmap}</shape>', tmp_path).warnings if "parameterises" in w]
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    p = mi.traverse(mi.load_dict({"type": "cube"}))
    corners = np.asarray(shapes[1]["vertices"], float)[np.asarray(shapes[1]["indices"])]
    theirs = np.array(p["vertex_positions"]).reshape(-1, 3)[np.array(p["faces"]).reshape(-1, 3)]
    np.testing.assert_array_equal(corners, theirs)  # the same triangles, corner for corner
    uv = np.asarray(shapes[1]["uvs"], float)[np.asarray(shapes[1]["indices"])]
    np.testing.assert_array_equal(uv, np.array(p["vertex_texcoords"]).reshape(-1, 2)[np.array(p["faces"]).reshape(-1, 3)])
    n = np.asarray(shapes[1]["normals"], float)[np.asarray(shapes[1]["indices"])]
    np.testing.assert_array_equal(n, np.array(p["vertex_normals"]).reshape(-1, 3)[np.array(p["faces"]).reshape(-1, 3)])


def test_an_anisotropic_sphere_warns_unless_mitsubas_pole_is_clfarms_y(tmp_path):
    # bench/scene_fuzz.py round 8, 8045 (1.7 % of the image's red; a gold sphere of alphas 0.15 and 0.54 alone 1.5 %,
    # 55x the noise): Mitsuba's alpha_u runs along its sphere's dp/du, around to_world's z; clfarm's around world y
    # (tests/test_surface_maps.py `test_an_analytic_spheres_anisotropy_runs_along_its_u_around_world_y`)
    aniso = '<bsdf type="roughconductor"><float name="alpha_u" value="0.15"/><float name="alpha_v" value="0.5"/></bsdf>'
    iso = '<bsdf type="roughconductor"><float name="alpha" value="0.3"/></bsdf>'
    back = f'<bsdf type="twosided"><bsdf type="diffuse"/>{aniso}</bsdf>'
    turned = {
        "z": '<point name="center" x="1" y="2" z="3"/><float name="radius" value="0.5"/>',
        "+y": '<transform name="to_world"><scale value="0.5"/><rotate x="1" angle="-90"/><translate x="1" y="2" z="3"/></transform>',
        "-y": '<transform name="to_world"><rotate x="1" angle="90"/><rotate y="1" angle="30"/></transform>',
        "x": '<transform name="to_world"><rotate y="1" angle="90"/></transform>',
    }

    def warned(place: str, bsdf: str) -> list[str]:
        return [w for w in _xml(f'<shape type="sphere">{turned[place]}{bsdf}</shape>', tmp_path).warnings if "on a sphere" in w]

    assert len(warned("z", aniso)) == 1 and "(0, 0, 1)" in warned("z", aniso)[0] and "around world y" in warned("z", aniso)[0]
    assert "(1, 0, 0)" in warned("x", aniso)[0] and "s.xml line 2" in warned("x", aniso)[0]
    assert len(warned("z", back)) == 1  # the anisotropic face of a two-BSDF twosided
    assert warned("+y", aniso) == warned("-y", aniso) == warned("z", iso) == []
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    # Mitsuba's own shading tangent at points of the sphere: along pole × n, the pole its to_world's z
    for pole, place in (((0, 0, 1), "z"), ((0, 1, 0), "+y"), ((0, -1, 0), "-y"), ((1, 0, 0), "x")):
        xml = f'<scene version="3.0.0"><shape type="sphere">{turned[place]}{aniso}</shape></scene>'
        sc = mi.load_string(xml)
        c = np.array(sc.bbox().center())
        for d in np.array([[0.3, -0.5, 0.8], [-0.7, 0.2, 0.4], [0.1, 0.9, -0.3]]):
            d = d / np.linalg.norm(d)
            si = sc.ray_intersect(mi.Ray3f(mi.Point3f(*(c + 5 * d)), mi.Vector3f(*(-d))))
            n, s = np.array(si.sh_frame.n), np.array(si.sh_frame.s)
            want = np.cross(pole, n)
            np.testing.assert_allclose(abs(s @ want) / np.linalg.norm(want), 1.0, atol=1e-5)


def test_a_checkerboard_on_a_sphere_warns_as_a_bitmap_does(tmp_path):
    # bench/scene_fuzz.py round 8, 8045: a checkered sphere (front, of a two-BSDF twosided) lay on clfarm's sphere
    # (u, v), not Mitsuba's, without a word (0.981 of Mitsuba's green at 160 σ under a point light; uniform, 0.9996)
    checks = '<texture type="checkerboard" name="reflectance"><rgb name="color0" value="0.8, 0.3, 0.6"/></texture>'
    plastic = '<bsdf type="plastic"/>'

    def warned(shape: str, bsdf: str) -> list[str]:
        return [w for w in _xml(f'<shape type="{shape}">{bsdf}</shape>', tmp_path).warnings if "parameterises (u, v)" in w]

    assert len(warned("sphere", f'<bsdf type="diffuse">{checks}</bsdf>')) == 1
    assert "checkerboard" in warned("sphere", f'<bsdf type="twosided"><bsdf type="diffuse">{checks}</bsdf>{plastic}</bsdf>')[0]
    assert len(warned("sphere", f'<bsdf type="twosided">{plastic}<bsdf type="diffuse">{checks}</bsdf></bsdf>')) == 1  # the back
    assert warned("rectangle", f'<bsdf type="diffuse">{checks}</bsdf>') == warned("sphere", '<bsdf type="diffuse"/>') == []


def test_a_define_the_scene_never_uses_is_refused_naming_it_as_mitsuba_does(tmp_path):
    """`-D name=value` for a parameter no `$name` of the XML uses was accepted silently (a misspelt -D
    rendered the file's default without a word); Mitsuba 3's loader refuses it ("Found unused parameters"),
    a <default> of that name or not, and so does the import now. One used only in an include counts."""
    from service.importers import ImportRefused

    sensor = '<sensor type="perspective"><sampler type="independent"><integer name="sample_count" value="$spp"/></sampler></sensor>'
    body = f'<default name="spp" value="4"/><default name="unused_default" value="1"/>{sensor}<shape type="sphere"/>'
    assert _xml(body, tmp_path, defines={"spp": "8"}).scene["integrator"]["spp"] == 8
    refused = [({"sp": "8"}, "-D sp=8: s.xml"), ({"unused_default": "2"}, "-D unused_default=2"), ({"spp": "8", "a": "1"}, "-D a=1")]
    for defines, named in refused:
        with pytest.raises(ImportRefused) as e:
            _xml(body, tmp_path, defines=defines)
        assert str(e.value).startswith(named) and "never uses $" in str(e.value), str(e.value)
    (tmp_path / "inc.xml").write_text('<scene version="3.0.0"><shape type="sphere"><float name="radius" value="$r"/></shape></scene>')
    assert _xml('<include filename="inc.xml"/>', tmp_path, defines={"r": "2"}).scene["shapes"][0]["radius"] == 2.0
    (tmp_path / "s.xml").write_text(f'<scene version="3.0.0">{body}</scene>')
    run = clfarm("import", str(tmp_path / "s.xml"), "-o", str(tmp_path / "out.json"), "-D", "sp=8")
    assert run.returncode == 2 and "-D sp=8" in run.stderr and "Traceback" not in run.stderr, run.stderr
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    with pytest.raises(RuntimeError, match=r"unused parameters"):  # what the import follows (3.9.1)
        mi.load_file(str(tmp_path / "s.xml"), unused_default="2")
    mi.load_file(str(tmp_path / "s.xml"), spp="8")
