"""Named users over real HTTP (real redis-server, real uvicorn; no workers, nothing renders):

* every route of the app is in one matrix of who may call it (the job's owner, another
  user, an admin, the worker token, no token); a route added without its line fails
  `test_every_route_of_the_app_is_in_the_matrix`, and every line is called as each of the
  five: another user's job or asset answers exactly as one that does not exist (404);
* each user lists only their own jobs (an admin all), the jobs from before users belong
  to ``default``, idempotency keys and queued-job limits are per user, an asset is usable
  only by who uploaded it, the workers list hides the jobs of others;
* the tokens file is re-read when it changes (a new user, a removed one, a rotated token,
  a session cookie revoked with its user's token); a malformed file keeps the last good
  one and logs the error; at start-up it stops the API, naming the field.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import httpx
import pytest
from farm_fixtures import start_farm, tiny_scene

from service.api.deps import SESSION_COOKIE
from service.protocol.queue import Queue, connect
from service.settings import Settings
from service.storage import Storage
from service.users import DEFAULT_USER, UserDirectory, UsersFileError, owner_name, parse_tokens_file, token_sha256

ALICE, BOB, ROOT = "alice-token-1111", "bob-token-2222", "root-token-3333"
DEFAULT, WORKER = "default-token-0000", "worker-token-9999"
MISSING_JOB, MISSING_SHA = "zzzzzz999999", "ee" * 32
ASSET = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


def tokens_toml(**users: tuple[str, str]) -> str:
    """[users.<name>] tables for name=(token, role)."""
    return "".join(f'[users.{name}]\ntoken_sha256 = "{token_sha256(tok)}"\nrole = "{role}"\n\n' for name, (tok, role) in users.items())


def write_atomically(path: Path, text: str) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def http(farm, token: str | None = None, **headers) -> httpx.Client:
    if token:
        headers["Authorization"] = f"Bearer {token}"
    return httpx.Client(base_url=farm.url, headers=headers, timeout=30)


def photon_scene(name: str) -> dict:
    """A photon-mapping scene: every route (the photon map's too) has something to answer about."""
    d = tiny_scene(width=32, height=32, tile=16, name=name)
    d["integrator"] = {"type": "photon", "spp": 1, "photons": 1000, "photon_tasks": 2, "passes": 1, "max_depth": 2, "seed": 1}
    return d


def submit(c: httpx.Client, scene: dict | None = None, **params) -> str:
    r = c.post("/v1/jobs", json=scene or tiny_scene(), params={"priority": 0, **params})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def legacy_job(q: Queue, jid: str, owner: str | None, client_token: str | None = None) -> None:
    """A job as the farm stored it before users: owner 'token:<hash>', 'addr:<host>' or none, in no user's index."""
    fields = {"name": f"legacy {owner}", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}
    if owner is not None:
        fields["owner"] = owner
    q.submit(jid, priority=0, tiles=1, fields=fields)
    q.cancel(jid)
    q.r.zrem("clfarm:jobs:owner:default", jid)
    if client_token:
        q.r.set(f"clfarm:token:{client_token}", jid)
        q.r.hset(f"clfarm:job:{jid}", "client_token", client_token)


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    root = tmp_path_factory.mktemp("users")
    tokens = root / "tokens.toml"
    tokens.write_text(tokens_toml(alice=(ALICE, "client"), bob=(BOB, "client"), root=(ROOT, "admin")))
    with start_farm(root / "data", workers=0, token=DEFAULT, worker_token=WORKER, tokens_file=tokens) as f:
        f.queue = Queue(connect(f.redis_url))
        # Jobs from before users: before the API has listed anything, so that it indexes them itself.
        legacy_job(f.queue, "legacy000001", "token:0123456789abcdef", client_token="old-key")
        legacy_job(f.queue, "legacy000002", "addr:127.0.0.1")
        legacy_job(f.queue, "legacy000003", None)
        yield f


@pytest.fixture(scope="module")
def users(farm):
    cs = {name: http(farm, tok) for name, tok in (("alice", ALICE), ("bob", BOB), ("root", ROOT), ("default", DEFAULT), ("worker", WORKER))}
    yield cs
    for c in cs.values():
        c.close()


@pytest.fixture(scope="module")
def world(users):
    """What the matrix asks about: alice's cancelled photon job and alice's asset."""
    alice = users["alice"]
    sha = alice.post("/v1/assets", content=ASSET).json()["sha256"]
    job = submit(alice, photon_scene("alice's"))
    assert alice.post(f"/v1/jobs/{job}/cancel").status_code == 200
    return {"job": job, "sha": sha}


# -- the matrix ---------------------------------------------------------------------------------
ROLES = ("owner", "other", "admin", "worker", "none")
TOKENS = {"owner": ALICE, "other": BOB, "admin": ROOT, "worker": WORKER, "none": None}
# ok: the route's own answer (not 401/403, not the hidden 404); hidden: exactly the 404 of a job or
# asset that does not exist; 401/403; public: 200 for everyone; any: no promise but no 5xx.
CLIENT_ON_JOB = ("ok", "hidden", "ok", 403, 401)
READER_ON_OBJECT = ("ok", "hidden", "ok", "ok", 401)
WORKER_ONLY = (403, 403, 403, "ok", 401)
CLIENTS = ("ok", "ok", "ok", 403, 401)
ANY_TOKEN = ("ok", "ok", "ok", "ok", 401)
# Operating workers: an admin only (the worker named does not exist: the admin hears 404, not 401/403).
ADMIN_ONLY = (403, 403, "allowed", 403, 401)
PUBLIC = ("public",) * 5
ELSEWHERE = ("any",) * 5

MATRIX: dict[tuple[str, str], tuple] = {
    ("POST", "/v1/assets"): CLIENTS,
    ("GET", "/v1/assets/{sha256}"): READER_ON_OBJECT,
    ("HEAD", "/v1/assets/{sha256}"): READER_ON_OBJECT,
    ("POST", "/v1/jobs"): CLIENTS,
    ("GET", "/v1/jobs"): CLIENTS,
    ("GET", "/v1/jobs/{job_id}"): CLIENT_ON_JOB,
    ("POST", "/v1/jobs/{job_id}/cancel"): CLIENT_ON_JOB,
    ("POST", "/v1/jobs/{job_id}/retry"): CLIENT_ON_JOB,
    ("DELETE", "/v1/jobs/{job_id}"): CLIENT_ON_JOB,
    ("PATCH", "/v1/jobs/{job_id}"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/scene"): READER_ON_OBJECT,
    ("GET", "/v1/jobs/{job_id}/image.exr"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/preview.png"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/tiles/{tile}.exr"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/tiles/{tile}/log"): CLIENT_ON_JOB,
    ("PUT", "/v1/jobs/{job_id}/tiles/{tile}.exr"): WORKER_ONLY,
    ("PUT", "/v1/jobs/{job_id}/tile-batch"): WORKER_ONLY,
    ("PUT", "/v1/jobs/{job_id}/photons/{pass_index}/{chunk}.npy"): WORKER_ONLY,
    ("GET", "/v1/jobs/{job_id}/photons/{pass_index}.npy"): READER_ON_OBJECT,
    ("GET", "/v1/jobs/{job_id}/events"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/frames"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/frames/{frame}"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/frames/{frame}/image.exr"): CLIENT_ON_JOB,
    ("GET", "/v1/jobs/{job_id}/frames/{frame}/preview.png"): CLIENT_ON_JOB,
    ("POST", "/v1/jobs/{job_id}/frames/{frame}/retry"): CLIENT_ON_JOB,
    ("POST", "/v1/jobs/{job_id}/refine"): CLIENT_ON_JOB,
    # Prepared BVHs are shared between workers only (a client never sees geometry it did not upload).
    ("GET", "/v1/prepared/{key}"): (403, 403, 403, "any", 401),  # no BVH is stored under the key: a worker hears 404
    ("PUT", "/v1/prepared/{key}"): WORKER_ONLY,
    ("GET", "/v1/workers"): CLIENTS,
    ("POST", "/v1/workers/{worker_id}/drain"): ADMIN_ONLY,
    ("POST", "/v1/workers/{worker_id}/disable"): ADMIN_ONLY,
    ("POST", "/v1/workers/{worker_id}/enable"): ADMIN_ONLY,
    ("DELETE", "/v1/workers/{worker_id}"): ADMIN_ONLY,
    ("GET", "/healthz"): PUBLIC,
    ("GET", "/readyz"): ANY_TOKEN,
    ("GET", "/metrics"): CLIENTS,
    ("GET", "/v1/me"): ANY_TOKEN,
    ("POST", "/v1/session"): CLIENTS,
    ("DELETE", "/v1/session"): CLIENTS,
    ("GET", "/"): PUBLIC,
    ("GET", "/static"): PUBLIC,
    # The HTTP contract and its viewers: any client user, once tokens are set (service/api/app.py).
    ("GET", "/openapi.json"): CLIENTS,
    ("GET", "/docs"): CLIENTS,
    ("GET", "/redoc"): CLIENTS,
}
MUTATING = {
    ("POST", "/v1/jobs/{job_id}/cancel"),
    ("POST", "/v1/jobs/{job_id}/retry"),
    ("DELETE", "/v1/jobs/{job_id}"),
    ("PATCH", "/v1/jobs/{job_id}"),
    ("POST", "/v1/jobs/{job_id}/frames/{frame}/retry"),
    ("POST", "/v1/jobs/{job_id}/refine"),
}


def app_routes() -> set[tuple[str, str]]:
    """Every (method, path) the app serves, included routers and mounts too."""
    from service.api.app import create_app

    app = create_app(Settings(redis_url="redis://127.0.0.1:1/0", token="t", worker_token="w"))  # built, never connected
    try:
        from fastapi.routing import iter_route_contexts

        routes = list(iter_route_contexts(app.routes))
    except ImportError:  # an older FastAPI: app.routes is flat
        routes = list(app.routes)
    out = set()
    for r in routes:
        methods = set(getattr(r, "methods", None) or {"GET"})  # a mount (static files) answers GET
        if "GET" in methods:
            methods.discard("HEAD")  # Starlette's implicit HEAD of a GET route
        out |= {(m, r.path) for m in methods}
    return out


def test_every_route_of_the_app_is_in_the_matrix():
    served = app_routes()
    assert len(served) >= 25
    missing = served - set(MATRIX)
    assert not missing, f"routes with no line in the users matrix (say who may call them): {sorted(missing)}"
    assert not set(MATRIX) - served, f"matrix lines for routes that no longer exist: {sorted(set(MATRIX) - served)}"


def concrete(path: str, job: str, sha: str) -> str:
    values = {"job_id": job, "sha256": sha, "tile": "0", "pass_index": "0", "chunk": "0", "worker_id": "no-such-worker"}
    values |= {"frame": "1", "key": "0" * 64}  # a single-frame job's frame; a key no BVH is stored under
    for name, value in values.items():
        path = path.replace("{" + name + "}", value)
    return "/static/app.js" if path == "/static" else path


def call(farm, method: str, path: str, token: str | None) -> httpx.Response:
    params = {"fence": 1, "worker": "w"} if method == "PUT" else None
    body = b"x" if method in ("POST", "PUT", "PATCH") else None
    if path.endswith("/refine"):  # a valid body: its validation comes before the job's owner is known
        body = b'{"add_spp": 1}'
    with http(farm, token) as c:
        if path.endswith("/events"):
            with c.stream(method, path) as r:  # the status (and a refusal's body), not the stream
                if r.status_code == 200:
                    return httpx.Response(200, content=b"")
                r.read()
                return r
        headers = {"content-type": "application/json"} if path.endswith("/refine") else None
        return c.request(method, path, content=body, params=params, headers=headers)


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize("route", sorted(MATRIX), ids=lambda r: f"{r[0]} {r[1]}")
def test_route_matrix(farm, users, world, route, role):
    method, template = route
    expected = MATRIX[route][ROLES.index(role)]
    job = world["job"]
    if route in MUTATING:  # each call acts on a job of its own, so that the order of the cases does not matter
        job = submit(users["alice"], photon_scene("mutated"))
        assert users["alice"].post(f"/v1/jobs/{job}/cancel").status_code == 200
    before = users["alice"].get(f"/v1/jobs/{job}").json()
    path = concrete(template, job, world["sha"])
    r = call(farm, method, path, TOKENS[role])
    what = (method, path, role, r.status_code, r.text[:300])
    assert r.status_code < 500, what
    if expected == "any":
        return
    if expected == "public":
        assert r.status_code == 200, what
    elif expected == "allowed":
        assert r.status_code not in (401, 403), what
    elif expected in (401, 403):
        assert r.status_code == expected, what
    elif expected == "hidden":
        # Exactly what the admin hears about a job (or asset) that does not exist.
        missing = call(farm, method, concrete(template, MISSING_JOB, MISSING_SHA), ROOT)
        assert r.status_code == missing.status_code == 404, what
        if method != "HEAD":
            assert r.text.replace(job, MISSING_JOB).replace(world["sha"], MISSING_SHA) == missing.text, (what, missing.text)
        assert users["alice"].get(f"/v1/jobs/{job}").json()["state"] == before["state"], "nothing another user did took effect"
    else:
        assert r.status_code not in (401, 403, 404), what  # the real job and asset exist: no route of theirs says 404


# -- what each user sees ----------------------------------------------------------------------------
def ids(c: httpx.Client, **params) -> list[str]:
    r = c.get("/v1/jobs", params={"limit": 500, **params})
    assert r.status_code == 200, r.text
    return [j["id"] for j in r.json()["jobs"]]


def test_each_user_lists_their_own_jobs_and_an_admin_all(users, world):
    alice, bob, root = users["alice"], users["bob"], users["root"]
    bobs = submit(bob)
    mine = ids(alice)
    assert world["job"] in mine and bobs not in mine
    assert bobs in ids(bob) and world["job"] not in ids(bob)
    everything = ids(root)
    assert {world["job"], bobs, "legacy000001"} <= set(everything)
    assert all(j["owner"] == "alice" for j in alice.get("/v1/jobs").json()["jobs"])
    assert root.get(f"/v1/jobs/{bobs}").json()["owner"] == "bob"
    # The state filter and the cursor keep to the user's own jobs.
    assert world["job"] in ids(alice, status="cancelled") and bobs not in ids(root, status="cancelled")
    assert set(ids(bob, status="queued")) == {j for j in ids(bob) if bob.get(f"/v1/jobs/{j}").json()["state"] == "queued"}
    paged, cursor = [], None
    while True:
        page = alice.get("/v1/jobs", params={"limit": 2, **({"cursor": cursor} if cursor is not None else {})}).json()
        paged += [j["id"] for j in page["jobs"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert paged == mine and len(paged) == len(set(paged))


def test_the_jobs_from_before_users_belong_to_default(users):
    default, alice, root = users["default"], users["alice"], users["root"]
    legacy = {"legacy000001", "legacy000002", "legacy000003"}
    assert legacy <= set(ids(default)), "default (CLFARM_TOKEN) lists every job submitted before users"
    assert legacy <= set(ids(default, status="cancelled"))
    assert not legacy & set(ids(alice))
    for jid in legacy:
        assert default.get(f"/v1/jobs/{jid}").json()["owner"] == DEFAULT_USER
        assert alice.get(f"/v1/jobs/{jid}").status_code == 404
        assert root.get(f"/v1/jobs/{jid}").status_code == 200
    # Its idempotency key from before users is still default's, and only default's.
    again = default.post("/v1/jobs", json=tiny_scene(), params={"client_token": "old-key", "priority": 0})
    assert again.status_code == 409 and "legacy000001" in again.json()["detail"]
    assert alice.post("/v1/jobs", json=tiny_scene(), params={"client_token": "old-key", "priority": 0}).status_code == 201
    assert default.post("/v1/jobs/legacy000002/retry").status_code == 200
    assert default.post("/v1/jobs/legacy000002/cancel").status_code == 200
    assert default.delete("/v1/jobs/legacy000002").status_code == 204
    assert "legacy000002" not in ids(default) and "legacy000002" not in ids(root)


def test_idempotency_keys_are_per_user(users):
    alice, bob = users["alice"], users["bob"]
    scene = tiny_scene(name="same key")
    a = alice.post("/v1/jobs", json=scene, params={"client_token": "render-42", "priority": 0})
    b = bob.post("/v1/jobs", json=scene, params={"client_token": "render-42", "priority": 0})
    assert a.status_code == b.status_code == 201, (a.text, b.text)
    assert a.json()["id"] != b.json()["id"], "bob's key is his own: he does not get alice's job"
    again = alice.post("/v1/jobs", json=scene, params={"client_token": "render-42", "priority": 0})
    assert again.status_code == 200 and again.json()["id"] == a.json()["id"] and again.json()["created"] is False
    # A key named like another user's ("alice:" + key) is still bob's own.
    c = bob.post("/v1/jobs", json=scene, params={"client_token": "alice:render-42", "priority": 0})
    assert c.status_code == 201 and c.json()["id"] not in (a.json()["id"], b.json()["id"])
    # Deleting the job frees the key for its user only.
    assert alice.post(f"/v1/jobs/{a.json()['id']}/cancel").status_code == 200
    assert alice.delete(f"/v1/jobs/{a.json()['id']}").status_code == 204
    fresh = alice.post("/v1/jobs", json=scene, params={"client_token": "render-42", "priority": 0})
    assert fresh.status_code == 201 and fresh.json()["id"] != a.json()["id"]
    assert bob.post("/v1/jobs", json=scene, params={"client_token": "render-42", "priority": 0}).json()["id"] == b.json()["id"]


def test_an_asset_is_usable_only_by_who_uploaded_it(farm, users):
    alice, bob, root, worker, default = users["alice"], users["bob"], users["root"], users["worker"], users["default"]
    data = b"v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n# alice's own\n"
    sha = alice.post("/v1/assets", content=data).json()["sha256"]
    scene = tiny_scene(name="with a mesh")
    scene["shapes"].append({"type": "mesh", "asset": sha, "format": "obj"})
    refused = bob.post("/v1/jobs", json=scene)
    assert refused.status_code == 422 and f"unknown asset {sha}" in refused.text, refused.text
    assert bob.get(f"/v1/assets/{sha}").status_code == 404 and bob.head(f"/v1/assets/{sha}").status_code == 404
    refused = bob.get(f"/v1/assets/{sha}").json()
    assert (refused["detail"], refused["errors"]) == (f"asset {sha} not found", [f"asset {sha} not found"])
    # What may use it: its uploader, an admin, the worker token.
    submit(alice, scene)
    submit(root, scene)
    assert worker.get(f"/v1/assets/{sha}").content == data and root.get(f"/v1/assets/{sha}").content == data
    # Bob, once he uploads the same bytes himself (stored once, shared), may use it too.
    again = bob.post("/v1/assets", content=data)
    assert again.status_code == 200 and again.json() == {"sha256": sha, "size": len(data), "created": False}
    assert bob.get(f"/v1/assets/{sha}").content == data
    submit(bob, scene)
    # An asset stored before users (no uploader recorded) is default's.
    old = b"v 0 0 0\nv 2 0 0\nv 0 2 0\nf 1 2 3\n# from before users\n"
    old_sha = hashlib.sha256(old).hexdigest()
    path = Storage(farm.data).asset_path(old_sha)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(old)
    assert default.get(f"/v1/assets/{old_sha}").content == old
    assert alice.get(f"/v1/assets/{old_sha}").status_code == 404


def test_the_workers_list_hides_the_jobs_of_other_users(farm, users, world):
    farm.queue.heartbeat("fake-worker", {"host": "h", "device": "d", "job": world["job"], "tile": "1"})
    seen = {name: {w["id"]: w for w in users[name].get("/v1/workers").json()}["fake-worker"] for name in ("alice", "bob", "root")}
    assert seen["alice"]["job"] == world["job"] and seen["alice"]["tile"] == 1
    assert seen["root"]["job"] == world["job"]
    assert seen["bob"]["job"] is None and seen["bob"]["tile"] is None and seen["bob"]["alive"] is True


def test_me_says_who_the_token_is(farm, users):
    expected = {
        "alice": ("alice", "client", "own"),
        "root": ("root", "admin", "all"),
        "default": ("default", "client", "own"),
        "worker": ("worker", "worker", "none"),
    }
    for name, (user, role, jobs) in expected.items():
        assert users[name].get("/v1/me").json() == {"user": user, "role": role, "auth": True, "jobs": jobs}
    with http(farm) as anonymous:
        assert anonymous.get("/v1/me").status_code == 401
    s = users["root"].post("/v1/session").json()
    assert s["user"] == "root" and s["role"] == "admin" and s["auth"] is True


def test_a_session_cookie_carries_its_user(farm, users, world):
    r = users["bob"].post("/v1/session")
    cookie = r.cookies[SESSION_COOKIE]
    assert cookie.split(".")[1] == "bob" and BOB not in cookie and token_sha256(BOB) not in cookie
    with http(farm, Cookie=f"{SESSION_COOKIE}={cookie}") as browser:
        assert browser.get("/v1/me").json()["user"] == "bob"
        assert world["job"] not in ids(browser)
        assert browser.get(f"/v1/jobs/{world['job']}").status_code == 404
        assert browser.get(f"/v1/jobs/{world['job']}/preview.png").status_code == 404
    # Another user's name under bob's MAC is refused.
    forged = cookie.replace(".bob.", ".alice.")
    with http(farm, Cookie=f"{SESSION_COOKIE}={forged}") as browser:
        assert browser.get("/v1/jobs").status_code == 401


# -- per-user limits, and the tokens file changing under a running API -------------------------------
@pytest.fixture(scope="module")
def small_farm(tmp_path_factory):
    root = tmp_path_factory.mktemp("users-small")
    tokens = root / "tokens.toml"
    tokens.write_text(tokens_toml(alice=(ALICE, "client"), bob=(BOB, "client")))
    with start_farm(root / "data", workers=0, worker_token=WORKER, tokens_file=tokens, max_queued_jobs_per_client=2) as f:
        f.tokens = tokens
        yield f


def test_the_queued_job_limit_is_per_user(small_farm):
    with http(small_farm, ALICE) as alice, http(small_farm, BOB) as bob:
        first, _ = submit(alice), submit(alice)
        over = alice.post("/v1/jobs", json=tiny_scene())
        assert over.status_code == 429 and over.json()["detail"].startswith("max_queued_jobs_per_client: this client has 2")
        submit(bob)  # alice's jobs are not bob's
        submit(bob)
        assert bob.post("/v1/jobs", json=tiny_scene()).status_code == 429
        assert alice.post(f"/v1/jobs/{first}/cancel").status_code == 200
        submit(alice)


def test_the_tokens_file_is_reread_when_it_changes(small_farm):
    erin, alice2 = "erin-token-5555", "alice-rotated-6666"
    with http(small_farm, ALICE) as alice:
        cookie = alice.post("/v1/session").cookies[SESSION_COOKIE]
    with http(small_farm, Cookie=f"{SESSION_COOKIE}={cookie}") as browser:
        assert browser.get("/v1/me").json()["user"] == "alice"
    # A new user, a removed one, a rotated token: each takes effect with no restart.
    write_atomically(small_farm.tokens, tokens_toml(alice=(alice2, "client"), erin=(erin, "admin")))
    with http(small_farm, erin) as c:
        assert c.get("/v1/me").json() == {"user": "erin", "role": "admin", "auth": True, "jobs": "all"}
    with http(small_farm, BOB) as c:
        assert c.get("/v1/jobs").status_code == 401
    with http(small_farm, ALICE) as c:
        assert c.get("/v1/jobs").status_code == 401
    with http(small_farm, alice2) as c:
        assert c.get("/v1/me").json()["user"] == "alice"
        assert len(ids(c)) >= 2, "a rotated token keeps its user's jobs"
    with http(small_farm, Cookie=f"{SESSION_COOKIE}={cookie}") as browser:
        assert browser.get("/v1/me").status_code == 401, "rotating alice's token revoked her session"
    # A malformed file keeps the last good directory, and says so in the API's log.
    small_farm.tokens.write_text('[users.mallory]\ntoken_sha256 = "not a hash"\n')
    with http(small_farm, erin) as c:
        assert c.get("/v1/me").json()["user"] == "erin"
    with http(small_farm, "mallory") as c:
        assert c.get("/v1/me").status_code == 401
    log = small_farm.log_tail("api", 200)
    assert "users.mallory.token_sha256: must be the 64 hex digits" in log and "keeping the 2 users" in log, log
    # Fixed, it applies; a user removed from it loses their session too.
    with http(small_farm, erin) as c:
        erin_cookie = c.post("/v1/session").cookies[SESSION_COOKIE]
    write_atomically(small_farm.tokens, tokens_toml(alice=(alice2, "client")))
    with http(small_farm, Cookie=f"{SESSION_COOKIE}={erin_cookie}") as browser:
        assert browser.get("/v1/jobs").status_code == 401, "removing erin revoked her session"
    with http(small_farm, erin) as c:
        assert c.get("/v1/me").status_code == 401


# -- the directory itself ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, message",
    [
        ("[users.alice\n", "not TOML"),
        ('[users.Alice]\ntoken_sha256 = "' + "a" * 64 + '"\n', "users.Alice: a user name is"),
        ('[users.default]\ntoken_sha256 = "' + "a" * 64 + '"\n', "users.default: the name 'default' is reserved"),
        ("[users.alice]\nrole = 'client'\n", "users.alice.token_sha256: must be the 64 hex digits"),
        ('[users.alice]\ntoken_sha256 = "' + "a" * 64 + '"\nrole = "root"\n', "users.alice.role: must be one of client, admin"),
        ('[users.alice]\ntoken_sha256 = "' + "a" * 64 + '"\ntoken = "x"\n', "users.alice.token: unknown field"),
        ('[users.a]\ntoken_sha256 = "' + "a" * 64 + '"\n[users.b]\ntoken_sha256 = "' + "A" * 64 + '"\n', "the same token as users.a"),
        ('[groups.x]\nname = "y"\n', "groups: unknown table"),
    ],
)
def test_a_bad_tokens_file_names_the_field(text, message):
    with pytest.raises(UsersFileError, match="^tokens.toml: .*") as e:
        parse_tokens_file(text, "tokens.toml")
    assert message in str(e.value)


def test_a_bad_tokens_file_stops_the_api_at_startup(tmp_path):
    from service.api.app import create_app

    bad = tmp_path / "tokens.toml"
    bad.write_text('[users.alice]\ntoken_sha256 = "abc"\n')
    with pytest.raises(UsersFileError, match=r"CLFARM_TOKENS_FILE .*tokens.toml: users.alice.token_sha256"):
        create_app(Settings(redis_url="redis://127.0.0.1:1/0", worker_token=WORKER, tokens_file=bad))
    with pytest.raises(UsersFileError, match="cannot be read"):
        UserDirectory(tmp_path / "absent.toml", None, WORKER)
    with pytest.raises(UsersFileError, match="CLFARM_WORKER_TOKEN is not"):
        UserDirectory(bad, DEFAULT, None)


def test_the_directory_reloads_and_keeps_the_last_good_one(tmp_path, caplog):
    path = tmp_path / "tokens.toml"
    path.write_text(tokens_toml(alice=(ALICE, "client")))
    d = UserDirectory(path, DEFAULT, WORKER)
    assert d.match(ALICE).name == "alice" and d.match(DEFAULT).name == "default" and d.match(WORKER).roles == {"worker"}
    assert d.match("alice-token-111") is None and d.match("") is None and d.match(None) is None
    write_atomically(path, tokens_toml(alice=(ALICE, "admin"), bob=(BOB, "client")))
    assert d.match(ALICE).role == "admin" and d.match(BOB).name == "bob"
    with caplog.at_level(logging.ERROR, logger="clfarm.users"):
        write_atomically(path, "[users.bob\n")
        assert d.match(BOB).name == "bob", "a broken file keeps the last good directory"
        assert d.match(BOB).name == "bob"
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1 and "not TOML" in errors[0].getMessage(), "logged once per change, not per request"
    write_atomically(path, tokens_toml(bob=(BOB, "client"), dup=(DEFAULT, "client")))
    assert d.match(ALICE).role == "admin", "a user with CLFARM_TOKEN's token is refused as a whole file"
    path.unlink()
    assert d.match(ALICE) is not None, "a file that vanished keeps the last good directory"


def test_one_token_alone_still_serves_both_roles():
    only = UserDirectory(None, DEFAULT, None)
    assert only.match(DEFAULT).name == "default" and only.match(DEFAULT).roles == {"client", "worker"}
    assert not UserDirectory(None, None, None).enabled
    assert UserDirectory(None, None, WORKER).match(WORKER).roles == {"client", "worker"}


@pytest.mark.parametrize(
    "stored, user",
    [
        (None, "default"),
        ("", "default"),
        ("token:0123abcd", "default"),
        ("addr:10.0.0.1", "default"),
        ("alice", "alice"),
        ("bob-2", "bob-2"),
    ],
)
def test_the_owners_from_before_users_are_default(stored, user):
    assert owner_name(stored) == user


# -- the dashboard ----------------------------------------------------------------------------------------
CHROMIUM = "/usr/bin/chromium"


def signed_in_page(browser, farm, token: str):
    context = browser.new_context(viewport={"width": 1366, "height": 860})
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(farm.url + "/")
    pg.locator("#login").wait_for(state="visible", timeout=10_000)
    pg.fill("#login-token", token)
    pg.click("#login-submit")
    pg.locator("#login").wait_for(state="hidden")
    pg.locator("#jobs-table tbody tr").first.wait_for(timeout=10_000)
    return context, pg, errors


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"the browser test needs Debian's chromium at {CHROMIUM}")
def test_the_dashboard_says_who_is_signed_in_and_whose_jobs_it_lists(farm, users):
    playwright_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright (the test extra)")
    alices = submit(users["alice"], tiny_scene(name="alice's on the dashboard"))
    bobs = submit(users["bob"], tiny_scene(name="bob's on the dashboard"))
    with playwright_api.sync_playwright() as p:
        args = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)
        try:
            for token, line, title, sees_bobs in (
                (ALICE, "signed in as alice (client): your jobs", "Your jobs", False),
                (ROOT, "signed in as root (admin): all jobs", "All jobs", True),
            ):
                context, pg, errors = signed_in_page(browser, farm, token)
                assert pg.inner_text("#whoami") == line
                assert pg.inner_text("#jobs-title") == title
                pg.locator(f'tr[data-job="{alices}"]').wait_for(timeout=10_000)
                assert (pg.locator(f'tr[data-job="{bobs}"]').count() == 1) is sees_bobs
                assert not errors, errors
                context.close()
        finally:
            browser.close()
