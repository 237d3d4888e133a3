"""A sequence's frames in the queue: frames × tiles as one job's tile tasks.

A job of F frames of T tiles each has F·T tile tasks; task ``n`` is tile
``n % T`` of frame index ``n // T`` (scene frame ``frame_start + index *
frame_step``). The job hash carries ``frames``, ``frame_start``,
``frame_step`` and ``frame_tiles`` (T; a still has none and is exactly the job
it always was). Tasks are enqueued frame by frame at submit, and a priority's
stream is FIFO, so workers take frame 1's tiles before frame 2's within the
job's priority (a retried tile goes to the back, as for a still).

The completion script that makes a frame's last tile done answers ``frame``
(once per frame: ``c:<index>`` in ``p:job:<id>:frames``) and emits a
``frame`` event (``state: assembling``); the API that got it assembles that
frame at once (image and preview) and reports it with `frame_done`
(``a:<index>``, ``frames_done``, event ``state: done``). The job's single
finalize, when every tile is done, assembles whatever frames are not yet
written (an API that died mid-frame, a reopened tile) and then ends the job,
so a frame's fault guarantees are the job's.

``retry_frame`` renders one frame again (its unfinished tiles, or all of them
when it is done); a failed or cancelled job goes back to that state once the
frame is through (``resume_state``).
"""

from __future__ import annotations

from collections import Counter
from typing import Any, NamedTuple, cast

from ..jobs import FrameInfo, FrameState, Job, TileCounts, TileInfo, TileState
from .records import ms_to_s, task_fields


def sequence_fields(frames: range, frame_tiles: int) -> dict[str, Any]:
    """The job hash fields of a sequence (a still: only its frame number, when it is not 1)."""
    if len(frames) <= 1:
        return {} if frames.start == 1 else {"frame_start": frames.start}
    return {"frames": len(frames), "frame_start": frames.start, "frame_step": frames.step, "frame_tiles": frame_tiles}


def frame_state(counts: TileCounts, assembled: bool) -> FrameState:
    if counts.done == counts.total:
        return FrameState.done if assembled else FrameState.assembling
    if counts.rendering:
        return FrameState.rendering
    if counts.total and counts.waiting == counts.total:  # (a photon sequence's frame: its photons are being traced)
        return FrameState.photons
    if counts.failed:
        return FrameState.failed
    if counts.cancelled:
        return FrameState.cancelled
    return FrameState.rendering if counts.done else FrameState.queued


def frame_infos(job: Job, tiles_hash: dict, marks: dict, indices: list[int] | None = None, with_tiles: bool = False) -> list[FrameInfo]:
    """The frames ``indices`` (all by default) of a job, from its tile hash and :frames marks."""
    ft = job.frame_tiles or job.counts.total
    out = []
    for i in range(job.frames) if indices is None else indices:
        tiles = None
        if with_tiles:
            tiles = [TileInfo(**{**task_fields(tiles_hash, i * ft + t), "index": t}) for t in range(ft)]
            states = Counter(TileState(t.state).value for t in tiles)
        else:  # the counts only: the state fields, not a model per tile (a page of the listing reads 50 000)
            states = Counter(tiles_hash.get(f"s:{i * ft + t}") or TileState.queued.value for t in range(ft))
        counts = TileCounts(total=ft, **{s.value: states.get(s.value, 0) for s in TileState})
        assembled = marks.get(f"a:{i}")
        if job.frames == 1:  # a still: its image is the job's
            assembled = "1" if job.done_at else None
        out.append(
            FrameInfo(
                frame=job.frame_start + i * job.frame_step,
                index=i,
                state=frame_state(counts, bool(assembled)),
                counts=counts,
                assembled_at=ms_to_s(marks.get(f"a:{i}")) or (job.done_at if job.frames == 1 else None),
                tiles=tiles,
            )
        )
    return out


def frame_index(job: Job, frame: int) -> int | None:
    """The index of scene frame ``frame`` in the job, or None when it renders no such frame."""
    off = frame - job.frame_start
    if off < 0 or off % job.frame_step:
        return None
    i = off // job.frame_step
    return i if i < job.frames else None


class FrameClock(NamedTuple):
    """What a frame's assembly reads of its job (`Frames.frame_clock`): the frame numbering,
    when the job started (running, else created; s), and the Redis clock now (s)."""

    frame_start: int
    frame_step: int
    started: float
    now: float


class Frames:
    """The queue's operations on a sequence's frames (mixed into `Queue`)."""

    r: Any
    prefix: str
    scripts: Any
    enqueue_chunk: int

    def _fk(self, job_id: str) -> str:
        return f"{self.prefix}:job:{job_id}:frames"

    def frame_marks(self, job_id: str) -> dict:
        return cast("dict", self.r.hgetall(self._fk(job_id)))

    def tiles_hash(self, job_id: str) -> dict:
        return cast("dict", self.r.hgetall(f"{self.prefix}:job:{job_id}:tiles"))

    def frame_clock(self, job_id: str) -> FrameClock | None:
        """The job's frame numbering, start and the clock, in one round trip of plain reads (None: no
        such job). A frame's assembly needs no more of the job: `get_job` (its log, blocklist,
        the model) and the clock's script cost the assembly thread twice as much, per frame."""
        p = self.r.pipeline(transaction=False)
        p.hmget(f"{self.prefix}:job:{job_id}", "id", "frame_start", "frame_step", "running_at", "created_at")
        p.time()
        (jid, start, step, running, created), (sec, usec) = p.execute()
        if jid is None:
            return None
        started = ms_to_s(running) or ms_to_s(created) or 0.0
        return FrameClock(int(start or 1), int(step or 1), started, int(sec) + int(usec) // 1000 / 1000.0)

    def frame_done(self, job_id: str, index: int) -> str:
        """Record frame ``index`` assembled: 'ok', 'duplicate', 'no' (retried meanwhile) or 'gone'."""
        return self.scripts.frame_done(args=[self.prefix, job_id, int(index)])

    def retry_frame(self, job_id: str, index: int) -> tuple[str, int]:
        """('ok', tiles requeued), or ('missing' | 'still' | 'no_frame' | the state that cannot be retried, 0)."""
        status, n = self.scripts.retry_frame(args=[self.prefix, job_id, int(index)])
        if status == "cleaning":  # see Queue.retry
            while self.scripts.cleanup(args=[self.prefix, job_id, self.enqueue_chunk])[0] == "more":
                pass
            status, n = self.scripts.retry_frame(args=[self.prefix, job_id, int(index)])
        return status, int(n)

    def count_bvh_build(self, job_id: str, refit: bool = False) -> None:
        """A worker built a BVH for this job (`Job.bvh_builds`), or refit one (`Job.bvh_refits`)."""
        key = f"{self.prefix}:job:{job_id}"
        if self.r.exists(key):
            self.r.hincrby(key, "bvh_refits" if refit else "bvh_builds", 1)

    def count_preparation(self, job_id: str, seconds: float, reused: bool = False) -> None:
        """A worker prepared a frame of this job, or a still's scene (`Job.frames_prepared`), or made a frame from
        the previous frame's resident scene (`Job.frames_reused`), in ``seconds`` (`Job.prepare_seconds`, summed)."""
        key = f"{self.prefix}:job:{job_id}"
        if self.r.exists(key):
            p = self.r.pipeline(transaction=False)
            p.hincrby(key, "frames_reused" if reused else "frames_prepared", 1)
            p.hincrbyfloat(key, "prepare_seconds", float(seconds))
            p.execute()
