"""Access tokens over real HTTP (real redis-server, uvicorn, a worker process):

* every route but /healthz refuses a request without the right token (401), and a
  token of the other role gets 403: a worker token cannot submit, cancel or read a
  job's results; a client token cannot upload tile results;
* a worker that has only its worker token renders a job that a client submitted;
  the CLI sends the client token from its settings;
* the dashboard's session cookie is HttpOnly, does not contain the token, is
  refused when forged or expired, and authorizes reads only (no cancel);
* asset, tile, job and static URLs cannot read a file outside where they should.

Named users (a tokens file; who owns which job and asset) are test_users.py's.
"""

from __future__ import annotations

import hashlib
import http.client as httplib
import json
import time
from urllib.parse import urlparse

import httpx
import pytest
from farm_fixtures import start_farm, tiny_scene
from inprocess_cli import clfarm_in_process

from service.api.deps import SESSION_COOKIE, make_session
from service.api.openapi import document
from service.protocol.queue import Queue, connect
from service.users import DEFAULT_USER, User, token_sha256

CLIENT, WORKER = "client-s3cret-0123", "worker-s3cret-4567"
CUBE_OBJ = b"v -0.3 0 -0.3\nv 0.3 0 -0.3\nv 0 0.5 0.3\nv 0 0 0.3\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
SECRET = b"top secret: not for HTTP"


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("auth") / "data", workers=1, lease=2.0, token=CLIENT, worker_token=WORKER) as f:
        f.wait_workers(1)  # the worker passed /readyz with its token
        yield f


def http(farm, token: str | None = None, **headers) -> httpx.Client:
    if token:
        headers["Authorization"] = f"Bearer {token}"
    return httpx.Client(base_url=farm.url, headers=headers, timeout=30)


@pytest.fixture(scope="module")
def client(farm):
    with http(farm, CLIENT) as c:
        yield c


@pytest.fixture(scope="module")
def worker(farm):
    with http(farm, WORKER) as c:
        yield c


@pytest.fixture(scope="module")
def job(client):
    """A job that exists and stays as it is (cancelled at once: the worker stays free for the others)."""
    r = client.post("/v1/jobs", json=tiny_scene(width=64, height=64, spp=65536, name="held"), params={"priority": 0})
    assert r.status_code == 201, r.text
    assert client.post(f"/v1/jobs/{r.json()['id']}/cancel").status_code == 200
    return r.json()["id"]


def operations() -> list[tuple[str, str]]:
    """Every (method, concrete path) of the OpenAPI document."""
    values = {"job_id": "abcdef123456", "sha256": "ab" * 32, "tile": "0"}
    out = []
    for path, ops in document()["paths"].items():
        concrete = path
        for name, value in values.items():
            concrete = concrete.replace("{" + name + "}", value)
        out += [(method.upper(), concrete) for method in ops if method in ("get", "head", "post", "put", "delete")]
    return out


def test_the_openapi_document_declares_the_security_schemes():
    doc = document()
    schemes = doc["components"]["securitySchemes"]
    assert schemes["clientToken"] == {**schemes["clientToken"], "type": "http", "scheme": "bearer"}
    assert schemes["workerToken"]["scheme"] == "bearer" and schemes["sessionCookie"]["in"] == "cookie"
    paths = doc["paths"]
    assert paths["/v1/jobs"]["post"]["security"] == [{"clientToken": []}]
    assert {"sessionCookie": []} in paths["/v1/jobs/{job_id}/events"]["get"]["security"]
    assert paths["/v1/jobs/{job_id}/tiles/{tile}.exr"]["put"]["security"] == [{"workerToken": []}]
    assert {"workerToken": []} in paths["/v1/jobs/{job_id}/scene"]["get"]["security"]
    assert "security" not in paths["/healthz"]["get"]


@pytest.mark.parametrize(
    "headers",
    [
        {},
        {"Authorization": "Bearer wrong-token"},
        {"Authorization": f"Basic {CLIENT}"},
        {"Authorization": f"Bearer {CLIENT[:-1]}"},
        {"Authorization": ("Bearer " + CLIENT + "\u00e9\u00ff").encode("latin-1")},  # not ASCII: compared as bytes, no 500
    ],
    ids=["none", "wrong", "basic", "prefix", "latin1"],
)
def test_every_route_but_healthz_needs_a_token(farm, headers):
    ops = operations()
    assert len(ops) >= 15
    with http(farm, **headers) as c:
        for method, path in ops:
            r = c.request(method, path, content=b"x" if method in ("POST", "PUT") else None)
            if path == "/healthz":
                assert r.status_code == 200
                continue
            assert r.status_code == 401, (method, path, r.status_code, r.text)
            assert r.headers["www-authenticate"] == "Bearer", (method, path)
            if method != "HEAD":
                assert "token" in r.json()["detail"]
        # The dashboard's own files are public: they hold no farm data, and they ask for the token.
        assert c.get("/").status_code == 200 and "clfarm" in c.get("/").text
        assert c.get("/static/app.js").status_code == 200


def test_a_worker_token_cannot_submit_cancel_or_read_results(worker, client, job):
    refused = [
        ("POST", "/v1/jobs"),
        ("GET", "/v1/jobs"),
        ("GET", f"/v1/jobs/{job}"),
        ("POST", f"/v1/jobs/{job}/cancel"),
        ("POST", f"/v1/jobs/{job}/retry"),
        ("DELETE", f"/v1/jobs/{job}"),
        ("GET", f"/v1/jobs/{job}/preview.png"),
        ("GET", f"/v1/jobs/{job}/image.exr"),
        ("GET", f"/v1/jobs/{job}/tiles/0.exr"),
        ("GET", f"/v1/jobs/{job}/events"),
        ("GET", "/v1/workers"),
        ("GET", "/metrics"),
        ("POST", "/v1/assets"),
        ("POST", "/v1/session"),
    ]
    for method, path in refused:
        r = worker.request(method, path, json=tiny_scene() if path == "/v1/jobs" else None)
        assert r.status_code == 403, (method, path, r.status_code, r.text)
        assert "client token" in r.json()["detail"]
    assert client.get(f"/v1/jobs/{job}").json()["state"] == "cancelled", "nothing the worker token did took effect"
    # What a worker needs to render it can read.
    assert worker.get(f"/v1/jobs/{job}/scene").status_code == 200
    assert worker.get("/readyz").status_code == 200


def test_a_client_token_cannot_upload_tile_results(client, worker, job):
    r = client.put(f"/v1/jobs/{job}/tiles/0.exr", params={"fence": 1, "worker": "w"}, content=b"fake")
    assert r.status_code == 403 and "worker token" in r.json()["detail"]
    # The worker token reaches the route itself, which then refuses the bogus result on its merits.
    r = worker.put(f"/v1/jobs/{job}/tiles/0.exr", params={"fence": 1, "worker": "w"}, content=b"fake")
    assert r.status_code in (409, 410, 422), r.text
    assert "token" not in r.json()["detail"]


def test_a_worker_with_the_worker_token_renders_what_a_client_submits(farm, client, worker, tmp_path):
    sha = client.post("/v1/assets", content=CUBE_OBJ).json()["sha256"]
    assert worker.get(f"/v1/assets/{sha}").content == CUBE_OBJ
    assert worker.head(f"/v1/assets/{sha}").status_code == 200
    scene = tiny_scene(spp=4, name="auth e2e")
    scene["shapes"].append({"type": "mesh", "asset": sha, "format": "obj"})
    jid = client.post("/v1/jobs", json=scene, params={"priority": 90}).json()["id"]
    done = farm.wait_job(jid, timeout=60)  # farm.client sends the client token
    assert done["state"] == "done", done
    assert {t["worker"] for t in done["tiles"]} == {farm.client.workers()[0]["id"]}
    assert client.get(f"/v1/jobs/{jid}/image.exr").content[:4] == b"\x76\x2f\x31\x01"
    assert worker.get(f"/v1/jobs/{jid}/image.exr").status_code == 403


def cli(farm, *args: str, token: str | None = CLIENT):
    """The CLI in this process (tests/inprocess_cli.py), with only CLFARM_URL and CLFARM_TOKEN set."""
    return clfarm_in_process(*args, env={"CLFARM_URL": farm.url, **({"CLFARM_TOKEN": token} if token else {})})


def test_the_cli_sends_the_client_token_from_its_settings(farm, job, tmp_path):
    ok = cli(farm, "status", "--json")
    assert ok.exit_code == 0, ok.stdout + ok.stderr
    assert job in [j["id"] for j in json.loads(ok.stdout)["jobs"]]
    refused = cli(farm, "status", token=None)
    assert refused.exit_code != 0 and "token" in (refused.stdout + refused.stderr)
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(tiny_scene(spp=1, name="from the cli")))
    sub = cli(farm, "submit", str(scene), "--priority", "0")
    assert sub.exit_code == 0, sub.stdout + sub.stderr
    assert farm.client.job(sub.stdout.strip().split()[-1])["name"] == "from the cli"


def test_the_session_cookie_reads_but_never_writes(farm, client, job):
    r = client.post("/v1/session")
    assert r.status_code == 200 and r.json()["auth"] is True and r.json()["expires_at"] > time.time()
    set_cookie = r.headers["set-cookie"]
    assert set_cookie.startswith(f"{SESSION_COOKIE}=")
    lowered = set_cookie.lower()
    assert "httponly" in lowered and "samesite=strict" in lowered and "path=/" in lowered and "max-age=3600" in lowered
    value = r.cookies[SESSION_COOKIE]
    assert CLIENT not in value and hashlib.sha256(CLIENT.encode()).hexdigest() not in value

    with http(farm, Cookie=f"{SESSION_COOKIE}={value}") as browser:
        assert browser.get("/v1/jobs").status_code == 200
        assert browser.get(f"/v1/jobs/{job}").json()["state"] == "cancelled"
        assert browser.get(f"/v1/jobs/{job}/preview.png").headers["content-type"] == "image/png"
        with browser.stream("GET", f"/v1/jobs/{job}/events") as es:
            assert es.status_code == 200
            first = next(line for line in es.iter_lines() if line.startswith("event:"))
            assert first == "event: snapshot"
        # A forged cross-site request carries the cookie too: it must change nothing.
        for method, path in (
            ("POST", f"/v1/jobs/{job}/retry"),
            ("DELETE", f"/v1/jobs/{job}"),
            ("POST", "/v1/jobs"),
            ("PUT", f"/v1/jobs/{job}/tiles/0.exr?fence=1&worker=w"),
            ("POST", "/v1/session"),
        ):
            assert browser.request(method, path, content=b"{}").status_code == 401, (method, path)
        assert browser.get(f"/v1/jobs/{job}/scene").status_code == 401, "the cookie is the client's, for client reads"
    assert client.get(f"/v1/jobs/{job}").json()["state"] == "cancelled"

    key = Queue(connect(farm.redis_url)).session_secret()  # the farm's own key: only the expiry is wrong
    default = User(DEFAULT_USER, frozenset({"client"}), token_sha256(CLIENT))
    assert make_session(key, default, 60)[0].split(".")[1] == DEFAULT_USER
    expired, _ = make_session(key, default, 3600, now=time.time() - 7200)
    other, _ = make_session(b"another farm's key", default, 3600)
    rotated, _ = make_session(key, User(DEFAULT_USER, frozenset({"client"}), token_sha256("the token before")), 3600)
    tampered = value[:-1] + ("0" if value[-1] != "0" else "1")
    future = value.split(".")
    future[2] = str(int(future[2]) + 86400)  # a later expiry under the old MAC
    renamed = value.replace(f"v2.{DEFAULT_USER}.", "v2.worker.")  # another user under this user's MAC
    v1 = "v1." + value.split(".", 2)[2]  # the format from before users
    bad_cookies = (
        expired,
        other,
        rotated,
        tampered,
        ".".join(future),
        renamed,
        v1,
        "v2...",
        "garbage",
        "v2.default.99999999999999999999.00",
    )
    for bad in bad_cookies:
        with http(farm, Cookie=f"{SESSION_COOKIE}={bad}") as c:
            assert c.get("/v1/jobs").status_code == 401, bad

    out = client.delete("/v1/session")
    assert out.status_code == 204
    assert f"{SESSION_COOKIE}=" in out.headers["set-cookie"] and "max-age=0" in out.headers["set-cookie"].lower()


def test_one_token_serves_both_roles_when_only_one_is_set(tmp_path):
    with start_farm(tmp_path, workers=0, token="only-one") as farm:
        with http(farm, "only-one") as c:
            jid = c.post("/v1/jobs", json=tiny_scene()).json()["id"]
            assert c.get(f"/v1/jobs/{jid}/scene").status_code == 200
            assert c.put(f"/v1/jobs/{jid}/tiles/0.exr", params={"fence": 1, "worker": "w"}, content=b"x").status_code == 409
            assert c.get("/v1/workers").status_code == 200
        with http(farm) as anonymous:
            assert anonymous.get("/readyz").status_code == 401


def raw_get(farm, path: str, token: str = CLIENT) -> tuple[int, bytes]:
    """A GET of exactly this path (httpx would normalize dot segments)."""
    u = urlparse(farm.url)
    conn = httplib.HTTPConnection(u.hostname, u.port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_accept_encoding=True)
        conn.putheader("Authorization", f"Bearer {token}")
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


def test_urls_cannot_read_outside_the_storage_directory(farm, client, job):
    data = farm.data
    (data / "secret.txt").write_bytes(SECRET)
    (data.parent / "outside.txt").write_bytes(SECRET)
    (data / "jobs" / job / "secret.exr").write_bytes(SECRET)
    real = client.get("/v1/jobs").json()  # the routes work with this token
    assert real["jobs"]
    attempts = [
        "/v1/assets/../secret.txt",
        "/v1/assets/..%2fsecret.txt",
        "/v1/assets/..%2F..%2Foutside.txt",
        "/v1/assets/%2e%2e%2f%2e%2e%2fsecret.txt",
        "/v1/assets/..%5c..%5csecret.txt",
        "/v1/assets/%2Fetc%2Fpasswd",
        "/v1/assets/" + "../" * 6 + "etc/passwd",
        "/v1/assets/....//....//secret.txt",
        f"/v1/jobs/{job}/tiles/..%2fsecret.exr",
        f"/v1/jobs/{job}/tiles/../secret.exr",
        f"/v1/jobs/{job}/tiles/-1.exr",
        f"/v1/jobs/{job}/tiles/%2e%2e%2f%2e%2e%2f%2e%2e%2fsecret.exr",
        f"/v1/jobs/{job}/tiles/0x1.exr",
        "/v1/jobs/..%2f..%2fsecret.txt/scene",
        "/v1/jobs/%2e%2e/scene",
        f"/v1/jobs/{job}/../../secret.txt",
        "/v1/jobs/..%2f..%2f/image.exr",
        "/v1/jobs/%2e%2e%2f%2e%2e%2foutside.txt%00/preview.png",
        "/static/../../../../../etc/passwd",
        "/static/..%2f..%2fdeps.py",
        "/static/%2e%2e/routes/dashboard.py",
        "/static/%2e%2e%2f%2e%2e%2fsettings.py",
        "/static/..%5c..%5cdeps.py",
        "/static//etc/passwd",
        "/" + "..%2f" * 8 + "etc/passwd",
        "//etc/passwd",
    ]
    for path in attempts:
        status, body = raw_get(farm, path)
        assert status in (400, 404, 405, 422), (path, status, body[:200])
        assert SECRET not in body and b"root:" not in body and b"import " not in body, path
    # What the routes are for still works.
    sha = client.post("/v1/assets", content=CUBE_OBJ).json()["sha256"]
    assert raw_get(farm, f"/v1/assets/{sha}") == (200, CUBE_OBJ)
    assert raw_get(farm, "/static/app.css")[0] == 200
