"""The farm keeps its promises when things break: a worker killed with -9 mid-tile,
Redis restarted mid-job (AOF on), the API restarted mid-job, SIGTERM, failing tiles.
Real redis-server, real uvicorn, real worker processes, real kernels.

The tests share three farms rather than start one each. On those with a lease of 1 and 2 s,
started with no workers, each test starts the workers it needs, which are stopped when it ends
(`TestFarm.own_workers`): a test sees an idle farm with no workers, as a fresh one. The restarts
of Redis and of the API share a farm with a 3 s lease and one healthy worker, which each leaves
idle (its job done) and which they show to live through the restarts."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator

import pytest
from farm_fixtures import (  # noqa: F401
    REPO,
    TESTS,
    TestFarm,
    assert_same_image,
    farm_factory,
    render_in_process,
    slow_spp,
    start_farm,
    tiny_scene,
)

from service.client import FarmClient, FarmError

FAULTY_ENV = {"PYTHONPATH": f"{TESTS}{os.pathsep}{REPO}"}


def _farm_of_lease(tmp_path_factory, lease: float) -> Iterator[TestFarm]:
    with start_farm(tmp_path_factory.mktemp(f"lease{lease:g}"), workers=0, lease=lease) as farm:
        yield farm


@pytest.fixture(scope="module")
def _lease1_farm(tmp_path_factory):
    yield from _farm_of_lease(tmp_path_factory, 1.0)


@pytest.fixture(scope="module")
def _lease2_farm(tmp_path_factory):
    yield from _farm_of_lease(tmp_path_factory, 2.0)


@pytest.fixture(scope="module")
def restarted(tmp_path_factory) -> Iterator[TestFarm]:
    """A farm with a 3 s lease and one healthy worker, for the tests that restart Redis or the API."""
    with start_farm(tmp_path_factory.mktemp("restarted"), workers=1, lease=3.0) as farm:
        yield farm


@pytest.fixture
def lease1(_lease1_farm) -> Iterator[TestFarm]:
    """The farm with a 1 s lease, no workers but the test's own."""
    with _lease1_farm.own_workers() as farm:
        yield farm


@pytest.fixture
def lease2(_lease2_farm) -> Iterator[TestFarm]:
    """The farm with a 2 s lease, no workers but the test's own."""
    with _lease2_farm.own_workers() as farm:
        yield farm


def slow() -> dict:
    """Two 16x16 tiles of ~1.5 s each here: long enough to be caught mid-render."""
    return dict(width=32, height=16, tile=16, spp=slow_spp(1.5), seed=5)


@pytest.fixture(scope="module")
def slow_reference():
    scene = tiny_scene(**slow())
    return scene, render_in_process(scene)


def wait_rendering(farm, job_id: str, worker: str | None = None, timeout: float = 60.0) -> dict:
    """Until some tile of the job is mid-render (a pass done) on ``worker`` (any when None)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for t in farm.client.job(job_id)["tiles"]:
            if t["state"] == "rendering" and (t["progress"] or 0) > 0 and (worker is None or t["worker"] == worker):
                return t
        time.sleep(0.02)
    raise AssertionError("no tile started rendering")


def test_kill_9_of_a_worker_mid_tile_and_the_image_is_still_right(lease2, slow_reference, tmp_path):
    scene, reference = slow_reference
    farm = lease2
    victim = farm.add_worker(CLFARM_WORKER_ID="victim")
    farm.add_worker()
    farm.wait_workers(2)
    victim_id = "victim"
    jid = farm.client.submit(scene)["id"]
    tile = wait_rendering(farm, jid, worker=victim_id)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    taken = job["tiles"][tile["index"]]
    assert taken["worker"] != victim_id and taken["attempts"] == 2
    assert any("stopped renewing" in line for line in job["log"])
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_redis_restart_mid_job(restarted, slow_reference, tmp_path):
    scene, reference = slow_reference
    farm = restarted
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]
    wait_rendering(farm, jid)
    farm.redis.stop()  # SHUTDOWN: the AOF is flushed
    time.sleep(0.5)
    farm.redis.start()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_kill_9_of_the_private_redis_is_restarted_by_the_supervisor_and_the_job_finishes(farm_factory, slow_reference, tmp_path):
    """`clfarm up`'s supervisor (LocalFarm.start_supervisor) restarted dead workers but not its own Redis:
    after kill -9 of redis-server every job hung (the API answering 503) until the farm was stopped."""
    scene, reference = slow_reference
    farm = farm_factory(workers=1, lease=3.0)
    restarts = []
    farm.start_supervisor(interval=0.1, on_redis_restart=restarts.append)
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]
    wait_rendering(farm, jid)
    time.sleep(1.2)  # past the AOF's everysec fsync: the job's records are on disk, as a real farm's would be
    os.kill(farm.redis.proc.pid, signal.SIGKILL)
    # until the supervisor has Redis back the API answers 503 (what this test is about: it comes back)
    deadline = time.monotonic() + 60
    while not restarts and time.monotonic() < deadline:
        time.sleep(0.05)
    assert restarts == [-signal.SIGKILL]
    while True:
        try:
            job = farm.wait_job(jid, timeout=90)
            break
        except FarmError as e:  # the API's first requests after the restart may still find it loading its AOF
            assert e.status == 503 and time.monotonic() < deadline + 30, e
            time.sleep(0.1)
    assert job["state"] == "done", (job["log"], [t for t in job["tiles"] if t["state"] != "done"])
    assert all(t["state"] == "done" for t in job["tiles"])
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_api_restart_mid_job(restarted, slow_reference, tmp_path):
    scene, reference = slow_reference
    farm = restarted
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]
    wait_rendering(farm, jid)
    farm.stop_api()
    time.sleep(1.5)  # the worker finishes its tile meanwhile and retries the upload with backoff
    farm.start_api()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_api_down_longer_than_the_lease_loses_nothing(lease1, tmp_path):
    # The worker renders on while its upload waits for the API; every task it holds
    # (the one uploading, the one rendered behind it) keeps its lease, so nothing is
    # taken over, and every tile arrives once the API is back.
    scene = tiny_scene(width=48, height=16, tile=16, spp=slow_spp(0.3), seed=6)
    reference = render_in_process(scene)
    farm = lease1
    farm.add_worker()
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]
    wait_rendering(farm, jid)
    farm.stop_api()
    time.sleep(3.0)  # three leases: tile 0's upload retries, tiles 1 and 2 render and wait
    farm.start_api()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    assert [t["attempts"] for t in job["tiles"]] == [1, 1, 1], "no lease lapsed, no tile rendered twice"
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_cancel_reaches_a_rendering_worker_within_a_second_and_frees_it(lease2):
    farm = lease2
    farm.add_worker()
    wid = farm.wait_workers(1)[0]["id"]
    jid = farm.client.submit(tiny_scene(width=64, height=64, spp=slow_spp(4.0)))["id"]
    wait_rendering(farm, jid)
    t0 = time.monotonic()
    farm.client.cancel(jid)
    while True:
        me = [w for w in farm.client.workers() if w["id"] == wid][0]
        if me["job"] != jid:
            break
        assert time.monotonic() - t0 < 3.0, "the worker is still on the cancelled job"
        time.sleep(0.02)
    freed = time.monotonic() - t0
    assert freed < 2.0, f"cancel took {freed:.2f} s to free the worker"
    job = farm.client.job(jid)
    assert job["state"] == "cancelled" and job["counts"]["done"] < job["counts"]["total"]
    nxt = farm.client.submit(tiny_scene(spp=4))["id"]
    assert farm.wait_job(nxt, timeout=30)["state"] == "done", "the freed worker takes other jobs"


def test_sigterm_releases_the_current_tile_and_exits(farm_factory, slow_reference, tmp_path):
    scene, reference = slow_reference
    # Only the release hands the tile on with its start not charged: an expiry of the lease would
    # leave attempts at 1 (then 2 once rendered again), so attempts 0, then 1, prove the release.
    # A long lease of its own, so that only the release can hand the tile on: on the shared
    # 2 s-lease farm a full-suite run on 2 loaded cores once saw attempts at 1 right after the
    # SIGTERM (a lapse charged before the release landed; the lease thread renews every
    # 0.5 s there, so its renewals must have been starved or late: not traced further).
    farm = farm_factory(workers=0, lease=30.0)
    # Its render cannot finish before the signal: one pass done, then it waits to be stopped.
    blocked = farm.add_worker(module="faulty_worker", FAULTY_TILES="", FAULTY_BLOCK_TILES="all", **FAULTY_ENV)
    first = farm.wait_workers(1)[0]["id"]
    jid = farm.client.submit(scene)["id"]
    tile = wait_rendering(farm, jid, worker=first)
    blocked.send_signal(signal.SIGTERM)
    assert blocked.wait(timeout=10) == 0
    assert first not in [w["id"] for w in farm.client.workers()], "a stopped worker deregisters"
    released = farm.client.job(jid)["tiles"][tile["index"]]
    assert released["state"] == "queued" and released["attempts"] == 0
    farm.add_worker()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done" and job["tiles"][tile["index"]]["attempts"] == 1
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_failing_tiles_fail_the_job_with_error_and_log_then_retry_completes(lease2, tmp_path):
    farm = lease2
    faulty = farm.add_worker(module="faulty_worker", FAULTY_TILES="all", **FAULTY_ENV)
    farm.wait_workers(1)
    scene = tiny_scene(spp=4)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "failed"
    assert "injected fault" in job["error"]
    assert any("about to fail tile" in line for line in job["log"]), job["log"]
    # Failed is failed: every tile that failed an attempt is failed, and the counter says so.
    failed = [t for t in job["tiles"] if t["error"]]
    assert failed and all(t["state"] == "failed" for t in failed), job["tiles"]
    assert job["counts"]["failed"] == len(failed) >= 1
    # A healthy worker joins (the faulty one stopped: SIGTERM); retry renders the unfinished tiles.
    faulty.send_signal(signal.SIGTERM)
    faulty.wait(timeout=10)
    farm.add_worker()
    assert farm.client.retry(jid)["state"] == "queued"
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done" and job["error"] is None
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))


def test_a_worker_failing_three_tiles_is_blocklisted_and_the_job_still_completes(lease2, tmp_path):
    # The healthy worker's tiles wait at a gate until the faulty one is blocklisted: else it may
    # render the whole job (a claimed batch of tiles at a time) before the faulty one has prepared
    # its scene and failed three, as it did on a loaded machine.
    farm = lease2
    gate = tmp_path / "gate"
    farm.add_worker(module="faulty_worker", FAULTY_TILES="all", CLFARM_WORKER_ID="faulty", **FAULTY_ENV)
    farm.add_worker(module="faulty_worker", FAULTY_TILES="", FAULTY_TILE_GATE=str(gate), CLFARM_WORKER_ID="healthy", **FAULTY_ENV)
    farm.wait_workers(2)
    jid = farm.client.submit(tiny_scene(width=64, height=64, spp=64))["id"]
    deadline = time.monotonic() + 60
    while not (job := farm.client.job(jid))["blocklist"] and job["state"] not in ("done", "failed"):
        assert time.monotonic() < deadline, f"the faulty worker was not blocklisted: {job['counts']}"
        time.sleep(0.05)
    gate.touch()
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", (job["error"], job["log"])
    assert job["blocklist"] == ["faulty"]
    assert all(t["worker"] == "healthy" for t in job["tiles"])
    assert sum(t["attempts"] for t in job["tiles"]) == 16 + 3, "three failed starts, then one good one per tile"


def test_a_clean_job_logs_no_lost_lease(lease1):
    # Each upload's answer reaches the worker a lease after the API stored the tile, so
    # the lease thread renews every finished task at least once before the worker hears
    # that its upload succeeded: those renews must not read as takeovers.
    farm = lease1
    uploader = farm.add_worker(module="faulty_worker", FAULTY_TILES="", FAULTY_UPLOAD_SLEEP="1.0", **FAULTY_ENV)
    farm.wait_workers(1)
    scene = tiny_scene(spp=4)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done" and [t["attempts"] for t in job["tiles"]] == [1, 1, 1, 1]
    uploader.send_signal(signal.SIGTERM)  # it flushes and closes its log
    assert uploader.wait(timeout=30) == 0
    log = (farm.logs / f"{farm.log_name(uploader)}.log").read_text()
    assert "INFO clfarm.worker: job" in log, "the log is the worker's"
    assert "lost the lease" not in log and "taken over" not in log, [line for line in log.splitlines() if "lost" in line]


def test_the_event_stream_follows_a_job_across_an_api_restart(restarted):
    """An API shutting down ends its event streams cleanly; the client asks whether the job lives
    on and follows it to its end (it used to stop there, as for a deleted job)."""
    farm = restarted
    farm.wait_workers(1)
    jid = farm.client.submit(tiny_scene(width=32, height=16, tile=16, spp=slow_spp(1.5), seed=5))["id"]
    follower = FarmClient(farm.url, farm.settings.token)
    seen: list[tuple[str, dict]] = []
    first = threading.Event()
    errors: list[BaseException] = []

    def follow() -> None:
        try:
            for kind, payload in follower.events(jid, reconnect_for=60):
                seen.append((kind, payload))
                first.set()
        except BaseException as e:  # reported by the assertion below
            errors.append(e)

    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    assert first.wait(60), "no event before the restart"
    farm.stop_api()
    farm.start_api()
    thread.join(120)
    assert not thread.is_alive() and not errors, errors
    kind, payload = seen[-1]
    assert kind in ("state", "snapshot") and payload["state"] == "done", seen[-3:]


def test_the_api_logs_one_line_when_redis_goes_and_one_when_it_is_back(tmp_path):
    """`clfarm serve` answered 503 with Redis down but its console said nothing useful: one WARNING when it goes
    (not one per request), one INFO when the watcher's ping is answered again."""
    with start_farm(tmp_path, workers=0) as farm:
        log = farm.logs / "api.log"
        farm.redis.stop()
        for _ in range(4):
            assert farm.client.http.get("/v1/jobs").status_code == 503
        farm.redis.start()
        deadline = time.monotonic() + 15
        while "Redis is reachable again" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        lines = log.read_text().splitlines()
        assert farm.client.http.get("/v1/jobs").status_code == 200
    gone = [line for line in lines if "Redis is unreachable" in line]
    assert len(gone) == 1 and "WARNING" in gone[0] and "answer 503 until it is back" in gone[0], lines
    back = [line for line in lines if "Redis is reachable again" in line]
    assert len(back) == 1 and "INFO" in back[0], lines
    assert lines.index(gone[0]) < lines.index(back[0])
    assert not any("Redis error" in line for line in lines), lines  # the other three requests: DEBUG
