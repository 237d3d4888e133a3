"""Ended jobs are removed after ``job_retention_days`` (service/api/job_retention.py): records and folder, as by
``DELETE /v1/jobs/{id}``; jobs not ended stay whatever their age, and the farm goes on rendering right.

A real farm (API, Redis, a worker) with a retention of three seconds; and the deletion's guard in Redis (a job
not ended, or ended after the cutoff, is kept) against the same scripts.
"""

from __future__ import annotations

import time

import pytest
from farm_fixtures import assert_same_image, farm_factory, render_in_process, tiny_scene  # noqa: F401

from service.client import FarmError
from service.protocol.queue import Queue, connect


def wait_gone(farm, job_id: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            farm.client.job(job_id, tiles=False)
        except FarmError as e:
            assert e.status == 404, e
            return
        assert time.monotonic() < deadline, f"job {job_id} still there after {timeout} s"
        time.sleep(0.1)


def test_jobs_ended_longer_ago_than_the_retention_are_removed_and_others_stay(farm_factory, tmp_path):
    farm = farm_factory(workers=1, job_retention_days=3 / 86400)
    scene = tiny_scene(width=32, height=16, spp=4)
    waiting = farm.client.submit(tiny_scene(width=16, height=16, spp=4, seed=9), require_tags="nowhere")["id"]  # never claimed
    done = farm.client.submit(scene)["id"]
    cancelled = farm.client.submit(tiny_scene(width=16, height=16, spp=4, seed=8), require_tags="nowhere")["id"]
    farm.client.cancel(cancelled)
    assert farm.wait_job(done)["state"] == "done"
    for job_id in (done, cancelled):
        wait_gone(farm, job_id)
        assert not (farm.data / "jobs" / job_id).exists(), "its folder went with its records"
    assert " jobs that ended more than job_retention_days=3.47222e-05 ago: " in farm.log_tail("api", 200)
    assert farm.client.job(waiting, tiles=False)["state"] == "queued", "a job that has not ended stays, however old"
    assert (farm.data / "jobs" / waiting / "scene.json").is_file()
    # The same scene again is rendered again (the removed job is no render-cache answer), to the same image.
    again = farm.client.submit(scene)
    assert again["id"] != done and farm.wait_job(again["id"])["state"] == "done"
    farm.client.fetch_image(again["id"], tmp_path / "again.exr")
    assert_same_image(tmp_path / "again.exr", render_in_process(scene))


def test_the_deletion_of_the_sweep_keeps_a_job_not_ended_or_ended_after_the_cutoff(farm_factory):
    farm = farm_factory(workers=1)  # (no retention: only the guard is under test)
    queue = Queue.from_settings(farm.settings, connect(farm.redis_url))
    done = farm.client.submit(tiny_scene(width=16, height=16, spp=4))["id"]
    waiting = farm.client.submit(tiny_scene(width=16, height=16, spp=4, seed=3), require_tags="nowhere")["id"]
    assert farm.wait_job(done)["state"] == "done"
    ((jid, ended),) = [(j, at) for j, at in queue.ended_jobs("done", 0, 10) if j == done]
    assert ended > 0
    assert queue.delete(done, ended_before_ms=ended) == "kept", "ended at the cutoff, not before"
    assert queue.delete(waiting, ended_before_ms=queue.now_ms() + 10**9) == "kept", "queued: not ended"
    assert farm.client.job(done, tiles=False)["state"] == "done" and farm.client.job(waiting, tiles=False)["state"] == "queued"
    assert queue.delete(done, ended_before_ms=ended + 1) == "ok"
    with pytest.raises(FarmError):
        farm.client.job(done, tiles=False)


def test_a_negative_retention_is_refused_naming_its_setting(monkeypatch):
    from service.settings import Settings

    monkeypatch.setenv("CLFARM_JOB_RETENTION_DAYS", "-1")
    with pytest.raises(ValueError, match="job_retention_days"):
        Settings()
