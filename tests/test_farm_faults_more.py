"""More faults at chosen moments of a job's life (round 5): Redis lost while the API assembles the
final frame, and the like. Real redis-server, real uvicorn, real worker processes, real kernels;
a fault at one exact moment comes from `redis_proxy.RedisProxy` (real sockets, commands cut by
content), so nothing races the wall clock."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator

import httpx
import pytest
from farm_fixtures import TestFarm, assert_same_image, render_in_process, slow_spp, start_farm, tiny_scene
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


@pytest.fixture(scope="module")
def plain_farm(tmp_path_factory) -> Iterator[TestFarm]:
    """A farm (1 s lease) with no workers of its own, shared by the module's tests that start theirs."""
    with start_farm(tmp_path_factory.mktemp("plain"), workers=0, lease=1.0) as farm:
        yield farm


@pytest.fixture
def plain(plain_farm) -> Iterator[TestFarm]:
    """`plain_farm` for one test: the workers it adds are stopped, its jobs cancelled, after it."""
    with plain_farm.own_workers() as farm:
        yield farm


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
    before = proxy.cuts
    proxy.cut(script_sha("finish"), times=3)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=60)
    assert proxy.cuts - before == 3, "the fault did not happen: the test proves nothing"
    assert job["state"] == "done", job
    assert all(t["state"] == "done" and t["attempts"] == 1 for t in job["tiles"]), job["tiles"]
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))


def test_an_assembly_that_keeps_failing_on_a_redis_error_fails_the_job_naming_it(proxied):
    """The other side of the test above: a Redis error on every try, with Redis answering in between
    (the recovery loop hands the job on only then), is no outage; after TRANSIENT_TRIES tries the job
    fails with the error rather than stay assembling for ever."""
    from service.api.assembly import TRANSIENT_TRIES

    farm, proxy = proxied
    before = proxy.cuts
    proxy.cut(script_sha("finish"), times=3 * TRANSIENT_TRIES + 3)  # more than the tries need
    try:
        jid = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=16))["id"]
        job = farm.wait_job(jid, timeout=60)
    finally:
        proxy.cut(b"", 0)
    assert proxy.cuts - before == 3 * TRANSIENT_TRIES  # each try: redis-py's first and its two retries
    assert job["state"] == "failed", job
    assert f"assembling the frame failed {TRANSIENT_TRIES} times on a Redis error" in job["error"], job["error"]


@pytest.mark.parametrize("script", ["complete_batch", "finish"])
def test_kill_9_of_the_api_mid_upload_or_mid_assembly_loses_nothing(proxied, tmp_path, script):
    """The API killed at the exact moment it sends a tile batch's completion (the tiles stored, not yet
    done) or the job's finish (the frame written, the job not yet done); started again, the job ends
    done with every tile once and the right image."""
    farm, proxy = proxied
    scene = tiny_scene(width=32, height=16, spp=8, seed=14)
    api = farm.api
    assert api is not None
    before = proxy.cuts
    proxy.cut(script_sha(script), times=1, on_cut=lambda: os.kill(api.pid, signal.SIGKILL))
    jid = farm.client.submit(scene)["id"]
    api.wait(timeout=60)
    assert proxy.cuts > before and api.returncode == -signal.SIGKILL
    farm.start_api()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    assert all(t["state"] == "done" and t["attempts"] == 1 for t in job["tiles"]), job["tiles"]
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))


def _limit_file_size(pid: int, soft: str) -> None:
    """RLIMIT_FSIZE of a running process (its soft limit only, so it can be lifted again): past it
    a write fails with EFBIG, as one fails with ENOSPC on a full disk (Python ignores SIGXFSZ)."""
    subprocess.run(["prlimit", f"--pid={pid}", f"--fsize={soft}:unlimited"], check=True)


@pytest.mark.skipif(shutil.which("prlimit") is None, reason="needs util-linux's prlimit")
def test_storage_that_cannot_be_written_is_a_clear_507_and_the_job_finishes_once_it_can(plain, tmp_path):
    """A full disk under the API answered every upload with a bare 500 Internal Server Error (the worker
    retried without saying why, the client saw nothing to fix). Now it is 507 naming the system's
    error; the worker keeps its tiles and retries, and the job ends done once the disk has room."""
    farm = plain
    worker = farm.add_worker()
    farm.wait_workers(1)
    scene = tiny_scene(width=32, height=16, spp=8, seed=12)
    jid = farm.client.submit(scene)["id"]  # (the scene is stored before the disk fills)
    _limit_file_size(farm.api.pid, "1024")
    try:
        r = httpx.post(f"{farm.url}/v1/assets", content=os.urandom(4096), headers={"content-type": "application/octet-stream"})
        assert r.status_code == 507, r.text
        assert "the farm's storage is full: File too large" in r.json()["detail"], r.json()
        worker_log = farm.logs / f"{farm.log_name(worker)}.log"
        deadline = time.monotonic() + 60
        while "HTTP 507: the farm's storage is full" not in worker_log.read_text():
            assert time.monotonic() < deadline, farm.log_tail(farm.log_name(worker))
            time.sleep(0.05)
        assert farm.client.job(jid)["state"] == "running"
    finally:
        _limit_file_size(farm.api.pid, "unlimited")
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))
    assert "Internal Server Error" not in worker_log.read_text()


def test_a_worker_stopped_past_its_lease_then_continued_has_its_late_result_refused(plain, tmp_path):
    """SIGSTOP of a worker mid-tile, past its lease: the tile is taken over; after SIGCONT the stopped
    worker's late result must not count (its fence is stale), the tile is done once, by the other
    worker, and the image is right."""
    farm = plain
    victim = farm.add_worker(CLFARM_WORKER_ID="victim")
    farm.add_worker(CLFARM_WORKER_ID="other")
    farm.wait_workers(2)
    scene = tiny_scene(width=32, height=16, tile=16, spp=slow_spp(1.0), seed=13)
    jid = farm.client.submit(scene)["id"]
    tile = wait_rendering(farm, jid, "victim")["index"]
    os.kill(victim.pid, signal.SIGSTOP)
    try:
        taken = _poll(lambda: farm.client.job(jid)["tiles"][tile], lambda t: t["worker"] == "other", 60)
        assert taken["attempts"] == 2, taken
    finally:
        os.kill(victim.pid, signal.SIGCONT)
    victim_log = farm.logs / f"{farm.log_name(victim)}.log"
    _poll(victim_log.read_text, lambda text: "lost the lease on" in text or "result dropped" in text, 60)
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    t = job["tiles"][tile]
    assert t["worker"] == "other" and t["attempts"] == 2, t
    assert victim.poll() is None, "the continued worker died"
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))


def _poll(read, ok, timeout: float):
    """``read()`` until ``ok`` of it (the last value), or AssertionError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = read()
        if ok(value):
            return value
        assert time.monotonic() < deadline, value
        time.sleep(0.05)


def wait_rendering(farm: TestFarm, job_id: str, worker: str) -> dict:
    """Until a tile of the job is mid-render (a pass done) on ``worker``."""
    tiles = _poll(
        lambda: farm.client.job(job_id)["tiles"],
        lambda ts: any(t["state"] == "rendering" and (t["progress"] or 0) > 0 and t["worker"] == worker for t in ts),
        60,
    )
    return next(t for t in tiles if t["state"] == "rendering" and (t["progress"] or 0) > 0 and t["worker"] == worker)


@pytest.mark.skipif(shutil.which("prlimit") is None, reason="needs util-linux's prlimit")
def test_a_frame_that_cannot_be_written_fails_naming_why_and_retry_assembles_it(plain, tmp_path):
    """The disk filling before the final frame: the job failed with "cannot write <path>: " (OpenImageIO's
    reason was read after close() had cleared it), and `retry` of that job, every tile done, left it
    queued for ever (nothing to enqueue, nothing to complete). Now the failure names the reason and the
    free space, and retry assembles the frame from the stored tiles."""
    farm = plain
    farm.add_worker()
    farm.wait_workers(1)
    scene = tiny_scene(width=64, height=64, tile=8, spp=2, seed=15)
    jid = farm.client.submit(scene)["id"]
    _limit_file_size(farm.api.pid, "20000")  # tiles (~4 KB) fit, the frame (~60 KB) does not
    try:
        job = farm.wait_job(jid, timeout=60)
    finally:
        _limit_file_size(farm.api.pid, "unlimited")
    assert job["state"] == "failed" and job["counts"]["done"] == 64, job
    assert "Failed OpenEXR write" in job["error"] and "bytes free on its disk" in job["error"], job["error"]
    assert str(farm.data) not in job["error"]  # (the server's paths stay out of what clients read)
    assert farm.client.retry(jid)["state"] in ("assembling", "done")
    job = farm.wait_job(jid, timeout=30)
    assert job["state"] == "done", job
    assert all(t["attempts"] == 1 for t in job["tiles"]), "a tile was rendered again"
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))
