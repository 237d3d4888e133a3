"""`clfarm submit` and `render` read only the files inside the scene's folder (issue 9, item 8).

A scene is data that may come from anyone; the files it names are read and
uploaded by the user running the CLI. A name that resolves outside the scene
file's folder (``..``, an absolute path, a symlink) is refused, naming the
field, with exit code 2 and nothing uploaded, unless ``--allow-outside-files``.
"""

from __future__ import annotations

import hashlib
import json

import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401
from test_cli import TRI_OBJ, clean_env, clfarm

from service.client import check_named_files
from service.scene import SceneError, validate_scene
from worker.assets import AssetError, AssetSource

SECRET_OBJ = "v -0.5 0.2 0.8\nv 0.5 0.2 0.8\nv 0 1.3 0.8\nf 1 2 3\n# secret\n"


def layout(tmp_path, how: str):
    """A scene folder whose scene names a mesh outside it (``how``), and the outside file's bytes."""
    outside = tmp_path / "private" / "secret.obj"
    outside.parent.mkdir()
    outside.write_text(SECRET_OBJ)
    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "meshes").mkdir()
    (folder / "meshes" / "tri.obj").write_text(TRI_OBJ)
    if how == "dotdot":
        name = "../private/secret.obj"
    elif how == "absolute":
        name = str(outside)
    else:  # a symlink inside the folder that points out of it
        (folder / "meshes" / "link.obj").symlink_to(outside)
        name = "meshes/link.obj"
    scene = tiny_scene(width=16, height=16, spp=4)
    scene["shapes"].append({"type": "mesh", "file": "meshes/tri.obj", "material": "red"})
    scene["shapes"].append({"type": "mesh", "file": name, "material": "red"})
    path = folder / "scene.json"
    path.write_text(json.dumps(scene))
    return path, outside.read_bytes()


def asset_stored(farm, blob: bytes) -> bool:
    return farm.client.http.head(f"/v1/assets/{hashlib.sha256(blob).hexdigest()}").status_code == 200


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlink"])
def test_submit_refuses_a_file_outside_the_scene_folder_and_uploads_nothing(api_farm, tmp_path, how):
    scene, secret = layout(tmp_path, how)
    r = clfarm("submit", scene, env=clean_env(CLFARM_URL=api_farm.url))
    assert r.returncode == 2, r.stdout + r.stderr
    text = " ".join(r.stderr.split())
    assert "shapes[4].file:" in text and "is outside the scene's folder" in text, r.stderr
    assert "--allow-outside-files" in text and "Traceback" not in r.stderr
    assert not asset_stored(api_farm, secret), "the outside file was uploaded"
    assert not asset_stored(api_farm, TRI_OBJ.encode()), "nothing is uploaded when a file is refused"


def test_allow_outside_files_uploads_it(api_farm, tmp_path):
    scene, secret = layout(tmp_path, "dotdot")
    r = clfarm("submit", scene, "--allow-outside-files", env=clean_env(CLFARM_URL=api_farm.url))
    assert r.returncode == 0, r.stderr
    assert asset_stored(api_farm, secret)


@pytest.mark.parametrize("mode", ["--in-process", "temporary farm"])
def test_render_refuses_a_file_outside_the_scene_folder(tmp_path, mode):
    scene, _ = layout(tmp_path, "symlink")
    out = tmp_path / "out.exr"
    r = clfarm("render", scene, "-o", out, *([mode] if mode.startswith("--") else []))
    assert r.returncode == 2, r.stdout + r.stderr
    assert "shapes[4].file:" in r.stderr and "outside the scene's folder" in " ".join(r.stderr.split()), r.stderr
    assert "temporary local farm" not in r.stderr, "refused before any farm starts"
    assert not out.exists()


def test_every_outside_field_is_named_at_once(tmp_path):
    scene_path, _ = layout(tmp_path, "absolute")
    data = json.loads(scene_path.read_text())
    data["shapes"][3]["file"] = "../private/secret.obj"
    with pytest.raises(SceneError) as e:
        check_named_files(validate_scene(data), scene_path.parent)
    assert [m.split(":")[0] for m in e.value.messages] == ["shapes[3].file", "shapes[4].file"]
    check_named_files(validate_scene(data), scene_path.parent, allow_outside=True)  # allowed: both readable


def test_a_confined_asset_source_refuses_what_resolves_outside(tmp_path):
    """The in-process renderer's own check: a file swapped for a symlink after the CLI's check is still refused."""
    scene, secret = layout(tmp_path, "symlink")
    confined = AssetSource(base_dir=scene.parent, confine=True)
    assert confined.file_bytes("meshes/tri.obj") == TRI_OBJ.encode()
    for name in ("meshes/link.obj", "../private/secret.obj", str(tmp_path / "private" / "secret.obj")):
        with pytest.raises(AssetError, match="outside the scene's folder"):
            confined.file_bytes(name)
    assert AssetSource(base_dir=scene.parent).file_bytes("meshes/link.obj") == secret, "unconfined: as before"
