"""docker-compose.yml's commands are real: each service's command runs here on loopback,
with the compose environment mapped (service host names → 127.0.0.1, container ports →
free ports, volumes → temporary folders), the worker replicas as separate processes, the
API's healthcheck as written; then a job renders through them. Redis has a password
(``CLFARM_REDIS_PASSWORD``, which compose requires) that the API and workers read from
their environment and that no command line shows."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import tomllib

import httpx
import pytest
import yaml
from farm_fixtures import REPO, assert_same_image, render_in_process, tiny_scene

from service.client import FarmClient
from service.localfarm import free_port, python_env
from service.redis_server import find_redis_server

COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())


PASSWORD = "compose-test-" + "ab12" * 8


def test_compose_declares_the_farm():
    s = COMPOSE["services"]
    assert set(s) == {"redis", "api", "worker"}
    script = s["redis"]["command"][-1]
    assert s["redis"]["command"][:2] == ["sh", "-c"] and "--appendonly yes" in script
    assert "requirepass $$CLFARM_REDIS_PASSWORD" in script, "the password comes from the environment, as config on stdin"
    for name in ("redis", "api", "worker"):
        assert s[name]["environment"]["CLFARM_REDIS_PASSWORD"].startswith("${CLFARM_REDIS_PASSWORD:?"), f"{name}: required"
    assert s["worker"]["deploy"]["replicas"] == 2
    assert all("healthcheck" in s[name] for name in ("redis", "api"))
    assert s["api"]["depends_on"]["redis"]["condition"] == "service_healthy"
    assert any(v.endswith(":/var/lib/clfarm") for v in s["api"]["volumes"])
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["clfarm"] == "service.cli:main", "the test runs `clfarm` as python -m service.cli"


class Mapper:
    """Rewrites compose strings for loopback: hosts, ports and volume paths."""

    def __init__(self, tmp):
        self.ports = {"redis": (6379, free_port()), "api": (8000, free_port())}
        self.paths = {}
        for name, svc in COMPOSE["services"].items():
            for vol in svc.get("volumes", []):
                src, dst = vol.split(":")[:2]
                self.paths[dst] = str(tmp / f"{name}-{src}")

    def __call__(self, text: str, service: str | None = None) -> str:
        # Compose's own interpolation: $$ (a literal $), ${NAME:-default}, ${NAME:?error} and ${NAME} from the environment.
        def interpolate(m: re.Match) -> str:
            if m.group(0) == "$$":
                return "$"
            value = os.environ.get(m.group(1))
            if m.group(2) == "?" and not value:
                raise AssertionError(f"compose refuses to start: {m.group(3)}")
            return value or (m.group(3) if m.group(2) == "-" else "") or ""

        text = re.sub(r"\$\$|\$\{(\w+)(?::([-?])([^}]*))?\}", interpolate, text)
        for host, (inner, outer) in self.ports.items():
            text = re.sub(rf"\b{host}:{inner}\b", f"127.0.0.1:{outer}", text)
        if service in self.ports:
            inner, outer = self.ports[service]
            text = text.replace(f"127.0.0.1:{inner}", f"127.0.0.1:{outer}")
            text = "127.0.0.1" if text == "0.0.0.0" else text
            text = str(outer) if text == str(inner) else text
        for dst, src in sorted(self.paths.items(), key=lambda kv: -len(kv[0])):
            text = text.replace(dst, src)
        return text

    def command(self, service: str) -> list[str]:
        argv = [self(a, service) for a in COMPOSE["services"][service]["command"]]
        if argv[0] == "clfarm":
            argv = [sys.executable, "-m", "service.cli", *argv[1:]]
        elif argv[:2] == ["sh", "-c"]:  # redis: the server reads its password as config on stdin
            inner, outer = self.ports["redis"]
            assert "exec redis-server - " in argv[2]
            argv[2] = argv[2].replace("exec redis-server - ", f"exec {find_redis_server()} - --port {outer} --bind 127.0.0.1 ", 1)
        return argv

    def env(self, service: str) -> dict[str, str]:
        return python_env({k: self(str(v)) for k, v in (COMPOSE["services"][service].get("environment") or {}).items()})


def healthy(argv: list[str], env: dict, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while subprocess.run(argv, env=env, capture_output=True).returncode != 0:
        assert time.monotonic() < deadline, f"healthcheck {argv} never passed"
        time.sleep(0.1)


def test_compose_refuses_to_start_without_a_redis_password(tmp_path, monkeypatch):
    monkeypatch.delenv("CLFARM_REDIS_PASSWORD", raising=False)
    with pytest.raises(AssertionError, match="compose refuses to start"):
        Mapper(tmp_path).env("api")


@pytest.mark.timeout(180)
def test_compose_services_run_and_render_a_job(tmp_path, monkeypatch):
    monkeypatch.setenv("CLFARM_REDIS_PASSWORD", PASSWORD)
    m = Mapper(tmp_path)
    for path in m.paths.values():
        (tmp_path / path).mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []
    logs = tmp_path / "logs"
    logs.mkdir()

    def start(service: str, n: int = 0) -> None:
        out = open(logs / f"{service}{n}.log", "wb")
        procs.append(subprocess.Popen(m.command(service), env=m.env(service), stdout=out, stderr=subprocess.STDOUT))

    try:
        start("redis")
        redis_port = m.ports["redis"][1]
        import redis as redis_py

        healthy([sys.executable, "-c", f"import redis; redis.Redis(port={redis_port}, password={PASSWORD!r}).ping()"], python_env({}))
        with pytest.raises(redis_py.AuthenticationError):
            redis_py.Redis(port=redis_port).ping()
        assert PASSWORD not in open(f"/proc/{procs[0].pid}/cmdline").read(), "no command line shows the password"
        start("api")
        api_check = COMPOSE["services"]["api"]["healthcheck"]["test"]
        assert api_check[0] == "CMD" and api_check[1] == "python"
        healthy([sys.executable, *[m(a, "api") for a in api_check[2:]]], python_env({}))
        for n in range(COMPOSE["services"]["worker"]["deploy"]["replicas"]):
            start("worker", n)
        url = f"http://127.0.0.1:{m.ports['api'][1]}"
        scene = tiny_scene(width=48, height=32, spp=8, seed=11)
        with FarmClient(url) as client:
            deadline = time.monotonic() + 60
            while len([w for w in client.workers() if w["alive"]]) < 2:
                assert time.monotonic() < deadline, (logs / "worker0.log").read_text()[-2000:]
                time.sleep(0.1)
            jid = client.submit(scene)["id"]
            while client.job(jid)["state"] not in ("done", "failed", "cancelled"):
                assert time.monotonic() < deadline + 60
                time.sleep(0.1)
            assert client.job(jid)["state"] == "done"
            client.fetch_image(jid, tmp_path / "out.exr")
        assert_same_image(tmp_path / "out.exr", render_in_process(scene))
        assert redis_py.Redis(port=redis_port, password=PASSWORD).config_get("appendonly")["appendonly"] == "yes"
        for p in procs:
            assert PASSWORD not in open(f"/proc/{p.pid}/cmdline").read()
        assert any((tmp_path / "api-farm-data" / "jobs").iterdir()), "the API stored into the mapped volume"
        assert httpx.get(url + "/readyz").status_code == 200
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
