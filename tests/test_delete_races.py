"""A job deleted while a write into its folder is on its way: a worker's photon upload checked (the job there)
and not yet stored, a done job's preview not yet written (a tile upload between its scene look-up and its
write, a sequence's frame assembled while it renders are the same case, with no Redis call in that window to
order them by: their writes meet the folder gone as these do).
The delete removed the folder, and the late write made it again: the folder stayed for good, of a job no
record names. Now the delete renames the folder away before it removes it and nothing but a submit makes a
job's folder, so the late write fails (the upload answers 410) and nothing is left.

Real redis-server, uvicorn and worker processes; each race is played in one order, without a clock: the
API reaches Redis through a `RedisProxy`, which runs the DELETE (over HTTP) between the moment Redis answers
the API's read (or its finish) and the moment the API gets that answer."""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Callable, Iterator

import httpx
import pytest
import redis
from farm_fixtures import TestFarm, tiny_scene
from redis_proxy import RedisProxy
from test_farm_photon import photon_scene

from service.protocol.scripts import SCRIPT_NAMES, source
from service.redis_server import PrivateRedis
from service.settings import Settings


@pytest.fixture
def proxied(tmp_path) -> Iterator[tuple[TestFarm, RedisProxy]]:
    """Redis and the API, no workers yet; every process of the farm reaches Redis through a `RedisProxy`."""
    server = PrivateRedis(tmp_path / "redis").start()
    proxy = RedisProxy(server.socket, tmp_path / "proxy.sock")
    farm = TestFarm(Settings(lease_seconds=2.0), workers=0, data_dir=tmp_path / "farm", redis_url=f"unix://:{server.password}@{proxy.path}")
    try:
        farm.start()
        # Every script loaded: each call is an EVALSHA that runs (a first call's NOSCRIPT, then its EVAL with the
        # source, would meet the patterns below before the command they stand for).
        direct = redis.Redis(unix_socket_path=str(server.socket), password=server.password)
        for name in SCRIPT_NAMES:
            direct.script_load(source(name))
        direct.close()
        yield farm, proxy
    finally:
        farm.stop()
        proxy.close()
        server.stop()


def wait_for(condition: Callable[[], object], what: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"{what}: not after {timeout} s"
        time.sleep(0.05)


class Deleter:
    """The hook: DELETE the job over HTTP (its answer kept), once."""

    def __init__(self, farm: TestFarm):
        self.farm, self.job_id, self.status, self.done = farm, "", 0, threading.Event()

    def __call__(self) -> None:
        with httpx.Client(base_url=self.farm.url, headers=self.farm.auth_headers(), timeout=60) as http:
            self.status = http.delete(f"/v1/jobs/{self.job_id}").status_code
        self.done.set()


def test_a_job_deleted_while_a_worker_uploads_its_tile_leaves_no_folder(proxied):
    farm, proxy = proxied
    deleter = Deleter(farm)
    deleter.job_id = jid = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=3))["id"]
    folder = farm.data / "jobs" / jid
    assert folder.is_dir()
    proxy.hold(b"first_sample\r\n$3\r\nspp\r\n", 1, deleter)  # the upload's check (fence, sample range) has read the job
    worker = farm.add_worker()
    wait_for(deleter.done.is_set, "the upload's check meeting the delete")
    assert deleter.status == 204
    log = farm.log_name(worker)
    wait_for(lambda: f"job {jid} tile 0: result dropped" in farm.log_tail(log, 50), "the worker dropping its refused upload")
    assert "410" in farm.log_tail(log, 50) and "was deleted" in farm.log_tail(log, 50)
    assert not folder.exists(), sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))
    assert not any((farm.data / "tmp").iterdir())  # the renamed folder is gone too


def test_a_job_deleted_once_done_before_its_preview_is_written_leaves_no_folder(proxied):
    farm, proxy = proxied
    deleter = Deleter(farm)
    proxy.hold(hashlib.sha1(source("finish").encode()).hexdigest().encode(), 1, deleter)  # done: deletable
    deleter.job_id = jid = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=4))["id"]
    folder = farm.data / "jobs" / jid
    farm.add_worker()
    wait_for(deleter.done.is_set, "the job's finish meeting the delete")
    assert deleter.status == 204
    wait_for(
        lambda: (folder / "preview.png").exists() or "was deleted while it was assembled" in farm.log_tail("api", 200),
        "the assembly's end",
    )
    assert not folder.exists(), sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_a_job_deleted_while_a_worker_uploads_its_photons_leaves_no_folder(proxied):
    """The photon upload's fence check reads Redis after the scene (the tile upload's reads the scene after it:
    there a delete in between answers 410 before any write). The delete comes between the check and the write."""
    farm, proxy = proxied
    deleter = Deleter(farm)
    deleter.job_id = jid = farm.client.submit(photon_scene())["id"]
    folder = farm.data / "jobs" / jid
    proxy.hold(f"{jid}:photons\r\n$3\r\ns:".encode(), 1, deleter)  # the first photon upload's fence check has read the job
    worker = farm.add_worker()
    wait_for(deleter.done.is_set, "the photon upload's check meeting the delete")
    assert deleter.status == 204
    log = farm.log_name(worker)
    wait_for(lambda: f"job {jid} photon task 0: result dropped" in farm.log_tail(log, 50), "the worker dropping its refused upload")
    assert not folder.exists(), sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))
    assert f"HTTP 410: job {jid} was deleted" in farm.log_tail(log, 50), farm.log_tail(log, 50)  # (its write met the folder gone)
