"""The render cache (service/render_cache.py) over real HTTP: a real Redis, the real API, a real worker.

A user who submits a scene they have a done job of gets that job back at once
(200, its id, ``cached: true``) and can fetch its image; another user, a
``no_cache`` submit, another spp, another asset or a deleted job all render
anew (201).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import httpx
import pytest

from service import render_cache
from service.scene import validate_scene
from tests.farm_fixtures import REPO, assert_same_image, render_in_process, start_farm, tiny_scene
from tests.test_users import ALICE, BOB, DEFAULT, WORKER, http, tokens_toml

MESH_A = b"v -1 0 -1\nv 1 0 -1\nv 0 1.5 -1\nf 1 2 3\n"
MESH_B = b"v -1 0 -1\nv 1 0 -1\nv 0 1.2 -1\nf 1 2 3\n"


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    tokens = root / "tokens.toml"
    tokens.write_text(tokens_toml(alice=(ALICE, "client"), bob=(BOB, "client")))
    with start_farm(root / "data", workers=1, token=DEFAULT, worker_token=WORKER, tokens_file=tokens) as f:
        f.wait_workers(1)
        yield f


@pytest.fixture(scope="module")
def alice(farm):
    with http(farm, ALICE) as c:
        yield c


@pytest.fixture(scope="module")
def bob(farm):
    with http(farm, BOB) as c:
        yield c


def submit(c: httpx.Client, scene: dict, **params) -> httpx.Response:
    r = c.post("/v1/jobs", json=scene, params=params)
    assert r.status_code in (200, 201), r.text
    return r


def wait_done(c: httpx.Client, jid: str, timeout: float = 180.0) -> str:
    """The job's terminal state, asked as its owner (the farm's client token is another user)."""
    deadline = time.monotonic() + timeout
    while (state := c.get(f"/v1/jobs/{jid}").json()["state"]) not in ("done", "failed", "cancelled"):
        assert time.monotonic() < deadline, f"job {jid} still {state} after {timeout} s"
        time.sleep(0.05)
    return state


def rendered(farm, c: httpx.Client, scene: dict, **params) -> str:
    """A new job of this scene, waited for until done."""
    r = submit(c, scene, **params)
    assert r.status_code == 201 and r.json()["cached"] is False, r.text
    jid = r.json()["id"]
    assert wait_done(c, jid) == "done"
    return jid


def test_the_same_user_gets_the_done_job_back_at_once(farm, alice, tmp_path):
    scene = tiny_scene(spp=4, name="cached once")
    first = rendered(farm, alice, scene)
    again = submit(alice, scene, priority=90)
    assert again.status_code == 200, again.text
    body = again.json()
    assert body["id"] == first and body["cached"] is True and body["created"] is False and body["state"] == "done"
    assert "location" not in again.headers
    image = alice.get(f"/v1/jobs/{first}/image.exr")
    assert image.status_code == 200 and len(image.content) > 1000
    # The CLI's submit answers with the same job; --no-cache renders again.
    env_args = [sys.executable, "-m", "service.cli", "--url", farm.url, "--token", ALICE]
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    cli = subprocess.run([*env_args, "submit", str(path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0 and cli.stdout.strip() == first, (cli.stdout, cli.stderr)
    fresh = subprocess.run([*env_args, "submit", "--no-cache", str(path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert fresh.returncode == 0 and fresh.stdout.strip() not in ("", first), (fresh.stdout, fresh.stderr)
    wait_done(alice, fresh.stdout.strip())


def test_another_users_identical_scene_is_rendered_for_them(farm, alice, bob):
    scene = tiny_scene(spp=4, name="alice's and bob's")
    first = rendered(farm, alice, scene)
    theirs = submit(bob, scene)
    assert theirs.status_code == 201 and theirs.json()["id"] != first and theirs.json()["cached"] is False
    wait_done(bob, theirs.json()["id"])
    # Bob's own job is now his answer, and alice's stays hers.
    assert submit(bob, scene).json() | {"state": "done"} == {**theirs.json(), "state": "done", "created": False, "cached": True}
    assert submit(alice, scene).json()["id"] == first


def test_no_cache_renders_again(farm, alice):
    scene = tiny_scene(spp=4, name="no cache")
    first = rendered(farm, alice, scene)
    again = submit(alice, scene, no_cache="true")
    assert again.status_code == 201 and again.json()["id"] != first and again.json()["cached"] is False
    wait_done(alice, again.json()["id"])


def test_another_spp_or_another_asset_is_another_render(farm, alice):
    a = alice.post("/v1/assets", content=MESH_A).json()["sha256"]
    b = alice.post("/v1/assets", content=MESH_B).json()["sha256"]
    scene = tiny_scene(spp=4, name="with a mesh")
    scene["shapes"].append({"type": "mesh", "asset": a, "format": "obj", "material": "red"})
    first = rendered(farm, alice, scene)
    assert submit(alice, scene).json()["id"] == first
    more = {**scene, "integrator": {**scene["integrator"], "spp": 5}}
    r = submit(alice, more)
    assert r.status_code == 201 and r.json()["id"] != first
    other_mesh = {**scene, "shapes": scene["shapes"][:-1] + [{**scene["shapes"][-1], "asset": b}]}
    r2 = submit(alice, other_mesh)
    assert r2.status_code == 201 and r2.json()["id"] not in (first, r.json()["id"])
    for jid in (r.json()["id"], r2.json()["id"]):
        wait_done(alice, jid)


def test_a_deleted_job_is_no_longer_an_answer(farm, alice):
    scene = tiny_scene(spp=4, name="deleted")
    first = rendered(farm, alice, scene)
    assert submit(alice, scene).json()["id"] == first
    assert alice.delete(f"/v1/jobs/{first}").status_code == 204
    r = submit(alice, scene)
    assert r.status_code == 201 and r.json()["id"] != first and r.json()["cached"] is False
    wait_done(alice, r.json()["id"])


def test_a_job_that_is_not_done_is_not_an_answer(farm, alice):
    scene = tiny_scene(spp=4, name="cancelled")
    r = submit(alice, scene)
    alice.post(f"/v1/jobs/{r.json()['id']}/cancel")
    state = wait_done(alice, r.json()["id"])
    again = submit(alice, scene)
    assert (again.status_code == 201) == (state != "done"), (state, again.text)


def test_the_key_is_the_scene_and_the_renderer_version():
    scene = validate_scene(tiny_scene(spp=4))
    assert render_key_of(tiny_scene(spp=4)) == render_cache.render_key(scene)
    assert render_key_of(tiny_scene(spp=5)) != render_cache.render_key(scene)
    assert render_key_of(tiny_scene(spp=4, seed=2)) != render_cache.render_key(scene)
    assert render_cache.render_key(scene, version="0.0.0-other") != render_cache.render_key(scene)


def render_key_of(d: dict) -> str:
    return render_cache.render_key(validate_scene(d))


def test_a_refined_job_answers_its_new_spp_not_its_old_one(farm, alice, tmp_path):
    """After `POST /v1/jobs/{id}/refine` (service/refine.py) the job is the cache's answer for the refined scene only."""
    scene = tiny_scene(spp=2, name="refined")
    first = rendered(farm, alice, scene)
    r = alice.post(f"/v1/jobs/{first}/refine", json={"add_spp": 2})
    # (re-opened: running, or already past its few new tiles on a fast farm)
    assert r.status_code == 202 and r.json()["spp"] == 4 and r.json()["refines"] == 1, r.text
    assert r.json()["state"] in ("running", "assembling", "done"), r.text
    during = submit(alice, scene).json()["id"]
    assert during != first  # while it refines: no answer, a job of its own
    assert wait_done(alice, first) == "done" and wait_done(alice, during) == "done"
    old = submit(alice, scene)  # the old scene's answer is that job, never the refined one
    assert old.status_code == 200 and old.json()["cached"] is True and old.json()["id"] == during
    new = submit(alice, tiny_scene(spp=4, name="refined"))
    assert new.status_code == 200 and new.json()["cached"] is True and new.json()["id"] == first
    # Refined again, from the CLI (N: the new spp in all): the stored sums of [0, 4) and samples [4, 8).
    env_args = [sys.executable, "-m", "service.cli", "--url", farm.url, "--token", ALICE]
    cli = subprocess.run([*env_args, "refine", first, "--spp", "8"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0 and cli.stdout.split() == [first, "running:", "samples", "4", "to", "8", "per", "pixel"], cli
    assert wait_done(alice, first) == "done" and alice.get(f"/v1/jobs/{first}").json()["refines"] == 2
    image = tmp_path / "refined.exr"
    image.write_bytes(alice.get(f"/v1/jobs/{first}/image.exr").content)
    assert_same_image(image, render_in_process(tiny_scene(spp=8, name="refined")))
