"""A slow Redis: every reply reaches the farm's processes 0.3 leases after Redis sent it (a `RedisProxy` delay line
in front of a real redis-server; the API and two workers all reach Redis through it). A worker's lease thread made
its round (heartbeat, the operator's mark, the renewal of the tile rendering, those of the tiles it held besides)
as four or five round trips one after the other: under 0.3 leases a reply, its renewals came more than a lease
apart, the other worker took its tiles over and each takeover was charged as an attempt of a healthy worker. Now
the round is one round trip, and the rounds are spaced from their starts: the job ends done, each tile rendered once
(attempts 1, no takeover), its image the in-process one."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import redis
from farm_fixtures import (  # noqa: F401
    TestFarm,
    assert_same_image,
    farm_behind_proxy,
    redis_server,
    render_in_process,
    slow_spp,
    tiny_scene,
)
from redis_proxy import RedisProxy
from test_queue_enqueue import queue  # noqa: F401  (the fixture: a Queue on a real redis-server)

from service.redis_server import PrivateRedis
from service.settings import Settings

LEASE = 2.0


@pytest.fixture
def slow_redis_farm(tmp_path) -> Iterator[tuple[TestFarm, RedisProxy, PrivateRedis]]:
    with farm_behind_proxy(tmp_path, Settings(lease_seconds=LEASE)) as farm_proxy_server:
        yield farm_proxy_server


def test_a_job_under_a_steady_delay_of_a_third_of_the_lease_ends_done_with_nothing_taken_over(slow_redis_farm, tmp_path):
    farm, proxy, server = slow_redis_farm
    farm.add_worker()
    farm.add_worker()
    farm.wait_workers(2)
    # Tiles of about 1.5 leases each (so each is renewed several times while it renders), more tiles than workers.
    scene = tiny_scene(width=48, height=32, spp=slow_spp(1.5 * LEASE), seed=4)
    proxy.delay(0.3 * LEASE)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=240)
    proxy.delay(0)
    assert job["state"] == "done", (job, farm.log_tail("worker0"), farm.log_tail("worker1"))
    tiles = farm.client.job(jid, tiles=True)["tiles"]
    assert len(tiles) == 6 and all(t["attempts"] == 1 for t in tiles), (tiles, farm.client.job(jid)["log"])
    direct = redis.Redis(unix_socket_path=str(server.socket), password=server.password, decode_responses=True)
    assert int(direct.hget("clfarm:stats", "takeovers:tile") or 0) == 0
    direct.close()
    out = tmp_path / "slow.exr"
    farm.client.fetch_image(jid, out)
    assert_same_image(out, render_in_process(scene))
    assert all(w.poll() is None for w in farm.workers)


def test_the_lease_round_heartbeats_reads_the_mark_and_renews_in_one_pipeline_also_after_a_script_flush(queue):
    """`Queue.lease_round` answers as the separate calls do (the heartbeat registered, the mark, each renewal's status),
    and a Redis that lost its scripts (SCRIPT FLUSH, as after a restart) gets them loaded and the round made again."""
    queue.submit("j", priority=50, tiles=3, fields={"name": "t", "scene_sha256": "x", "width": 48, "height": 16, "spp": 1, "tile_size": 16})
    queue.heartbeat("w1", {"host": "test"})
    tasks = [queue.claim("w1")[0] for _ in range(3)]
    assert all(t is not None for t in tasks)
    current, *held = tasks
    assert queue.lease_round("w1", {"host": "h"}, current, "2/8", held) == (None, "ok", ["ok", "ok"])
    queue.control_worker("w1", "disable")
    queue.r.script_flush()
    assert queue.lease_round("w1", {"host": "h"}, None, "", held) == ("disabled", None, ["ok", "ok"])
    assert queue.r.hget("clfarm:job:j:tiles", f"p:{current.tile}") == "2/8"
    assert queue.registration("w1")[0] == "h"
