"""A submit that Redis does not take: the scene was written to the storage folder first (a worker may claim
a tile the moment Redis has the job, and fetches the scene then), and that folder stayed for good. Now a
submit Redis refuses (out of memory, MISCONF) removes it at once; one whose outcome the API cannot learn
(Redis unreachable) leaves it with a marker, and a later API start removes it where Redis has no such job.
Real redis-server and uvicorn, over HTTP; Redis lost at the exact moment of the submit comes from
`redis_proxy.RedisProxy` (a command cut by content), so nothing races the wall clock."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from farm_fixtures import TestFarm, farm_behind_proxy, farm_factory, tiny_scene  # noqa: F401
from redis_proxy import RedisProxy
from test_redis_refusals import misconf, out_of_memory

from service.client import FarmError
from service.protocol.scripts import source
from service.redis_server import PrivateRedis
from service.settings import Settings


def job_folders(data: Path) -> set[str]:
    return {p.name for p in (data / "jobs").iterdir()}


def markers(data: Path) -> set[str]:
    folder = data / "submitting"
    return {p.name for p in folder.iterdir()} if folder.is_dir() else set()


def age(path: Path, seconds: float) -> None:
    then = path.stat().st_mtime - seconds  # by the file's own (the filesystem's) clock
    os.utime(path, (then, then))


@pytest.mark.parametrize("fault", ["oom", "misconf"])
def test_a_submit_redis_refuses_leaves_no_files(farm_factory, tmp_path, fault):
    farm = farm_factory(workers=0)
    kept = farm.client.submit(tiny_scene(seed=1))["id"]
    assert job_folders(farm.data) == {kept} and markers(farm.data) == set()
    r = redis.Redis.from_url(farm.redis.url, decode_responses=True)
    lift = out_of_memory(r) if fault == "oom" else misconf(r, tmp_path / "gone")
    try:
        with pytest.raises(FarmError) as refused:
            farm.client.submit(tiny_scene(seed=2))
        assert refused.value.status == 503, refused.value
    finally:
        lift()
    assert job_folders(farm.data) == {kept} and markers(farm.data) == set()
    new = farm.client.submit(tiny_scene(seed=3))["id"]
    assert job_folders(farm.data) == {kept, new} and markers(farm.data) == set()
    assert (farm.data / "jobs" / new / "scene.json").is_file()


@pytest.fixture
def proxied(tmp_path) -> Iterator[tuple[TestFarm, RedisProxy, PrivateRedis]]:
    """Redis and the API, no workers; the API reaches Redis through a `RedisProxy`."""
    with farm_behind_proxy(tmp_path, Settings()) as farm_proxy_server:
        yield farm_proxy_server


def submit_sha() -> bytes:
    return hashlib.sha1(source("submit").encode()).hexdigest().encode()


def test_redis_lost_at_the_submit_leaves_files_that_the_next_start_removes(proxied):
    farm, proxy, server = proxied
    kept = farm.client.submit(tiny_scene(seed=1))["id"]  # (the submit script is loaded: the next one is an EVALSHA)

    def kill_redis() -> None:
        assert server.proc is not None
        server.proc.kill()
        server.proc.wait()

    proxy.cut(submit_sha(), times=1, on_cut=kill_redis)  # the submit never runs, and Redis cannot be asked after it
    with pytest.raises(FarmError) as refused:
        farm.client.submit(tiny_scene(seed=2))
    assert refused.value.status == 503 and proxy.cuts == 1, refused.value
    (lost,) = job_folders(farm.data) - {kept}
    assert markers(farm.data) == {lost}  # the outcome unknown: the files wait for a start
    assert (farm.data / "jobs" / lost / "scene.json").is_file()
    server.proc = None
    server.start()  # the same AOF and socket: the kept job is still there
    farm.stop_api()
    age(farm.data / "submitting" / lost, 3600)
    (farm.data / "submitting" / kept).touch()  # a submit Redis took whose API died before it dropped its marker
    age(farm.data / "submitting" / kept, 3600)
    fresh = "0123456789ab"  # another API's submit in progress now: not idle, left alone
    (farm.data / "jobs" / fresh).mkdir()
    (farm.data / "jobs" / fresh / "scene.json").write_text("{}")
    (farm.data / "submitting" / fresh).touch()
    farm.start_api()
    assert job_folders(farm.data) == {kept, fresh} and markers(farm.data) == {fresh}
    assert farm.client.job(kept)["state"] == "queued"
    assert "removed the files of 1 submit(s) that Redis never took" in farm.log_tail("api", 200)


def test_a_submit_whose_reply_was_lost_keeps_the_files_of_the_job_redis_has(proxied):
    farm, proxy, _ = proxied
    farm.client.submit(tiny_scene(seed=1))
    before = set(job_folders(farm.data))
    proxy.cut(submit_sha(), times=3, after=True)  # run, the replies lost: redis-py's first try and its two retries
    with pytest.raises(FarmError) as refused:
        farm.client.submit(tiny_scene(seed=2))
    assert refused.value.status == 503 and proxy.cuts == 3, refused.value
    (made,) = job_folders(farm.data) - before
    assert markers(farm.data) == set()  # Redis said it has the job: its files are its own
    assert farm.client.job(made)["state"] == "queued"
    assert (farm.data / "jobs" / made / "scene.json").is_file()
