"""`clfarm up` as a user runs it: it stops everything it started, and it never shares silently.

Issue 9, items 16, 17 and 20: SIGTERM and SIGHUP stop the private Redis too (as
Ctrl-C does); a port that something holds (another clfarm API included) is an
error before anything starts; a second farm on the same data directory is
refused; a Redis left running on the data directory's socket is stopped and
replaced, never shared; and the private Redis has a password that no command
line shows.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import redis
from farm_fixtures import start_farm, tiny_scene
from test_cli import clean_env

from service.localfarm import free_port
from service.redis_server import PrivateRedis, find_redis_server, socket_path_for
from service.settings import Settings


@pytest.fixture(scope="module")
def running_farm(tmp_path_factory):
    """A farm with a worker (and a long lease) that these tests only look at, or try to start another on."""
    with start_farm(tmp_path_factory.mktemp("running") / "data", workers=1, lease=30.0) as farm:
        farm.wait_workers(1)
        yield farm


def start_up(data: Path, port: int, *extra: str, workers: int = 0) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "service.cli", "--data", str(data), "up", "--workers", str(workers), "--port", str(port), *extra],
        env=clean_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_up(proc: subprocess.Popen, port: int) -> str:
    """Until `up` says the farm is up (its API answers then); returns what it printed so far."""
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith("farm up"):
            assert httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=5).status_code == 200
            return "".join(seen)
    raise AssertionError(f"clfarm up exited with {proc.wait()} before it was up: {''.join(seen)}")


def cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")


def children_of(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_everything_up_started(tmp_path, sig):
    port = free_port()
    proc = start_up(tmp_path / "data", port, workers=1)
    try:
        wait_up(proc, port)
        children = children_of(proc.pid)
        assert len(children) >= 3, "Redis, the API and a worker"
    finally:
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
    assert code == 0, proc.stderr.read()
    with pytest.raises(httpx.TransportError):
        httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2)
    assert not PrivateRedis(tmp_path / "data").answering(), "the private Redis stopped too"
    for pid in children:
        assert not Path(f"/proc/{pid}").exists() or "zombie" in (Path(f"/proc/{pid}/status").read_text().lower()), cmdline(pid)


def test_a_port_held_by_another_clfarm_api_is_refused_before_anything_starts(running_farm, tmp_path):
    other = running_farm  # a clfarm API that answers /readyz with no token, as this `up` would ask
    r = subprocess.run(
        [sys.executable, "-m", "service.cli", "--data", str(tmp_path / "data"), "up", "--workers", "0", "--port", str(other.port)],
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    text = " ".join(r.stderr.split())
    assert r.returncode != 0, r.stderr
    assert f"port {other.port}" in text and "is taken" in text, r.stderr
    assert "farm up" not in r.stderr, "nothing may claim to be up"
    assert not PrivateRedis(tmp_path / "data").answering(), "no Redis was started for the refused farm"
    assert other.client.http.get("/readyz").status_code == 200, "the other farm is untouched"


def test_a_port_held_by_any_process_is_refused(tmp_path):
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        r = subprocess.run(
            [sys.executable, "-m", "service.cli", "--data", str(tmp_path / "data"), "up", "--workers", "0", "--port", str(port)],
            env=clean_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert r.returncode != 0 and "is taken" in r.stderr and "farm up" not in r.stderr, r.stderr


def test_a_second_farm_on_the_same_data_directory_is_refused(running_farm):
    first = running_farm
    r = subprocess.run(
        [sys.executable, "-m", "service.cli", "--data", str(first.data), "up", "--workers", "0", "--port", str(free_port())],
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0 and "another clfarm farm" in r.stderr and "farm up" not in r.stderr, r.stderr
    assert first.client.http.get("/readyz").status_code == 200, "the first farm and its Redis still run"


def leftover_redis(data: Path, password: str | None = None) -> subprocess.Popen:
    """A redis-server on the data directory's socket that no farm owns (as a crashed farm, or an older clfarm, leaves it)."""
    (data / "redis").mkdir(parents=True)
    sock = socket_path_for(data)
    argv = [find_redis_server(), "--port", "0", "--unixsocket", str(sock), "--dir", str(data / "redis")]
    argv += ["--appendonly", "yes", "--save", ""]
    proc = subprocess.Popen(argv + (["--requirepass", password] if password else []), stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 15
    while not PrivateRedis(data).answering():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    return proc


def test_a_redis_left_running_on_the_data_directory_is_stopped_and_replaced_not_shared(tmp_path):
    data = tmp_path / "data"
    old = leftover_redis(data)
    try:
        redis.Redis(unix_socket_path=str(socket_path_for(data))).set("clfarm:test:kept", "yes")
        port = free_port()
        proc = start_up(data, port)
        try:
            err = " ".join(wait_up(proc, port).split())
            assert old.wait(timeout=30) == 0, "the leftover Redis was shut down"
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
        assert "left running by an earlier farm" in err and "stopped" in err, err
        server = PrivateRedis(data).start()  # the same data: the leftover's AOF was flushed and taken over
        try:
            assert redis.Redis.from_url(server.url).get("clfarm:test:kept") == b"yes"
        finally:
            server.stop()
    finally:
        if old.poll() is None:
            old.kill()
            old.wait()


def test_a_foreign_redis_on_the_socket_is_an_error_not_shared(tmp_path):
    data = tmp_path / "data"
    foreign = leftover_redis(data, password="not-ours")
    try:
        r = subprocess.run(
            [sys.executable, "-m", "service.cli", "--data", str(data), "up", "--workers", "0", "--port", str(free_port())],
            env=clean_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode != 0 and "refuses the password" in " ".join(r.stderr.split()) and "farm up" not in r.stderr, r.stderr
        assert foreign.poll() is None, "it was left alone"
    finally:
        foreign.kill()
        foreign.wait()


def test_the_private_redis_needs_its_password_and_no_command_line_shows_it(running_farm):
    farm = running_farm
    sock = str(farm.redis.socket)
    with pytest.raises(redis.AuthenticationError):
        redis.Redis(unix_socket_path=sock).ping()
    with pytest.raises(redis.AuthenticationError):
        redis.Redis(unix_socket_path=sock, password="guess").ping()
    assert redis.Redis(unix_socket_path=sock, password=farm.redis.password).ping()
    assert len(farm.redis.password) >= 32
    for pid in (farm.redis.proc.pid, farm.api.pid, farm.workers[0].pid):
        assert farm.redis.password not in cmdline(pid)
    assert os.stat(farm.redis.config).st_mode & 0o777 == 0o600
    assert farm.redis.password in farm.redis.config.read_text()


def test_a_redis_password_setting_reaches_the_url():
    s = Settings(redis_url="redis://redis:6379/0", redis_password="s3cr:t")
    assert redis.connection.parse_url(s.redis_url)["password"] == "s3cr:t"
    assert Settings(redis_url="redis://:inline@redis:6379/0", redis_password="other").redis_url == "redis://:inline@redis:6379/0"
    unix = Settings(redis_url="unix:///run/clfarm/redis.sock", redis_password="pw").redis_url
    assert redis.connection.parse_url(unix) == {**redis.connection.parse_url("unix:///run/clfarm/redis.sock"), "password": "pw"}


def test_up_starts_its_api_again_after_kill_9_and_keeps_the_jobs(tmp_path):
    """kill -9 of the API stopped the whole farm `up` started (workers, Redis): now the API comes back on
    its port and the jobs submitted before are still there (Redis holds them)."""
    port = free_port()
    proc = start_up(tmp_path / "data", port)
    try:
        wait_up(proc, port)
        url = f"http://127.0.0.1:{port}"
        jid = httpx.post(f"{url}/v1/jobs", json=tiny_scene(), timeout=10).json()["id"]
        api = next(pid for pid in children_of(proc.pid) if " serve " in cmdline(pid))
        time.sleep(5.5)  # past API_RESTART_AFTER_S: a crash right after its start would stop the farm instead
        os.kill(api, signal.SIGKILL)
        deadline = time.monotonic() + 60
        r = None
        while time.monotonic() < deadline:
            try:
                r = httpx.get(f"{url}/v1/jobs/{jid}", params={"tiles": "false"}, timeout=2)
                if r.status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.1)
        assert r is not None and r.status_code == 200 and r.json()["id"] == jid, "the API did not come back in 60 s"
        assert api not in children_of(proc.pid) and proc.poll() is None
    finally:
        proc.send_signal(signal.SIGTERM)
        out = proc.communicate(timeout=60)[1]
    assert "the API exited with -9; restarting it" in " ".join(out.split()), out
