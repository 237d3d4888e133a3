"""A Redis that answers but refuses writes for now: out of memory (``maxmemory`` with ``noeviction``) and
MISCONF (its snapshot cannot be saved, ``stop-writes-on-bgsave-error yes``). Both reach a script as a plain
ResponseError ("Error running script ...: -OOM command not allowed ..."), which a worker's claim let out: the
worker died (its job waited for a supervisor's restart). Now the worker waits them out as it does an unreachable
Redis, the API answers 503 naming the cause, and the farm renders again once Redis is well.

Real redis-server, uvicorn, worker processes and kernels; each fault is lifted only once the worker's log shows
that its claim met it, so nothing races the wall clock.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable

import pytest
import redis
from farm_fixtures import TestFarm, assert_same_image, redis_server, render_in_process, start_farm, tiny_scene  # noqa: F401

from service.api.redis_outage import RedisOutage
from service.client import FarmError
from service.protocol.queue import Queue, connect


@pytest.fixture(scope="module")
def plain_farm(tmp_path_factory):
    """Redis and the API, no workers of their own (each test starts one)."""
    with start_farm(tmp_path_factory.mktemp("refusals"), workers=0, lease=2.0) as farm:
        yield farm


def wait_for(condition: Callable[[], bool], what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"{what}: not after {timeout} s"
        time.sleep(0.05)


def out_of_memory(r: redis.Redis) -> Callable[[], None]:
    r.config_set("maxmemory-policy", "noeviction")
    r.config_set("maxmemory", str(max(1, int(r.info("memory")["used_memory"]) // 2)))
    return lambda: r.config_set("maxmemory", "0")


def misconf(r: redis.Redis, scratch) -> Callable[[], None]:
    # The snapshot's directory removed under Redis (it fails even for root); the dump dir put back to lift it.
    old = r.config_get("dir")["dir"]
    scratch.mkdir()
    r.config_set("save", "3600 1")
    r.config_set("dir", str(scratch))
    shutil.rmtree(scratch)
    r.bgsave()
    wait_for(lambda: r.info("persistence")["rdb_last_bgsave_status"] == "err", "the snapshot failing")

    def lift() -> None:
        r.config_set("dir", old)
        r.bgsave()
        wait_for(lambda: r.info("persistence")["rdb_last_bgsave_status"] == "ok", "the snapshot saved")
        r.config_set("save", "")

    return lift


@pytest.mark.parametrize("fault,code,reason", [("oom", "-OOM", "out of memory"), ("misconf", "-MISCONF", "failed to save its snapshot")])
def test_redis_refusing_writes_holds_the_worker_and_the_job_finishes_once_it_is_lifted(plain_farm: TestFarm, tmp_path, fault, code, reason):
    with plain_farm.own_workers() as farm:
        r = redis.Redis.from_url(farm.redis.url, decode_responses=True)
        scene = tiny_scene(width=32, height=16, spp=8, seed=5)
        worker = farm.add_worker()
        log = farm.log_name(worker)
        farm.wait_workers(1)  # idle: it claims again every half lease
        lift = out_of_memory(r) if fault == "oom" else misconf(r, tmp_path / "gone")
        try:
            wait_for(lambda: code in farm.log_tail(log, 40) or worker.poll() is not None, f"the worker's claim meeting {code}")
            assert worker.poll() is None, farm.log_tail(log, 40)
            with pytest.raises(FarmError) as refused:
                farm.client.submit(scene)
            assert refused.value.status == 503 and reason in refused.value.detail, refused.value
        finally:
            lift()
        jid = farm.client.submit(scene)["id"]
        job = farm.wait_job(jid, timeout=60)
        assert job["state"] == "done", job
        assert worker.poll() is None, farm.log_tail(log, 40)
        assert all(t["state"] == "done" and t["attempts"] == 1 for t in job["tiles"]), job["tiles"]
        farm.client.fetch_image(jid, tmp_path / "out.exr")
        assert_same_image(tmp_path / "out.exr", render_in_process(scene))


def test_the_apis_outage_watcher_waits_until_a_full_redis_accepts_writes_again(redis_server):  # noqa: F811
    """The API's watcher pinged: a Redis out of memory answers PING, so each 503 logged "unreachable" and, a
    second later, "reachable again", over and over. Its probe is now a write, which ends the outage only once
    Redis takes writes. The real watcher and Redis; each probe counted, so nothing waits on the clock."""
    import asyncio

    queue = Queue(connect(redis_server.url), lease_seconds=1.0)
    r = redis.Redis.from_url(redis_server.url)
    probes: list[bool] = []

    def probe() -> bool:
        try:
            ok = queue.writable()
        except redis.RedisError:
            ok = False
        probes.append(ok)
        return ok

    async def scenario() -> None:
        outage = RedisOutage(probe, interval=0.01)
        lift = out_of_memory(r)
        try:
            with pytest.raises(redis.RedisError) as refused:
                queue.writable()
            outage.failed(refused.value)
            for _ in range(3000):  # (30 s at most)
                if len(probes) >= 5 or not outage.down:
                    break
                await asyncio.sleep(0.01)
            assert outage.down and not any(probes), probes
        finally:
            lift()
        for _ in range(3000):
            if not outage.down:
                break
            await asyncio.sleep(0.01)
        assert not outage.down and probes[-1], probes

    try:
        asyncio.run(scenario())
    finally:
        queue.r.close()


def test_a_password_redis_refuses_is_named_as_the_farms_password(redis_server):  # noqa: F811
    """Redis started again with another password than the farm's (a real redis-server, a wrong password): the error
    says whose password it is (the API's 503 and log), and it is waited out as an unreachable Redis is."""
    from service.protocol.connection import password_refused, unavailable_for_now

    wrong = connect(redis_server.url.replace(f":{redis_server.password}@", ":not-the-password@"))
    with pytest.raises(redis.AuthenticationError) as e:
        wrong.ping()
    wrong.close()
    why = password_refused(e.value)
    assert why is not None and why.startswith("Redis refuses the farm's password (CLFARM_REDIS_PASSWORD"), why
    assert unavailable_for_now(e.value)
    assert password_refused(redis.ConnectionError("Connection refused")) is None


def test_the_api_answers_503_naming_the_password_while_redis_refuses_it(tmp_path):
    """The farm's Redis given another password under a running API (CONFIG SET requirepass, its connections killed so
    that it must log in again): a submit is 503 naming the farm's password; the password back, the submit goes in."""
    with start_farm(tmp_path / "farm", workers=0) as farm:
        r = redis.Redis.from_url(farm.redis.url)
        r.config_set("requirepass", "another-password")
        try:
            r.execute_command("CLIENT", "KILL", "TYPE", "normal", "SKIPME", "yes")
            with pytest.raises(FarmError) as e:
                farm.client.submit(tiny_scene(width=16, height=16, spp=1))
            assert e.value.status == 503 and "Redis refuses the farm's password (CLFARM_REDIS_PASSWORD" in e.value.detail, e.value
        finally:
            r.config_set("requirepass", farm.redis.password)  # (this connection logged in before the change)
        deadline = time.monotonic() + 30
        while True:
            try:
                farm.client.submit(tiny_scene(width=16, height=16, spp=1))
                break
            except FarmError as again:
                assert again.status == 503 and time.monotonic() < deadline, again
                time.sleep(0.2)
        r.close()
