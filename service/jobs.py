"""The job model: states, per-tile states, and what the API returns about a job.

A job moves ``queued → running → assembling → done``, or ends ``failed`` (a
tile ran out of attempts) or ``cancelled``. ``retry`` takes a failed or
cancelled job back to ``queued``. Each state is entered with a timestamp
(``<state>_at``, seconds since the epoch, from the Redis clock so that every
machine agrees).

A tile moves ``queued → rendering → done``; ``rendering → queued`` again when
its worker fails it (under the attempt limit), gives it back (SIGTERM) or
stops renewing its lease and another worker takes it over. When the job ends
without it, a tile whose last attempt failed (an error or a timeout, on its
last attempt or while it waited for its retry) is ``failed``, with its error;
any other unfinished tile is ``cancelled``. The counts say the same.

Tasks come in kinds: tiles, and for a photon-mapping job photon tasks (one
per chunk of photons per pass), which move through the same states. A kind
can wait on another: the gather tiles of a photon job start ``waiting`` and
are queued at once when the last photon task is done. The job's ``stage``
says which is running: ``photons`` (the photon pass), then ``gather``; a job
without dependencies is in stage ``tiles`` throughout.
"""

from __future__ import annotations

from enum import Enum

from pydantic import BaseModel, Field


class JobState(str, Enum):
    queued = "queued"
    running = "running"
    assembling = "assembling"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"


class TileState(str, Enum):
    waiting = "waiting"
    queued = "queued"
    rendering = "rendering"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"


ACTIVE_STATES = frozenset({JobState.queued, JobState.running})
"""States in which tiles are handed out; cancel is possible only from these."""

TERMINAL_STATES = frozenset({JobState.done, JobState.failed, JobState.cancelled})

RETRYABLE_STATES = frozenset({JobState.failed, JobState.cancelled})

MIN_PRIORITY, MAX_PRIORITY, DEFAULT_PRIORITY = 0, 100, 50


class JobStage(str, Enum):
    photons = "photons"
    gather = "gather"
    tiles = "tiles"


class TileInfo(BaseModel):
    index: int
    state: TileState
    attempts: int = 0
    worker: str | None = None
    error: str | None = None
    seconds: float | None = Field(default=None, description="render time on the worker")
    started_at: float | None = None
    finished_at: float | None = None
    progress: float | None = Field(default=None, description="fraction of the samples done, while rendering")


class PhotonTaskInfo(TileInfo):
    """A photon task: photons [first, first + count) of pass ``pass_index``, the ``chunk``-th of the pass."""

    pass_index: int
    chunk: int


class TileCounts(BaseModel):
    total: int
    waiting: int = 0
    queued: int = 0
    rendering: int = 0
    done: int = 0
    failed: int = Field(default=0, description="tasks whose last attempt failed (an error or a timeout) when the job ended")
    cancelled: int = Field(default=0, description="tasks the job ended without, none of whose attempts failed last")


class Job(BaseModel):
    id: str
    name: str
    state: JobState
    priority: int
    client_token: str | None = None
    scene_sha256: str
    width: int
    height: int
    spp: int
    tile_size: int
    counts: TileCounts
    stage: JobStage | None = Field(
        default=None,
        description="photons: the photon pass runs and the gather tiles wait; gather: the tiles of a photon job; tiles: any other job",
    )
    photon_counts: TileCounts | None = Field(default=None, description="photon tasks by state (photon jobs only)")
    created_at: float
    queued_at: float | None = None
    running_at: float | None = None
    assembling_at: float | None = None
    done_at: float | None = None
    failed_at: float | None = None
    cancelled_at: float | None = None
    error: str | None = Field(default=None, description="why the job failed")
    log: list[str] = Field(default_factory=list, description="worker log lines sent with tile failures")
    blocklist: list[str] = Field(default_factory=list, description="workers barred from this job after repeated failures")
    render_seconds: float | None = Field(default=None, description="wall time from the first claim to the final image")
    tiles: list[TileInfo] | None = None
    photon_tasks: list[PhotonTaskInfo] | None = Field(
        default=None, description="photon jobs: passes x photon_tasks tasks, pass-major (task = pass * photon_tasks + chunk)"
    )

    @property
    def progress(self) -> float:
        return self.counts.done / self.counts.total if self.counts.total else 0.0


class JobList(BaseModel):
    jobs: list[Job]
    next_cursor: int | None = Field(default=None, description="pass as `cursor` for the next page; null on the last page")


class SubmitResult(BaseModel):
    id: str
    state: JobState
    tiles: int
    photon_tasks: int = Field(default=0, description="photon tasks that run before the tiles (photon jobs)")
    created: bool = Field(description="false when the client token named a job submitted before")


class WorkerInfo(BaseModel):
    id: str
    host: str = ""
    pid: int | None = None
    device: str = ""
    compute_units: int | None = None
    alive: bool
    last_seen: float
    started_at: float | None = None
    job: str | None = Field(default=None, description="job of the tile being rendered")
    tile: int | None = None
    photon_task: int | None = Field(default=None, description="photon task being traced (photon-mapping jobs)")
    tiles_done: int = 0
    tiles_failed: int = 0
    scenes_built: int = Field(default=0, description="scenes parsed and uploaded (one per job while it stays cached)")


class AssetInfo(BaseModel):
    sha256: str
    size: int
    created: bool = Field(default=True, description="false when the asset was already stored")


class ErrorBody(BaseModel):
    """Every 4xx/5xx body: ``errors`` lists field-naming messages (``shapes[3].material.ior: must be > 1``)."""

    detail: str
    errors: list[str] = Field(default_factory=list)
