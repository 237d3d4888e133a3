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
without dependencies is in stage ``tiles`` throughout. Before any of that,
while the first workers to claim its tasks prepare the scene (meshes, BVH,
kernel programs) and nothing has rendered yet, a running job's stage reads
``preparing``; each such task's ``phase`` says which step it is at.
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
    preparing = "preparing"
    photons = "photons"
    gather = "gather"
    tiles = "tiles"


class TileInfo(BaseModel):
    index: int = Field(
        description="tiles: row-major over the film window (a sequence's: frame-major); "
        "photon tasks: (frame_index * passes + pass) * photon_tasks + chunk"
    )
    state: TileState = Field(description="waiting, queued, rendering, done; failed or cancelled with its job")
    attempts: int = Field(default=0, description="claims by workers so far (a retry or a takeover claims again)")
    worker: str | None = Field(default=None, description="id of the worker that holds it or finished it")
    error: str | None = Field(default=None, description="the last failure's message")
    seconds: float | None = Field(default=None, description="render time on the worker")
    started_at: float | None = Field(default=None, description="when the latest claim began, seconds since the epoch")
    finished_at: float | None = Field(default=None, description="when it was done or failed, seconds since the epoch")
    progress: float | None = Field(
        default=None,
        description="while rendering: the fraction of the samples done; while preparing: of the preparation's steps begun before this one",
    )
    phase: str | None = Field(
        default=None,
        description="what its worker does now: preparing:scene (meshes, textures), preparing:bvh (BVH build and upload), "
        "preparing:programs (kernel builds), sampling",
    )


class PhotonTaskInfo(TileInfo):
    """A photon task: photons [first, first + count) of pass ``pass_index``, the ``chunk``-th of the pass
    (of the frame ``frame_index`` of a sequence)."""

    pass_index: int = Field(description="the progressive pass it belongs to (0-based)")
    chunk: int = Field(description="its chunk of the pass's photons (0-based, below photon_tasks)")
    frame_index: int = Field(default=0, description="a sequence's frame it traces, by index in the job (0-based; a still: 0)")


class TileCounts(BaseModel):
    total: int = Field(description="tasks of this kind in the job")
    waiting: int = Field(default=0, description="waiting for the tasks they depend on (a photon job's gather tiles)")
    queued: int = Field(default=0, description="in the queue, not claimed")
    rendering: int = Field(default=0, description="claimed by a worker")
    done: int = Field(default=0, description="rendered and stored")
    failed: int = Field(default=0, description="tasks whose last attempt failed (an error or a timeout) when the job ended")
    cancelled: int = Field(default=0, description="tasks the job ended without, none of whose attempts failed last")


class Job(BaseModel):
    id: str = Field(description="the job's id")
    name: str = Field(description="the scene's name")
    state: JobState = Field(description="queued, running, assembling, done; or failed, cancelled")
    priority: int = Field(description=f"{MIN_PRIORITY} to {MAX_PRIORITY}: higher renders first")
    client_token: str | None = Field(default=None, description="the idempotency key it was submitted with (one per user)")
    owner: str | None = Field(default=None, description="the user who submitted it (default: CLFARM_TOKEN, or from before users)")
    scene_sha256: str = Field(description="sha256 of the scene's canonical JSON")
    width: int = Field(description="film width, pixels")
    height: int = Field(description="film height, pixels")
    spp: int = Field(description="samples per pixel (raised by each refine)")
    refines: int = Field(default=0, description="times the job was refined (POST /v1/jobs/{id}/refine)")
    first_sample: int = Field(
        default=0, description="the first sample its current round of tiles renders: 0, or the spp before the last refine"
    )
    tile_size: int = Field(description="tile edge, pixels")
    counts: TileCounts = Field(description="tiles by state")
    stage: JobStage | None = Field(
        default=None,
        description="preparing: the first workers prepare the scene (meshes, BVH, programs) and no task has rendered yet; "
        "photons: the photon pass runs and the gather tiles wait; gather: the tiles of a photon job; tiles: any other job",
    )
    photon_counts: TileCounts | None = Field(default=None, description="photon tasks by state (photon jobs only)")
    created_at: float = Field(description="when it was submitted, seconds since the epoch")
    queued_at: float | None = Field(default=None, description="when it last entered queued, seconds since the epoch")
    running_at: float | None = Field(
        default=None, description="when it last entered running (a claim of the queued job), seconds since the epoch"
    )
    assembling_at: float | None = Field(default=None, description="when its last task was done, seconds since the epoch")
    done_at: float | None = Field(default=None, description="when its image was written, seconds since the epoch")
    failed_at: float | None = Field(default=None, description="when it failed, seconds since the epoch")
    cancelled_at: float | None = Field(default=None, description="when it was cancelled, seconds since the epoch")
    error: str | None = Field(default=None, description="why the job failed")
    warnings: list[str] = Field(
        default_factory=list,
        description="an imported scene's (glTF, Mitsuba XML) features that were approximated or dropped, and what a mesh file's "
        "reader left out (an OBJ's polylines and points, concave polygons fan-triangulated), naming the shape and line",
    )
    log: list[str] = Field(default_factory=list, description="worker log lines sent with tile failures")
    blocklist: list[str] = Field(default_factory=list, description="workers barred from this job after repeated failures")
    render_seconds: float | None = Field(default=None, description="wall time from the first claim to the final image")
    require_tags: list[str] = Field(default_factory=list, description="tags a worker must have (every one) to render its tasks")
    suspended: bool = Field(default=False, description="suspended: its tasks in hand finish, no new ones start until resumed")
    waiting_for: str | None = Field(
        default=None,
        description="why its queued tasks are not being claimed, when nothing will claim them now: "
        "suspended, or no live worker may (none alive, all draining or disabled, or none with its required tags)",
    )
    tiles: list[TileInfo] | None = Field(
        default=None,
        description="GET /v1/jobs/{id}: its tiles by index, a page of at most tiles_limit from tiles_from (every tile of a job "
        "of up to 10000); null with ?tiles=false, in lists and in other replies",
    )
    tiles_next: int | None = Field(
        default=None, description="the tiles_from of the next page of tiles; null when this page reaches the last tile (or has none)"
    )
    photon_tasks: list[PhotonTaskInfo] | None = Field(
        default=None,
        description="photon jobs: frames x passes x photon_tasks tasks, frame- then pass-major "
        "(task = (frame_index * passes + pass) * photon_tasks + chunk; a still's frame_index is 0)",
    )
    frames: int = Field(
        default=1, description="frames the job renders (1: a still); tile task n is tile n % frame_tiles of frame index n // frame_tiles"
    )
    frame_start: int = Field(default=1, description="the scene frame number of its first frame")
    frame_step: int = Field(default=1, description="frames between two of its frames (scene frame numbers)")
    frame_tiles: int = Field(default=0, description="tiles per frame (sequences; 0 for a still, whose tiles are the frame's)")
    frames_done: int = Field(default=0, description="frames assembled: their image and preview exist (sequences)")
    frames_gathering: int = Field(
        default=0,
        description="photon-mapping sequences: frames whose photon tasks are all done, so their gather tiles are claimable "
        "(the others are still tracing photons; each frame waits for its own photons only)",
    )
    bvh_builds: int = Field(
        default=0, description="BVH builds the workers made for it (one per worker when only the camera or materials move)"
    )
    bvh_refits: int = Field(
        default=0, description="BVHs the workers refit for it: frames whose shapes moved, the tree of an earlier frame refit to them"
    )
    frames_prepared: int = Field(
        default=0,
        description="scenes the workers prepared for it in full (compile, BVH lookup, build or refit, every upload): "
        "a still's once per worker, a sequence's frames that could not reuse the frame before",
    )
    frames_reused: int = Field(
        default=0,
        description="sequence frames a worker made from the previous frame's resident scene: the camera only changed "
        "(every buffer shared), or materials and lights (only the changed buffers uploaded; docs/animation.md)",
    )
    prepare_seconds: float = Field(
        default=0.0, description="seconds the workers spent preparing its scenes and frames, prepared or reused, summed over workers"
    )

    @property
    def progress(self) -> float:
        return self.counts.done / self.counts.total if self.counts.total else 0.0


class JobList(BaseModel):
    jobs: list[Job] = Field(description="this page of jobs, newest first")
    next_cursor: int | None = Field(default=None, description="pass as `cursor` for the next page; null on the last page")


class SubmitResult(BaseModel):
    id: str = Field(description="the job's id")
    state: JobState = Field(description="the job's state now")
    tiles: int = Field(description="tiles the image is rendered in")
    photon_tasks: int = Field(default=0, description="photon tasks that run before the tiles (photon jobs)")
    created: bool = Field(description="false when the client token or the render cache named a job submitted before")
    cached: bool = Field(
        default=False,
        description=(
            "true when the render cache answered: this user has a done job of the same scene, assets and renderer version,"
            " and `id` is that job (its image is ready); submit with no_cache=true to render again"
        ),
    )
    warnings: list[str] = Field(
        default_factory=list,
        description="an imported scene's (glTF, Mitsuba XML) features that were approximated or dropped, and what a mesh file's "
        "reader left out (an OBJ's polylines and points, concave polygons fan-triangulated), naming the shape and line",
    )


class WorkerState(str, Enum):
    busy = "busy"
    idle = "idle"
    draining = "draining"
    disabled = "disabled"
    offline = "offline"


class WorkerInfo(BaseModel):
    id: str = Field(description="the worker's id")
    host: str = Field(default="", description="host name of its machine")
    pid: int | None = Field(default=None, description="its process id")
    device: str = Field(default="", description="its OpenCL device")
    compute_units: int | None = Field(default=None, description="the device's compute units")
    alive: bool = Field(description="its last heartbeat is less than one tile lease old")
    last_seen: float = Field(description="its last heartbeat, seconds since the epoch")
    seen_ago: float = Field(
        default=0.0, description="seconds since its last heartbeat, by the farm's (Redis') clock: right whatever the reader's clock says"
    )
    started_at: float | None = Field(default=None, description="when it started, seconds since the epoch")
    job: str | None = Field(default=None, description="job of the tile being rendered")
    tile: int | None = Field(default=None, description="index of the tile being rendered")
    photon_task: int | None = Field(default=None, description="photon task being traced (photon-mapping jobs)")
    tiles_done: int = Field(default=0, description="tiles it rendered and stored")
    tiles_failed: int = Field(default=0, description="tasks (tiles or photon tasks) that failed on it")
    scenes_built: int = Field(default=0, description="scenes parsed and uploaded (one per job while it stays cached)")
    bvh_built: int = Field(default=0, description="BVHs it built (and offered to the farm's prepared-BVH store)")
    bvh_fetched: int = Field(default=0, description="BVHs it fetched from the prepared-BVH store instead of building them")
    tags: list[str] = Field(default_factory=list, description="its tags (clfarm worker --tags): it renders jobs that require only these")
    state: WorkerState = Field(
        default=WorkerState.idle,
        description="busy or idle; draining (finishes its task, then exits), disabled (claims nothing until enabled); offline",
    )
    hung_recoveries: int = Field(default=0, description="hung renders it abandoned, each time on a fresh device context")
    bvh_builds: int = Field(default=0, description="BVHs built (a sequence whose geometry does not move: one for all its frames)")
    bvh_refits: int = Field(default=0, description="BVHs refit instead of built (sequence frames whose shapes moved)")
    scene_reuses: int = Field(
        default=0, description="sequence frames made from the previous frame's resident scene (camera only, or materials and lights)"
    )
    frames_prepared: int = Field(default=0, description="scenes and sequence frames it prepared in full")
    prepare_seconds: float = Field(default=0.0, description="seconds it spent preparing scenes and frames, prepared or reused")


class AssetInfo(BaseModel):
    sha256: str = Field(description="the asset's content address: sha256 of its bytes, lowercase hex")
    size: int = Field(description="bytes")
    created: bool = Field(default=True, description="false when the asset was already stored")


class ErrorBody(BaseModel):
    """Every 4xx/5xx body: ``errors`` lists field-naming messages (``shapes[3].material.ior: must be > 1``)."""

    detail: str = Field(description="what went wrong, in one line")
    errors: list[str] = Field(default_factory=list, description="one message per wrong field, each naming it")


class FrameState(str, Enum):
    photons = "photons"  # a photon-mapping sequence's frame whose photon tasks are not all done (its tiles wait)
    queued = "queued"
    rendering = "rendering"
    assembling = "assembling"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"


class FrameInfo(BaseModel):
    """One frame of a job: its state from its tiles', and where its results are."""

    frame: int = Field(description="the scene's frame number")
    index: int = Field(description="its position in the job's frames (0-based)")
    state: FrameState = Field(
        description="queued (no tile started), rendering, assembling (every tile done), done (image and preview written), "
        "failed or cancelled (a tile ended so)"
    )
    counts: TileCounts = Field(description="its tiles by state")
    assembled_at: float | None = Field(default=None, description="when its image was written, seconds since the epoch")
    tiles: list[TileInfo] | None = Field(default=None, description="its tiles, by index within the frame (GET .../frames/{n} only)")


class FrameList(BaseModel):
    job: str = Field(description="the job's id")
    frames: list[FrameInfo] = Field(description="the frames of this page, in order (every frame of a job of up to 50000 tiles)")
    done: int = Field(description="frames done")
    total: int = Field(description="frames in the job")
    next: int | None = Field(default=None, description="the frame number the next page starts at (?from=); null on the last page")
