"""Turning stored tile results into the final frame and the live preview.

`finalize(job)` runs once per job: in the API instance whose tile upload made
the job's last tile done (the queue hands that instance the ``finalize``
outcome), or later in whichever instance `recover()` hands a job whose
assembler vanished. Tiles are added in index order so that the sums are
those of an in-process render. A tile file that has gone missing sends that
tile back to the queue instead of failing the job.

A job that becomes done is recorded in its owner's render cache
(`service.render_cache`), so that submitting the same scene again answers
with it.

The preview of a running job keeps one `FilmAccumulator` per job (a few jobs,
least recently used) and adds only the tiles finished since the last look.
A refined job's accumulator is per round (keyed by its first sample) and
starts from the stored sums of the samples before it (`service.refine`).

A failed assembly fails the job with the reason, which clients read: the
server's paths in it are replaced by ``<path>`` (the log has them). Redis
going away mid-assembly is not a failure of the job: the assembly is left to
`recover`, once the guard lapses.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import redis

from .. import __version__, refine, render_cache
from ..imaging.assemble import FilmAccumulator
from ..imaging.exr import write_frame
from ..imaging.preview import png_bytes, write_png
from ..protocol.connection import QueueUnavailable, refusal
from ..protocol.queue import Queue
from ..protocol.tile_result import TileResult
from ..scene import Scene, tile_grid, validate_scene
from ..settings import Settings
from ..storage import JobDeleted, Storage
from .frame_assembly import FrameAssembly, accumulator_key
from .redaction import Redactor

log = logging.getLogger("clfarm.api.assembly")

TRANSIENT_REDIS_ERRORS = (redis.ConnectionError, redis.TimeoutError, redis.exceptions.ReadOnlyError, QueueUnavailable)
"""Errors that say Redis is unreachable for now, not that the job cannot be assembled (BusyLoadingError,
Redis loading its AOF after a restart, is a ConnectionError)."""

TRANSIENT_TRIES = 5
"""Assemblies of one job in a row that a Redis error may cut short before the job fails with it (each
try after the first needs Redis answering the recovery loop: one that keeps failing is no outage)."""


class Assembler(FrameAssembly):
    def __init__(self, queue: Queue, storage: Storage, settings: Settings, previews: int = 8):
        self.queue = queue
        self.storage = storage
        self.settings = settings
        self._scenes: OrderedDict[str, Scene] = OrderedDict()
        self._grids: OrderedDict[str, list] = OrderedDict()
        self._previews: OrderedDict[tuple[str, int], FilmAccumulator] = OrderedDict()  # (job or frame key, first sample)
        self._previews_max = previews
        self._lock = threading.Lock()
        self._preview_lock = threading.Lock()  # one preview build at a time: accumulators are not thread-safe
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="assemble")
        self._redact = Redactor(storage.root)
        self._interrupted: dict[str, int] = {}  # job -> assemblies in a row cut short by a Redis error

    # -- scenes -------------------------------------------------------------------------
    def scene(self, job_id: str) -> Scene | None:
        """The job's validated scene (parsed once per API process)."""
        with self._lock:
            if job_id in self._scenes:
                self._scenes.move_to_end(job_id)
                return self._scenes[job_id]
        text = self.storage.scene_text(job_id)
        if text is None:
            return None
        scene = validate_scene(text, self.settings.limits)
        with self._lock:
            self._scenes[job_id] = scene
            while len(self._scenes) > 32:
                self._scenes.popitem(last=False)
        return scene

    def tiles(self, job_id: str) -> list | None:
        """The job's tile grid (computed once per job: it is per-upload work otherwise)."""
        with self._lock:
            grid = self._grids.get(job_id)
        if grid is None:
            scene = self.scene(job_id)
            if scene is None:
                return None
            grid = tile_grid(scene.film)
            with self._lock:
                self._grids[job_id] = grid
                while len(self._grids) > 32:
                    self._grids.popitem(last=False)
        return grid

    def forget(self, job_id: str) -> None:
        with self._lock:
            self._interrupted.pop(job_id, None)  # (a job deleted after an interrupted assembly)
            self._scenes.pop(job_id, None)
            self._grids.pop(job_id, None)
            # the job's rounds (job_id, first sample), a sequence's frames ("job_id/frame", 0)
            for key in [k for k in self._previews if k[0] == job_id or k[0].startswith(job_id + "/")]:
                self._previews.pop(key)

    # -- the final frame --------------------------------------------------------------------
    def finalize_soon(self, job_id: str) -> None:
        self._pool.submit(self._finalize_logged, job_id)

    def _finalize_logged(self, job_id: str) -> None:
        try:
            self.finalize(job_id)
            self._interrupted.pop(job_id, None)
        except JobDeleted:  # done, then deleted before its preview was written: nothing is left to write it for
            log.info("job %s was deleted while it was assembled", job_id)
            self._interrupted.pop(job_id, None)
        except Exception as e:
            if not isinstance(e, TRANSIENT_REDIS_ERRORS) and refusal(e) is None:  # (refusal: out of memory, MISCONF...)
                log.exception("assembling job %s failed", job_id)  # a failed assembly fails the job, with the reason
                self._abort(job_id, f"assembling the frame failed: {e}")
                return
            # Redis went away (killed, restarting, loading its AOF, failing over) mid-assembly: nothing
            # is wrong with the job. Its guard lapses after a lease and `recover` assembles it again
            # (which it can only do with Redis answering), unless that keeps failing the same way.
            times = self._interrupted[job_id] = self._interrupted.get(job_id, 0) + 1
            if times < TRANSIENT_TRIES:
                log.warning("assembling job %s was interrupted by Redis (%s): it is assembled again once Redis is back", job_id, e)
                return
            self._abort(job_id, f"assembling the frame failed {times} times on a Redis error: {e}")

    def _abort(self, job_id: str, message: str) -> None:
        self._interrupted.pop(job_id, None)
        try:
            self.queue.abort_assembly(job_id, self._redact(message))
        except Exception:
            log.exception("could not record the failure of job %s (its guard will lapse and it will be retried)", job_id)

    def finalize(self, job_id: str) -> None:
        began = time.perf_counter()
        scene = self.scene(job_id)
        job = self.queue.get_job(job_id, tiles=False)
        if scene is None or job is None:
            return
        if job.frames > 1:
            self.finalize_sequence(job_id, scene, job)
            return
        scene = refine.refined_scene(self.storage, job_id, scene, job)
        missing = []
        with self._preview_lock:
            # Tiles uploaded to this API are in the accumulator already; after a restart
            # (or for tiles another API instance stored) they are read from storage.
            acc = self._accumulator(job_id, scene, job.first_sample)
            for k, tile in enumerate(t for t in tile_grid(scene.film) if t.index not in acc.tiles_added):
                path = self.storage.tile_path(job_id, tile.index)
                if not path.is_file():
                    missing.append(tile.index)
                    continue
                acc.add(TileResult.read_exr(path))
                if k % 64 == 63:
                    self.queue.extend_assembly(job_id)
            if missing:
                log.warning("job %s: tile results %s are missing from storage; rendering them again", job_id, missing)
                self.queue.reopen_tiles(job_id, missing)
                return
            image = acc.image()
        started = job.running_at or job.created_at
        seconds = max(0.0, self.queue.now() - started)
        # With film.denoise the denoised layer is written with it (Open Image Denoise, in this thread).
        with self.storage.into_job(job_id):
            write_frame(self.storage.image_path(job_id), image, scene, seconds, __version__)
        if self.queue.finish_assembly(job_id, seconds):
            render_cache.remember(self.queue, scene, job)  # the owner's next submit of this scene is answered with it
            self._observe_done(job.created_at, time.perf_counter() - began)
        # The stored preview comes after "done" (it is not the result): until it exists,
        # GET preview.png assembles one from the tiles, which are kept.
        with self.storage.into_job(job_id):
            write_png(self.storage.preview_path(job_id), image)
        with self._lock:
            self._previews.pop((job_id, job.first_sample), None)

    def _observe_done(self, created_at: float, assembly_seconds: float) -> None:
        """The job's duration and its assembly time into /metrics (once: only the finishing call gets here)."""
        try:
            self.queue.observe("assembly_seconds", assembly_seconds)
            self.queue.observe("job_seconds", self.queue.now() - created_at)
        except Exception:  # a figure lost is no reason to fail a finished job
            log.exception("recording the metrics of a finished job failed")

    def recover(self) -> list[str]:
        """Assemble the jobs whose assembler vanished; returns their ids."""
        jobs = self.queue.recover_assembly()
        for job_id in jobs:
            log.info("job %s: taking over its assembly", job_id)
            self._finalize_logged(job_id)
        self._drop_settled_interruptions()
        return jobs

    def _drop_settled_interruptions(self) -> None:
        """Forget the interrupted counts of jobs no longer assembling: deleted, or assembled (or failed)
        by another API instance's recovery, which this one never hears of (they grew without bound)."""
        ids = list(self._interrupted)
        for job_id, state in zip(ids, self.queue.job_states(ids), strict=True):
            if state != "assembling":
                self._interrupted.pop(job_id, None)

    # -- the preview -------------------------------------------------------------------------
    def preview_png(self, job_id: str, total: int) -> bytes | None:
        scene = self.scene(job_id)
        if scene is None:
            return None
        samples = self.queue.sample_range(job_id)
        with self._preview_lock:
            acc = self._accumulator(job_id, scene, samples[0] if samples else 0)
            for n in self.queue.done_tiles(job_id, total):
                path = self.storage.tile_path(job_id, n)
                if n not in acc.tiles_added and path.is_file():
                    acc.add(TileResult.read_exr(path))
            return png_bytes(acc.image())

    def _accumulator(self, job_id: str, scene: Scene, first_sample: int = 0) -> FilmAccumulator:
        """The in-memory film of the job's round from ``first_sample`` (LRU; a sequence's frames by
        `accumulator_key`, which refine never rounds); the caller holds the preview lock."""
        key = (job_id, first_sample)
        with self._lock:
            acc = self._previews.pop(key, None)
        if acc is None:
            acc = FilmAccumulator(scene.film)
            refine.load_base(acc, self.storage, job_id, first_sample)
        with self._lock:
            self._previews[key] = acc
            while len(self._previews) > self._previews_max:
                self._previews.popitem(last=False)
        return acc

    def add_tiles(self, job_id: str, results: list[tuple[TileResult, int | None]]) -> None:
        """Tiles just stored and completed ((result, frame index)): into the job's film now, so that
        assembly at the end only divides and writes (and live previews need not re-read them); a
        sequence's tiles into their frames' films. A batch upload's tiles under one hold of the
        preview lock and one look-up of each film."""
        scene = self.scene(job_id)
        if scene is None:
            return
        with self._preview_lock:
            films: dict[tuple[str, int], FilmAccumulator] = {}
            for result, frame_index in results:
                key = job_id if frame_index is None else accumulator_key(job_id, frame_index)
                first = result.sample_range[0] if result.sample_range else 0
                acc = films.get((key, first))
                if acc is None:
                    acc = films[key, first] = self._accumulator(key, scene, first)
                acc.add(result)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=False)
