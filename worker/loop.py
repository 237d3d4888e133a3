"""The worker process (`clfarm worker`): claim a task, render it, upload it, repeat.

A task is a tile, or a photon task of a photon-mapping job (trace one chunk of
one pass's photons and upload them; the queue hands out the job's gather tiles
only once every photon task is done). A gather tile's renderer fetches each
pass's photon map from the API once (`photon_source`) and keeps it with the
job's scene.

* Registers and heartbeats (id, host, device, compute units, current tile)
  from a lease thread that also renews the lease of the tile being rendered,
  a round every ``min(1 s, lease/4)`` from the start of the last (heartbeat,
  mark and renewals in one round trip, so a Redis whose replies come 0.3
  leases late still sees every lease renewed in time). A renew that finds the job cancelled, or the
  task taken over, stops the render at the next sample pass, so a cancel
  reaches a busy worker within about a second and frees it.
* Keeps the renderers (parsed scene, BVH, device buffers) of recent jobs in
  an LRU (`scene_cache`), so each job is prepared once per worker. A
  sequence's frames each get a renderer (`frame_renderers`) whose BVH comes
  from a cache keyed by geometry content, so a camera-only or material-only
  animation builds one BVH per worker (``bvh_builds`` in the heartbeat and
  the job), and a frame whose shapes moved refits it (``bvh_refits``); a
  frame that differs from the previous one only in the camera takes its
  renderer's device buffers whole, one whose materials or lights changed
  uploads only the buffers that did (``scene_reuses``; ``frames_prepared``
  and ``prepare_seconds`` the others and the time: in the heartbeat and, as
  ``frames_reused``, ``frames_prepared``, ``prepare_seconds``, the job).
* Uploads finished tiles from a background thread while the next one
  renders (one upload in flight), so the device does not wait on HTTP; up
  to ``upload_batch_tiles`` finished tiles of a job go in one request (a
  tile waits about ``upload_batch_seconds`` for others, then the lease thread
  sends the batch even while the next tile renders), since each HTTP
  request costs more CPU than a small tile's handling. Each tile of a batch
  keeps its own lease until its upload is answered, and is answered on its
  own (a stale fence refuses that tile only); a worker killed with tiles
  waiting loses only their render time: their leases lapse and they are
  rendered again.
* Claims several small tiles at once (``claim_batch_seconds``): as many of the job's tiles as
  it expects to render in about that long at its last tile's pace (of one frame, in a
  sequence, so that a frame's renderer is made by one worker, not by each), in one claim
  script. Each keeps its own fence and lease, renewed by the lease thread until its upload is
  answered, so a worker killed with -9 loses only the render time of what it held (their
  leases lapse and they are rendered again); a stop, a drain or a disable gives back those not
  started, and one taken over or cancelled while it waited is given back unrendered; so does a
  job of a higher priority waiting (checked every ``PRIORITY_CHECK_SECONDS``), which then gets
  the next claim; where that claim gets nothing of the higher band (its work needs a tag this
  worker lacks, or blocklists it), the checks space out up to ``PRIORITY_CHECK_MAX_SECONDS``.
  A batch upload the API refuses as too large (413) goes in halves.
* Redis or the API being down never loses the tile in hand: every call backs
  off and retries, and the lease keeps being renewed where possible; if it
  lapses meanwhile, the fence makes the late upload harmless. A claim names
  the tasks still in hand (uploading, waiting to upload), so a worker never
  takes its own task over; after an outage of Redis itself the queue gives
  every live worker a lease to renew before anything is taken over.
* A task whose upload succeeded is no longer renewed (a renew racing the
  upload's answer hears 'done', not 'lost'): "lost the lease ... (taken
  over)" is logged only when another worker took the task over.
* SIGTERM (or SIGINT, or SIGHUP) releases the current tile at the next sample pass (it
  goes straight back to the queue, not counted as an attempt) and exits (0; 129 after a
  SIGHUP, so that a supervisor starts it again); a second one exits at once (the lease
  then hands the tile on).
* A task still running after ``tile_timeout_seconds``, or a tile whose render
  reports no sample pass for ``tile_stall_seconds`` (hung), stops being renewed
  and fails with that reason (an attempt; the job fails once they are used up,
  with "tile N exceeded tile_timeout_seconds" or "tile N made no progress").
  A render that reaches its next sample pass stops there and the worker goes
  on. The render runs in a thread of its own, so a kernel that does not return
  within a short grace is abandoned: the lease thread records the failure, and
  the worker drops its resident scenes, opens a fresh OpenCL context and queue
  and goes on with the next task (`hung_recoveries` counts these). After
  ``max_hung_recoveries`` of them (abandoned threads may still hold the device)
  the next one exits the process with code 75 (`EXIT_TASK_TIMEOUT`) for its
  supervisor (`clfarm up`, docker's restart policy, systemd) to start a fresh one.
* Tags (``worker_tags``, ``clfarm worker --tags``) go with every claim: the
  queue hands this worker only jobs whose required tags it has.
* Operators drain or disable a worker (`service.protocol.worker_control`):
  draining, it finishes the task in hand and its upload, then exits with code
  0; disabled, it gives the task in hand back at once and idles until enabled.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import logging
import math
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
from service.protocol.connection import unavailable_for_now
from service.protocol.queue import MAX_CLAIM_BATCH, Queue, Task, connect
from service.scene import tile_grid, validate_scene
from service.settings import Settings, get_settings
from service.worker_tags import parse_tags

from .api_client import ApiClient, ApiRefused, GaveUp
from .assets import AssetSource
from .bvh_sharing import SharingStats
from .frame_renderers import FrameRenderers, is_sequence
from .scene_cache import GeometryCache, SceneCache
from .task_log import TaskLogCapture

if TYPE_CHECKING:
    from .device import Device

log = logging.getLogger("clfarm.worker")

T = TypeVar("T")

PRIORITY_CHECK_SECONDS = 0.1  # how late a higher-priority job may see a worker's tiles claimed together go back
# A higher band's waiting task this worker cannot take (its job's tags, a blocklist) makes every check true: after
# a release whose claim got nothing of a higher band, the checks space out, doubling up to this (a batch lasts
# about claim_batch_seconds anyway, after which the claim goes by priority), instead of a release of the whole
# batch after every tile (each tile's claim and release events, over and over)
PRIORITY_CHECK_MAX_SECONDS = 5.0
EXIT_TASK_TIMEOUT = 75  # EX_TEMPFAIL: a task hung past tile_timeout_seconds; restart this worker
# 128 + SIGHUP, as a shell reports a process the hangup killed: the worker was not asked to stop by its operator (SIGTERM,
# a drain: exit 0), so a supervisor that restarts a failed worker (`clfarm up`, systemd's on-failure) starts it again.
EXIT_HANG_UP = 129
EXIT_ID_IN_USE = 78  # EX_CONFIG: another live worker has this worker's id (`Worker.check_id_free`)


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
class _Rendered:
    """A rendered task waiting for its upload."""

    cur: _InFlight
    send: Callable  # the task's own upload: send(keep_trying) -> the API's outcome
    seconds: float
    exr: Callable[[], bytes] | None  # a tile's EXR, for a batch upload (None: a photon task, uploaded alone)
    at: float = field(default_factory=time.monotonic)


@dataclass
class _InFlight:
    task: Task
    cancelled: threading.Event = field(default_factory=threading.Event)
    lost: threading.Event = field(default_factory=threading.Event)
    uploaded: threading.Event = field(default_factory=threading.Event)  # the API stored it: nothing left to renew
    timed_out: threading.Event = field(default_factory=threading.Event)
    started: float = field(default_factory=time.monotonic)
    last_progress: float = field(default_factory=time.monotonic)  # a sample pass done (or the scene ready)
    scene_ready: bool = False
    timeout_reason: str = ""  # why it timed out: "timeout" (tile_timeout_seconds) or "stall" (tile_stall_seconds)
    abandoned: threading.Event = field(default_factory=threading.Event)  # its render hung: the worker goes on without it
    grace_until: float = 0.0
    progress: str = ""
    samples: int = 0  # what the tile renders: pixels x spp (the worker's samples-per-second figure)
    _settled: bool = False
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def settle(self) -> bool:
        """True for the first caller only: the main thread when the render returns, or the
        lease thread giving up on a hung one; the other then leaves the task alone."""
        with self._lock:
            first, self._settled = not self._settled, True
            return first


class _ApiBvhShare:
    """The API's prepared-BVH store (worker/bvh_sharing.py's BvhShare): a fetch waits out an API
    outage for a few seconds at most (then the BVH is built here); a store, in the background, a minute."""

    FETCH_SECONDS, STORE_SECONDS = 10.0, 60.0

    def __init__(self, api: ApiClient, keep_trying: Callable[[], bool], max_bytes: int):
        self.api, self.keep_trying, self.max_bytes = api, keep_trying, max_bytes

    def _until(self, seconds: float) -> Callable[[], bool]:
        deadline = time.monotonic() + seconds
        return lambda: self.keep_trying() and time.monotonic() < deadline

    def fetch(self, key: str) -> memoryview | None:
        return self.api.prepared(key, self._until(self.FETCH_SECONDS), self.max_bytes)

    def store(self, key: str, parts: list[bytes | memoryview]) -> None:
        self.api.put_prepared(key, parts, self._until(self.STORE_SECONDS))


class Worker:
    def __init__(self, settings: Settings | None = None):
        self.settings = settings or get_settings()
        s = self.settings
        if not s.redis_url or not s.url:
            raise SystemExit("clfarm worker needs CLFARM_REDIS_URL and CLFARM_URL (the farm's Redis and API)")
        self.id = s.worker_id or f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(2)}"
        self.queue = Queue.from_settings(s, connect(s.redis_url))
        self.api = ApiClient(
            s.url,
            s.worker_token or s.token,
            s.asset_cache_dir,
            s.backoff_max_seconds,
            patience=s.api_patience_seconds,
            asset_cache_bytes=s.asset_cache_bytes,
        )
        self.cache: SceneCache = SceneCache(s.scene_cache_size)
        self.bvh_stats = SharingStats()
        self.geometry: GeometryCache = GeometryCache(2, s.bvh_refit_max_sah_ratio)  # sequences' BVHs by geometry content
        self.stopping = threading.Event()
        # an API call of a held task gave up after api_patience_seconds: claim nothing more until the API answers (`run`)
        self.api_unreachable = threading.Event()
        self.current: _InFlight | None = None  # being rendered
        self.queued: deque[_InFlight] = deque()  # claimed with the one rendering, not started yet (claim_batch_seconds)
        self.tile_seconds: dict[str, float] = {}  # the last tile's render time of each recent job (sizes a claim)
        self._priority_checked = 0.0  # when _higher_priority_waits last asked
        self._priority_spacing = PRIORITY_CHECK_SECONDS  # its spacing now (`_after_priority_release`)
        self._released_band: int | None = None  # the band of the tiles last given back for a higher one
        self.pending: list[_Rendered] = []  # rendered, waiting to be uploaded (a batch being gathered)
        self.uploading: list[_InFlight] = []  # rendered, being uploaded
        self._upload_thread: threading.Thread | None = None
        self._batch_lock = threading.Lock()  # pending and the start of an upload: the main and the lease thread
        self.device: Device | None = None
        self.interval = min(1.0, s.lease_seconds / 4)
        self.exit_code = 0  # the process's, once `run` returns (`install_signals`)
        self._slow_said = -math.inf  # when the lease thread last said that Redis is slow (`_say_slow`)
        self.ring = _Ring()
        logging.getLogger("clfarm").addHandler(self.ring)
        self._vanished: set[str] = set()  # jobs the API no longer knows, said once each
        self.task_log = TaskLogCapture()  # each task's own records, stored with its failure
        logging.getLogger().addHandler(self.task_log)
        self.tiles_done = 0
        self.tags = parse_tags(s.worker_tags, "worker_tags")
        self.mark: str | None = None  # the operator's control mark: draining, disabled (see service.protocol.worker_control)
        self.hung_recoveries = 0
        self.samples_rendered = 0
        self.render_seconds = 0.0
        self._still_bvh_builds = 0
        self.scene_reuses = 0  # sequence frames made from the previous frame's scene (camera only, or buffers updated: frame_renderers)
        self.frames_prepared = 0  # scenes and sequence frames prepared in full
        self.prepare_seconds = 0.0  # every preparation's seconds, summed (reused frames too)

    # -- process ----------------------------------------------------------------------
    def install_signals(self) -> None:
        """SIGTERM, SIGINT and SIGHUP stop the worker, its tile given back; after a SIGHUP it exits with
        `EXIT_HANG_UP` (`run`). A SIGHUP's default action killed it on the spot: its tile waited a lease and was
        charged an attempt, and a terminal closed or a `kill -HUP` (a reload, to most daemons) is no failure of it."""

        def on_signal(signum, _frame):
            if self.stopping.is_set():
                log.warning("second signal: exiting now")
                os._exit(1)
            log.info("signal %d: releasing the current tile and exiting", signum)
            if signum == signal.SIGHUP:
                self.exit_code = EXIT_HANG_UP
            self.stopping.set()

        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, on_signal)

    def run(self) -> None:
        from .device import default_device

        self.check_id_free()
        self.device = default_device()
        log.info("worker %s on %s", self.id, self.device.description())
        lease_thread = threading.Thread(target=self._lease_loop, name="lease", daemon=True)
        lease_thread.start()
        self.api.wait_ready(keep_trying=lambda: not self.stopping.is_set())
        idle_wait = max(0.05, min(2.0, self.settings.lease_seconds / 2))
        try:
            while not self.stopping.is_set():
                if self.queued:
                    if self.mark in ("draining", "disabled"):
                        self._release_queued()  # a drained or disabled worker keeps only the task in hand
                        continue
                    if self._higher_priority_waits():
                        self._released_band = _band(self.queued[0].task.stream)
                        self._release_queued()
                        continue
                    self._run_task(self.queued[0].task, self.queued.popleft())
                    continue
                if self.api_unreachable.is_set():
                    # (whatever this worker renders now, it could not hand in: the claimed tiles go back, for workers
                    # that reach the API, and nothing more is claimed until it answers)
                    self._release_queued()
                    self.api.wait_ready(keep_trying=lambda: not self.stopping.is_set())
                    log.info("the API answers again: claiming")
                    self.api_unreachable.clear()
                    continue
                tasks, doorbell, refused = self._claim()
                if refused == "draining":
                    self._drained()
                    break
                if not tasks:
                    self.flush_uploads()  # nothing more to batch them with for now
                    # idle: whatever the priority checks backed off from (`_after_priority_release`) is over; a check
                    # spaced out by an earlier job's untakeable or raced-for work must not delay the next job's
                    self._priority_spacing = PRIORITY_CHECK_SECONDS
                    if doorbell is not None:
                        self._redis(functools.partial(self.queue.wait_for_work, doorbell, idle_wait))
                    continue
                self._after_priority_release(tasks[0])
                self.queued.extend(_InFlight(t) for t in tasks[1:])  # renewed by the lease thread from now on
                self._priority_checked = time.monotonic()  # the claim found nothing of a higher priority
                self._run_task(tasks[0])
        except GaveUp:
            pass  # stopping while Redis or the API was down
        finally:
            self._release_queued()
            self.wait_upload()
            self.stopping.set()
            try:
                self.queue.deregister(self.id)
            except redis.RedisError:
                pass
            self.api.close()
            log.info("worker %s stopped", self.id)

    def check_id_free(self) -> None:
        """Exit (code `EXIT_ID_IN_USE`) if another live worker heartbeats under this worker's id.

        Two workers given one id (a copied config) merged into one row of the registry, each heartbeat
        overwriting the other's, their counts lost when either stopped and deregistered, and an operator's
        drain or disable reached both. A registration under the id from another process is waited on, before
        this worker's first heartbeat: it lapses (a lease without a heartbeat: a predecessor that died, a
        restart under its id) and this worker goes on, or it heartbeats again (a twin) and this one exits."""
        me = (socket.gethostname(), str(os.getpid()))
        try:
            first = self._redis(lambda: self.queue.registration(self.id))
            while first is not None and first[:2] != me:
                if self.stopping.wait(self.interval):
                    return
                seen = self._redis(lambda: self.queue.registration(self.id))
                if seen is None or seen[2] == first[2] and self._redis(self.queue.now) * 1000 - seen[2] >= self.queue.lease_ms:
                    return  # deregistered meanwhile, or silent for a lease: not alive
                if seen[2] != first[2]:
                    log.error(
                        "worker id %s is in use by a live worker (host %s, pid %s): give each worker its own id "
                        "(CLFARM_WORKER_ID); exiting with code %d",
                        self.id,
                        seen[0],
                        seen[1],
                        EXIT_ID_IN_USE,
                    )
                    raise SystemExit(EXIT_ID_IN_USE)
        except GaveUp:
            return  # stopping while Redis was down

    # -- Redis with backoff ----------------------------------------------------------------
    def _redis(self, fn: Callable[[], T], give_up_when_stopping: bool = True, patience: float | None = None) -> T:
        """Call fn until Redis answers (and does not refuse it for now: `unavailable_for_now`); give up when
        stopping, or after ``patience`` seconds.

        Backs off exponentially from 0.1 s, doubling up to ``backoff_max_seconds``."""
        start = time.monotonic()

        def give_up(_: tenacity.RetryCallState) -> bool:
            return (give_up_when_stopping and self.stopping.is_set()) or (patience is not None and time.monotonic() - start > patience)

        def log_retry(state: tenacity.RetryCallState) -> None:
            log.warning("Redis unreachable (%s); retrying in %.1f s", failure(state), next_sleep(state))

        def gave_up(state: tenacity.RetryCallState) -> NoReturn:
            raise GaveUp(str(failure(state))) from None

        retrying = tenacity.Retrying(
            # Also a Redis that answers but refuses for now (out of memory, MISCONF, read-only): it was a
            # ResponseError out of the claim that took the worker down, and the job waited for a restart.
            retry=tenacity.retry_if_exception(lambda e: isinstance(e, OSError) or unavailable_for_now(e)),
            stop=give_up,
            wait=exponential(0.1, self.settings.backoff_max_seconds),
            before_sleep=log_retry,
            retry_error_callback=gave_up,
        )
        return retrying(fn)

    def _held(self) -> list[Task]:
        """The tasks in hand besides the one rendering: their lapsed leases are renewed by a claim, not taken over."""
        held = [self.current, *self.queued, *(r.cur for r in self.pending), *self.uploading]
        return [cur.task for cur in held if cur is not None and not cur.uploaded.is_set()]

    def _claim(self) -> tuple[list[Task], str | None, str | None]:
        """A claim: one task, or with it more tiles of the job last rendered where its tiles are fast (`_claim_more`)."""
        more, job = self._claim_more()
        try:
            return self._redis(lambda: self.queue.claim_batch(self.id, more, job, held=self._held(), tags=self.tags))
        except GaveUp:
            return [], None, None

    def _claim_more(self) -> tuple[int, str]:
        """(how many more tiles the next claim may take, of which job): as many as render in about
        ``claim_batch_seconds`` at the last tile's pace of the job last rendered (none before its first tile)."""
        if not self.tile_seconds:
            return 0, ""
        job, seconds = next(reversed(self.tile_seconds.items()))
        budget = self.settings.claim_batch_seconds
        if budget <= 0 or seconds <= 0:
            return (0, "") if budget <= 0 else (MAX_CLAIM_BATCH - 1, job)
        return max(0, min(MAX_CLAIM_BATCH - 1, int(budget / seconds) - 1)), job

    def _higher_priority_waits(self) -> bool:
        """Whether a job of a higher priority than the tiles claimed together waits (checked every
        ``PRIORITY_CHECK_SECONDS`` at most): they go back, and the next claim takes its tile."""
        now = time.monotonic()
        if now - self._priority_checked < self._priority_spacing:
            return False
        self._priority_checked = now
        try:
            return self.queue.work_above(self.queued[0].task.stream)
        except redis.RedisError:
            return False  # the claim after these finds it

    def _after_priority_release(self, claimed: Task) -> None:
        """The claim after tiles went back for a higher band: it took that band's work (the checks stay
        `PRIORITY_CHECK_SECONDS` apart), or the same or a lower band's (the waiting work is not this worker's:
        they space out, up to `PRIORITY_CHECK_MAX_SECONDS`)."""
        if self._released_band is None:
            return
        futile = _band(claimed.stream) <= self._released_band
        self._priority_spacing = min(PRIORITY_CHECK_MAX_SECONDS, 2 * self._priority_spacing) if futile else PRIORITY_CHECK_SECONDS
        self._released_band = None

    def _release_queued(self) -> None:
        """Give back the tasks claimed with an earlier one and not started (stopping, draining, disabled):
        one call for them all, waiting out a Redis outage for ``lease_seconds`` at most (then their leases
        hand them on)."""
        waiting = [cur for cur in self.queued if not cur.lost.is_set()]
        self.queued.clear()
        if not waiting:
            return
        try:
            statuses = self._redis(
                lambda: [self.queue.release(self.id, cur.task) for cur in waiting],
                give_up_when_stopping=False,
                patience=self.settings.lease_seconds,
            )
            log.info("released %d tiles claimed and not started (%s)", len(waiting), ", ".join(sorted(set(statuses))))
        except (redis.RedisError, GaveUp) as e:
            log.warning("could not release %d tiles claimed and not started (%s); their leases will hand them on", len(waiting), e)

    def _drained(self) -> None:
        """Drained: the last upload finishes, the mark goes, the worker exits (code 0)."""
        self.wait_upload()
        log.info("worker %s drained: exiting", self.id)
        try:
            self._redis(lambda: self.queue.control_worker(self.id, "drained"), patience=self.settings.lease_seconds)
        except (redis.RedisError, GaveUp):
            pass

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
            "bvh_built": self.bvh_stats.built,
            "bvh_fetched": self.bvh_stats.fetched,
            "tags": ",".join(self.tags),
            "hung_recoveries": self.hung_recoveries,
            "samples_rendered": self.samples_rendered,
            "render_seconds": repr(self.render_seconds),
            "bvh_builds": self.geometry.builds + self._still_bvh_builds,
            "bvh_refits": self.geometry.refits,
            "scene_reuses": self.scene_reuses,
            "frames_prepared": self.frames_prepared,
            "prepare_seconds": repr(self.prepare_seconds),
        }

    def _lease_loop(self) -> None:
        while True:
            current = self.current
            if current is not None:
                try:
                    self._watch_timeout(current)
                except Exception:  # never let the lease thread die
                    log.exception("watching the timeout of %s failed", current.task.name)
            started = time.monotonic()
            try:
                # Every task this worker holds keeps its lease: one rendering, those claimed with it
                # and not started, those waiting for their upload (which may take long while the API
                # is down), those uploading; with the heartbeat and the operator's mark, in one round
                # trip (a slow Redis costs one reply's delay a round, not one per call).
                renewing = current if current is not None and not current.timed_out.is_set() and not current.uploaded.is_set() else None
                held = [cur for cur in [*self.queued, *(r.cur for r in self.pending), *self.uploading] if not cur.uploaded.is_set()]
                task, progress = (renewing.task, renewing.progress) if renewing is not None else (None, "")
                mark, status, statuses = self.queue.lease_round(self.id, self._info(), task, progress, [c.task for c in held])
                self._follow_mark(current, mark)
                if renewing is not None and status is not None:
                    self._renewed(renewing, status)
                for cur, st in zip(held, statuses, strict=True):
                    self._renewed(cur, st)
                self._say_slow(time.monotonic() - started)
                self._flush_stale_uploads()
            except (redis.RedisError, OSError) as e:
                log.debug("lease thread: Redis unreachable (%s)", e)
            # Rounds spaced from their starts: a slow reply shortens the wait, not the lease's margin.
            time.sleep(max(self.interval / 4, self.interval - (time.monotonic() - started)))

    def _say_slow(self, seconds: float) -> None:
        """A WARNING (once a minute at most) when a lease round took over a quarter of the lease: Redis answers so
        slowly that leases are at risk (a round over the lease loses this worker's tiles to others)."""
        lease = self.settings.lease_seconds
        now = time.monotonic()
        if seconds > lease / 4 and now - self._slow_said >= 60.0:
            self._slow_said = now
            log.warning(
                "Redis answered this worker's lease round in %.2f s (the lease is %g s): its tiles are taken over if that nears the lease",
                seconds,
                lease,
            )

    def _follow_mark(self, current: _InFlight | None, mark: str | None) -> None:
        """Follow the operator's mark (read in the lease round); disabled, the task being rendered stops at its next
        pass and goes back."""
        if mark != self.mark:
            log.info("worker %s: %s", self.id, mark or "enabled")
            self.mark = mark
        if mark == "disabled" and current is not None and not current.cancelled.is_set():
            log.info("worker disabled: giving back %s of job %s", current.task.name, current.task.job)
            current.cancelled.set()
        if mark == "disabled":
            for waiting in list(self.queued):  # given back by the main thread as it comes to them
                waiting.cancelled.set()

    # -- the per-task timeout ----------------------------------------------------------------
    def _timeout_message(self, cur: _InFlight) -> str:
        now = time.monotonic()
        if cur.timeout_reason == "stall":
            return (
                f"{cur.task.name} made no progress for {now - cur.last_progress:.1f} s "
                f"(tile_stall_seconds={self.settings.tile_stall_seconds:g}; hung) on worker {self.id}"
            )
        return (
            f"{cur.task.name} exceeded tile_timeout_seconds={self.settings.tile_timeout_seconds:g} "
            f"(running for {now - cur.started:.1f} s on worker {self.id})"
        )

    def _watch_timeout(self, cur: _InFlight) -> None:
        now = time.monotonic()
        if not cur.timed_out.is_set():
            if now - cur.started >= self.settings.tile_timeout_seconds:
                cur.timeout_reason = "timeout"
            elif cur.scene_ready and cur.task.kind == "tile" and now - cur.last_progress >= self.settings.tile_stall_seconds:
                # From the scene being ready (a build is bounded by tile_timeout_seconds alone); photon
                # tasks report no passes: only their run time is bounded.
                cur.timeout_reason = "stall"
            else:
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
        """The kernel did not return: record the failure; the main thread goes on with a fresh device
        context (`_recover_device`), or, past ``max_hung_recoveries``, let an upload in flight finish and exit."""
        if self.hung_recoveries < self.settings.max_hung_recoveries:
            message = self._timeout_message(cur)
            log.error("job %s: %s; abandoning its render and going on with a fresh device context", cur.task.job, message)
            try:
                self._fail(cur, TaskTimeout(message), with_traceback=False, give_up_when_stopping=False)
            finally:
                cur.abandoned.set()
            return
        try:
            message = self._timeout_message(cur)
            log.error(
                "job %s: %s; its kernel cannot be interrupted: exiting with code %d so that a supervisor " "restarts this worker",
                cur.task.job,
                message,
                EXIT_TASK_TIMEOUT,
            )
            self._fail(cur, TaskTimeout(message), with_traceback=False, give_up_when_stopping=False)
            with self._batch_lock:  # the finished tiles still waiting go before the exit
                if self.pending and (self._upload_thread is None or not self._upload_thread.is_alive()):
                    self._start_upload_locked()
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
        self._renewed(cur, self.queue.renew(self.id, cur.task, cur.progress))

    def _renewed(self, cur: _InFlight, status: str) -> None:
        """What a renew's answer means for the task: done (its upload's), cancelled (its job), lost (taken over)."""
        if status == "done" or cur.uploaded.is_set():
            cur.uploaded.set()  # the upload completed it while this renew was on its way
        elif status == "cancelled" and not cur.cancelled.is_set():
            log.info("job %s is no longer active: stopping %s", cur.task.job, cur.task.name)
            cur.cancelled.set()
        elif status == "gone" and not cur.lost.is_set():
            self._say_vanished(cur.task.job, "Redis has no record of it")
            cur.lost.set()  # nothing to give back: stopped, dropped
        elif status == "lost" and not cur.lost.is_set():
            log.warning("lost the lease on %s of job %s (taken over)", cur.task.name, cur.task.job)
            cur.lost.set()

    # -- one task ---------------------------------------------------------------------------
    def _build(self, job_id: str, keep_trying, cur: _InFlight):
        from .render import SceneRenderer

        def on_prepare(phase: str, step: int, steps: int) -> None:
            # Shown at once (not at the next lease renewal): the job's `preparing` stage
            # and a `preparing` event, so a long BVH build is visible as such.
            cur.progress = f"prep:{step}/{steps}:{phase}"
            try:
                self._renew(cur)
            except redis.RedisError as e:  # the lease thread keeps trying; the stage shows late
                log.warning("could not report the preparation of job %s: %s", job_id, e)

        scene = validate_scene(self.api.scene_json(job_id, keep_trying), self.settings.limits)
        assets = AssetSource(
            fetch=lambda sha: self.api.asset(sha, keep_trying), fetch_file=lambda sha: self.api.asset_file(sha, keep_trying)
        )
        share = _ApiBvhShare(self.api, keep_trying, self.settings.max_prepared_bytes) if self.settings.share_prepared else None
        if is_sequence(scene):  # each frame's renderer is made when its first tile comes
            assert self.device is not None
            photon_source_of = None
            if scene.integrator.type == "photon":  # each frame's maps, fetched by frame index
                photon_source_of = lambda i: lambda p: self._photon_pass(job_id, p, i)  # noqa: E731
            frames = FrameRenderers(
                job_id,
                scene,
                assets,
                self.device,
                self.geometry,
                self.settings.limits,
                photon_source_of=photon_source_of,
                bvh_share=share,
                bvh_stats=self.bvh_stats,
            )
            return frames, frames.grid
        photon_source = (lambda p: self._photon_pass(job_id, p)) if scene.integrator.type == "photon" else None
        renderer = SceneRenderer(
            scene, assets, self.device, photon_source=photon_source, on_prepare=on_prepare, bvh_share=share, bvh_stats=self.bvh_stats
        )
        log.info("job %s: scene ready in %.2f s", job_id, renderer.prepare_seconds)
        try:
            self.queue.observe("scene_prepare_seconds", renderer.prepare_seconds)
        except redis.RedisError as e:  # a figure lost is no reason to fail the tile
            log.debug("could not record the scene's preparation time (%s)", e)
        self._still_bvh_builds += 1
        self._count_bvh_build(job_id)
        self._count_preparation(job_id, renderer.prepare_seconds)
        return renderer, tile_grid(scene.film)

    def _count_bvh_build(self, job_id: str, refit: bool = False) -> None:
        """The job's ``bvh_builds`` or ``bvh_refits`` (a statistic: not worth waiting for Redis over)."""
        try:
            self.queue.count_bvh_build(job_id, refit=refit)
        except redis.RedisError as e:
            log.debug("could not count a BVH %s of job %s (%s)", "refit" if refit else "build", job_id, e)

    def _count_preparation(self, job_id: str, seconds: float, reused: bool = False) -> None:
        """A scene or frame prepared (or reused) for the job: the worker's and the job's figures (statistics too)."""
        self.prepare_seconds += seconds
        if reused:
            self.scene_reuses += 1
        else:
            self.frames_prepared += 1
        try:
            self.queue.count_preparation(job_id, seconds, reused=reused)
        except redis.RedisError as e:
            log.debug("could not count a preparation of job %s (%s)", job_id, e)

    def _photon_pass(self, job_id: str, pass_index: int, frame_index: int = 0):
        """A pass's photon map (of a sequence's frame ``frame_index``), fetched from the API (the
        renderer loads it once per job, or per frame)."""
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
        photons = photons_from_bytes(self.api.photon_pass(job_id, pass_index, keep_trying, frame_index))
        of = f" of frame index {frame_index}" if frame_index else ""
        log.info("job %s: photon map of pass %d%s fetched (%d photons)", job_id, pass_index, of, len(photons))
        return photons

    def _run_task(self, task: Task, cur: _InFlight | None = None) -> None:
        """Render the task (``cur``: its record since it was claimed with an earlier one) and queue its upload."""
        if self.pending and self.pending[0].cur.task.job != task.job:
            self.flush_uploads()  # a batch is one job's
        with self.task_log.task(_log_key(task)):
            self._run_task_logged(task, cur)

    def _run_task_logged(self, task: Task, waited: _InFlight | None) -> None:
        from .render import RenderCancelled

        cur = waited or _InFlight(task)
        if waited is not None:
            if waited.lost.is_set() or waited.cancelled.is_set():
                self._give_back(waited)  # taken over, or its job ended, while it waited: nothing to render
                return
            cur.started = cur.last_progress = time.monotonic()  # its timeouts count from its start
        self.current = cur

        def should_stop() -> bool:
            return self.stopping.is_set() or cur.cancelled.is_set() or cur.lost.is_set() or cur.timed_out.is_set()

        def on_pass(done: int, total: int) -> None:
            cur.progress = f"{done}/{total}"
            cur.last_progress = time.monotonic()

        keep_trying = lambda: not should_stop()  # noqa: E731
        mine = True
        try:
            try:
                send, seconds, exr = self._render_apart(cur, keep_trying, should_stop, on_pass)
            finally:
                self.current = None
                mine = cur.settle()
        except (RenderCancelled, GaveUp) as e:
            if not mine:
                self._after_hung(cur)
                return
            if cur.timed_out.is_set():
                self._fail(cur, TaskTimeout(self._timeout_message(cur)), with_traceback=False)
            else:
                if isinstance(e, GaveUp) and not should_stop():
                    self._api_lost(cur, "answer (the task's scene, assets or photons)")
                self._give_back(cur)
            return
        except Exception as e:  # the task failed; the queue decides between retry and failing the job
            if not mine:
                self._after_hung(cur)
            elif self.stopping.is_set():
                # A failure while the worker stops is no verdict on the task: a signal mid-build was seen to
                # fail PoCL's program build (its cache file's rename). Handed on uncharged, as a stop does;
                # a task that really fails fails again on the next worker, and is charged there.
                log.warning("job %s %s: %s: %s while stopping; released, not charged", task.job, task.name, type(e).__name__, e)
                self._give_back(cur)
            elif _job_unknown(e, task.job):
                self._drop_vanished(cur, e)
            elif _own_disk(e):
                # The worker's disk (full, read-only, over its file size limit) is no verdict on the job: the
                # tile goes back uncharged, for another worker, and this one pauses rather than claim it again
                # at once (no hot loop of claims while its disk stays full).
                log.warning(
                    "job %s %s: this worker's disk failed (%s: %s); released, not charged", task.job, task.name, type(e).__name__, e
                )
                self._give_back(cur)
                self.stopping.wait(OWN_DISK_PAUSE_SECONDS)
            else:
                self._fail(cur, e)
            return
        if not mine:
            self._after_hung(cur)
            return
        if exr is not None:
            self.tile_seconds.pop(task.job, None)
            self.tile_seconds[task.job] = seconds  # the most recent job last
            while len(self.tile_seconds) > 8:
                self.tile_seconds.pop(next(iter(self.tile_seconds)))
        # Encode and upload in the background while the next task renders (one upload
        # at a time): the device does not idle for the HTTP round trip. The lease
        # thread keeps renewing the tasks waiting and uploading.
        with self._batch_lock:
            self.pending.append(_Rendered(cur, send, seconds, exr))
            first = self.pending[0]
            full = (
                exr is None
                or len(self.pending) >= self.settings.upload_batch_tiles
                or time.monotonic() - first.at >= self.settings.upload_batch_seconds
            )
        if full:
            self.flush_uploads()

    def flush_uploads(self) -> None:
        """Start the upload of the tasks waiting (after the upload in flight ends), in one request where they are tiles."""
        while True:
            self._join_upload()  # the waiting tasks keep their leases meanwhile
            with self._batch_lock:
                if not self.pending:
                    return  # none, or the lease thread sent them meanwhile
                if self._upload_thread is None or not self._upload_thread.is_alive():
                    self._start_upload_locked()
                    return

    def _flush_stale_uploads(self) -> None:
        """From the lease thread: a batch whose first tile has waited ``upload_batch_seconds`` goes now, also while the
        next tile renders (a long or hung render must not hold finished tiles back); not while an upload is in flight
        (the lease thread never waits for one: the next tick tries again)."""
        with self._batch_lock:
            if not self.pending or time.monotonic() - self.pending[0].at < self.settings.upload_batch_seconds:
                return
            if self._upload_thread is not None and self._upload_thread.is_alive():
                return
            self._start_upload_locked()

    def _start_upload_locked(self) -> None:
        """The waiting tasks become one upload, in a thread of its own (the caller holds _batch_lock; none in flight)."""
        batch = list(self.pending)
        self.uploading = [r.cur for r in batch]
        self.pending = []
        self._upload_thread = threading.Thread(target=self._upload_batch, args=(batch,), name="upload", daemon=True)
        self._upload_thread.start()

    def _render_apart(self, cur: _InFlight, keep_trying, should_stop, on_pass):
        """Build (once per job) and render the task in a thread of its own; (send, seconds).

        The main thread waits for it, or stops waiting once the lease thread has
        abandoned a hung render (`_abandon_hung`): that thread may never return, so
        it works on the scene cache and device of its start, which the worker replaces.
        """
        from .render import RenderCancelled

        task, cache = cur.task, self.cache
        outcome: dict = {}

        def body() -> None:
            with self.task_log.task(_log_key(task)):  # this thread's records are the task's too (its tile log)
                body_logged()

        def body_logged() -> None:
            try:
                renderer, grid = cache.get(task.job, lambda: self._build(task.job, keep_trying, cur))
                if isinstance(renderer, FrameRenderers):
                    renderer = self._frame_renderer(renderer, task)
                cur.last_progress = time.monotonic()  # the scene is ready: the no-progress clock starts here
                cur.scene_ready = True
                if task.kind == "photon":
                    outcome["value"] = self._trace_photons(renderer, task, should_stop)
                else:
                    outcome["value"] = self._render_tile(renderer, grid, task, should_stop, on_pass)
                    tile = grid[task.tile % len(grid)]  # a sequence's task n is tile n % len(grid) of its frame
                    cur.samples = tile.width * tile.height * renderer.scene.integrator.spp
            except BaseException as e:  # handed to the main thread as it was raised
                outcome["error"] = e

        thread = threading.Thread(target=body, name=f"render {task.job} {task.name}", daemon=True)
        thread.start()
        while thread.is_alive() and not cur.abandoned.is_set():
            thread.join(0.05)
        if cur.abandoned.is_set() and thread.is_alive():
            raise RenderCancelled(f"{task.name} abandoned (hung)")
        if "error" in outcome:
            raise outcome["error"]
        return outcome["value"]

    def _after_hung(self, cur: _InFlight) -> None:
        """The lease thread gave up on this task (and recorded its failure): recover the device, go on."""
        cur.abandoned.wait()  # it has recorded the failure (or is exiting the process)
        self._recover_device()

    def _recover_device(self) -> None:
        """A fresh OpenCL context and queue, and no resident scenes (their buffers live on the old context)."""
        from .device import open_device

        self.hung_recoveries += 1
        builds = self.cache.builds
        self.cache = SceneCache(self.settings.scene_cache_size)
        self.cache.builds = builds  # scenes_built counts this process's builds
        geometry_builds, geometry_refits = self.geometry.builds, self.geometry.refits
        self.geometry = GeometryCache(2, self.settings.bvh_refit_max_sah_ratio)  # its BVHs live on the old context too
        self.geometry.builds, self.geometry.refits = geometry_builds, geometry_refits
        try:
            self.device = open_device(self.settings)
        except Exception:
            log.exception("a fresh device context could not be opened: exiting with code %d", EXIT_TASK_TIMEOUT)
            os._exit(EXIT_TASK_TIMEOUT)
        log.info("worker %s: fresh device context after a hung render (%d so far)", self.id, self.hung_recoveries)

    def _frame_renderer(self, frames: FrameRenderers, task: Task):
        """The renderer of the frame a sequence's tile or photon task belongs to (its BVH counted when built)."""
        frame = frames.photon_frame_of(task.tile) if task.kind == "photon" else frames.frame_of(task.tile)[0]
        before, refits, reuses = self.geometry.builds, self.geometry.refits, frames.scene_reuses
        prepared, seconds = frames.frames_prepared, frames.prepare_seconds
        renderer = frames.renderer(frame)
        if frames.scene_reuses > reuses or frames.frames_prepared > prepared:  # (not when the frame's renderer was kept)
            self._count_preparation(task.job, frames.prepare_seconds - seconds, reused=frames.scene_reuses > reuses)
        if self.geometry.builds > before:
            self._count_bvh_build(task.job)
        if self.geometry.refits > refits:
            self._count_bvh_build(task.job, refit=True)
        return renderer

    def _render_tile(self, renderer, grid, task: Task, should_stop, on_pass):
        film = renderer.scene.film
        # The job's current round: samples [0, spp), or [old spp, new spp) after a refine (service/refine.py).
        # (None: the job is gone; its upload will be told so.)
        samples = task.samples or self._redis(lambda: self.queue.sample_range(task.job))  # read with the claim
        # A sequence's task n is tile n % len(grid) of its frame (a still's n is below len(grid)).
        result = renderer.render_tile(grid[task.tile % len(grid)], should_stop=should_stop, on_pass=on_pass, samples=samples)

        def exr() -> bytes:
            return result.to_exr_bytes(film.width, film.height)

        def send(keep_trying):
            return self.api.upload_tile(task.job, task.tile, task.fence, self.id, exr(), keep_trying=keep_trying)

        return send, result.seconds, exr

    def _trace_photons(self, renderer, task: Task, should_stop):
        from service.protocol.photons import photon_task_of

        from .photon_map import photons_to_bytes
        from .render import RenderCancelled

        if should_stop():
            raise RenderCancelled(f"{task.name} stopped before tracing")
        integ = renderer.scene.integrator
        frame_index, pass_index, chunk = photon_task_of(task.tile, integ.passes, integ.photon_tasks)  # (a still's frame index: 0)
        t0 = time.perf_counter()
        photons = renderer.trace_photons(pass_index, chunk)
        seconds = time.perf_counter() - t0

        def send(keep_trying):
            npy = photons_to_bytes(photons)
            return self.api.upload_photons(task.job, pass_index, chunk, task.fence, self.id, npy, seconds, keep_trying, frame_index)

        return send, seconds, None

    def wait_upload(self) -> None:
        """Upload what waits, and wait for the uploads to end."""
        self.flush_uploads()
        self._join_upload()

    def _join_upload(self) -> None:
        upload = self._upload_thread  # kept (not reset): the lease thread may start the next one meanwhile
        if upload is not None:
            upload.join()

    def _upload_batch(self, batch: list[_Rendered]) -> None:
        try:
            if len(batch) == 1 or any(r.exr is None for r in batch):
                for r in batch:
                    with self.task_log.task(_log_key(r.cur.task)):
                        self._upload_logged(r.cur, functools.partial(r.send, _worth_it([r.cur])), r.seconds)
            else:
                self._upload_tiles(batch)
        finally:
            for r in batch:
                self.task_log.pop(_log_key(r.cur.task))  # ended (a failure took its lines already)
            self.uploading = []

    def _upload_tiles(self, batch: list[_Rendered]) -> None:
        """A batch of one job's tiles in one request, each tile's outcome handled as its own upload's."""
        first = batch[0].cur.task
        try:
            exrs = [r.exr() for r in batch if r.exr is not None]
            outcomes = self.api.upload_tiles(
                first.job,
                self.id,
                [(r.cur.task.tile, r.cur.task.fence, exr) for r, exr in zip(batch, exrs, strict=True)],
                _worth_it([r.cur for r in batch]),
            )
            if len(outcomes) != len(batch):
                raise RuntimeError(f"the API answered {len(outcomes)} outcomes for a batch of {len(batch)} tiles")
        except Exception as e:  # the whole request: each tile as if its own upload had met it
            if isinstance(e, ApiRefused) and e.status == 413 and len(batch) > 1:
                # over the API's max_upload_bytes together (a batch of many claimed tiles): halves, each its own request
                for part in (batch[: len(batch) // 2], batch[len(batch) // 2 :]):
                    self._upload_part(part)
                return
            for r in batch:
                with self.task_log.task(_log_key(r.cur.task)):
                    self._upload_logged(r.cur, _raiser(e), r.seconds)
            return
        for r, outcome in zip(batch, outcomes, strict=True):
            with self.task_log.task(_log_key(r.cur.task)):
                self._upload_logged(r.cur, functools.partial(_outcome, outcome), r.seconds)

    def _upload_part(self, part: list[_Rendered]) -> None:
        """Part of a batch the API refused as too large: one tile as its own upload, more as a smaller batch."""
        if len(part) > 1:
            self._upload_tiles(part)
            return
        (r,) = part
        with self.task_log.task(_log_key(r.cur.task)):
            self._upload_logged(r.cur, functools.partial(r.send, _worth_it([r.cur])), r.seconds)

    def _upload_logged(self, cur: _InFlight, send: Callable[[], dict], seconds: float) -> None:
        task = cur.task
        try:
            # Once rendered, keep trying through an API outage even while stopping:
            # only a lost lease or a cancelled job makes the result worthless.
            outcome = send()
            cur.uploaded.set()
            self.tiles_done += 1
            if task.kind == "tile":
                self.samples_rendered += cur.samples
                self.render_seconds += seconds
            log.info("job %s %s: %s (%.2f s)", task.job, task.name, outcome.get("status"), seconds)
        except GaveUp:
            if not (cur.lost.is_set() or cur.cancelled.is_set() or self.stopping.is_set()):
                self._api_lost(cur, "take its result")
            self._give_back(cur)
        except ApiRefused as e:
            if e.status in (409, 410):
                log.info("job %s %s: result dropped (%s)", task.job, task.name, e)
                self._give_back(cur)
            elif _job_unknown(e, task.job):
                self._drop_vanished(cur, e)
            else:
                self._fail(cur, e)
        except Exception as e:
            self._fail(cur, e)

    def _drop_vanished(self, cur: _InFlight, e: BaseException) -> None:
        """The API no longer knows the task's job (a Redis restarted without its data, the job deleted):
        the task is dropped, not failed (a failure would go to a queue entry that is gone too). Said once a job."""
        task = cur.task
        self.task_log.pop(_log_key(task))
        self.cache.drop(task.job)
        self._say_vanished(task.job, str(e))
        with contextlib.suppress(redis.RedisError):
            self.queue.release(self.id, task)  # (when its queue entry is still there: a job deleted, not lost)

    def _say_vanished(self, job: str, why: str) -> None:
        if job not in self._vanished:
            self._vanished.add(job)
            causes = "deleted, or Redis restarted without its data"
            log.warning("job %s no longer exists on the farm (%s: %s): its tasks are dropped", job, why, causes)

    def _api_lost(self, cur: _InFlight, what: str) -> None:
        """The API did not ``what`` for api_patience_seconds while this worker held ``cur`` (a worker cut off from the
        API while Redis answers kept its tiles for ever, renewing their leases): the task goes back (the caller's
        `_give_back`) for a worker that reaches the API, and `run` claims nothing more until the API answers."""
        log.warning(
            "job %s %s: the API did not %s for api_patience_seconds=%g: given back for another worker; claiming nothing "
            "more until the API answers",
            cur.task.job,
            cur.task.name,
            what,
            self.settings.api_patience_seconds,
        )
        self.api_unreachable.set()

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
        own = self.task_log.pop(_log_key(task))  # what this task logged, and nothing else
        if with_traceback:
            trace = traceback.format_exc().rstrip().splitlines()
            lines += trace[-15:]
            own += trace
        if not isinstance(e, TaskTimeout):
            self.cache.drop(task.job)  # a failed build or a broken renderer is not reused

        def report() -> str:
            # The attempt's log first: it is there when the failure (and the job's end) is seen.
            self.queue.store_task_log(task.job, task.kind, task.tile, task.attempt, self.id, error, own)
            return self.queue.fail(self.id, task, error, lines)

        try:
            status = self._redis(
                report,
                give_up_when_stopping=give_up_when_stopping,
                patience=None if give_up_when_stopping else self.settings.lease_seconds,
            )
            log.info("job %s %s: failure recorded (%s)", task.job, task.name, status)
        except (redis.RedisError, GaveUp) as e2:
            log.error("could not record the failure of %s (%s); its lease will hand it on", task.name, e2)


def _job_unknown(e: BaseException, job: str) -> bool:
    """Whether ``e`` is the API's 404 for the job itself ("job J not found", "job J has no tile N"),
    not one of a wrong URL (which is the farm's setup: failed and charged as before)."""
    return isinstance(e, ApiRefused) and e.status == 404 and f"job {job} " in str(e)


OWN_DISK_PAUSE_SECONDS = 5.0
"""How long a worker whose own disk failed a task waits before it claims again."""
_OWN_DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG})


def _own_disk(e: BaseException) -> bool:
    """Whether ``e`` (or what it was raised from) is this machine's disk: full, over quota, read-only,
    or a file over RLIMIT_FSIZE. A task touches no disk but the worker's own (its caches, temporary
    files): the job's data comes over HTTP, so such an error is never the job's."""
    seen = 0
    while e is not None and seen < 8:
        if isinstance(e, OSError) and e.errno in _OWN_DISK_ERRNOS:
            return True
        e = e.__cause__ or e.__context__  # type: ignore[assignment]
        seen += 1
    return False


def _worth_it(curs: list[_InFlight]) -> Callable[[], bool]:
    """keep_trying of an upload: while one of its tasks is neither lost nor cancelled (not stopping: they are rendered;
    the API client's api_patience_seconds bounds it: then the tiles go back to the queue)."""
    return lambda: any(not (c.lost.is_set() or c.cancelled.is_set()) for c in curs)


def _outcome(answer: dict) -> dict:
    """A batch's answer for one tile, as its own upload would have returned it (or raised)."""
    if answer.get("status") == "refused":
        raise ApiRefused(int(answer.get("error") or 422), str(answer.get("detail")))
    return answer


def _raiser(e: Exception) -> Callable[[], dict]:
    def send() -> dict:
        raise e

    return send


def _band(stream: str) -> int:
    """The priority band of a task stream (``...:tasks:050``: Queue.work_above reads it the same way)."""
    return int(stream.rsplit(":", 1)[1])


def _log_key(task: Task) -> tuple[str, str, int, str]:
    """One attempt of one task (the fence tells attempts apart)."""
    return (task.job, task.kind, task.tile, task.fence)


def run(settings: Settings | None = None) -> None:
    from service.logging_setup import configure_logging

    configure_logging(settings or get_settings())
    worker = Worker(settings)
    worker.install_signals()
    worker.run()
    if worker.exit_code:
        raise SystemExit(worker.exit_code)


if __name__ == "__main__":
    run()
