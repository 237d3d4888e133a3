"""`render --in-process` loads a scene's mesh files on a thread from the start (worker/assets.py
AssetSource.prefetch_meshes): compile_scene then gets the same arrays, and a bad file the same
error, as loading it itself."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.meshfile import MeshFileError, load_mesh
from tests.scenes import scene
from worker.assets import AssetError, AssetSource, mesh_files
from worker.scene_compile import compile_scene


def _obj(path, n=40, seed=5):
    rng = np.random.default_rng(seed)
    v = rng.uniform(-1, 1, (n, 3))
    f = rng.integers(1, n + 1, (2 * n, 3))
    path.write_text("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in f))
    return path


def test_a_prefetched_mesh_is_the_loaded_one_and_handed_out_once(tmp_path):
    _obj(tmp_path / "a.obj")
    want = load_mesh((tmp_path / "a.obj").read_bytes(), "obj")
    assets = AssetSource(base_dir=tmp_path)
    assets.prefetch_meshes([("a.obj", None, "obj")])
    assert ("a.obj", None, "obj") in assets._meshes
    got = assets.mesh("a.obj", None, "obj")
    assert not assets._meshes  # taken: nothing keeps it
    again = assets.mesh("a.obj", None, "obj")  # loaded here this time
    for m in (got, again):
        assert m.vertices.tobytes() == want.vertices.tobytes() and m.faces.tobytes() == want.faces.tobytes()


@pytest.mark.parametrize("name, content, error", [("bad.obj", "v 0 0 0\nf 1 2 9\n", MeshFileError), ("missing.obj", None, AssetError)])
def test_a_prefetched_bad_file_raises_what_loading_it_raises(tmp_path, name, content, error):
    if content is not None:
        (tmp_path / name).write_text(content)
    direct = AssetSource(base_dir=tmp_path)
    with pytest.raises(error) as want:
        direct.mesh(name, None, "obj")
    assets = AssetSource(base_dir=tmp_path)
    assets.prefetch_meshes([(name, None, "obj")])
    with pytest.raises(error) as got:
        assets.mesh(name, None, "obj")
    assert str(got.value) == str(want.value)


def test_compile_scene_with_prefetched_meshes_gives_the_same_arrays(tmp_path):
    _obj(tmp_path / "a.obj", seed=1)
    _obj(tmp_path / "b.obj", n=30, seed=2)
    shapes = [
        {"type": "mesh", "file": "a.obj", "transform": [{"rotate_y": 30}]},
        {"type": "mesh", "file": "b.obj", "transform": [{"translate": [0, 1, 0]}]},
        {"type": "mesh", "file": "a.obj", "flip_normals": True},  # the same file twice: the second loads it itself
        {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": [[0, 1, 2]]},
    ]
    sc = validate_scene(scene(shapes, lights=[{"type": "point", "position": [0, 3, 0], "intensity": 1.0}]))
    keys = mesh_files(sc)
    assert keys == [("a.obj", None, "obj"), ("b.obj", None, "obj"), ("a.obj", None, "obj")]  # not the inline mesh
    want = compile_scene(sc, AssetSource(base_dir=tmp_path))
    assets = AssetSource(base_dir=tmp_path)
    assets.prefetch_meshes(keys)
    got = compile_scene(sc, assets)
    assert not assets._meshes
    for name in ("triangles", "tri_normals", "tri_uvs", "tri_info", "tri_ng", "lights"):
        assert getattr(got, name).tobytes() == getattr(want, name).tobytes(), name


def test_the_document_guess_is_what_the_validated_scene_names(tmp_path):
    """`mesh_files_of_document` (what `render --in-process` starts loading before validating) gives
    `mesh_files` of the validated scene for files (suffix or format) and assets, and leaves out what
    is not a mesh file, or is malformed, rather than raising."""
    from worker.assets import mesh_files_of_document

    sha = "ab" * 32
    shapes = [
        {"type": "mesh", "file": "a.obj"},
        {"type": "mesh", "file": "B.PLY"},
        {"type": "mesh", "file": "c.mesh", "format": "obj"},
        {"type": "mesh", "asset": sha, "format": "ply"},
        {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": [[0, 1, 2]]},
        {"type": "sphere", "center": [0, 0, 0], "radius": 1.0},
    ]
    doc = scene(shapes, lights=[{"type": "point", "position": [0, 3, 0], "intensity": 1.0}])
    assert mesh_files_of_document(doc) == mesh_files(validate_scene(doc))
    assert mesh_files_of_document(doc) == [("a.obj", None, "obj"), ("B.PLY", None, "ply"), ("c.mesh", None, "obj"), (None, sha, "ply")]
    odd = [{"type": "mesh", "file": 3}, {"type": "mesh", "file": "x.stl"}, {"type": "mesh", "asset": sha}, {"type": "mesh"}, "mesh", None]
    assert mesh_files_of_document({"shapes": odd}) == []
    assert mesh_files_of_document({"shapes": "mesh"}) == [] and mesh_files_of_document([1]) == []


def test_keep_prefetched_lets_go_of_the_guesses_the_scene_does_not_name(tmp_path):
    _obj(tmp_path / "a.obj")
    _obj(tmp_path / "b.obj", seed=3)
    assets = AssetSource(base_dir=tmp_path)
    assets.prefetch_meshes([("a.obj", None, "obj"), ("b.obj", None, "obj")])
    assets.keep_prefetched([("b.obj", None, "obj")])
    assert list(assets._meshes) == [("b.obj", None, "obj")]
    want = load_mesh((tmp_path / "b.obj").read_bytes(), "obj")
    assert assets.mesh("b.obj", None, "obj").vertices.tobytes() == want.vertices.tobytes()


def test_prefetched_warnings_wait_for_the_loads_and_leave_the_meshes_to_take(tmp_path):
    (tmp_path / "lines.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nl 1 2\nf 1 2 3\n")
    (tmp_path / "bad.obj").write_text("v 0 0 0\nf 1 2 9\n")
    _obj(tmp_path / "clean.obj")
    keys = [("lines.obj", None, "obj"), ("bad.obj", None, "obj"), ("clean.obj", None, "obj")]
    assets = AssetSource(base_dir=tmp_path)
    assets.prefetch_meshes(keys)
    notes = assets.prefetched_warnings(keys)
    assert list(notes) == [keys[0], keys[2]]  # the failed load left out: `mesh` raises it
    assert notes[keys[2]] == () and any("'l' line(s)" in w for w in notes[keys[0]])
    assert len(assets.mesh(*keys[0]).faces) == 1 and not any(k == keys[0] for k in assets._meshes)
    with pytest.raises(MeshFileError, match="bad.obj"):
        assets.mesh(*keys[1])


def test_render_in_process_prints_each_mesh_files_warnings_once_before_rendering(tmp_path):
    """`clfarm render --in-process scene.json`: what the OBJ reader left out, on stderr, once per
    file (two shapes name lines.obj), before the image is written; as `clfarm submit` prints the farm's."""
    import json

    from farm_fixtures import tiny_scene
    from inprocess_cli import clfarm_in_process

    (tmp_path / "lines.obj").write_text("v -1 0 -1\nv 1 0 -1\nv 0 1 -1\nl 1 2\nl 2 3\nf 1 2 3\n")
    (tmp_path / "concave.obj").write_text("v 0 0 0\nv 2 0 0\nv 2 2 0\nv 1 0.5 0\nv 0 2 0\nf 1 2 3 4 5\n")
    _obj(tmp_path / "clean.obj")
    doc = tiny_scene(width=16, height=16, spp=1)
    doc["shapes"] += [{"type": "mesh", "file": f} for f in ("lines.obj", "clean.obj", "lines.obj", "concave.obj")]
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    r = clfarm_in_process("render", tmp_path / "scene.json", "-o", tmp_path / "out.exr", "--in-process")
    assert r.exit_code == 0, r.stderr
    err = " ".join(r.stderr.split())
    lines = "warning: shapes[3].file (lines.obj): line 4: 2 'l' line(s) (polylines) ignored"
    concave = "warning: shapes[6].file (concave.obj): line 6 ('f 1 2 3 4 5'): 1 concave polygon(s) fan-triangulated"
    assert err.count(lines) == 1 and err.count(concave) == 1 and err.count("warning:") == 2
    assert "shapes[5]" not in err and "clean.obj" not in err
    assert err.index("warning:") < err.index("wrote ")
