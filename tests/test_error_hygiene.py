"""What the API tells clients names none of its files, and its contract is behind the token.

Over real HTTP to the real `clfarm serve`: an upload that does not parse
(OpenImageIO names the temporary file it was handed, or the stored asset),
Redis unreachable (redis-py names the unix socket) and a failed assembly (an
OSError names the job's folder) answer or record their reason without the
storage directory, the temporary directory or the home directory in it. With
tokens configured, ``/openapi.json``, ``/docs`` and ``/redoc`` take the
client token or the dashboard's session cookie, like every client route.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import httpx
import pytest
from farm_fixtures import api_farm, farm_factory, start_farm, tiny_scene  # noqa: F401

from service.protocol.queue import Queue, connect


def assert_names_no_server_path(text: str, farm) -> None:
    for root in {str(farm.data), str(farm.data.resolve()), tempfile.gettempdir(), str(Path.home())}:
        assert root not in text, f"{root} appears in: {text}"


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


def test_a_tile_upload_that_is_not_an_exr_names_no_temporary_file(api_farm, http):
    job = http.post("/v1/jobs", json=tiny_scene(), params={"priority": 100}).json()
    queue = Queue.from_settings(api_farm.settings, connect(api_farm.redis_url))
    try:
        task = queue.claim("hygiene-worker")[0]
    finally:
        queue.r.close()
    assert task is not None and task.job == job["id"]
    r = http.put(
        f"/v1/jobs/{task.job}/tiles/{task.tile}.exr",
        params={"fence": task.fence, "worker": "hygiene-worker"},
        content=b"this is not an OpenEXR file" * 8,
    )
    assert r.status_code == 422 and r.json()["errors"][0].startswith("body: not a tile result EXR"), r.text
    assert_names_no_server_path(r.text, api_farm)


def test_an_image_asset_that_does_not_parse_names_no_stored_file(api_farm, http):
    sha = http.post("/v1/assets", content=b"not an image at all" * 8, headers={"content-type": "application/octet-stream"}).json()["sha256"]
    scene = tiny_scene()
    scene["shapes"][1]["material"] = {"type": "diffuse", "reflectance": {"type": "image", "asset": sha, "format": "png"}}
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any("shapes[1].material.reflectance.asset" in e for e in r.json()["errors"]), r.text
    assert_names_no_server_path(r.text, api_farm)


def test_redis_unreachable_is_503_naming_no_socket_path(farm_factory):
    farm = farm_factory(workers=0)
    assert farm.redis is not None and farm.redis_url.startswith("unix://")
    farm.redis.stop()
    r = httpx.get(farm.url + "/v1/jobs", timeout=30)
    assert r.status_code == 503 and r.json()["detail"].startswith("Redis is unavailable"), r.text
    assert_names_no_server_path(r.text, farm)


def test_a_failed_assembly_records_its_reason_without_the_jobs_folder(farm_factory):
    farm = farm_factory(workers=0)
    job = farm.client.submit(tiny_scene(width=16, height=16, tile=16, spp=1))
    # The frame cannot be written: its name is taken by a folder (root ignores permissions).
    (farm.data / "jobs" / job["id"] / "image.exr").mkdir()
    farm.add_worker()
    done = farm.wait_job(job["id"])
    assert done["state"] == "failed" and done["error"].startswith("assembling the frame failed"), done["error"]
    assert_names_no_server_path(done["error"], farm)
    assert "<path>" in done["error"]


@pytest.fixture(scope="module")
def token_farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("docs"), workers=0, token="docs-client", worker_token="docs-worker") as farm:
        yield farm


@pytest.mark.parametrize("path", ["/openapi.json", "/docs", "/redoc"])
def test_the_contract_and_its_viewers_need_the_client_token(token_farm, path):
    url = token_farm.url + path
    assert httpx.get(url).status_code == 401
    assert httpx.get(url, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert httpx.get(url, headers={"Authorization": "Bearer docs-worker"}).status_code == 403
    ok = httpx.get(url, headers={"Authorization": "Bearer docs-client"})
    assert ok.status_code == 200
    if path == "/openapi.json":
        assert "/v1/jobs" in ok.json()["paths"]
    else:
        assert "/openapi.json" in ok.text


def test_a_signed_in_browser_opens_the_docs_with_its_session_cookie(token_farm):
    with httpx.Client(base_url=token_farm.url) as browser:
        assert browser.post("/v1/session", headers={"Authorization": "Bearer docs-client"}).status_code == 200
        assert browser.get("/docs").status_code == 200
        assert "/v1/jobs" in browser.get("/openapi.json").json()["paths"]  # what the page fetches


def test_without_tokens_the_contract_is_open(http):
    assert "/v1/jobs" in http.get("/openapi.json").json()["paths"]
    assert http.get("/docs").status_code == 200 and http.get("/redoc").status_code == 200


def test_a_batch_upload_that_is_not_an_exr_names_no_temporary_file(api_farm, http):
    """A batch answers 200 with each refused tile's reason, which went around the error handlers' redaction:
    an empty or unreadable tile's detail named the temporary file in the storage directory."""
    job = http.post("/v1/jobs", json=tiny_scene(), params={"priority": 100}).json()
    queue = Queue.from_settings(api_farm.settings, connect(api_farm.redis_url))
    try:  # (the module's other jobs are queued too: claimed and left)
        while (task := queue.claim("hygiene-batcher")[0]) is not None and task.job != job["id"]:
            pass
    finally:
        queue.r.close()
    assert task is not None and task.job == job["id"]
    for body in (b"", b"this is not an OpenEXR file" * 8):
        params = {"tiles": str(task.tile), "fences": task.fence, "sizes": str(len(body)), "worker": "hygiene-batcher"}
        r = http.put(f"/v1/jobs/{task.job}/tile-batch", params=params, content=body)
        assert r.status_code == 200, r.text
        (outcome,) = r.json()["results"]
        assert (outcome["status"], outcome["error"]) == ("refused", 422) and outcome["detail"].startswith("body: not a tile result EXR")
        assert_names_no_server_path(r.text, api_farm)
