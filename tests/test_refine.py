"""Refining a finished render (service/refine.py): only samples [spp, spp + N) are rendered, added to the
stored sums, and the image equals a fresh render of spp + N samples. In process (real kernels) and on a
real farm (redis-server, uvicorn, worker processes), with a worker killed by -9 mid-refine."""

from __future__ import annotations

import os
import re
import signal

import numpy as np
import pytest
from farm_fixtures import api_farm, exr_channels, farm_factory, render_in_process, slow_spp, tiny_scene  # noqa: F401
from inprocess_cli import clfarm_in_process
from test_farm_faults import wait_rendering

from service.imaging.assemble import FilmAccumulator
from service.imaging.exr import read_exr
from service.protocol.tile_result import TileResult
from service.scene import tile_grid, validate_scene


def _rgba(path) -> np.ndarray:
    ch = exr_channels(path)
    return np.stack([ch["R"], ch["G"], ch["B"], ch["A"]], axis=-1)


def test_in_process_refine_equals_the_full_render():
    from worker.assets import AssetSource
    from worker.render import SceneRenderer

    scene = validate_scene(tiny_scene(32, 32, 16, spp=8, seed=3))
    renderer = SceneRenderer(scene, AssetSource())
    base = FilmAccumulator(scene.film)
    for tile in tile_grid(scene.film):
        base.add(renderer.render_tile(tile, samples=(0, 4)))
    # Stored and read back as the farm does (a whole-window float32 EXR), then the next samples added.
    stored = TileResult.from_exr_bytes(base.as_result((0, 4)).to_exr_bytes(32, 32))
    refined = FilmAccumulator(scene.film)
    refined.add_base(stored)
    for tile in tile_grid(scene.film):
        part = renderer.render_tile(tile, samples=(4, 8))
        assert part.sample_range == (4, 8) and part.aov_count.max() == 4
        refined.add(part)
    full = render_in_process(tiny_scene(32, 32, 16, spp=8, seed=3))
    got = refined.image()
    assert float(full.rgba[..., :3].mean()) > 0.01
    assert np.abs(got.rgba - full.rgba).max() <= 1e-5
    assert np.abs(got.depth - full.depth).max() <= 1e-5
    assert (got.spp == 8).all()
    four = base.image().rgba
    assert np.abs(four - full.rgba).max() > 1e-3  # the refine changed the image: the comparison means something


def test_refine_on_the_farm_with_a_worker_killed_mid_refine(farm_factory, tmp_path):  # noqa: F811
    add = slow_spp(1.5)  # two 16x16 tiles of ~1.5 s each in the refine: caught mid-render
    scene = tiny_scene(32, 16, 16, spp=4, seed=5)
    farm = farm_factory(workers=1, lease=1.5)
    farm.add_worker()
    farm.wait_workers(2)
    jid = farm.client.submit(scene)["id"]
    assert farm.wait_job(jid)["state"] == "done"
    farm.client.fetch_image(jid, tmp_path / "before.exr")

    job = farm.client.refine(jid, add)
    assert job["state"] == "running" and job["spp"] == 4 + add and job["first_sample"] == 4 and job["refines"] == 1
    # the worker that renders first is the victim (with claims of several tiles, either may hold both tiles)
    tile = wait_rendering(farm, jid)
    victim = tile["worker"]
    process = farm.workers[int(re.search(r"-local(\d+)-", victim).group(1))]
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", job
    assert job["tiles"][tile["index"]]["worker"] != victim
    farm.client.fetch_image(jid, tmp_path / "after.exr")

    reference = render_in_process(tiny_scene(32, 16, 16, spp=4 + add, seed=5))
    got = _rgba(tmp_path / "after.exr")
    assert np.abs(got - reference.rgba).max() <= 1e-5
    assert np.abs(_rgba(tmp_path / "before.exr") - reference.rgba).max() > 1e-3
    _, attrs = read_exr(tmp_path / "after.exr")
    assert attrs["clfarm:spp"] == 4 + add
    assert farm.client.http.get(f"/v1/jobs/{jid}/scene").json()["integrator"]["spp"] == 4 + add


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"add_spp": 0}, "add_spp"),
        ({"add_spp": "x"}, "add_spp"),
        ({"add_spp": "4"}, "add_spp"),  # (a numeric string and a bool were taken as numbers)
        ({"add_spp": True}, "add_spp"),
        ({}, "add_spp"),
        ({"add_spp": 4, "spp": 1}, "spp"),
    ],
)
def test_refine_validation_names_the_field(api_farm, body, field):  # noqa: F811
    jid = api_farm.client.submit(tiny_scene(16, 16, 16, spp=2, name="v"))["id"]
    r = api_farm.client.http.post(f"/v1/jobs/{jid}/refine", json=body)
    assert r.status_code == 422, r.text
    assert any(e.split(":")[0].split(".")[-1] == field for e in r.json()["errors"]), r.json()


def test_refine_past_max_spp_names_add_spp(api_farm):  # noqa: F811
    jid = api_farm.client.submit(tiny_scene(16, 16, 16, spp=2, name="m"))["id"]
    r = api_farm.client.http.post(f"/v1/jobs/{jid}/refine", json={"add_spp": 10**9})
    assert r.status_code == 422 and r.json()["errors"][0].startswith("add_spp: 2 + 1000000000"), r.text


def test_refine_refuses_unfinished_jobs_and_integrators_that_cannot(api_farm):  # noqa: F811
    client = api_farm.client
    queued = client.submit(tiny_scene(16, 16, 16, spp=2, name="q"))["id"]
    r = client.http.post(f"/v1/jobs/{queued}/refine", json={"add_spp": 4})
    assert r.status_code == 409 and "only a done job can be refined" in r.json()["detail"]

    photon = tiny_scene(16, 16, 16, spp=2, name="p")
    photon["integrator"] = {"type": "photon", "spp": 2, "photons": 1000}
    pid = client.submit(photon)["id"]
    r = client.http.post(f"/v1/jobs/{pid}/refine", json={"add_spp": 4})
    assert r.status_code == 409 and "photon mapping cannot be refined" in r.json()["detail"]

    adaptive = tiny_scene(16, 16, 16, spp=32, name="a")
    adaptive["integrator"].update(noise_threshold=0.05, min_spp=4)
    aid = client.submit(adaptive)["id"]
    r = client.http.post(f"/v1/jobs/{aid}/refine", json={"add_spp": 4})
    assert r.status_code == 409 and "noise_threshold" in r.json()["errors"][0]

    assert client.http.post("/v1/jobs/nosuchjob0/refine", json={"add_spp": 4}).status_code == 404
    refused = clfarm(api_farm, "refine", queued, "--spp", "+4")
    assert refused.exit_code == 2 and "only a done job can be refined" in refused.stdout + refused.stderr
    bad = clfarm(api_farm, "refine", queued, "--spp", "more")
    assert bad.exit_code == 2 and "--spp: must be +N" in bad.stdout + bad.stderr


@pytest.mark.parametrize(
    "spp, message",
    [
        ("2", "--spp 2: job {} has 2 samples per pixel already; refine to more, or add some with +N"),
        ("1", "--spp 1: job {} has 2 samples per pixel already; refine to more, or add some with +N"),
        ("+0", "--spp +0: add at least 1 sample per pixel"),
    ],
)
def test_refine_to_no_more_samples_is_exit_2_naming_the_option(api_farm, spp, message):  # noqa: F811
    """`clfarm refine J --spp 8` of a job at 12 spp (or +0) sent add_spp <= 0, and the farm's 422
    named `body.add_spp`, which the user never typed."""
    jid = api_farm.client.submit(tiny_scene(16, 16, 16, spp=2, name="r"))["id"]
    r = clfarm(api_farm, "refine", jid, "--spp", spp)
    assert r.exit_code == 2 and message.format(jid) in " ".join((r.stdout + r.stderr).split()), r.stdout + r.stderr
    assert api_farm.client.job(jid, tiles=False)["spp"] == 2


def clfarm(farm, *args: str):
    """The CLI against the farm, in this process (tests/inprocess_cli.py)."""
    auth = ["--token", farm.settings.token] if farm.settings.token else []
    return clfarm_in_process("--url", farm.url, *auth, *args)
