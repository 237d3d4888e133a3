"""The worker process (`clfarm worker`): claim a task, render it, upload it, repeat.

A task is a tile, or a photon task of a photon-mapping job (trace one chunk of
one pass's photons and upload them; the queue hands out the job's gather tiles
only once every photon task is done). A gather tile's renderer fetches each
pass's photon map from the API once (`photon_source`) and keeps it with the
job's scene.

* Registers and heartbeats (id, host, device, compute units, current tile)
  from a lease thread that also renews the lease of the tile being rendered,
  every ``min(1 s, lease/4)``. A renew that finds the job cancelled, or the
  task taken over, stops the render at the next sample pass, so a cancel
  reaches a busy worker within about a second and frees it.
* Keeps the renderers (parsed scene, BVH, device buffers) of recent jobs in
  an LRU (`scene_cache`), so each job is prepared once per worker.
* Uploads a finished tile from a background thread while the next one
  renders (one upload in flight), so the device does not wait on HTTP.
* Redis or the API being down never loses the tile in hand: every call backs
  off and retries, and the lease keeps being renewed where possible; if it
  lapses meanwhile, the fence makes the late upload harmless. A claim names
  the tasks still in hand (uploading, waiting to upload), so a worker never
  takes its own task over; after an outage of Redis itself the queue gives
  every live worker a lease to renew before anything is taken over.
* A task whose upload succeeded is no longer renewed (a renew racing the
  upload's answer hears 'done', not 'lost'): "lost the lease ... (taken
  over)" is logged only when another worker took the task over.
* SIGTERM (or SIGINT) releases the current tile at the next sample pass (it
  goes straight back to the queue, not counted as an attempt) and exits; a
  second one exits at once (the lease then hands the tile on).
* A task still running after ``tile_timeout_seconds`` stops being renewed and
  fails (an attempt; the job fails once they are used up, with "tile N
  exceeded tile_timeout_seconds"). A render that reaches its next sample pass
  stops there and the worker goes on; a kernel that does not return within a
  short grace cannot be interrupted, so the lease thread records the failure
  and exits the process with code 75 (`EXIT_TASK_TIMEOUT`) for its supervisor
  (`clfarm up`, docker's restart policy, systemd) to start a fresh one.
"""

from __future__ import annotations

import functools
import logging
import os
import secrets
import signal
import socket
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NoReturn, TypeVar

import redis
import tenacity

from service.backoff import exponential, failure, next_sleep
from service.protocol.queue import Queue, Task, connect
from service.scene import tile_grid, validate_scene
from service.settings import Settings, get_settings

from .api_client import ApiClient, ApiRefused, GaveUp
from .assets import AssetSource
from .scene_cache import SceneCache

if TYPE_CHECKING:
    from .device import Device

log = logging.getLogger("clfarm.worker")

T = TypeVar("T")

EXIT_TASK_TIMEOUT = 75  # EX_TEMPFAIL: a task hung past tile_timeout_seconds; restart this worker


class TaskTimeout(RuntimeError):
    """A task ran past tile_timeout_seconds."""


class _Ring(logging.Handler):
    """The last log lines of this worker: they travel with a tile failure to the job's log."""

    def __init__(self, size: int = 50):
        super().__init__(logging.INFO)
        self.lines: deque[str] = deque(maxlen=size)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(self.format(record))


@dataclass
class _InFlight:
    task: Task
    cancelled: threading.Event = field(default_factory=threading.Event)
    lost: threading.Event = field(default_factory=threading.Event)
    uploaded: threading.Event = field(default_factory=threading.Event)  # the API stored it: nothing left to renew
    timed_out: threading.Event = field(default_factory=threading.Event)
    started: float = field(default_factory=time.monotonic)
    grace_until: float = 0.0
    progress: str = ""
    _settled: bool = False
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def settle(self) -> bool:
        """True for the first caller only: the main thread when the render returns, or the
        lease thread giving up on a hung one; the other then leaves the task alone."""
        with self._lock:
            first, self._settled = not self._settled, True
            return first


class Worker:
    def __init__(self, settings: Settings | None = None):
        self.settings = settings or get_settings()
        s = self.settings
        if not s.redis_url or not s.url:
            raise SystemExit("clfarm worker needs CLFARM_REDIS_URL and CLFARM_URL (the farm's Redis and API)")
        self.id = s.worker_id or f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(2)}"
        self.queue = Queue.from_settings(s, connect(s.redis_url))
        self.api = ApiClient(s.url, s.worker_token or s.token, s.asset_cache_dir, s.backoff_max_seconds)
        self.cache: SceneCache = SceneCache(s.scene_cache_size)
        self.stopping = threading.Event()
        self.current: _InFlight | None = None  # being rendered
        self.waiting: _InFlight | None = None  # rendered, waiting for the previous upload to finish
        self.uploading: _InFlight | None = None  # rendered, being uploaded
        self._upload_thread: threading.Thread | None = None
        self.device: Device | None = None
        self.interval = min(1.0, s.lease_seconds / 4)
        self.ring = _Ring()
        logging.getLogger("clfarm").addHandler(self.ring)
        self.tiles_done = 0

    # -- process ----------------------------------------------------------------------
    def install_signals(self) -> None:
        def on_signal(signum, _frame):
            if self.stopping.is_set():
                log.warning("second signal: exiting now")
                os._exit(1)
            log.info("signal %d: releasing the current tile and exiting", signum)
            self.stopping.set()

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)

    def run(self) -> None:
        from .device import default_device

        self.device = default_device()
        log.info("worker %s on %s", self.id, self.device.description())
        lease_thread = threading.Thread(target=self._lease_loop, name="lease", daemon=True)
        lease_thread.start()
        self.api.wait_ready(keep_trying=lambda: not self.stopping.is_set())
        idle_wait = max(0.05, min(2.0, self.settings.lease_seconds / 2))
        try:
            while not self.stopping.is_set():
                task, doorbell = self._claim()
                if task is None:
                    if doorbell is not None:
                        self._redis(functools.partial(self.queue.wait_for_work, doorbell, idle_wait))
                    continue
                self._run_task(task)
        except GaveUp:
            pass  # stopping while Redis or the API was down
        finally:
            self.wait_upload()
            self.stopping.set()
            try:
                self.queue.deregister(self.id)
            except redis.RedisError:
                pass
            self.api.close()
            log.info("worker %s stopped", self.id)

    # -- Redis with backoff ----------------------------------------------------------------
    def _redis(self, fn: Callable[[], T], give_up_when_stopping: bool = True, patience: float | None = None) -> T:
        """Call fn until Redis answers; give up when stopping, or after ``patience`` seconds.

        Backs off exponentially from 0.1 s, doubling up to ``backoff_max_seconds``."""
        start = time.monotonic()

        def give_up(_: tenacity.RetryCallState) -> bool:
            return (give_up_when_stopping and self.stopping.is_set()) or (patience is not None and time.monotonic() - start > patience)

        def log_retry(state: tenacity.RetryCallState) -> None:
            log.warning("Redis unreachable (%s); retrying in %.1f s", failure(state), next_sleep(state))

        def gave_up(state: tenacity.RetryCallState) -> NoReturn:
            raise GaveUp(str(failure(state))) from None

        retrying = tenacity.Retrying(
            retry=tenacity.retry_if_exception_type((redis.ConnectionError, redis.TimeoutError, OSError)),
            stop=give_up,
            wait=exponential(0.1, self.settings.backoff_max_seconds),
            before_sleep=log_retry,
            retry_error_callback=gave_up,
        )
        return retrying(fn)

    def _held(self) -> list[Task]:
        """The tasks in hand besides the one rendering: their lapsed leases are renewed by a claim, not taken over."""
        return [cur.task for cur in (self.current, self.waiting, self.uploading) if cur is not None and not cur.uploaded.is_set()]

    def _claim(self) -> tuple[Task | None, str | None]:
        try:
            return self._redis(lambda: self.queue.claim(self.id, held=self._held()))
        except GaveUp:
            return None, None

    # -- the lease thread ---------------------------------------------------------------------
    def _info(self) -> dict:
        cur = self.current
        return {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "device": self.device.description() if self.device else "",
            "compute_units": self.device.compute_units if self.device else "",
            "job": cur.task.job if cur else "",
            "tile": cur.task.tile if cur and cur.task.kind == "tile" else "",
            "photon_task": cur.task.tile if cur and cur.task.kind == "photon" else "",
            "scenes_built": self.cache.builds,
        }

    def _lease_loop(self) -> None:
        while True:
            current = self.current
            if current is not None:
                try:
                    self._watch_timeout(current)
                except Exception:  # never let the lease thread die
                    log.exception("watching the timeout of %s failed", current.task.name)
            try:
                self.queue.heartbeat(self.id, self._info())
                if current is not None and not current.timed_out.is_set():
                    self._renew(current)
                # Every task this worker holds keeps its lease: one rendering, one waiting
                # for the upload ahead of it (which may take long while the API is down), one uploading.
                for held in (self.waiting, self.uploading):
                    if held is not None:
                        self._renew(held)
            except (redis.RedisError, OSError) as e:
                log.debug("lease thread: Redis unreachable (%s)", e)
            time.sleep(self.interval)

    # -- the per-task timeout ----------------------------------------------------------------
    def _timeout_message(self, cur: _InFlight) -> str:
        return (
            f"{cur.task.name} exceeded tile_timeout_seconds={self.settings.tile_timeout_seconds:g} "
            f"(running for {time.monotonic() - cur.started:.1f} s on worker {self.id})"
        )

    def _watch_timeout(self, cur: _InFlight) -> None:
        now = time.monotonic()
        if now - cur.started < self.settings.tile_timeout_seconds:
            return
        if not cur.timed_out.is_set():
            # Stop renewing; a render that reaches its next sample pass stops there.
            log.error("job %s: %s; stopping it", cur.task.job, self._timeout_message(cur))
            cur.grace_until = now + 2 * self.interval
            cur.timed_out.set()
            return
        if now < cur.grace_until or not cur.settle():
            return
        self._abandon_hung(cur)

    def _abandon_hung(self, cur: _InFlight) -> None:
        """The kernel did not return: record the failure, let an upload in flight finish, exit."""
        try:
            message = self._timeout_message(cur)
            log.error(
                "job %s: %s; its kernel cannot be interrupted: exiting with code %d so that a supervisor " "restarts this worker",
                cur.task.job,
                message,
                EXIT_TASK_TIMEOUT,
            )
            self._fail(cur, TaskTimeout(message), with_traceback=False, give_up_when_stopping=False)
            upload = self._upload_thread
            if upload is not None:
                upload.join(timeout=max(1.0, self.settings.lease_seconds / 2))
            try:
                self.queue.deregister(self.id)
            except redis.RedisError:
                pass
        finally:
            for handler in logging.getLogger().handlers + logging.getLogger("clfarm").handlers:
                handler.flush()
            os._exit(EXIT_TASK_TIMEOUT)

    def _renew(self, cur: _InFlight) -> None:
        if cur.uploaded.is_set():
            return  # done: its entry is acked, there is no lease left to keep
        status = self.queue.renew(self.id, cur.task, cur.progress)
        if status == "done" or cur.uploaded.is_set():
            cur.uploaded.set()  # the upload completed it while this renew was on its way
        elif status == "cancelled" and not cur.cancelled.is_set():
            log.info("job %s is no longer active: stopping %s", cur.task.job, cur.task.name)
            cur.cancelled.set()
        elif status == "lost" and not cur.lost.is_set():
            log.warning("lost the lease on %s of job %s (taken over)", cur.task.name, cur.task.job)
            cur.lost.set()

    # -- one task ---------------------------------------------------------------------------
    def _build(self, job_id: str, keep_trying):
        from .render import SceneRenderer

        scene = validate_scene(self.api.scene_json(job_id, keep_trying), self.settings.limits)
        assets = AssetSource(fetch=lambda sha: self.api.asset(sha, keep_trying))
        photon_source = (lambda p: self._photon_pass(job_id, p)) if scene.integrator.type == "photon" else None
        renderer = SceneRenderer(scene, assets, self.device, photon_source=photon_source)
        log.info("job %s: scene ready in %.2f s", job_id, renderer.prepare_seconds)
        return renderer, tile_grid(scene.film)

    def _photon_pass(self, job_id: str, pass_index: int):
        """A pass's photon map, fetched from the API (the renderer loads it once per job)."""
        from .photon_map import photons_from_bytes

        cur = self.current
        if cur is None:
            keep_trying = lambda: not self.stopping.is_set()  # noqa: E731
        else:
            keep_trying = lambda: not (
                self.stopping.is_set()
                or cur.cancelled.is_set()  # noqa: E731
                or cur.lost.is_set()
                or cur.timed_out.is_set()
            )
        photons = photons_from_bytes(self.api.photon_pass(job_id, pass_index, keep_trying))
        log.info("job %s: photon map of pass %d fetched (%d photons)", job_id, pass_index, len(photons))
        return photons

    def _run_task(self, task: Task) -> None:
        from .render import RenderCancelled

        cur = _InFlight(task)
        self.current = cur

        def should_stop() -> bool:
            return self.stopping.is_set() or cur.cancelled.is_set() or cur.lost.is_set() or cur.timed_out.is_set()

        def on_pass(done: int, total: int) -> None:
            cur.progress = f"{done}/{total}"

        keep_trying = lambda: not should_stop()  # noqa: E731
        mine = True
        try:
            try:
                renderer, grid = self.cache.get(task.job, lambda: self._build(task.job, keep_trying))
                if task.kind == "photon":
                    send, seconds = self._trace_photons(renderer, task, should_stop)
                else:
                    send, seconds = self._render_tile(renderer, grid, task, should_stop, on_pass)
            finally:
                self.current = None
                mine = cur.settle()
        except (RenderCancelled, GaveUp):
            if not mine:
                return  # the lease thread gave up on this task and is exiting the process
            if cur.timed_out.is_set():
                self._fail(cur, TaskTimeout(self._timeout_message(cur)), with_traceback=False)
            else:
                self._give_back(cur)
            return
        except Exception as e:  # the task failed; the queue decides between retry and failing the job
            if mine:
                self._fail(cur, e)
            return
        if not mine:
            return
        # Encode and upload in the background while the next task renders (one upload
        # at a time): the device does not idle for the HTTP round trip. The lease
        # thread keeps renewing the uploading task.
        self.waiting = cur
        try:
            self.wait_upload()
        finally:
            self.waiting = None
        self.uploading = cur
        self._upload_thread = threading.Thread(target=self._upload, args=(cur, send, seconds), name="upload", daemon=True)
        self._upload_thread.start()

    def _render_tile(self, renderer, grid, task: Task, should_stop, on_pass):
        film = renderer.scene.film
        # The job's current round: samples [0, spp), or [old spp, new spp) after a refine (service/refine.py).
        # (None: the job is gone; its upload will be told so.)
        samples = self._redis(lambda: self.queue.sample_range(task.job))
        result = renderer.render_tile(grid[task.tile], should_stop=should_stop, on_pass=on_pass, samples=samples)

        def send(keep_trying):
            exr = result.to_exr_bytes(film.width, film.height)
            return self.api.upload_tile(task.job, task.tile, task.fence, self.id, exr, keep_trying=keep_trying)

        return send, result.seconds

    def _trace_photons(self, renderer, task: Task, should_stop):
        from .photon_map import photons_to_bytes
        from .render import RenderCancelled

        if should_stop():
            raise RenderCancelled(f"{task.name} stopped before tracing")
        pass_index, chunk = divmod(task.tile, renderer.scene.integrator.photon_tasks)
        t0 = time.perf_counter()
        photons = renderer.trace_photons(pass_index, chunk)
        seconds = time.perf_counter() - t0

        def send(keep_trying):
            npy = photons_to_bytes(photons)
            return self.api.upload_photons(task.job, pass_index, chunk, task.fence, self.id, npy, seconds, keep_trying)

        return send, seconds

    def wait_upload(self) -> None:
        if self._upload_thread is not None:
            self._upload_thread.join()
            self._upload_thread = None

    def _upload(self, cur: _InFlight, send, seconds: float) -> None:
        task = cur.task
        try:
            # Once rendered, keep trying through an API outage even while stopping:
            # only a lost lease or a cancelled job makes the result worthless.
            outcome = send(lambda: not (cur.lost.is_set() or cur.cancelled.is_set()))
            cur.uploaded.set()
            self.tiles_done += 1
            log.info("job %s %s: %s (%.2f s)", task.job, task.name, outcome.get("status"), seconds)
        except GaveUp:
            self._give_back(cur)
        except ApiRefused as e:
            if e.status in (409, 410):
                log.info("job %s %s: result dropped (%s)", task.job, task.name, e)
                self._give_back(cur)
            else:
                self._fail(cur, e)
        except Exception as e:
            self._fail(cur, e)
        finally:
            self.uploading = None

    def _give_back(self, cur: _InFlight) -> None:
        if cur.lost.is_set():
            return  # another worker owns it now
        try:
            status = self._redis(
                lambda: self.queue.release(self.id, cur.task), give_up_when_stopping=False, patience=self.settings.lease_seconds
            )
            log.info("job %s %s: released (%s)", cur.task.job, cur.task.name, status)
        except (redis.RedisError, GaveUp) as e:
            log.warning("could not release %s of job %s (%s); its lease will hand it on", cur.task.name, cur.task.job, e)

    def _fail(self, cur: _InFlight, e: Exception, with_traceback: bool = True, give_up_when_stopping: bool = True) -> None:
        task = cur.task
        error = f"{type(e).__name__}: {e}"
        log.error("job %s %s failed: %s", task.job, task.name, error)
        lines = list(self.ring.lines)
        if with_traceback:
            lines += traceback.format_exc().rstrip().splitlines()[-15:]
        if not isinstance(e, TaskTimeout):
            self.cache.drop(task.job)  # a failed build or a broken renderer is not reused
        try:
            status = self._redis(
                lambda: self.queue.fail(self.id, task, error, lines),
                give_up_when_stopping=give_up_when_stopping,
                patience=None if give_up_when_stopping else self.settings.lease_seconds,
            )
            log.info("job %s %s: failure recorded (%s)", task.job, task.name, status)
        except (redis.RedisError, GaveUp) as e2:
            log.error("could not record the failure of %s (%s); its lease will hand it on", task.name, e2)


def run(settings: Settings | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    worker = Worker(settings)
    worker.install_signals()
    worker.run()


if __name__ == "__main__":
    run()
