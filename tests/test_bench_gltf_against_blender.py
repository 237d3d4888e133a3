"""bench/gltf_against_blender.py's files: each case's glTF is what its docstring says (checked through clfarm's import,
which CI runs without bpy), so a comparison against Blender's importer compares the feature it names."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.gltf_against_blender import CASES, GLB, write_case
from service.importers import Options, import_path
from service.scene import validate_scene


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_case_imports_with_its_camera_and_lights(tmp_path, name):
    path, film = write_case(name, 1, tmp_path / name)
    assert path.suffix == (".glb" if name in GLB else ".gltf")
    result, _ = import_path(path, options=Options(spp=4, resolution=film))
    validate_scene(result.scene)
    lights = [light["type"] for light in result.scene["lights"]]
    assert lights == ([] if name == "emissive" else ["directional", "point"])
    assert not any("has no camera" in w for w in result.warnings)


def _import(tmp_path, name: str):
    path, film = write_case(name, 1, tmp_path / name)
    return import_path(path, options=Options(spp=4, resolution=film))[0].scene


def test_the_cases_draw_what_they_name(tmp_path):
    shapes = _import(tmp_path, "no-normals")["shapes"]
    assert ["normals" in s for s in shapes] == [True, False, True]  # the floor, the sphere without, the one with
    strip, fan = _import(tmp_path, "strip-fan")["shapes"][1:]
    assert len(strip["indices"]) == 16 and len(fan["indices"]) == 16  # 18 strip vertices, a fan of 16 + 2
    scenes = _import(tmp_path, "scenes")
    assert len(scenes["shapes"]) == 2 and scenes["name"] == "drawn"  # scene 1's floor and sphere, not scene 0's cube
    sparse = np.asarray(_import(tmp_path, "sparse")["shapes"][1]["vertices"])
    assert np.isclose(sparse[:, 1].max() - sparse[:, 1].min(), 1.8)  # the top face raised by 0.8 through `sparse`
    for mirrored in _import(tmp_path, "mirror")["shapes"][1:]:  # scaled (−1, 1, 1); a mirroring matrix
        v, i = np.asarray(mirrored["vertices"]), np.asarray(mirrored["indices"])
        n = np.cross(v[i[:, 1]] - v[i[:, 0]], v[i[:, 2]] - v[i[:, 0]])
        assert np.all(np.einsum("ij,ij->i", n, v[i].mean(axis=1) - v.mean(axis=0)) > 0)  # still wound outwards
    write_case("texcoord1", 1, tmp_path / "texcoord1")
    doc = json.loads((tmp_path / "texcoord1" / "texcoord1.gltf").read_text())
    assert doc["materials"][1]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] == 1
