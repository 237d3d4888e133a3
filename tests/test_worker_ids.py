"""Two workers given one id (a copied config): they merged into one row of the registry, each heartbeat
overwriting the other's host and pid, their counts reset when either stopped and deregistered, and an
operator's drain or disable reached both. Now the second exits at its start, saying why, while a worker
restarted under the id of one that died (a supervisor's restart, kill -9) starts once that one's heartbeat
lapses. Real redis-server, uvicorn and worker processes."""

from __future__ import annotations

import os
import signal
import time

import pytest
from farm_fixtures import TestFarm, start_farm, tiny_scene

from worker.loop import EXIT_ID_IN_USE


@pytest.fixture(scope="module")
def plain_farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("ids"), workers=0, lease=1.0) as farm:
        yield farm


def registered(farm: TestFarm, wid: str) -> dict | None:
    return next((w for w in farm.client.workers() if w["id"] == wid and w["alive"]), None)


def test_a_second_worker_under_a_live_workers_id_exits_saying_so(plain_farm: TestFarm):
    with plain_farm.own_workers() as farm:
        first = farm.add_worker(CLFARM_WORKER_ID="twin")
        farm.wait_workers(1)
        second = farm.add_worker(CLFARM_WORKER_ID="twin")
        assert second.wait(timeout=60) == EXIT_ID_IN_USE, farm.log_tail(farm.log_name(second), 20)
        assert "in use by a live worker" in farm.log_tail(farm.log_name(second), 20)
        assert first.poll() is None
        row = registered(farm, "twin")
        assert row is not None and row["pid"] == first.pid, row
        jid = farm.client.submit(tiny_scene(width=16, height=16, spp=4))["id"]
        assert farm.wait_job(jid, timeout=60)["state"] == "done"


def test_a_worker_restarted_under_the_id_of_one_that_died_starts(plain_farm: TestFarm):
    with plain_farm.own_workers() as farm:
        dead = farm.add_worker(CLFARM_WORKER_ID="phoenix")
        farm.wait_workers(1)
        os.kill(dead.pid, signal.SIGKILL)
        dead.wait()
        again = farm.add_worker(CLFARM_WORKER_ID="phoenix")
        deadline = time.monotonic() + 60
        while (row := registered(farm, "phoenix")) is None or row["pid"] != again.pid:
            assert again.poll() is None, farm.log_tail(farm.log_name(again), 20)
            assert time.monotonic() < deadline, f"the restarted worker did not register: {row}"
            time.sleep(0.05)
        jid = farm.client.submit(tiny_scene(width=16, height=16, spp=4, seed=2))["id"]
        assert farm.wait_job(jid, timeout=60)["state"] == "done"
