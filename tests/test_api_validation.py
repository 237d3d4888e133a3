"""Bad input gets a clear 4xx naming the field, over real HTTP, and never reaches a worker."""

from __future__ import annotations

import hashlib

import httpx
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

CUBE_OBJ = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


def jobs_total(http) -> int:
    return len(http.get("/v1/jobs", params={"limit": 500}).json()["jobs"])


def test_invalid_scene_is_422_with_the_contracts_field_messages(http):
    scene = tiny_scene()
    scene["shapes"][0]["material"] = {"type": "dielectric", "ior": 0.5}
    scene["film"]["width"] = 0
    before = jobs_total(http)
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422
    errors = r.json()["errors"]
    assert "shapes[0].material.ior: must be > 1.0" in errors
    assert any(e.startswith("film.width: must be >= 1") for e in errors)
    assert jobs_total(http) == before


@pytest.mark.parametrize(
    "body, expected",
    [
        (b"{not json", "scene is not valid JSON"),
        (b"", "body: a scene (JSON) is required"),
        (b"[1, 2]", "valid dictionary"),
        (b'{"camera": {"eye": [0,0,1], "target": [0,0,0], "fov": 40}}', "film: is required"),
    ],
)
def test_malformed_bodies_are_422_not_500(http, body, expected):
    r = http.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert any(expected in e for e in r.json()["errors"]), r.json()


def test_bad_query_parameters_are_422_naming_them(http):
    r = http.post("/v1/jobs", params={"priority": 101}, json=tiny_scene())
    assert r.status_code == 422
    assert any(e.startswith("query.priority:") for e in r.json()["errors"])
    assert http.get("/v1/jobs", params={"status": "bogus"}).status_code == 422
    assert http.get("/v1/jobs/NOT-AN-ID").status_code == 422


def test_unknown_asset_is_422_and_a_mesh_file_path_is_refused(http):
    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "asset": "ab" * 32, "format": "obj"})
    scene["shapes"].append({"type": "mesh", "file": "meshes/knot.obj"})
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422
    errors = r.json()["errors"]
    assert any(e.startswith("shapes[3].asset: unknown asset " + "ab" * 32) for e in errors)
    assert any(e.startswith("shapes[4].file: a farm scene names meshes and terrain points by asset sha256") for e in errors)


def test_asset_that_does_not_parse_is_422(http):
    sha = http.post("/v1/assets", content=b"this is not a mesh").json()["sha256"]
    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "asset": sha, "format": "obj"})
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422
    assert any(e.startswith("shapes[3].asset: ") for e in r.json()["errors"])


def test_asset_upload_is_content_addressed_and_readable(http):
    sha = hashlib.sha256(CUBE_OBJ).hexdigest()
    assert http.head(f"/v1/assets/{sha}").status_code == 404
    r = http.post("/v1/assets", content=CUBE_OBJ, params={"sha256": sha})
    assert r.status_code == 201 and r.json() == {"sha256": sha, "size": len(CUBE_OBJ), "created": True}
    again = http.post("/v1/assets", content=CUBE_OBJ)
    assert again.status_code == 200 and again.json()["created"] is False
    head = http.head(f"/v1/assets/{sha}")
    assert head.status_code == 200 and head.headers["content-length"] == str(len(CUBE_OBJ))
    assert http.get(f"/v1/assets/{sha}").content == CUBE_OBJ
    assert http.post("/v1/assets", content=b"other", params={"sha256": sha}).status_code == 422
    assert http.get("/v1/assets/not-a-hash").status_code == 422
    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "asset": sha, "format": "obj"})
    ok = http.post("/v1/jobs", json=scene)
    assert ok.status_code == 201, ok.text
    http.delete(f"/v1/jobs/{ok.json()['id']}")


def test_oversized_upload_is_413_whether_announced_or_streamed(http, api_farm):
    limit = api_farm.settings.max_upload_bytes
    big = b"x" * (limit + 1)
    assert http.post("/v1/assets", content=big).status_code == 413

    def chunks():  # no Content-Length: the limit must hold while streaming
        for i in range(0, len(big), 8192):
            yield big[i : i + 8192]

    r = http.post("/v1/assets", content=chunks())
    assert r.status_code == 413
    assert "exceeds the limit" in r.json()["detail"]
    assert http.head(f"/v1/assets/{hashlib.sha256(big).hexdigest()}").status_code == 404
    assert http.post("/v1/assets", content=b"x" * limit).status_code == 201


def test_nothing_invalid_was_queued(http):
    metrics = http.get("/metrics").text
    assert "clfarm_queue_depth 0.0" in metrics
