"""The job resource over real HTTP (no workers): submit, list, inspect, cancel, retry, delete, results, events."""

from __future__ import annotations

import json

import httpx
import pytest
from farm_fixtures import api_farm, start_farm, tiny_scene  # noqa: F401


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


def submit(http, scene=None, **params):
    r = http.post("/v1/jobs", json=scene or tiny_scene(), params=params)
    assert r.status_code in (200, 201), r.text
    return r


def test_submit_then_get_shows_counts_and_per_tile_state(http):
    r = submit(http, tiny_scene(width=48, height=32), priority=70)
    assert r.status_code == 201 and r.headers["location"] == f"/v1/jobs/{r.json()['id']}"
    job = http.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["state"] == "queued" and job["priority"] == 70
    assert job["counts"] == {"total": 6, "waiting": 0, "queued": 6, "rendering": 0, "done": 0, "failed": 0, "cancelled": 0}
    assert job["stage"] == "tiles" and job["photon_counts"] is None and job["photon_tasks"] is None
    assert [t["index"] for t in job["tiles"]] == list(range(6))
    assert all(t["state"] == "queued" and t["attempts"] == 0 for t in job["tiles"])
    assert job["created_at"] > 0 and job["queued_at"] >= job["created_at"]
    assert json.loads(http.get(f"/v1/jobs/{job['id']}/scene").text)["film"]["width"] == 48


def test_client_token_makes_a_retried_submit_return_the_same_job(http):
    first = submit(http, client_token="render-42")
    again = submit(http, client_token="render-42")
    assert first.status_code == 201 and again.status_code == 200
    assert again.json()["id"] == first.json()["id"] and again.json()["created"] is False
    other = http.post("/v1/jobs", json=tiny_scene(spp=3), params={"client_token": "render-42"})
    assert other.status_code == 409 and "client_token" in other.json()["detail"]


def test_list_filters_by_status_and_paginates(http):
    ids = [submit(http).json()["id"] for _ in range(3)]
    http.post(f"/v1/jobs/{ids[0]}/cancel")
    page1 = http.get("/v1/jobs", params={"limit": 2}).json()
    page2 = http.get("/v1/jobs", params={"limit": 2, "cursor": page1["next_cursor"]}).json()
    assert [j["id"] for j in page1["jobs"]] == [ids[2], ids[1]]
    assert page2["jobs"][0]["id"] == ids[0]
    cancelled = http.get("/v1/jobs", params={"status": "cancelled", "limit": 500}).json()["jobs"]
    assert ids[0] in [j["id"] for j in cancelled] and ids[1] not in [j["id"] for j in cancelled]


def test_cancel_retry_delete_and_their_conflicts(http):
    jid = submit(http).json()["id"]
    assert http.post(f"/v1/jobs/{jid}/retry").status_code == 409
    c = http.post(f"/v1/jobs/{jid}/cancel")
    assert c.status_code == 200 and c.json()["state"] == "cancelled" and c.json()["cancelled_at"]
    assert http.post(f"/v1/jobs/{jid}/cancel").status_code == 409
    r = http.post(f"/v1/jobs/{jid}/retry")
    assert r.status_code == 200 and r.json()["state"] == "queued" and r.json()["counts"]["queued"] == 4
    assert http.delete(f"/v1/jobs/{jid}").status_code == 204
    for path in ("", "/scene", "/image.exr", "/preview.png", "/tiles/0.exr"):
        assert http.get(f"/v1/jobs/{jid}{path}").status_code == 404, path
    assert http.delete(f"/v1/jobs/{jid}").status_code == 404
    assert http.post(f"/v1/jobs/{jid}/cancel").status_code == 404


def test_results_before_the_job_is_done(http):
    jid = submit(http).json()["id"]
    assert http.get(f"/v1/jobs/{jid}/image.exr").status_code == 409
    assert http.get(f"/v1/jobs/{jid}/tiles/0.exr").status_code == 409
    assert http.get(f"/v1/jobs/{jid}/tiles/99.exr").status_code == 404
    png = http.get(f"/v1/jobs/{jid}/preview.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_stale_or_bogus_tile_upload_is_refused(http):
    jid = submit(http).json()["id"]
    r = http.put(f"/v1/jobs/{jid}/tiles/0.exr", params={"fence": 1, "worker": "w"}, content=b"garbage")
    assert r.status_code == 409, "tile 0 was never claimed: fence 1 is not current"
    assert http.put(f"/v1/jobs/{jid}/tiles/0.exr", params={"worker": "w"}, content=b"x").status_code == 422


def test_events_start_with_a_snapshot_and_end_with_the_terminal_state(http):
    jid = submit(http).json()["id"]
    events = []
    with http.stream("GET", f"/v1/jobs/{jid}/events") as resp:
        assert resp.headers["content-type"].startswith("text/event-stream")
        kind = None
        for line in resp.iter_lines():
            if line.startswith("event:"):
                kind = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                events.append((kind, json.loads(line.split(":", 1)[1])))
                if kind == "snapshot":
                    http.post(f"/v1/jobs/{jid}/cancel")
    assert events[0][0] == "snapshot" and events[0][1]["state"] == "queued"
    assert events[-1] == ("state", {"state": "cancelled", "previous": "queued"})
    assert http.get("/v1/jobs/ffffffffffff/events").status_code == 404


def test_farm_endpoints(http):
    assert http.get("/healthz").json()["status"] == "ok"
    ready = http.get("/readyz")
    assert ready.status_code == 200 and ready.json()["redis"] and ready.json()["storage"]
    assert http.get("/v1/workers").json() == []
    text = http.get("/metrics").text
    for name in (
        'clfarm_jobs{state="queued"}',
        "clfarm_tiles_rendered_total",
        'clfarm_tile_seconds_bucket{le="+Inf"}',
        "clfarm_queue_depth",
        "clfarm_workers_alive",
    ):
        assert name in text, name


def test_a_token_is_required_when_configured(tmp_path):
    with start_farm(tmp_path, workers=0, token="s3cret") as farm:
        with httpx.Client(base_url=farm.url) as c:
            assert c.get("/v1/jobs").status_code == 401
            assert c.get("/v1/jobs", headers={"Authorization": "Bearer wrong"}).status_code == 401
            assert c.get("/v1/jobs", headers={"Authorization": "Bearer s3cret"}).status_code == 200
            assert c.get("/healthz").status_code == 200
