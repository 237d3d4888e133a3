"""The farm on one machine: Redis, the API and N workers as child processes.

`clfarm up` runs one until Ctrl-C; `clfarm render` starts a temporary one in
a temporary data directory when no farm is configured, and the tests start
them too. The API and the workers are the same commands a studio runs
(``python -m service.cli serve`` / ``worker``), configured through the
environment (``CLFARM_REDIS_URL``, ``CLFARM_URL``, ``CLFARM_DATA``), each in
its own session so that Ctrl-C reaches only this process, which then stops
them in order: workers first (they give back their tiles), then the API,
then Redis (which flushes its AOF). Their output goes to ``<data>/logs/``.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from .redis_server import PrivateRedis
from .settings import Settings

_PR_SET_PDEATHSIG = 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:  # runs in the child before exec
    os.setsid()
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass  # not Linux: children outlive a parent killed with -9


def python_env(extra: dict[str, str]) -> dict[str, str]:
    """The environment for a child `python -m service.cli`: ours, plus the source tree on PYTHONPATH."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    env.update(extra)
    return env


class LocalFarm:
    def __init__(
        self,
        settings: Settings,
        workers: int = 1,
        data_dir: str | os.PathLike | None = None,
        port: int | None = None,
        redis_url: str | None = None,
        extra_env: dict[str, str] | None = None,
    ):
        self.settings = settings
        self.n_workers = workers
        self.data = Path(data_dir or settings.data)
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.redis_url = redis_url if redis_url is not None else settings.redis_url
        self.extra_env = dict(extra_env or {})
        self.redis: PrivateRedis | None = None
        self.api: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.logs = self.data / "logs"

    # -- environment ------------------------------------------------------------------
    def env(self, **more: str) -> dict[str, str]:
        base = {
            "CLFARM_REDIS_URL": self.redis_url or "",
            "CLFARM_URL": self.url,
            "CLFARM_DATA": str(self.data),
            "CLFARM_LEASE_SECONDS": repr(self.settings.lease_seconds),
            **({"CLFARM_TOKEN": self.settings.token} if self.settings.token else {}),
            **({"CLFARM_WORKER_TOKEN": self.settings.worker_token} if self.settings.worker_token else {}),
            **self.extra_env,
        }
        return python_env({**base, **more})

    def _spawn(self, name: str, args: list[str], env: dict[str, str], module: str = "service.cli") -> subprocess.Popen:
        self.logs.mkdir(parents=True, exist_ok=True)
        out = open(self.logs / f"{name}.log", "ab")
        try:
            return subprocess.Popen(
                [sys.executable, "-m", module, *args],
                env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent,
            )
        finally:
            out.close()

    # -- lifecycle ----------------------------------------------------------------------
    def start(self, timeout: float = 60.0) -> "LocalFarm":
        self.data.mkdir(parents=True, exist_ok=True)
        try:
            if not self.redis_url:
                self.redis = PrivateRedis(self.data, self.settings.redis_server, self.settings.redis_appendfsync).start()
                self.redis_url = self.redis.url
            self.start_api(timeout)
            for _ in range(self.n_workers):
                self.add_worker()
        except BaseException:
            self.stop()
            raise
        return self

    def start_api(self, timeout: float = 60.0) -> None:
        self.api = self._spawn("api", ["serve", "--host", "127.0.0.1", "--port", str(self.port)], self.env())
        self.wait_ready(timeout)

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if self.api is not None and self.api.poll() is not None:
                raise RuntimeError(f"the API exited with {self.api.returncode}; see {self.logs / 'api.log'}:\n{self.log_tail('api')}")
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the API did not become ready within {timeout:.0f} s; see {self.logs / 'api.log'}")
            time.sleep(0.05)

    def add_worker(self, module: str = "service.cli", args: tuple[str, ...] = ("worker",), **env: str) -> subprocess.Popen:
        """Start one more worker (``module`` lets a test run the worker loop under a wrapper)."""
        n = len(self.workers)
        wid = env.pop("CLFARM_WORKER_ID", None) or f"{socket.gethostname()}-local{n}-{os.getpid()}"
        proc = self._spawn(f"worker{n}", list(args), self.env(CLFARM_WORKER_ID=wid, **env), module)
        self.workers.append(proc)
        return proc

    def log_tail(self, name: str, lines: int = 20) -> str:
        try:
            return "\n".join((self.logs / f"{name}.log").read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    @staticmethod
    def _terminate(proc: subprocess.Popen | None, timeout: float) -> None:
        if proc is None or proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def stop_api(self, timeout: float = 10.0) -> None:
        self._terminate(self.api, timeout)

    def stop(self, timeout: float = 15.0) -> None:
        for w in self.workers:
            if w.poll() is None:
                w.send_signal(signal.SIGTERM)
        for w in self.workers:
            self._terminate(w, timeout)
        self.stop_api(timeout)
        if self.redis is not None:
            self.redis.stop()

    def __enter__(self) -> "LocalFarm":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
