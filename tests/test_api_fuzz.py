"""schemathesis against openapi.yaml, over real HTTP to a live farm (real redis-server,
real uvicorn, no workers): for every operation, a bounded number of generated requests,
valid and invalid, and each response must be no 5xx, a documented status code, a
documented content type, and a body that matches the documented schema.

The first farm runs without tokens so that the generated requests reach the routes' own
validation (with a wrong token they would all stop at 401; test_auth covers that side). Then
the same with tokens: the client token (401s and 403s documented), the worker token on the
worker routes (uploads reaching the fence checks of a real job), and a named user of a tokens
file on every route (their own jobs, another user's: 404, generated ids).
"""

from __future__ import annotations

import hashlib
import os
import zlib

import httpx
import pytest

schemathesis = pytest.importorskip("schemathesis", reason="pip install schemathesis (the test extra)")

from farm_fixtures import REPO, start_farm, tiny_scene  # noqa: E402
from hypothesis import HealthCheck, Phase, settings  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

schemathesis.serializer.alias("image/x-exr", "application/octet-stream")  # tile uploads: bytes as generated
schema = schemathesis.openapi.from_path(str(REPO / "openapi.yaml"))
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("fuzz"), workers=1, max_upload_bytes=256 * 1024) as f:
        # Real state for generated requests to meet: a done job (image, tiles, preview) and a
        # cancelled one. Then the worker stops, so that no generated scene is ever rendered
        # (and both event streams end at once, after their snapshot).
        f.wait_workers(1)
        done = f.client.submit(tiny_scene(width=16, height=16, spp=1, name="fuzz done"))["id"]
        f.wait_job(done, timeout=300)  # done (or failed, if the renderer is broken: real state either way)
        f.workers[0].terminate()
        f.workers[0].wait(15)
        cancelled = f.client.submit(tiny_scene(name="fuzz cancelled"))["id"]
        f.client.cancel(cancelled)
        f.real_jobs = [done, cancelled]
        yield f


# CLFARM_FUZZ_EXAMPLES=200 CLFARM_FUZZ_RANDOM=1 digs deeper (minutes); the default is quick and repeatable.
EXAMPLES = int(os.environ.get("CLFARM_FUZZ_EXAMPLES", "20"))
RANDOM = os.environ.get("CLFARM_FUZZ_RANDOM", "") not in ("", "0")


@schema.parametrize()
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=not RANDOM,  # the same examples every run: a failure reproduces
    # No explicit phase: schemathesis 4 adds its coverage cases (every keyword's boundary values of
    # every field) as explicit examples, and the Scene body's schema has grown to tens of thousands
    # of them (a quarter of an hour of POST /v1/jobs alone); generated cases stay bounded.
    phases=[Phase.generate, Phase.target, Phase.shrink],
    suppress_health_check=list(HealthCheck),
)
def test_api_conforms_to_openapi_yaml(case, farm):
    params = case.path_parameters or {}
    if isinstance(params.get("job_id"), str):
        # A third of the cases ask about the done job, a third about the cancelled one.
        pick = zlib.crc32(params["job_id"].encode()) % 3
        if pick:
            params["job_id"] = farm.real_jobs[pick - 1]
    case.call_and_validate(base_url=farm.url, checks=CHECKS, timeout=30)


@pytest.fixture(scope="module")
def token_farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("fuzz-tokens"), workers=0, token="fuzz-client", worker_token="fuzz-worker") as f:
        yield f


# POST /v1/jobs is left out here: its Scene bodies are the slow part to generate, and the
# test above covers it; what differs with tokens is the same for every route.
@schema.exclude(method="POST", path="/v1/jobs").parametrize()
@settings(
    max_examples=5, deadline=None, derandomize=not RANDOM, phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck)
)
def test_api_with_tokens_conforms_too(case, token_farm):
    """With tokens on, the 401s and 403s (a client token on worker routes) are documented, bodies included."""
    case.call_and_validate(base_url=token_farm.url, checks=CHECKS, timeout=30, headers={"Authorization": "Bearer fuzz-client"})


# -- named users and the worker token -------------------------------------------------------------
# A farm with a tokens file (alice: client, bob: client, root: admin), CLFARM_TOKEN and its own
# worker token, and real jobs for the generated requests to meet: alice's photon job (queued: its
# photon and tile uploads reach the fence checks), alice's cancelled job and bob's job (a 404 for alice).
USERS_TOKENS = {"alice": "fuzz-alice", "bob": "fuzz-bob", "root": "fuzz-root"}
WORKER_PATHS = [
    "/v1/jobs/{job_id}/tiles/{tile}.exr",
    "/v1/jobs/{job_id}/photons/{pass_index}/{chunk}.npy",
    "/v1/jobs/{job_id}/photons/{pass_index}.npy",
    "/v1/jobs/{job_id}/scene",
    "/v1/assets/{sha256}",
    "/readyz",
    "/v1/me",
]


@pytest.fixture(scope="module")
def users_farm(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz-users")
    tokens = root / "tokens.toml"
    roles = {"alice": "client", "bob": "client", "root": "admin"}
    tokens.write_text(
        "".join(
            f"[users.{n}]\ntoken_sha256 = '{hashlib.sha256(t.encode()).hexdigest()}'\nrole = '{roles[n]}'\n"
            for n, t in USERS_TOKENS.items()
        )
    )
    with start_farm(root / "data", workers=0, token="fuzz-client", worker_token="fuzz-worker", tokens_file=tokens) as f:

        def submit(token: str, scene: dict) -> str:
            r = httpx.post(f"{f.url}/v1/jobs", json=scene, headers={"Authorization": f"Bearer {token}"}, timeout=30)
            assert r.status_code == 201, r.text
            return r.json()["id"]

        photon = tiny_scene(width=16, height=16, name="fuzz photons")
        photon["integrator"] = {"type": "photon", "spp": 1, "photons": 500, "photon_tasks": 2, "passes": 1, "max_depth": 2}
        alice = USERS_TOKENS["alice"]
        queued = submit(alice, photon)
        cancelled = submit(alice, tiny_scene(name="fuzz cancelled"))
        httpx.post(f"{f.url}/v1/jobs/{cancelled}/cancel", headers={"Authorization": f"Bearer {alice}"}, timeout=30)
        f.real_jobs = [queued, cancelled, submit(USERS_TOKENS["bob"], tiny_scene(name="fuzz bob's"))]
        yield f


def _real_job(case, farm) -> None:
    """Most cases ask about a real job (one of farm.real_jobs), the others about a generated id."""
    params = case.path_parameters or {}
    if isinstance(params.get("job_id"), str):
        pick = zlib.crc32(params["job_id"].encode()) % (len(farm.real_jobs) + 1)
        if pick:
            params["job_id"] = farm.real_jobs[pick - 1]


FEW = settings(
    max_examples=max(5, EXAMPLES // 2),
    deadline=None,
    derandomize=not RANDOM,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=list(HealthCheck),
)


@schema.include(path=WORKER_PATHS).parametrize()
@FEW
def test_worker_routes_conform_with_the_worker_token(case, users_farm):
    """The worker token on what workers call (uploads, scenes, assets, photon maps): documented answers, no 5xx."""
    _real_job(case, users_farm)
    case.call_and_validate(base_url=users_farm.url, checks=CHECKS, timeout=30, headers={"Authorization": "Bearer fuzz-worker"})


@schema.exclude(method="POST", path="/v1/jobs").parametrize()
@FEW
def test_api_with_named_users_conforms_too(case, users_farm):
    """A named user (alice) on every route: her own jobs, another user's (404) and generated ids all answer as documented."""
    _real_job(case, users_farm)
    case.call_and_validate(base_url=users_farm.url, checks=CHECKS, timeout=30, headers={"Authorization": f"Bearer {USERS_TOKENS['alice']}"})
