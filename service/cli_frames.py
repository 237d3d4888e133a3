"""The CLI's frames: ``submit --frames``, ``fetch`` of a sequence, ``retry --frame`` and watch's frame bars.

``clfarm submit scene.json --frames 1-120x2`` sets the scene's animation range
to those frames (`service.frame_ranges`); ``clfarm fetch JOB -o
'out/shot.####.exr'`` writes every frame (each run of ``#`` is the frame
number, zero-padded to its length), ``--frame N`` one; ``clfarm retry JOB
--frame N`` renders one frame again. A still is a one-frame job: its frame
is its animation's frame (1 without one).
"""

from __future__ import annotations

from pathlib import Path

from .frame_ranges import FrameRangeError, apply_range, frame_name, frame_numbers, has_pattern, parse_range
from .output_files import check_writable


def with_frames(data: dict, frames: str | None) -> dict:
    """The scene document with ``--frames`` applied (unchanged without it); `FrameRangeError` naming the option."""
    if frames is None:
        return data
    return apply_range(data, parse_range(frames))


def check_frame(job_id: str, job: dict, frame: int) -> None:
    """`FrameRangeError` naming --frame unless ``frame`` is one of the job's (the frames written as --frames
    takes them: fetch said "frames 1..6", retry the API's "frame: 9 ... (frames 1-6)")."""
    numbers = frame_numbers(job)
    if frame not in numbers:
        step = int(job.get("frame_step") or 1)
        frames = f"{numbers[0]}-{numbers[-1]}" + (f"x{step}" if step != 1 and len(numbers) > 1 else "")
        raise FrameRangeError(f"--frame: {frame} is not a frame of job {job_id} (frames {frames})")


def fetch_frames(client, job_id: str, output: Path, frame: int | None, preview: Path | None) -> list[tuple[Path, int]]:
    """Write the frames asked for; (path, bytes) of each EXR written.

    ``frame``: that frame only (``output`` may have ``#``); otherwise every frame
    of the job, which needs ``#`` in ``output`` when there are several."""
    job = client.job(job_id, tiles=False)
    numbers = frame_numbers(job)
    if frame is not None:
        check_frame(job_id, job, frame)
        numbers = [frame]
    elif len(numbers) > 1 and not has_pattern(str(output)):
        raise FrameRangeError(
            f"-o: job {job_id} is a sequence of {len(numbers)} frames; name them with # (e.g. out/shot.####.exr), "
            "or pick one with --frame N"
        )
    if preview is not None and len(numbers) > 1 and not has_pattern(str(preview)):
        raise FrameRangeError("--preview: name one file per frame with # (e.g. out/shot.####.png)")
    targets = [Path(frame_name(str(output), k)) if has_pattern(str(output)) else output for k in numbers]
    pngs = [None if preview is None else Path(frame_name(str(preview), k)) if has_pattern(str(preview)) else preview for k in numbers]
    # every file checked before the first download: a name too long (a long run of #), a folder that is a file
    # (/dev/null/####.exr) is one plain message naming the option, not a traceback after some frames were written
    for target, png in zip(targets, pngs, strict=True):
        check_writable("-o", target)
        if png is not None:
            check_writable("--preview", png)
    written = []
    for k, target, png in zip(numbers, targets, pngs, strict=True):
        written.append((target, client.fetch_frame(job_id, k, target)))
        if png is not None:
            client.fetch_frame_preview(job_id, k, png)
    return written


class FrameBars:
    """watch's bars of a sequence: frames done / total, and the tiles of the frame rendering now."""

    def __init__(self, bar, client, job_id: str):
        self.bar = bar
        self.client = client
        self.job_id = job_id
        self.frames_task = None
        self.tiles_task = None
        self.frame_tiles = 0
        self.start = 1
        self.step = 1
        self.done_by_frame: dict[int, int] = {}

    def snapshot(self, job: dict) -> None:
        if int(job.get("frames") or 1) <= 1:
            return
        self.frame_tiles = int(job["frame_tiles"])
        self.start, self.step = int(job["frame_start"]), int(job["frame_step"])
        # The frame rendering now (the first not done is at or before index frames_done, and frames render in
        # order) from the frame route: one frame's tiles, whatever the job's length; the frames before it count done.
        current = min(int(job.get("frames_done") or 0), int(job["frames"]) - 1)
        info = self.client.frame(self.job_id, self.start + current * self.step)
        self.done_by_frame = {i: self.frame_tiles for i in range(current)}
        self.done_by_frame[current] = int(info["counts"]["done"])
        if self.frames_task is None:
            self.frames_task = self.bar.add_task(f"{self.job_id} frames", total=int(job["frames"]), unit="frames")
            self.tiles_task = self.bar.add_task(f"{self.job_id} frame {self.start}", total=self.frame_tiles, unit="tiles")
        self.bar.update(self.frames_task, completed=int(job.get("frames_done") or 0))
        self.bar.update(
            self.tiles_task, completed=self.done_by_frame[current], description=f"{self.job_id} frame {self.start + current * self.step}"
        )

    def event(self, kind: str, data: dict) -> None:
        if self.frames_task is None:
            return
        if kind == "frame" and data.get("state") == "done":
            self.bar.update(self.frames_task, completed=data.get("done", 0))
        elif kind == "frame" and data.get("state") == "queued":  # retry --frame
            self.done_by_frame[int(data["index"])] = 0
        elif kind == "tile" and data.get("state") == "done" and "tile" in data:
            index = int(data["tile"]) // self.frame_tiles
            self.done_by_frame[index] = self.done_by_frame.get(index, 0) + 1
            current = min((i for i, d in self.done_by_frame.items() if d < self.frame_tiles), default=index)
            self.bar.update(
                self.tiles_task,
                completed=min(self.frame_tiles, self.done_by_frame.get(current, 0)),
                description=f"{self.job_id} frame {self.start + current * self.step}",
            )
