"""The worker process (`clfarm worker`): claim a tile, render it, upload it, repeat.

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
  lapses meanwhile, the fence makes the late upload harmless.
* SIGTERM (or SIGINT) releases the current tile at the next sample pass (it
  goes straight back to the queue, not counted as an attempt) and exits; a
  second one exits at once (the lease then hands the tile on).
"""

from __future__ import annotations

import logging
import os
import secrets
import signal
import socket
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field

import redis

from service.protocol.queue import Queue, Task, connect
from service.scene import tile_grid, validate_scene
from service.settings import Settings, get_settings

from .api_client import ApiClient, ApiRefused, GaveUp
from .assets import AssetSource
from .scene_cache import SceneCache

log = logging.getLogger("clfarm.worker")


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
    progress: str = ""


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
        self.uploading: _InFlight | None = None  # rendered, being uploaded
        self._upload_thread: threading.Thread | None = None
        self.device = None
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
        try:
            while not self.stopping.is_set():
                task, doorbell = self._claim()
                if task is None:
                    if doorbell is not None:
                        self._redis(lambda: self.queue.wait_for_work(doorbell, max(0.05, min(2.0, self.settings.lease_seconds / 2))))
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
    def _redis(self, fn, give_up_when_stopping: bool = True, patience: float | None = None):
        """Call fn until Redis answers; give up when stopping, or after ``patience`` seconds."""
        delay, start = 0.1, time.monotonic()
        while True:
            try:
                return fn()
            except (redis.ConnectionError, redis.TimeoutError, OSError) as e:
                if (give_up_when_stopping and self.stopping.is_set()) or (
                    patience is not None and time.monotonic() - start > patience
                ):
                    raise GaveUp(str(e)) from None
                log.warning("Redis unreachable (%s); retrying in %.1f s", e, delay)
                time.sleep(delay)
                delay = min(delay * 2, self.settings.backoff_max_seconds)

    def _claim(self) -> tuple[Task | None, str | None]:
        try:
            return self._redis(lambda: self.queue.claim(self.id))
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
            "tile": cur.task.tile if cur else "",
            "scenes_built": self.cache.builds,
        }

    def _lease_loop(self) -> None:
        while True:
            try:
                self.queue.heartbeat(self.id, self._info())
                for cur in (self.current, self.uploading):
                    if cur is not None:
                        self._renew(cur)
            except (redis.RedisError, OSError) as e:
                log.debug("lease thread: Redis unreachable (%s)", e)
            time.sleep(self.interval)

    def _renew(self, cur: _InFlight) -> None:
        status = self.queue.renew(self.id, cur.task, cur.progress)
        if status == "cancelled" and not cur.cancelled.is_set():
            log.info("job %s is no longer active: stopping tile %d", cur.task.job, cur.task.tile)
            cur.cancelled.set()
        elif status == "lost" and not cur.lost.is_set():
            log.warning("lost the lease on tile %d of job %s (taken over)", cur.task.tile, cur.task.job)
            cur.lost.set()

    # -- one task ---------------------------------------------------------------------------
    def _build(self, job_id: str, keep_trying):
        from .render import SceneRenderer

        scene = validate_scene(self.api.scene_json(job_id, keep_trying), self.settings.limits)
        assets = AssetSource(fetch=lambda sha: self.api.asset(sha, keep_trying))
        renderer = SceneRenderer(scene, assets, self.device)
        log.info("job %s: scene ready in %.2f s", job_id, renderer.prepare_seconds)
        return renderer, tile_grid(scene.film)

    def _run_task(self, task: Task) -> None:
        from .render import RenderCancelled

        cur = _InFlight(task)
        self.current = cur

        def should_stop() -> bool:
            return self.stopping.is_set() or cur.cancelled.is_set() or cur.lost.is_set()

        def on_pass(done: int, total: int) -> None:
            cur.progress = f"{done}/{total}"

        keep_trying = lambda: not should_stop()  # noqa: E731
        try:
            renderer, grid = self.cache.get(task.job, lambda: self._build(task.job, keep_trying))
            film = renderer.scene.film
            result = renderer.render_tile(grid[task.tile], should_stop=should_stop, on_pass=on_pass)
        except (RenderCancelled, GaveUp):
            self._give_back(cur)
            return
        except Exception as e:  # the tile failed; the queue decides between retry and failing the job
            self._fail(cur, e)
            return
        finally:
            self.current = None
        # Encode and upload in the background while the next tile renders (one upload
        # at a time): the device does not idle for the HTTP round trip. The lease
        # thread keeps renewing the uploading tile.
        self.wait_upload()
        self.uploading = cur
        self._upload_thread = threading.Thread(target=self._upload, args=(cur, result, film), name="upload", daemon=True)
        self._upload_thread.start()

    def wait_upload(self) -> None:
        if self._upload_thread is not None:
            self._upload_thread.join()
            self._upload_thread = None

    def _upload(self, cur: _InFlight, result, film) -> None:
        task = cur.task
        try:
            exr = result.to_exr_bytes(film.width, film.height)
            # Once rendered, keep trying through an API outage even while stopping:
            # only a lost lease or a cancelled job makes the result worthless.
            outcome = self.api.upload_tile(
                task.job, task.tile, task.fence, self.id, exr,
                keep_trying=lambda: not (cur.lost.is_set() or cur.cancelled.is_set()),
            )
            self.tiles_done += 1
            log.info("job %s tile %d: %s (%.2f s)", task.job, task.tile, outcome.get("status"), result.seconds)
        except GaveUp:
            self._give_back(cur)
        except ApiRefused as e:
            if e.status in (409, 410):
                log.info("job %s tile %d: result dropped (%s)", task.job, task.tile, e)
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
            log.info("job %s tile %d: released (%s)", cur.task.job, cur.task.tile, status)
        except (redis.RedisError, GaveUp) as e:
            log.warning("could not release tile %d of job %s (%s); its lease will hand it on", cur.task.tile, cur.task.job, e)

    def _fail(self, cur: _InFlight, e: Exception) -> None:
        task = cur.task
        error = f"{type(e).__name__}: {e}"
        log.error("job %s tile %d failed: %s", task.job, task.tile, error)
        lines = list(self.ring.lines) + traceback.format_exc().rstrip().splitlines()[-15:]
        self.cache.drop(task.job)  # a failed build or a broken renderer is not reused
        try:
            status = self._redis(lambda: self.queue.fail(self.id, task, error, lines))
            log.info("job %s tile %d: failure recorded (%s)", task.job, task.tile, status)
        except (redis.RedisError, GaveUp) as e2:
            log.error("could not record the failure of tile %d (%s); its lease will hand it on", task.tile, e2)


def run(settings: Settings | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    worker = Worker(settings)
    worker.install_signals()
    worker.run()


if __name__ == "__main__":
    run()
