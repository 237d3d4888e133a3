"""Red-team round 9 (docs/security.md, "Red-team round 9"): entry points earlier rounds had not tried.

Each test is a probe that found something (fixed since) or that guards a promise the round checked: real
requests to a real API (redis-server, uvicorn; no workers) with tokens set, raw sockets where the bytes
themselves are the attack (an HTTP client would refuse to send them).
"""

from __future__ import annotations

import json
import os
import socket
import threading
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from farm_fixtures import TestFarm, start_farm, tiny_scene
from gltf_builder import quad_builder
from inprocess_cli import clfarm_in_process

from service.importers import MAX_WARNINGS
from service.scene.meshfile import load_obj_parts
from service.users import token_sha256

TOKEN, WORKER = "round9-client-token", "round9-worker-token"


@pytest.fixture(scope="module")
def farm(tmp_path_factory) -> Iterator[TestFarm]:
    with start_farm(tmp_path_factory.mktemp("round9"), workers=0, token=TOKEN, worker_token=WORKER) as f:
        yield f


def raw_request(farm: TestFarm, head: bytes, timeout: float = 30.0) -> tuple[int, bytes]:
    """Send ``head`` (a request's line and headers, without the blank line) as bytes; the status and the body."""
    port = int(farm.url.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(head + b"\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        reply = b""
        while chunk := s.recv(65536):
            reply += chunk
    status_line, _, rest = reply.partition(b"\r\n")
    return int(status_line.split(b" ")[1]), rest.partition(b"\r\n\r\n")[2]


@pytest.mark.parametrize("expiry", [b"\xb2", b"\xb3\xb9", b"1\xb9"])
def test_a_session_cookie_whose_expiry_is_a_latin_1_superscript_is_a_401_not_a_500(farm, expiry):
    # A header is latin-1 text: "\xb2" is "²", which str.isdigit() takes for a digit and int() refuses.
    status, body = raw_request(farm, b"GET /v1/jobs HTTP/1.1\r\nCookie: clfarm_session=v2.default." + expiry + b".abc")
    assert status == 401, body
    assert b"bearer token" in body
    # The same cookie path still signs a browser in.
    with httpx.Client(base_url=farm.url, timeout=30) as c:
        assert c.post("/v1/session", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        assert c.get("/v1/jobs").status_code == 200


ADMIN_TOKEN, CAROL_TOKEN = "round9-admin-token", "round9-carol-token"


def _tokens_file(path, **users: tuple[str, str]) -> None:
    """The tokens file (name=(token, role)), replaced at once as an operator's editor does (a new inode)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(f'[users.{n}]\ntoken_sha256 = "{token_sha256(t)}"\nrole = "{r}"\n\n' for n, (t, r) in users.items()))
    os.replace(tmp, path)


@pytest.fixture(scope="module")
def users_farm(tmp_path_factory) -> Iterator[TestFarm]:
    root = tmp_path_factory.mktemp("round9-users")
    tokens = root / "tokens.toml"
    _tokens_file(tokens, root=(ADMIN_TOKEN, "admin"), carol=(CAROL_TOKEN, "client"))
    with start_farm(root / "data", workers=0, worker_token=WORKER, tokens_file=tokens) as f:
        f.tokens = tokens  # type: ignore[attr-defined]
        yield f


@pytest.mark.parametrize("change", ["removed", "rotated"])
def test_an_event_stream_sends_nothing_more_once_its_users_token_is_revoked(users_farm, change):
    tokens = users_farm.tokens
    _tokens_file(tokens, root=(ADMIN_TOKEN, "admin"), carol=(CAROL_TOKEN, "client"))
    with (
        httpx.Client(base_url=users_farm.url, headers={"Authorization": f"Bearer {CAROL_TOKEN}"}, timeout=60) as carol,
        httpx.Client(base_url=users_farm.url, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}, timeout=60) as admin,
    ):
        job = carol.post("/v1/jobs", json=tiny_scene()).json()["id"]
        events = []
        with carol.stream("GET", f"/v1/jobs/{job}/events") as stream:
            assert stream.status_code == 200
            lines = stream.iter_lines()
            for line in lines:
                if line.startswith("event:"):
                    events.append(line.split(":", 1)[1].strip())
                    break
            assert events == ["snapshot"]
            if change == "removed":
                _tokens_file(tokens, root=(ADMIN_TOKEN, "admin"))
            else:
                _tokens_file(tokens, root=(ADMIN_TOKEN, "admin"), carol=("round9-carols-new-token", "client"))
            assert carol.get("/v1/jobs").status_code == 401
            assert admin.post(f"/v1/jobs/{job}/cancel").status_code == 200  # an event the stream would have sent
            data = []
            for line in lines:  # to the stream's end: the API ends it
                if line.startswith("event:"):
                    events.append(line.split(":", 1)[1].strip())
                elif line.startswith("data:"):
                    data.append(line)
        assert events == ["snapshot", "error"], events
        assert "no longer valid" in data[-1]
        # Its reconnection is refused.
        assert carol.get(f"/v1/jobs/{job}/events").status_code == 401


def test_every_response_is_nosniff_and_every_dashboard_file_carries_the_pages_policy(farm):
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=farm.url, timeout=30) as c:
        html = c.post("/v1/assets", content=b"<html><script>alert(1)</script></html>", headers=auth).json()["sha256"]
        replies = {
            "page": c.get("/"),
            "page file": c.get("/static/index.html"),
            "script": c.get("/static/app.js"),
            "icon": c.get("/static/favicon.svg"),
            "json": c.get("/v1/jobs", headers=auth),
            "an asset of HTML bytes": c.get(f"/v1/assets/{html}", headers=auth),
            "a 404 naming a script": c.get("/v1/jobs/<svg onload=alert(1)>", headers=auth),
            "a 401": c.get("/v1/jobs"),
            "a HEAD": c.head(f"/v1/assets/{html}", headers=auth),
            "a 304": c.get("/static/app.js", headers={"If-None-Match": c.get("/static/app.js").headers["etag"]}),
            "the docs": c.get("/docs", headers=auth),
            "healthz": c.get("/healthz"),
        }
    for what, r in replies.items():
        assert r.status_code < 500, (what, r.status_code)
        assert r.headers.get("x-content-type-options") == "nosniff", (what, dict(r.headers))
    assert replies["a 304"].status_code == 304
    assert replies["an asset of HTML bytes"].headers["content-type"] == "application/octet-stream"
    page_policy = replies["page"].headers["content-security-policy"]
    assert "frame-ancestors 'none'" in page_policy and "script-src 'self'" in page_policy
    for what in ("page file", "script", "icon"):
        assert replies[what].headers.get("content-security-policy") == page_policy, what


@pytest.mark.parametrize("field", ["extensionsRequired", "extensionsUsed"])
@pytest.mark.parametrize("entry", [{"KHR_x": 1}, ["KHR_x"], 5, None])
def test_a_gltf_extension_name_that_is_no_string_is_exit_2_naming_the_field(tmp_path, field, entry):
    doc = quad_builder().doc([0])
    doc["nodes"] = [{"mesh": 0}]
    doc[field] = ["KHR_texture_transform", entry]
    (tmp_path / "s.gltf").write_text(json.dumps(doc))
    r = clfarm_in_process("import", tmp_path / "s.gltf", "-o", tmp_path / "out" / "scene.json")
    assert r.exit_code == 2, r.stdout + r.stderr
    assert f"{field}[1]: must be an extension name (a string)" in " ".join((r.stdout + r.stderr).split())


def test_an_obj_of_many_interleaved_usemtl_parts_is_split_as_face_by_face_grouping_would(tmp_path):
    # The parts were found with one mask over every face per material (10^5 usemtl names over 10^5 faces: minutes);
    # now by one sort. Each part must still hold exactly its material's faces, in file order, whatever the interleaving.
    rng = np.random.default_rng(9)
    vertices = np.round(rng.uniform(-1, 1, (40, 3)), 6)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    expected: dict[str | None, list[list[int]]] = {}
    current: str | None = None
    for i in range(300):
        if i % 7 == 3:
            current = f"m{int(rng.integers(0, 25))}"
            lines.append(f"usemtl {current}")
        n = int(rng.integers(3, 6))
        face = [int(k) for k in rng.choice(40, n, replace=False)]
        lines.append("f " + " ".join(str(k + 1) for k in face))
        expected.setdefault(current, []).append(face)
    lines.append("usemtl unused")  # a usemtl no face follows
    parts = load_obj_parts(("\n".join(lines) + "\n").encode())
    assert [name for name, _ in parts.parts] == list(expected)  # in the order the materials first draw
    for name, mesh in parts.parts:
        triangles = [(f[0], f[j], f[j + 1]) for f in expected[name] for j in range(1, len(f) - 1)]  # fans
        np.testing.assert_array_equal(mesh.vertices[mesh.faces], vertices[np.asarray(triangles)].astype(mesh.vertices.dtype))


_LONG = "n" * 300  # past a file name's 255 bytes
_TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


def _mitsuba_ply(name: str) -> str:
    return f'<scene version="3.0.0"><shape type="ply"><string name="filename" value="{name}"/></shape></scene>'


@pytest.mark.parametrize(
    "scene, text, refusal",
    [
        ("s.obj", f"mtllib {_LONG}.mtl\n{_TRIANGLE}", None),  # an mtllib that cannot be is one not found: warned
        ("s.obj", f"mtllib loop\n{_TRIANGLE}", None),
        ("s.xml", _mitsuba_ply(f"{_LONG}.ply"), "cannot be a path here: File name too long"),
        ("s.xml", _mitsuba_ply("loop"), "cannot be a path here: Symlink loop"),
    ],
)
def test_an_import_naming_a_file_no_path_can_be_is_named_not_a_traceback(tmp_path, scene, text, refusal):
    os.symlink("loop2", tmp_path / "loop")
    os.symlink("loop", tmp_path / "loop2")
    (tmp_path / scene).write_text(text)
    r = clfarm_in_process("import", tmp_path / scene, "-o", tmp_path / "out" / "scene.json")  # (a crash fails here)
    said = " ".join((r.stdout + r.stderr).split())
    if refusal is None:
        assert r.exit_code == 0, said
        assert "not found: its materials are a diffuse 0.8" in said
    else:
        assert r.exit_code == 2, said
        assert '<shape type="ply"> (s.xml line 1)' in said and refusal in said


@pytest.mark.parametrize("kind", ["device", "fifo"])
@pytest.mark.parametrize("command, name", [("render", "scene.json"), ("import", "scene.obj")])
def test_a_scene_file_that_is_a_device_or_a_fifo_is_exit_2_not_read_or_waited_on(tmp_path, kind, command, name):
    # /dev/zero as the scene of `clfarm render --in-process` was read without end (10 GiB in 8 s); a FIFO waited on
    # for ever. /dev/null stands for the devices here: a regression reads it as an empty file (another message).
    scene = tmp_path / name
    os.symlink("/dev/null", scene) if kind == "device" else os.mkfifo(scene)
    args = [command, scene, *(["--in-process"] if command == "render" else []), "-o", tmp_path / "out" / "o.exr"]
    if command == "import":
        args[-1] = tmp_path / "out" / "scene.json"
    outcome: list = []
    t = threading.Thread(target=lambda: outcome.append(clfarm_in_process(*args)), daemon=True)
    t.start()
    t.join(60)
    assert not t.is_alive(), "the CLI waited on the FIFO"
    said = " ".join((outcome[0].stdout + outcome[0].stderr).split())
    assert outcome[0].exit_code == 2, said
    assert f"cannot read {scene}: not a regular file" in said


def test_a_mesh_file_that_is_a_symlink_loop_is_exit_2_naming_the_field(tmp_path):
    os.symlink("b.obj", tmp_path / "a.obj")
    os.symlink("a.obj", tmp_path / "b.obj")
    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "file": "a.obj"})
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    r = clfarm_in_process("render", tmp_path / "scene.json", "--in-process", "-o", tmp_path / "o.exr")
    said = " ".join((r.stdout + r.stderr).split())
    assert r.exit_code == 2, said
    assert "shapes[3].file: cannot read a.obj: Symlink loop" in said


def test_an_import_of_thousands_of_warnings_keeps_a_hundred_in_the_job_record(farm):
    # 2000 usemtl names without their MTL: one warning each. The job record (every read of the job, every list page,
    # every stream's snapshot) held them all: 10^5 of them, from a 2 MB OBJ, made an 8 MB record.
    obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "".join(f"usemtl m{i}\nf 1 2 3\n" for i in range(2000))
    with httpx.Client(base_url=farm.url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=120) as c:
        sha = c.post("/v1/assets", content=obj.encode()).json()["sha256"]
        r = c.post("/v1/jobs", json={"import": {"format": "obj", "asset": sha}})
        assert r.status_code == 201, r.text
        for warnings in (r.json()["warnings"], c.get(f"/v1/jobs/{r.json()['id']}", params={"tiles": "false"}).json()["warnings"]):
            # 2002 in all (the camera and the light it added are warned last): the first 99, then their count
            expected = [f"scene.obj: usemtl 'm{i}': no such material in the MTL files; a diffuse 0.8 used" for i in range(99)]
            assert warnings == expected + ["... and 1903 more warnings (2002 in all; the first 99 shown)"]
            assert len(warnings) == MAX_WARNINGS
