"""A sequence's frames assembled one by one, as soon as each frame's tiles are done.

The queue answers ``frame`` to the upload that completes a frame's last tile
(`service.protocol.frames`); that API instance assembles the frame in its
assembly thread: the frame's tiles (task ``index * frame_tiles + tile``) are
added in grid order, as for a still, and the image is written as
``frames/<k>.exr`` (k the scene frame number), with the metadata of
``scene_at(scene, k)``. Then `frame_done` records it and the ``frame`` event
says ``done``.

A done frame's preview ``frames/<k>.png`` is made on its first GET
(`frame_preview_png`, from the frame's tiles, as the live preview is) and kept:
a sequence whose previews nobody looks at does not pay a PNG per frame (about
4 ms of the API's CPU per 128² frame, docs/farm-overhead.md). An assembly
removes the frame's kept preview first (a retried frame's old one), under the
preview lock that a preview being made holds too, so no preview of the tiles
before an assembly outlives it.

The job's single finalize (every tile done) assembles every frame not
recorded yet — one whose assembler died, one whose tile file was lost (those
tiles go back to the queue, as a still's do) — and only then ends the job:
whatever happened to one API, the job ends with every frame written.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

from .. import __version__, render_cache
from ..atomicfile import private_dir, write_atomic
from ..imaging.assemble import FilmAccumulator
from ..imaging.exr import write_frame
from ..imaging.preview import png_bytes
from ..jobs import Job
from ..protocol.frames import FrameClock
from ..protocol.queue import Queue
from ..protocol.tile_result import TileResult
from ..scene import Scene, tile_grid
from ..scene.timeline import scene_at
from ..settings import Settings
from ..storage import JobDeleted, Storage

log = logging.getLogger("clfarm.api.assembly")


def accumulator_key(job_id: str, index: int) -> str:
    """The preview LRU's key of a sequence's frame (a still's is its job id)."""
    return f"{job_id}/{index}"


class FrameAssembly:
    """The per-frame half of `Assembler` (mixed in: the attributes and methods below are its)."""

    queue: Queue
    storage: Storage
    settings: Settings
    _lock: threading.Lock
    _preview_lock: threading.Lock
    _pool: ThreadPoolExecutor
    _previews: OrderedDict[tuple[str, int], FilmAccumulator]

    def scene(self, job_id: str) -> Scene | None:
        raise NotImplementedError

    def tiles(self, job_id: str) -> list | None:
        raise NotImplementedError

    def _accumulator(self, job_id: str, scene: Scene, first_sample: int = 0) -> FilmAccumulator:
        raise NotImplementedError

    def frame_tiles(self, job_id: str) -> int:
        grid = self.tiles(job_id)
        return len(grid) if grid else 0

    def assemble_frame_soon(self, job_id: str, index: int) -> None:
        self._pool.submit(self._assemble_frame_logged, job_id, index)

    def _assemble_frame_logged(self, job_id: str, index: int) -> None:
        try:
            clock = self.queue.frame_clock(job_id)
            if clock is not None:
                missing = self.assemble_frame(job_id, clock, index)
                if missing:  # the job's finalize sends them back to the queue
                    log.warning(
                        "job %s frame index %d: tile results %s are missing; the finalize renders them again", job_id, index, missing
                    )
        except JobDeleted:  # deleted while the frame was assembled
            log.info("job %s was deleted while its frame index %d was assembled", job_id, index)
        except Exception:  # the job's finalize assembles it again, and fails the job if it fails again
            log.exception("assembling frame index %d of job %s failed", index, job_id)

    def assemble_frame(self, job_id: str, job: Job | FrameClock, index: int) -> list[int]:
        """Write frame ``index``'s image and record it; the tile tasks whose results are missing.
        ``job``: the job, or its `FrameClock` (which also carries the clock's reading)."""
        scene = self.scene(job_id)
        if scene is None:
            return []
        grid = tile_grid(scene.film)
        first = index * len(grid)
        missing = []
        frame = job.frame_start + index * job.frame_step
        with self._preview_lock:
            self.storage.frame_preview_path(job_id, frame).unlink(missing_ok=True)  # a retried frame's old preview
            acc = self._accumulator(accumulator_key(job_id, index), scene)
            for tile in grid:
                if tile.index in acc.tiles_added:
                    continue
                path = self.storage.tile_path(job_id, first + tile.index)
                if not path.is_file():
                    missing.append(first + tile.index)
                    continue
                acc.add(TileResult.read_exr(path))
            if missing:
                return missing
            image = acc.image()
        if isinstance(job, FrameClock):
            seconds = max(0.0, job.now - job.started)
        else:
            seconds = max(0.0, self.queue.now() - (job.running_at or job.created_at))
        with self.storage.into_job(job_id):
            private_dir(self.storage.frame_image_path(job_id, frame).parent)
            write_frame(self.storage.frame_image_path(job_id, frame), image, self._frame_scene(scene, frame), seconds, __version__)
        self.queue.frame_done(job_id, index)
        with self._lock:
            self._previews.pop((accumulator_key(job_id, index), 0), None)
        return []

    def _frame_scene(self, scene: Scene, frame: int) -> Scene:
        return scene_at(scene, frame, self.settings.limits)

    def finalize_sequence(self, job_id: str, scene: Scene, job: Job) -> None:
        """Every tile is done: write the frames not written yet, then end the job."""
        marks = self.queue.frame_marks(job_id)
        missing: list[int] = []
        for index in range(job.frames):
            frame = job.frame_start + index * job.frame_step
            if f"a:{index}" in marks and self.storage.frame_image_path(job_id, frame).is_file():
                continue
            missing += self.assemble_frame(job_id, job, index)
            self.queue.extend_assembly(job_id)
        if missing:
            log.warning("job %s: tile results %s are missing from storage; rendering them again", job_id, missing)
            self.queue.reopen_tiles(job_id, missing)
            return
        started = job.running_at or job.created_at
        if self.queue.finish_assembly(job_id, max(0.0, self.queue.now() - started)):
            render_cache.remember(self.queue, scene, job)

    def frame_preview_png(self, job_id: str, job: Job, index: int, keep: bool = False) -> bytes | None:
        """The preview of frame ``index``: its tiles done so far. ``keep`` (the frame is done):
        also stored as the frame's preview, which later GETs serve as a file."""
        scene = self.scene(job_id)
        if scene is None:
            return None
        ft = len(tile_grid(scene.film))
        tasks = list(range(index * ft, index * ft + ft))
        with self._preview_lock:
            acc = self._accumulator(accumulator_key(job_id, index), scene)
            states = self.queue.task_states(job_id, "tile", tasks)
            for n, state in zip(tasks, states, strict=False):
                path = self.storage.tile_path(job_id, n)
                if state == "done" and (n - index * ft) not in acc.tiles_added and path.is_file():
                    acc.add(TileResult.read_exr(path))
            png = png_bytes(acc.image())
            if keep and len(acc.tiles_added) == ft:
                frame = job.frame_start + index * job.frame_step
                with self.storage.into_job(job_id):
                    write_atomic(self.storage.frame_preview_path(job_id, frame), png, durable=False)
                with self._lock:  # later GETs read the file
                    self._previews.pop((accumulator_key(job_id, index), 0), None)
            return png
