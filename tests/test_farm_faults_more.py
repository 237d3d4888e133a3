"""More faults at chosen moments of a job's life (round 5): Redis lost while the API assembles the
final frame, and the like. Real redis-server, real uvicorn, real worker processes, real kernels;
a fault at one exact moment comes from `redis_proxy.RedisProxy` (real sockets, commands cut by
content), so nothing races the wall clock."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator

import pytest
from farm_fixtures import TestFarm, assert_same_image, render_in_process, tiny_scene
from redis_proxy import RedisProxy

from service.protocol.scripts import source
from service.redis_server import PrivateRedis
from service.settings import Settings


@pytest.fixture(scope="module")
def proxied(tmp_path_factory) -> Iterator[tuple[TestFarm, RedisProxy]]:
    """A farm (1 s lease, one worker) whose processes reach their Redis through a `RedisProxy`."""
    root = tmp_path_factory.mktemp("proxied")
    redis = PrivateRedis(root / "redis").start()
    proxy = RedisProxy(redis.socket, root / "proxy.sock")
    farm = TestFarm(Settings(lease_seconds=1.0), workers=1, data_dir=root / "farm", redis_url=f"unix://:{redis.password}@{proxy.path}")
    try:
        farm.start()
        farm.wait_workers(1)
        yield farm, proxy
    finally:
        farm.stop()
        proxy.close()
        redis.stop()


def script_sha(name: str) -> bytes:
    return hashlib.sha1(source(name).encode()).hexdigest().encode()


def test_redis_lost_while_the_final_frame_is_assembled_does_not_fail_the_job(proxied, tmp_path):
    """The assembler failed the job for good on any exception: Redis dropping the connection under
    `finish_assembly` (a kill -9, a restart, a failover, a timeout under load) turned a finished
    render into "failed: assembling the frame failed: Connection closed by server", since the abort
    that follows reached Redis again. Now the job stays assembling and recovery assembles it again."""
    farm, proxy = proxied
    scene = tiny_scene(width=32, height=16, spp=8, seed=11)
    # every try of finish_assembly (redis-py's first and its two retries) meets a dropped connection
    proxy.cut(script_sha("finish"), times=3)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=60)
    assert proxy.cuts == 3, "the fault did not happen: the test proves nothing"
    assert job["state"] == "done", job
    assert all(t["state"] == "done" and t["attempts"] == 1 for t in job["tiles"]), job["tiles"]
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))
