"""`clfarm up` stopped by SIGTERM while a job renders, then started again on the same data
directory: the first stops all of its processes and exits 0, the second resumes the job from
Redis's append-only file, and the image is the in-process render's. Real `clfarm up`
subprocesses (Redis, the API, a worker), real kernels."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import httpx
from farm_fixtures import REPO, assert_same_image, render_in_process, slow_spp, tiny_scene
from test_cli import clean_env

from service.client import FarmClient
from service.localfarm import free_port
from service.redis_server import PrivateRedis


def _up(data, out) -> tuple[subprocess.Popen, str]:
    """`clfarm up` on ``data`` (its output appended to ``out``) and the API's URL."""
    port = free_port()
    with open(out, "ab") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "--data", str(data), "up", "--workers", "1", "--port", str(port)],
            env=clean_env(CLFARM_LEASE_SECONDS="2"),
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=REPO,
        )
    return proc, f"http://127.0.0.1:{port}"


def _ready_client(proc: subprocess.Popen, url: str, out) -> FarmClient:
    """A client of the API at ``url`` once it answers /readyz (``proc`` alive meanwhile)."""
    deadline = time.monotonic() + 90
    while True:
        try:
            if httpx.get(url + "/readyz").status_code == 200:
                return FarmClient(url)
        except httpx.TransportError:
            pass
        assert proc.poll() is None and time.monotonic() < deadline, out.read_text()
        time.sleep(0.1)


def _children(pid: int) -> list[int]:
    return [int(p) for p in subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_sigterm_to_up_mid_job_stops_everything_and_a_second_up_resumes_the_job(tmp_path):
    data, out = tmp_path / "data", tmp_path / "up.out"
    scene = tiny_scene(width=32, height=32, tile=16, spp=slow_spp(1.5), seed=21)
    first, url = _up(data, out)
    try:
        client = _ready_client(first, url, out)
        jid = client.submit(scene)["id"]
        deadline = time.monotonic() + 90
        while (job := client.job(jid))["counts"]["done"] < 1:  # mid-job: one tile done, others to go
            assert job["state"] in ("queued", "running") and time.monotonic() < deadline, job
            time.sleep(0.1)
        children = _children(first.pid)
        assert len(children) >= 3, children  # Redis, the API, the worker
        first.send_signal(signal.SIGTERM)
        assert first.wait(timeout=60) == 0, out.read_text()
    finally:
        if first.poll() is None:
            first.kill()
    assert not [pid for pid in children if _alive(pid)], out.read_text()
    assert not PrivateRedis(data).answering()
    second, url = _up(data, out)
    try:
        client = _ready_client(second, url, out)
        deadline = time.monotonic() + 120
        while (job := client.job(jid))["state"] not in ("done", "failed", "cancelled"):
            assert time.monotonic() < deadline, job
            time.sleep(0.2)
        assert job["state"] == "done", job
        client.fetch_image(jid, tmp_path / "out.exr")
    finally:
        second.send_signal(signal.SIGTERM)
        assert second.wait(timeout=60) == 0, out.read_text()
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))
