"""Fixtures for farm tests: a real redis-server on a unix socket, a real uvicorn on
127.0.0.1 (a free port), real worker processes — all started through
`service.localfarm.LocalFarm`, the same code `clfarm up` runs.

Tests import what they use: ``from farm_fixtures import farm_factory, tiny_scene, ...``.

A farm is slow to start (the API and each worker are Python processes: seconds each on a loaded
2-core machine), so tests share one where they need no fresh farm: `shared_farm` (two workers),
`api_farm` (no workers), or a module-scoped farm started with no workers whose tests each start
their own, stopped at their end by `TestFarm.own_workers`. Farm settings that only workers read
(``tile_stall_seconds``, ``max_attempts``...) can go in one worker's environment instead
(``add_worker(CLFARM_TILE_STALL_SECONDS="1")``). Tests of the CLI's own logic run it in-process
(tests/inprocess_cli.py).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from redis_proxy import RedisProxy

from service.client import FarmClient, FarmError
from service.localfarm import LocalFarm, listen_on
from service.redis_server import PrivateRedis
from service.settings import Settings

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
TERMINAL = ("done", "failed", "cancelled")


def tiny_scene(width: int = 32, height: int = 32, tile: int = 16, spp: int = 8, seed: int = 1, name: str = "tiny") -> dict:
    """A small lit scene: a diffuse sphere on a floor under an area light."""
    return {
        "name": name,
        "camera": {"eye": [0, 1, 4], "target": [0, 0.6, 0], "fov": 40},
        "film": {"width": width, "height": height, "tile_size": tile, "filter": {"type": "gaussian"}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 4, "seed": seed},
        "materials": {"red": {"type": "diffuse", "reflectance": [0.7, 0.3, 0.2]}},
        "shapes": [
            {"type": "sphere", "center": [0, 0.6, 0], "radius": 0.6, "material": "red"},
            {"type": "rectangle", "transform": [{"scale": 4}, {"rotate_x": -90}]},
            {"type": "rectangle", "emission": [6, 6, 6], "transform": [{"scale": 0.5}, {"rotate_x": 90}, {"translate": [0, 2.5, 0]}]},
        ],
        "lights": [{"type": "environment", "radiance": [0.1, 0.1, 0.15]}],
    }


class TestFarm(LocalFarm):
    """A LocalFarm with a client and waiting helpers."""

    __test__ = False  # not a test class, where a test module imports it
    client: FarmClient
    worker_ids: list[str]

    def start(self, timeout: float = 60.0) -> TestFarm:
        self.worker_ids = []
        super().start(timeout)
        self.client = FarmClient(self.url, self.settings.token)  # the client token, when the farm has one
        return self

    def claim_port(self) -> None:
        """LocalFarm's, but the first claim binds port 0 and takes the port the kernel gives: two test
        processes (scripts/test runs two) starting farms at once can never be handed the same free port
        between LocalFarm's pick and its bind. A later claim (the API started again) rebinds that port."""
        if self._listener is None and not getattr(self, "_port_claimed", False):
            self._listener = listen_on(self.host, 0)
            self.port = self._listener.getsockname()[1]
            self.url = f"http://{self.host}:{self.port}"
        self._port_claimed = True
        super().claim_port()

    def stop(self, timeout: float = 15.0) -> None:
        if getattr(self, "client", None) is not None:
            self.client.close()
        super().stop(timeout)

    def wait_job(self, job_id: str, states=TERMINAL, timeout: float = 90.0) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            job = self.client.job(job_id)
            if job["state"] in states:
                return job
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"job {job_id} still {job['state']} after {timeout} s: {job['counts']}\n"
                    + "\n".join(self.log_tail(f"worker{i}", 15) for i in range(len(self.workers)))
                )
            time.sleep(0.05)

    def wait_rendering(self, job_id: str, timeout: float = 60.0) -> dict:
        """The job once a worker renders one of its tiles (its counts' ``rendering`` above 0)."""
        deadline = time.monotonic() + timeout
        while (job := self.client.job(job_id))["counts"]["rendering"] == 0:
            if time.monotonic() > deadline:
                raise AssertionError(f"no tile of job {job_id} rendering after {timeout} s: {job['counts']}\n" + self.log_tail("worker0"))
            time.sleep(0.02)
        return job

    def wait_workers(self, n: int, timeout: float = 60.0) -> list[dict]:
        deadline = time.monotonic() + timeout
        while True:
            alive = [w for w in self.client.workers() if w["alive"] and w["device"]]
            if len(alive) >= n:
                return alive
            if time.monotonic() > deadline:
                raise AssertionError(f"{len(alive)} of {n} workers registered:\n" + self.log_tail("worker0"))
            time.sleep(0.05)

    def add_worker(self, module: str = "service.cli", args: tuple[str, ...] = ("worker",), **env: str):
        """LocalFarm's, and the worker's id is kept in ``worker_ids`` (same index as ``workers``)."""
        env.setdefault("CLFARM_WORKER_ID", f"{socket.gethostname()}-local{len(self.workers)}-{os.getpid()}")  # LocalFarm's default
        self.worker_ids.append(env["CLFARM_WORKER_ID"])
        return super().add_worker(module, args, **env)

    def log_name(self, proc) -> str:
        """The log (``log_tail`` name) of a worker process this farm started."""
        return f"worker{self.workers.index(proc)}"

    @contextlib.contextmanager
    def own_workers(self, timeout: float = 30.0) -> Iterator[TestFarm]:
        """One test's use of a farm that several tests share (a module-scoped farm started with no
        workers): the workers it adds are stopped when it ends (SIGTERM: they give back their tiles
        and deregister), its unfinished jobs are cancelled, and the end waits until no worker reads
        alive (one killed with -9 does until its heartbeat lapses), so the next test starts on an
        idle farm with no workers, as on a fresh one, without paying for the farm's start-up."""
        first = len(self.workers)
        try:
            yield self
        finally:
            mine = self.workers[first:]
            for w in mine:
                if w.poll() is None:
                    w.send_signal(signal.SIGTERM)
            for w in mine:
                self._terminate(w, 15.0)
            for job in self.client.jobs()["jobs"]:
                if job["state"] not in TERMINAL:
                    with contextlib.suppress(FarmError):  # it ended meanwhile
                        self.client.cancel(job["id"])
            deadline = time.monotonic() + timeout
            while any(w["alive"] for w in self.client.workers()):
                assert time.monotonic() < deadline, f"workers still alive {timeout} s after the test: {self.client.workers()}"
                time.sleep(0.05)

    def replace_first_worker(self) -> None:
        """SIGTERM worker 0 (it releases its tile and exits) and start a healthy one."""
        os.kill(self.workers[0].pid, signal.SIGTERM)
        self.workers[0].wait(timeout=10)
        self.add_worker()


@contextlib.contextmanager
def start_farm(data: Path, workers: int = 1, lease: float = 2.0, env: dict | None = None, **settings) -> Iterator[TestFarm]:
    # Settings reach the farm's processes as CLFARM_* variables, as they would in production.
    env = {**{f"CLFARM_{k.upper()}": str(v) for k, v in settings.items()}, **(env or {})}
    farm = TestFarm(Settings(lease_seconds=lease, **settings), workers=workers, data_dir=data, redis_url="", extra_env=env)
    farm.start()
    try:
        yield farm
    finally:
        farm.stop()


@contextlib.contextmanager
def farm_behind_proxy(root: Path, settings: Settings) -> Iterator[tuple[TestFarm, RedisProxy, PrivateRedis]]:
    """A private Redis, a `RedisProxy` in front of it and the API (no workers) reaching Redis through the proxy;
    stopped in the reverse order."""
    server = PrivateRedis(root / "redis").start()
    proxy = RedisProxy(server.socket, root / "proxy.sock")
    farm = TestFarm(settings, workers=0, data_dir=root / "farm", redis_url=f"unix://:{server.password}@{proxy.path}")
    try:
        farm.start()
        yield farm, proxy, server
    finally:
        farm.stop()
        proxy.close()
        server.stop()


@pytest.fixture
def farm_factory(tmp_path):
    """farm_factory(workers=1, lease=2.0, env={...}) -> a started TestFarm (stopped after the test)."""
    stack = contextlib.ExitStack()
    count = [0]

    def make(**kw) -> TestFarm:
        count[0] += 1
        return stack.enter_context(start_farm(tmp_path / f"farm{count[0]}", **kw))

    with stack:
        yield make


@pytest.fixture(scope="module")
def shared_farm(tmp_path_factory) -> Iterator[TestFarm]:
    """One farm with two workers for the tests of a module that do not break it."""
    with start_farm(tmp_path_factory.mktemp("farm"), workers=2) as farm:
        farm.wait_workers(2)
        yield farm


@pytest.fixture(scope="module")
def api_farm(tmp_path_factory) -> Iterator[TestFarm]:
    """Redis and the API, no workers: nothing submitted is ever rendered."""
    with start_farm(tmp_path_factory.mktemp("api"), workers=0, max_upload_bytes=64 * 1024) as farm:
        yield farm


@pytest.fixture
def redis_server(tmp_path) -> Iterator[PrivateRedis]:
    server = PrivateRedis(tmp_path / "redis").start()
    try:
        yield server
    finally:
        server.stop()


def render_in_process(scene: dict):
    """The reference: the same scene rendered in this process (real kernels)."""
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    image, _ = render_frame(validate_scene(scene), AssetSource())
    return image


_SAMPLES_PER_SECOND: float | None = None


def slow_spp(seconds_per_tile: float, tile: int = 16) -> int:
    """The spp that makes one tile x tile tile of `tiny_scene` take about this long here.

    Tests that must catch a tile mid-render (kill -9, SIGTERM, restarts, cancel)
    need tiles that stay busy for a while; a fixed spp stops being slow the day
    the kernels get faster, so the rate is measured once on this machine (in
    this process, which is at least as fast as a worker sharing the cores).
    """
    global _SAMPLES_PER_SECOND
    if _SAMPLES_PER_SECOND is None:
        from service.scene import validate_scene
        from worker.assets import AssetSource
        from worker.render import render_frame

        probe = tiny_scene(width=32, height=32, tile=16, spp=64)
        render_frame(validate_scene(probe), AssetSource())  # warm-up: program builds
        _, seconds = render_frame(validate_scene(probe), AssetSource())
        _SAMPLES_PER_SECOND = 32 * 32 * 64 / max(seconds, 1e-3)
    from service.scene import DEFAULT_LIMITS

    # Capped at the contract's spp limit: where that is reached, tiles are simply faster.
    return min(DEFAULT_LIMITS.max_spp, max(64, int(_SAMPLES_PER_SECOND * seconds_per_tile / (tile * tile))))


def exr_channels(path: Path) -> dict[str, np.ndarray]:
    from service.imaging.exr import read_exr

    return read_exr(path)[0]


def assert_same_image(farm_exr: Path, image) -> None:
    """The farm's EXR equals the in-process image (up to float summation order)."""
    ch = exr_channels(farm_exr)
    rgba = np.stack([ch["R"], ch["G"], ch["B"], ch["A"]], axis=-1)
    assert rgba.shape == image.rgba.shape
    assert float(image.rgba[..., :3].mean()) > 0.01, "the reference image is black: the test would prove nothing"
    np.testing.assert_allclose(rgba, image.rgba, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ch["Z"], image.depth, rtol=1e-5, atol=1e-6)
