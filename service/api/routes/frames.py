"""A job's frames: list, one frame's state and tiles, its EXR and preview, retry one frame.

``{n}`` is the scene's frame number (``--frames 1-120x2`` renders frames
1, 3, ..., 119); a still is a one-frame job whose frame is its animation's
frame (1 without one), and its frame's image is the job's image. A frame's
image exists once the frame is done (event ``frame`` with ``state: done``),
while the rest of the sequence renders; it is served as ``NAME.####.exr``
(``frame_padding`` digits).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.responses import FileResponse

from ...jobs import FrameInfo, FrameList, FrameState, Job, JobState
from ...protocol.frames import frame_index, frame_infos
from ...protocol.tile_pages import tile_fields, tile_states
from ...users import User
from ..deps import ApiError, Farm, check_job_owner, current_user, error_responses, get_farm, require_client
from .jobs import JobPath, _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["frames"], dependencies=[Depends(require_client)])

FramePath = Path(..., ge=-1_000_000, le=1_000_000, description="the scene's frame number")
EXR = {"content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}}}
PNG: dict = {"content": {"image/png": {}}}
FRAMES_PAGE_TILES = 50_000  # tiles whose states one page of the listing reads, at most
FRAMES_PAGE_MAX = 1000  # frames in one page, at most


def _range_text(job: Job) -> str:
    last = job.frame_start + (job.frames - 1) * job.frame_step
    if job.frames == 1:
        return str(job.frame_start)
    return f"{job.frame_start}-{last}" + (f"x{job.frame_step}" if job.frame_step != 1 else "")


def _index_or_404(job: Job, frame: int, field: str = "frame") -> int:
    """The frame's index in the job, or a 404 naming ``field``: the listing's ``query.from``, which it said was ``frame``."""
    i = frame_index(job, frame)
    if i is None:
        raise ApiError(404, f"{field}: {frame} is not a frame of job {job.id} (frames {_range_text(job)})")
    return i


def _frames(farm: Farm, job: Job, indices: list[int], with_tiles: bool = False) -> list[FrameInfo]:
    """Frames ``indices`` (consecutive), from their own tiles' fields only (all of them with ``with_tiles``,
    else only the states): a request reads its frames, not the job's every tile (`protocol.tile_pages`)."""
    if not indices:
        return []
    ft = job.frame_tiles or job.counts.total
    read = tile_fields if with_tiles else tile_states
    fields = read(farm.queue.r, farm.queue.prefix, job.id, indices[0] * ft, (indices[-1] - indices[0] + 1) * ft)
    return frame_infos(job, fields, farm.queue.frame_marks(job.id), indices, with_tiles)


def frames_page_size(job: Job, limit: int) -> int:
    """Frames in one page of the listing: ``limit``, fewer where their tiles would be more than `FRAMES_PAGE_TILES`."""
    ft = job.frame_tiles or job.counts.total
    return max(1, min(limit, FRAMES_PAGE_TILES // max(1, ft)))


def file_name(job: Job, frame: int, padding: int, ext: str) -> str:
    """``NAME.####.ext``: the scene's name (or the job id) and the zero-padded frame number."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in (job.name or job.id))[:100] or job.id
    number = f"-{abs(frame):0{max(1, padding - 1)}d}" if frame < 0 else f"{frame:0{padding}d}"
    return f"{safe}.{number}.{ext}"


@router.get("/{job_id}/frames", response_model=FrameList, responses=error_responses(401, 404, 422, 503))
def list_frames(
    job_id: str = JobPath,
    start: int | None = Query(
        default=None, alias="from", ge=-1_000_000, le=1_000_000, description="the frame number to start at (next of the previous page)"
    ),
    limit: int = Query(default=FRAMES_PAGE_MAX, ge=1, le=FRAMES_PAGE_MAX, description="frames in the page, at most"),
    farm: Farm = Depends(get_farm),
    user: User = Depends(current_user),
) -> FrameList:
    """The job's frames in order, with their state and tile counts: every frame of a job of up to 50000 tiles;
    a bigger job's in pages of up to 50000 tiles' worth of frames (``next``)."""
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    first = 0 if start is None else _index_or_404(job, start, "query.from")
    last = min(job.frames, first + frames_page_size(job, limit))
    frames = _frames(farm, job, list(range(first, last)))
    nxt = job.frame_start + last * job.frame_step if last < job.frames else None
    done = job.frames_done if job.frames > 1 else int(job.state == JobState.done)
    return FrameList(job=job_id, frames=frames, done=done, total=job.frames, next=nxt)


@router.get("/{job_id}/frames/{frame}", response_model=FrameInfo, responses=error_responses(401, 404, 422, 503))
def get_frame(
    job_id: str = JobPath, frame: int = FramePath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)
) -> FrameInfo:
    """One frame: its state and its tiles (by index within the frame)."""
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    return _frames(farm, job, [_index_or_404(job, frame)], with_tiles=True)[0]


def _done_frame(farm: Farm, job: Job, frame: int) -> None:
    info = _frames(farm, job, [_index_or_404(job, frame)])[0]
    done = info.state == FrameState.done if job.frames > 1 else job.state == JobState.done
    if not done:
        raise ApiError(409, f"frame {frame} of job {job.id} is {info.state.value}; its image exists once it is done")


@router.get("/{job_id}/frames/{frame}/image.exr", response_class=FileResponse, responses={200: EXR, **error_responses(401, 404, 409, 422)})
def get_frame_image(job_id: str = JobPath, frame: int = FramePath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)):
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    _done_frame(farm, job, frame)
    path = farm.storage.frame_image_path(job_id, frame) if job.frames > 1 else farm.storage.image_path(job_id)
    if not path.is_file():
        raise ApiError(409, f"frame {frame} of job {job_id} is being written again; try again shortly")
    return FileResponse(path, media_type="image/x-exr", filename=file_name(job, frame, farm.settings.frame_padding, "exr"))


@router.get("/{job_id}/frames/{frame}/preview.png", responses={200: PNG, **error_responses(401, 404, 409, 422, 503)})
def get_frame_preview(job_id: str = JobPath, frame: int = FramePath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)):
    """The frame's preview once it is done (made on the first GET, then kept); before, a live one of its finished tiles."""
    job = _job_or_404(farm, job_id, tiles=False, user=user)
    i = _index_or_404(job, frame)
    stored = farm.storage.frame_preview_path(job_id, frame) if job.frames > 1 else farm.storage.preview_path(job_id)
    if stored.is_file() and (job.frames > 1 or job.state == JobState.done):
        return FileResponse(stored, media_type="image/png", filename=file_name(job, frame, farm.settings.frame_padding, "png"))
    if job.frames > 1:  # a done frame's preview is made on its first GET, and kept
        done = _frames(farm, job, [i])[0].state == FrameState.done
        png = farm.assembler.frame_preview_png(job_id, job, i, keep=done)
    else:
        png = farm.assembler.preview_png(job_id, job.counts.total)
    if png is None:
        raise ApiError(404, f"job {job_id} not found")
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})


@router.post("/{job_id}/frames/{frame}/retry", response_model=Job, responses=error_responses(401, 404, 409, 422, 503))
def retry_frame(job_id: str = JobPath, frame: int = FramePath, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Job:
    """Render one frame again: its unfinished tiles, or all of them when it is done. A failed or
    cancelled job goes back to that state once the frame is through; a done job is done again."""
    check_job_owner(farm, user, job_id)
    job = _job_or_404(farm, job_id, tiles=False)
    i = _index_or_404(job, frame)
    if job.frames == 1:
        raise ApiError(409, f"job {job_id} is a still; retry the job (POST /v1/jobs/{job_id}/retry)")
    status, _ = farm.queue.retry_frame(job_id, i)
    if status == "missing":
        raise ApiError(404, f"job {job_id} not found")
    if status != "ok":
        raise ApiError(409, f"job {job_id} is {status}; a frame is retried once the job is done, failed or cancelled")
    farm.queue.own(job_id)  # queued again: it counts against its client's limit
    return _job_or_404(farm, job_id, tiles=False)


def sequence_preview(farm: Farm, job: Job) -> Response:
    """A sequence's job preview: the first frame not done yet (live), or the last frame once all are."""
    current = _current_frame(farm, job)
    stored = farm.storage.frame_preview_path(job.id, current.frame)
    if current.state == FrameState.done and stored.is_file():
        return FileResponse(stored, media_type="image/png")
    png = farm.assembler.frame_preview_png(job.id, job, current.index, keep=current.state == FrameState.done)
    if png is None:
        raise ApiError(404, f"job {job.id} not found")
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})


def _current_frame(farm: Farm, job: Job) -> FrameInfo:
    """The first frame not done in the page of frames that ends at index ``frames_done`` (the last frame once all
    are done). Only ``frames_done`` frames are done, so one at or before that index is not; frames render in
    order, so it is mostly that one or just before it. One page's read, whatever the job's length."""
    last = min(job.frames_done, job.frames - 1)
    first = max(0, last - frames_page_size(job, FRAMES_PAGE_MAX) + 1)
    page = _frames(farm, job, list(range(first, last + 1)))
    return next((f for f in page if f.state != FrameState.done), page[-1])
