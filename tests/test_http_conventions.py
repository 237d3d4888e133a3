"""HTTP conventions of the API, over real HTTP against a real farm (Redis, uvicorn, one worker):

* ``If-None-Match`` with a result's ETag is a 304 (the EXR, the preview, a tile); a stale
  ETag gets the 200; ``Cache-Control`` is private, no-cache on finished results (a refine rewrites them), no-cache on a
  preview that can still change;
* ``HEAD`` answers every GET route of the app with the GET's status and headers, no body;
* error bodies are problem details (``application/problem+json``: type, title, status,
  detail, instance, and the field-naming ``errors``) on 401, 404 and 422;
* every event of a job's stream has its own id, and resuming at any of them loses and
  repeats nothing.
"""

from __future__ import annotations

import hashlib

import httpx
import pytest
from farm_fixtures import start_farm, tiny_scene
from httpx_sse import connect_sse

from service.settings import Settings

TOKEN, WORKER_TOKEN = "conventions-client-0000", "conventions-worker-0000"
ASSET = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("conventions"), workers=1, token=TOKEN, worker_token=WORKER_TOKEN) as f:
        yield f


@pytest.fixture(scope="module")
def http(farm):
    with httpx.Client(base_url=farm.url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def done_job(farm, http):
    r = http.post("/v1/jobs", json=tiny_scene(width=32, height=32, tile=16, spp=2, seed=3))
    assert r.status_code == 201, r.text
    jid = r.json()["id"]
    assert farm.wait_job(jid, timeout=90)["state"] == "done"
    return jid


@pytest.fixture(scope="module")
def unfinished_job(http):
    """A job that will never be done (cancelled at once): its preview can change no more, but is not a result."""
    r = http.post("/v1/jobs", json=tiny_scene(width=16, height=16, tile=16, spp=1, seed=9), params={"priority": 0})
    jid = r.json()["id"]
    http.post(f"/v1/jobs/{jid}/cancel")
    return jid


# -- ETag, If-None-Match, Cache-Control ---------------------------------------------------------
@pytest.mark.parametrize("result", ["image.exr", "preview.png", "tiles/1.exr"])
def test_a_finished_result_is_revalidated_and_its_etag_gives_304(http, done_job, result):
    url = f"/v1/jobs/{done_job}/{result}"
    first = http.get(url)
    assert first.status_code == 200 and first.content
    etag = first.headers["etag"]
    assert first.headers["cache-control"] == "private, no-cache"  # a refine rewrites it under the same URL
    for same in (etag, f"W/{etag}", f'"stale", {etag}', "*"):
        again = http.get(url, headers={"If-None-Match": same})
        assert again.status_code == 304, (same, again.status_code)
        assert again.content == b""
        assert again.headers["etag"] == etag and again.headers["cache-control"] == first.headers["cache-control"]
        assert "content-type" not in again.headers
    stale = http.get(url, headers={"If-None-Match": '"not-this-one"'})
    assert stale.status_code == 200 and stale.content == first.content and stale.headers["etag"] == etag
    assert http.head(url, headers={"If-None-Match": etag}).status_code == 304


def test_an_unfinished_preview_is_revalidated_with_a_content_etag(http, unfinished_job):
    url = f"/v1/jobs/{unfinished_job}/preview.png"
    first = http.get(url)
    assert first.status_code == 200 and first.headers["content-type"] == "image/png"
    assert first.headers["cache-control"] == "no-cache"
    assert first.headers["etag"] == '"' + hashlib.sha256(first.content).hexdigest()[:32] + '"'
    assert http.get(url, headers={"If-None-Match": first.headers["etag"]}).status_code == 304
    assert http.get(url, headers={"If-None-Match": '"older"'}).content == first.content


def test_a_conditional_get_of_an_error_is_the_error(http):
    r = http.get("/v1/jobs/nosuchjob0/image.exr", headers={"If-None-Match": "*"})
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"


# -- HEAD on every GET route --------------------------------------------------------------------
def get_routes() -> list[str]:
    """Every GET path template the app serves (its routers, docs and dashboard; not the static mount)."""
    from service.api.app import create_app

    app = create_app(Settings(redis_url="redis://127.0.0.1:1/0", token="t", worker_token="w"))  # built, never connected
    try:
        from fastapi.routing import iter_route_contexts

        routes = list(iter_route_contexts(app.routes))
    except ImportError:  # an older FastAPI: app.routes is flat
        routes = list(app.routes)
    # A mount (static files) has no methods: Starlette answers its HEAD itself.
    return sorted({r.path for r in routes if "GET" in (getattr(r, "methods", None) or ())})


def test_every_get_route_is_listed():
    routes = get_routes()
    assert len(routes) >= 18 and "/v1/jobs/{job_id}/image.exr" in routes and "/v1/jobs/{job_id}/tiles/{tile}/log" in routes


# What changes between two calls by itself: the server's clock, and the live figures.
_LIVE = {"/metrics", "/v1/workers", "/readyz"}


@pytest.mark.parametrize("template", get_routes())
def test_head_answers_every_get_route_with_its_headers_and_no_body(http, done_job, template):
    sha = http.post("/v1/assets", content=ASSET).json()["sha256"]
    # A single-frame job's frame is its scene's frame 1; no BVH is stored under key 0...0 (a 404, or the
    # client token's 401: HEAD must answer it the same way).
    values = {"job_id": done_job, "tile": "0", "pass_index": "0", "sha256": sha, "frame": "1", "key": "0" * 64}
    path = template.format(**{k: v for k, v in values.items() if "{" + k + "}" in template})
    with http.stream("GET", path) as got:  # an event stream: its headers, then hang up
        get_status, get_headers = got.status_code, dict(got.headers)
    head = http.head(path)
    assert head.status_code == get_status, (path, head.status_code, get_status)
    assert head.content == b""
    skip = {"date"} | ({"content-length"} if template in _LIVE else set())
    assert {k: v for k, v in head.headers.items() if k not in skip} == {k: v for k, v in get_headers.items() if k not in skip}, path


def test_head_of_a_route_without_get_is_still_refused(http):
    assert http.head("/v1/session").status_code == 405


# -- problem details ----------------------------------------------------------------------------
def assert_problem(r: httpx.Response, status: int, path: str) -> dict:
    assert r.status_code == status
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"] == "about:blank" and body["status"] == status and body["instance"] == path
    assert body["title"] == {401: "Unauthorized", 404: "Not Found", 422: "Unprocessable Content"}[status]
    assert isinstance(body["detail"], str) and body["detail"]
    assert isinstance(body["errors"], list) and body["errors"]
    return body


def test_404_is_problem_details(http):
    body = assert_problem(http.get("/v1/jobs/nosuchjob0"), 404, "/v1/jobs/nosuchjob0")
    assert body["detail"] == "job nosuchjob0 not found" and body["errors"] == [body["detail"]]


def test_422_is_problem_details_with_field_naming_errors(http):
    body = assert_problem(http.get("/v1/jobs", params={"limit": 0}), 422, "/v1/jobs")
    assert body["errors"] and all(e.startswith("query.limit: ") for e in body["errors"]), body
    scene = tiny_scene()
    scene["integrator"]["spp"] = 0
    bad = assert_problem(http.post("/v1/jobs", json=scene), 422, "/v1/jobs")
    assert any(e.startswith("integrator.spp") for e in bad["errors"]), bad


def test_401_is_problem_details(farm):
    with httpx.Client(base_url=farm.url, timeout=30) as anonymous:
        r = anonymous.get("/v1/jobs")
    assert_problem(r, 401, "/v1/jobs")
    assert r.headers["www-authenticate"] == "Bearer"


def test_the_openapi_document_says_problem_json(http):
    doc = http.get("/openapi.json").json()
    responses = doc["paths"]["/v1/jobs/{job_id}"]["get"]["responses"]
    assert set(responses["404"]["content"]) == {"application/problem+json"}
    assert {"type", "title", "status", "detail", "errors"} <= set(doc["components"]["schemas"]["ProblemDetails"]["properties"])


# -- unique SSE ids -----------------------------------------------------------------------------
def events(http, job_id: str, last_event_id: str | None) -> list[tuple[str, str, str | None]]:
    """Every message (event, data, id) of the job's stream (an ended job's stream ends)."""
    headers = {"Last-Event-ID": last_event_id} if last_event_id is not None else {}
    with connect_sse(http, "GET", f"/v1/jobs/{job_id}/events", headers=headers) as source:
        assert source.response.status_code == 200
        return [(m.event, m.data, m.id or None) for m in source.iter_sse()]


def test_every_event_has_its_own_id_and_resuming_at_any_loses_and_repeats_nothing(http, done_job):
    full = events(http, done_job, "0-0")  # the whole stream, from its first entry
    ids = [eid for _, _, eid in full]
    assert all(ids) and len(set(ids)) == len(ids), ids
    kinds = [kind for kind, _, _ in full]
    assert kinds.count("progress") == 4 and kinds[-1] == "state"
    for i, (kind, _, eid) in enumerate(full):
        if kind == "progress":
            assert full[i - 1][0] == "tile" and eid == f"{full[i - 1][2]}.1"
    for i, (_, _, eid) in enumerate(full):
        resumed = [m for m in events(http, done_job, eid) if m[2] is not None]  # an ended stream adds an id-less final state
        assert resumed == full[i + 1 :], (i, eid)


def test_the_snapshot_id_resumes_after_everything_it_covers(http, done_job):
    ((kind, _, eid),) = events(http, done_job, None)
    assert kind == "snapshot" and eid.endswith(".1")
    last = events(http, done_job, "0-0")[-1][2]
    assert eid == f"{last}.1"
    assert [m for m in events(http, done_job, eid) if m[2] is not None] == []
