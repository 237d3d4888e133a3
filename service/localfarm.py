"""The farm on one machine: Redis, the API and N workers as child processes.

`clfarm up` runs one until Ctrl-C; `clfarm render` starts a temporary one in
a temporary data directory when no farm is configured, and the tests start
them too. The API and the workers are the same commands a studio runs
(``python -m service.cli serve`` / ``worker``), configured through the
environment (``CLFARM_REDIS_URL``, ``CLFARM_URL``, ``CLFARM_DATA``), each in
its own session so that Ctrl-C reaches only this process, which then stops
them in order: workers first (they give back their tiles), then the API,
then Redis (which flushes its AOF). Their output goes to ``<data>/logs/``
(0700, its files 0600, like the whole data directory).

The API's port is claimed first, before anything starts: `start` binds and
listens on it here and hands the listening socket to the API process
(``clfarm serve --fd``), so a port that something else holds is an error
(`PortTaken`) before Redis or anything else has started, and whatever answers
on the port afterwards can only be this farm's own API (no other process can
accept on that socket), which `wait_ready` relies on.

`supervise` restarts a worker that died (a non-zero exit: a crash, kill -9,
or a task past ``tile_timeout_seconds``, which a worker can only escape by
exiting), with a back-off when one keeps dying; a worker that exits 0 was
asked to stop and stays stopped. `clfarm up` and the temporary farm of
`clfarm render` run it in the background (`start_supervisor`); tests that kill
workers on purpose leave it off.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from .atomicfile import atomic_path, make_private, open_private
from .childprocess import farm_child
from .redis_server import PrivateRedis
from .settings import Settings


class PortTaken(RuntimeError):
    pass


def listen_on(host: str, port: int) -> socket.socket:
    """A listening TCP socket on (host, port), or `PortTaken` naming what holds it."""
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    # SO_REUSEADDR lets us rebind past TIME_WAIT; Linux still refuses a port that has a listener.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(2048)
    except OSError as e:
        sock.close()
        raise PortTaken(
            f"port {port} on {host} is taken ({e.strerror}): another process (perhaps another farm) listens on it; "
            "stop it or choose another port (--port / CLFARM_PORT)"
        ) from None
    return sock


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def python_env(extra: dict[str, str]) -> dict[str, str]:
    """The environment for a child `python -m service.cli`: ours, plus the source tree on PYTHONPATH."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    env.update(extra)
    return env


@dataclass
class _WorkerSpec:
    """How worker N was started, to start it again."""

    name: str
    args: list[str]
    env: dict[str, str]
    module: str
    started: float = field(default_factory=time.monotonic)
    deaths: list[float] = field(default_factory=list)
    not_before: float = 0.0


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
        self.worker_specs: list[_WorkerSpec] = []
        self.restarts = 0
        self.logs = self.data / "logs"
        self.host = "127.0.0.1"
        self._listener: socket.socket | None = None
        self._stopping = threading.Event()
        self._supervisor: threading.Thread | None = None

    # -- environment ------------------------------------------------------------------
    def env(self, **more: str) -> dict[str, str]:
        base = {
            "CLFARM_REDIS_URL": self.redis_url or "",
            "CLFARM_URL": self.url,
            "CLFARM_DATA": str(self.data),
            "CLFARM_LEASE_SECONDS": repr(self.settings.lease_seconds),
            "CLFARM_LOG_LEVEL": self.settings.log_level,  # every process of the farm logs alike
            "CLFARM_LOG_FORMAT": self.settings.log_format,
            **({"CLFARM_TOKEN": self.settings.token} if self.settings.token else {}),
            **({"CLFARM_WORKER_TOKEN": self.settings.worker_token} if self.settings.worker_token else {}),
            **self.extra_env,
        }
        return python_env({**base, **more})

    def _spawn(
        self, name: str, args: list[str], env: dict[str, str], module: str = "service.cli", pass_fds: tuple[int, ...] = ()
    ) -> subprocess.Popen:
        make_private(self.logs)
        out = open_private(self.logs / f"{name}.log", append=True)
        try:
            return subprocess.Popen(
                [sys.executable, "-m", module, *args],
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                preexec_fn=farm_child,
                pass_fds=pass_fds,
            )
        finally:
            out.close()

    # -- lifecycle ----------------------------------------------------------------------
    def start(self, timeout: float = 60.0) -> LocalFarm:
        self.claim_port()  # PortTaken before anything starts
        try:
            make_private(self.data)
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

    def claim_port(self) -> None:
        """Bind and listen on the API's port (`PortTaken` if something holds it), for `start_api` to hand over."""
        if self._listener is None:
            self._listener = listen_on(self.host, self.port)

    def start_api(self, timeout: float = 60.0) -> None:
        self.claim_port()
        assert self._listener is not None
        fd = self._listener.fileno()
        try:
            self.api = self._spawn(
                "api", ["serve", "--fd", str(fd), "--host", self.host, "--port", str(self.port)], self.env(), pass_fds=(fd,)
            )
        finally:
            # The API holds the socket now; ours closes, so a dead API leaves the port refusing, not hanging.
            self._listener.close()
            self._listener = None
        self.wait_ready(timeout)

    def auth_headers(self) -> dict[str, str]:
        """/readyz takes either token when tokens are configured."""
        token = self.settings.token or self.settings.worker_token
        return {"Authorization": f"Bearer {token}"} if token else {}

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Until /readyz answers 200. Only our API process can answer: it holds the only listening socket on the port."""
        deadline = time.monotonic() + timeout
        while True:
            if self.api is not None and self.api.poll() is not None:
                raise RuntimeError(f"the API exited with {self.api.returncode}; see {self.logs / 'api.log'}:\n{self.log_tail('api')}")
            try:
                if httpx.get(self.url + "/readyz", headers=self.auth_headers(), timeout=2).status_code == 200:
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
        # Workers of one machine share its cores: each PoCL gets its share of threads, so N
        # workers do not run N x cores threads that preempt one another (unless set already).
        if "POCL_MAX_PTHREAD_COUNT" not in os.environ and "POCL_MAX_PTHREAD_COUNT" not in env:
            env["POCL_MAX_PTHREAD_COUNT"] = str(max(1, (os.cpu_count() or 1) // max(1, self.n_workers)))
        # numpy's BLAS threads spin for a while after scene setup and steal ~2 % from PoCL's.
        env.setdefault("OPENBLAS_NUM_THREADS", os.environ.get("OPENBLAS_NUM_THREADS", "1"))
        spec = _WorkerSpec(f"worker{n}", list(args), self.env(CLFARM_WORKER_ID=wid, **env), module)
        proc = self._spawn(spec.name, spec.args, spec.env, spec.module)
        self.workers.append(proc)
        self.worker_specs.append(spec)
        return proc

    # -- supervision ----------------------------------------------------------------------
    def supervise(self) -> list[tuple[int, int]]:
        """Start again the workers that died (non-zero exit); returns [(worker index, exit code)].

        A worker that died within a minute of the last deaths waits 0.5, 1, 2, ... up to 30 s
        before its restart, so a worker that cannot start does not spin.
        """
        restarted = []
        now = time.monotonic()
        for i, (proc, spec) in enumerate(zip(list(self.workers), list(self.worker_specs), strict=False)):
            code = proc.poll()
            if code is None or code == 0 or self._stopping.is_set():
                continue
            if not spec.not_before:
                spec.deaths = [t for t in spec.deaths if now - t < 60.0] + [now]
                spec.not_before = now + min(30.0, 0.5 * 2 ** (len(spec.deaths) - 1)) - 0.5
            if now < spec.not_before:
                continue
            with open_private(self.logs / f"{spec.name}.log", append=True) as f:
                f.write(f"--- clfarm: {spec.name} exited with {code}; restarting it\n".encode())
            self.workers[i] = self._spawn(spec.name, spec.args, spec.env, spec.module)
            spec.not_before, spec.started = 0.0, now
            self.restarts += 1
            restarted.append((i, code))
        return restarted

    def supervise_redis(self) -> int | None:
        """Start the private Redis again if its server died (kill -9, the OOM killer); returns its exit code.

        Its AOF holds the farm's state and its password is kept, so the API and the workers reconnect
        and the jobs go on (leases of tiles in hand run out and are taken over). Before, a dead
        server stayed dead: every job hung, the API answering 503, until someone stopped the farm.
        """
        redis = self.redis
        if redis is None or redis.proc is None or self._stopping.is_set():
            return None
        code = redis.proc.poll()
        if code is None:
            return None
        if redis.proc.stderr:
            redis.proc.stderr.close()
        redis.start()  # (the object holds the data directory's lock: it restarts its own server)
        self.restarts += 1
        return code

    def rotate_logs(self) -> list[Path]:
        """Each log file of the farm's processes past ``log_file_bytes`` copied to ``NAME.log.1`` (replacing the one
        before) and emptied in place; the files rotated. The processes keep writing to the same file: they hold it open
        in append mode, so their next line goes at its new end (logrotate's copytruncate; a line written between the
        copy and the truncation is lost). So a farm that runs for months keeps at most twice the cap per process."""
        cap = self.settings.log_file_bytes
        rotated = []
        try:
            logs = [p for p in self.logs.iterdir() if p.suffix == ".log"]
        except OSError:
            logs = []
        if self.redis is not None:
            logs.append(self.redis.dir / "redis.log")  # (the private Redis opens it for each line it writes)
        for log in logs:
            try:
                if not log.is_file() or log.stat().st_size <= cap:
                    continue
                with atomic_path(log.with_name(log.name + ".1")) as tmp:
                    shutil.copyfile(log, tmp)
                os.truncate(log, 0)
                rotated.append(log)
            except OSError as e:  # (a full disk: the next pass tries again)
                print(f"clfarm: rotating {log} failed: {e}", file=sys.stderr)
        return rotated

    def start_supervisor(
        self,
        interval: float = 0.5,
        on_restart: Callable[[int, int], None] | None = None,
        on_redis_restart: Callable[[int], None] | None = None,
    ) -> None:
        """Run `supervise_redis`, `supervise` and `rotate_logs` every ``interval`` seconds in a background thread until `stop`."""

        def loop() -> None:
            while not self._stopping.wait(interval):
                try:
                    code = self.supervise_redis()
                    if code is not None and on_redis_restart is not None:
                        on_redis_restart(code)
                    for i, code in self.supervise():
                        if on_restart is not None:
                            on_restart(i, code)
                    self.rotate_logs()
                except Exception as e:  # keep supervising; the next pass tries again
                    print(f"clfarm: supervising the workers failed: {e}", file=sys.stderr)

        self._supervisor = threading.Thread(target=loop, name="supervisor", daemon=True)
        self._supervisor.start()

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
        self._stopping.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout=5)
        for w in self.workers:
            if w.poll() is None:
                w.send_signal(signal.SIGTERM)
        for w in self.workers:
            self._terminate(w, timeout)
        self.stop_api(timeout)
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        if self.redis is not None:
            self.redis.stop()

    def __enter__(self) -> LocalFarm:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
