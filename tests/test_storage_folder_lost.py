"""The API's storage folders (jobs/, assets/, tmp/) moved away under a running farm while it is idle (an operator's
mistake, a volume remounted empty). The farm goes on: a new job's folder is made again and it renders to the right
image. A job done before has lost its image with the folder: its download says so (before: "job J is done; the image
exists once it is done", of a job that was done). Real redis-server, API and worker processes."""

from __future__ import annotations

import shutil

import pytest
from farm_fixtures import assert_same_image, farm_factory, render_in_process, tiny_scene  # noqa: F401

from service.client import FarmError


def test_storage_folders_moved_away_while_idle_new_jobs_render_and_an_old_image_is_said_missing(farm_factory, tmp_path):
    farm = farm_factory(workers=1, lease=2.0)
    old = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=1))["id"]
    assert farm.wait_job(old)["state"] == "done"
    for sub in ("jobs", "assets", "tmp"):
        shutil.move(farm.data / sub, tmp_path / f"moved-{sub}")
    scene = tiny_scene(width=32, height=16, spp=4, seed=2)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", (job, farm.log_tail("worker0"))
    farm.client.fetch_image(jid, tmp_path / "new.exr")
    assert_same_image(tmp_path / "new.exr", render_in_process(scene))
    with pytest.raises(FarmError) as e:
        farm.client.fetch_image(old, tmp_path / "old.exr")
    assert e.value.status == 409 and "is done, but its image is not in the farm's storage" in str(e.value), str(e.value)
    assert farm.workers[0].poll() is None
