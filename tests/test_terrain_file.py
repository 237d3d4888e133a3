"""Terrain points from a CSV or .npy file or asset (service/scene/terrainfile.py).

* A small CSV (with a header and a comment) and the same points as .npy make exactly
  the triangles the inline points make.
* Hostile files are refused before triangulation, by the loader and, through the real
  API (redis-server and uvicorn), with a 422 naming ``shapes[i].asset``: too many points
  for max_triangles (counted from the .npy header or the CSV's lines, before parsing),
  NaN, a wrong shape, an object dtype, a header that promises more data than there is.
* A farm scene that names the points by ``file`` is refused; ``format`` is required with an asset.
"""

from __future__ import annotations

import io

import httpx
import numpy as np
import pytest
from farm_fixtures import start_farm, tiny_scene

from service.scene import SceneError, validate_scene
from service.scene.terrainfile import TerrainFileError, load_points
from worker.assets import AssetSource
from worker.scene_compile import compile_scene

POINTS = np.random.default_rng(4).uniform(-1, 1, (40, 3)) * [2, 2, 0.3]
MAX_TRIANGLES = 1000


def csv_bytes(p: np.ndarray, header: bool = True) -> bytes:
    lines = (["x,y,h"] if header else []) + ["# survey 2026"] + [f"{x!r}, {y!r},{h!r}" for x, y, h in p.tolist()]
    return ("\n".join(lines) + "\n").encode()


def npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=True)
    return buf.getvalue()


def terrain_scene(shape: dict) -> dict:
    d = tiny_scene()
    d["shapes"] = [{"type": "terrain", **shape}] + d["shapes"][2:]
    return d


@pytest.mark.parametrize("fmt", ["csv", "npy"])
def test_a_file_makes_the_inline_terrain(tmp_path, fmt):
    (tmp_path / f"survey.{fmt}").write_bytes(csv_bytes(POINTS) if fmt == "csv" else npy_bytes(POINTS))
    from_file = compile_scene(validate_scene(terrain_scene({"file": f"survey.{fmt}"})), AssetSource(tmp_path))
    inline = compile_scene(validate_scene(terrain_scene({"points": POINTS.tolist()})))
    assert len(inline.triangles) > 40
    np.testing.assert_array_equal(from_file.triangles, inline.triangles)
    np.testing.assert_array_equal(from_file.tri_normals, inline.tri_normals)


HOSTILE = [
    ("csv", csv_bytes(np.zeros((600, 3))), "600 points make up to 1195 triangles, beyond the limit max_triangles=1000"),
    ("npy", npy_bytes(np.zeros((600, 3))), "600 points make up to 1195 triangles, beyond the limit max_triangles=1000"),
    ("csv", csv_bytes(np.vstack([POINTS[:5], [[0.1, np.nan, 0.0]]])), "point 5 is not finite"),
    ("npy", npy_bytes(np.vstack([POINTS[:5], [[0.1, 0.2, np.inf]]])), "point 5 is not finite"),
    ("csv", b"1,2,3\n4,5\n6,7,8\n0,0,1\n", "line 2 of the points: needs 3 comma-separated numbers"),
    ("csv", b"1,2,3\n4,5,zz\n6,7,8\n0,0,1\n", "not a number"),
    ("npy", npy_bytes(np.zeros((10, 2))), "shape (10, 2); terrain points need shape (n, 3)"),
    ("npy", npy_bytes(np.array([[{}, 1, 2]] * 4, dtype=object)), "dtype object"),
    ("npy", npy_bytes(np.zeros((8, 3)))[:-16], "the .npy data has"),
    ("csv", b"0,0,0\n1,1,0\n2,2,5\n", "all on one line"),
    ("csv", b"0,0,1e300\n1,0,0\n0,1,0\n", "beyond the limit max_coordinate"),
]


@pytest.mark.parametrize("fmt,data,needle", HOSTILE, ids=[f"{h[0]}-{i}" for i, h in enumerate(HOSTILE)])
def test_hostile_files_are_refused_by_the_loader(fmt, data, needle):
    with pytest.raises(TerrainFileError) as e:
        load_points(data, fmt, MAX_TRIANGLES, 1e6)
    assert needle in str(e.value)


def test_the_count_is_checked_before_parsing():
    # 100k lines of junk: refused by its line count, never parsed (a parse would say "not a number")
    junk = b"a,b,c\n" + b"x,y,z\n" * 100_000
    with pytest.raises(TerrainFileError) as e:
        load_points(junk, "csv", MAX_TRIANGLES, 1e6)
    assert "beyond the limit max_triangles" in str(e.value)


def test_the_contract():
    for shape, needle in (
        ({"asset": "0" * 64}, "format: is required with asset"),
        ({"file": "survey.txt"}, "file: must end in .csv or .npy"),
        ({"file": "a.csv", "points": POINTS.tolist()}, "give exactly one of points, file or asset"),
    ):
        with pytest.raises(SceneError) as e:
            validate_scene(terrain_scene(shape))
        assert any(m.startswith("shapes[0]") and needle in m for m in e.value.messages), e.value.messages


@pytest.fixture(scope="module")
def http(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("terrain"), workers=0, env={"CLFARM_LIMIT_MAX_TRIANGLES": str(MAX_TRIANGLES)}) as farm:
        with httpx.Client(base_url=farm.url, timeout=60) as c:
            yield c


def upload(http, data: bytes) -> str:
    r = http.post("/v1/assets", content=data)
    assert r.status_code in (200, 201), r.text
    return r.json()["sha256"]


@pytest.mark.parametrize("case", [0, 1, 2, 3, 7])
def test_hostile_assets_are_a_422_naming_the_field(http, case):
    fmt, data, needle = HOSTILE[case]
    r = http.post("/v1/jobs", json=terrain_scene({"asset": upload(http, data), "format": fmt}))
    assert r.status_code == 422, r.text
    assert any(e.startswith("shapes[0].asset:") and needle in e for e in r.json()["errors"]), r.json()["errors"]


def test_a_good_asset_is_accepted_and_a_file_is_not(http):
    r = http.post("/v1/jobs", json=terrain_scene({"asset": upload(http, csv_bytes(POINTS)), "format": "csv"}))
    assert r.status_code in (200, 201, 202), r.text
    r = http.post("/v1/jobs", json=terrain_scene({"file": "survey.csv"}))
    assert r.status_code == 422 and any(e.startswith("shapes[0].file:") for e in r.json()["errors"]), r.text
