"""Turning the queue's hashes into the API's models (`Job`, `TileInfo`, `PhotonTaskInfo`, `WorkerInfo`).

The fields are those of the key layout in `keys`: a job hash (counts
``n_<state>`` and ``photon_n_<state>``, ``<state>_at`` times in ms) and its
per-kind task hashes (``s:N``, ``a:N``, ... per task), and a worker's
heartbeat hash. Reading never fails on an old or partial record: a missing
field is its default.
"""

from __future__ import annotations

import json
from typing import Any, cast

from ..jobs import Job, JobStage, JobState, PhotonTaskInfo, TileCounts, TileInfo, TileState, WorkerInfo, WorkerState
from ..users import owner_name
from .photons import photon_task_of


def ms_to_s(v: Any) -> float | None:
    return None if v in (None, "") else int(float(v)) / 1000.0


def task_fields(hash_: dict, n: int) -> dict:
    """The fields of task ``n`` of a task hash, as `TileInfo` keywords."""
    g = lambda f: hash_.get(f"{f}:{n}")  # noqa: E731
    prog = g("p")
    sec = g("sec")
    frac, phase = task_progress(prog)
    return dict(
        index=n,
        state=g("s") or TileState.queued,
        attempts=int(g("a") or 0),
        worker=g("w"),
        error=g("e"),
        seconds=float(sec) if sec else None,
        started_at=ms_to_s(g("ts")),
        finished_at=ms_to_s(g("te")),
        progress=frac,
        phase=phase,
    )


def task_progress(prog: str | None) -> tuple[float | None, str | None]:
    """(fraction, phase) of a task's progress field: ``prep:STEP/STEPS:PHASE`` while its worker
    prepares the scene (phase ``preparing:PHASE``, the fraction of the steps begun before this
    one), ``DONE/TOTAL`` samples per pixel while it renders (phase ``sampling``)."""
    if not prog:
        return None, None
    preparing = prog.startswith("prep:")
    counts, _, step_name = prog.removeprefix("prep:").partition(":")
    done, _, tot = counts.partition("/")
    try:
        frac = int(done) / int(tot) if int(tot) else None
    except ValueError:
        return None, None
    return frac, (f"preparing:{step_name}" if preparing else "sampling")


def photon_passes(h: dict, n_photon: int) -> int:
    """A photon job's passes per frame: its ``photon_passes`` field, else (a job hash written without
    it) its photon tasks over its chunks and frames."""
    if h.get("photon_passes"):
        return max(1, int(h["photon_passes"]))
    return max(1, n_photon // (max(1, int(h.get("photon_chunks") or 1)) * max(1, int(h.get("frames") or 1))))


def photon_task_info(n: int, passes: int, chunks: int, fields: dict) -> PhotonTaskInfo:
    """Photon task ``n`` (frame index, pass and chunk: `photon_task_of`) with its task fields."""
    frame_index, pass_index, chunk = photon_task_of(n, passes, chunks)
    return PhotonTaskInfo(pass_index=pass_index, chunk=chunk, frame_index=frame_index, **fields)


def job_from(h: dict, log: list[str], blocklist: list[str], tiles_hash: dict | None, photons_hash: dict | None = None) -> Job:
    """A job from its hash; its tiles and photon tasks too where their hashes are given."""
    total = int(h.get("tiles", 0))
    counts = TileCounts(total=total, **{s.value: max(0, int(h.get(f"n_{s.value}", 0))) for s in TileState})
    n_photon = int(h.get("photon_tasks", 0))
    photon_counts = None
    if n_photon:
        photon_counts = TileCounts(total=n_photon, **{s.value: max(0, int(h.get(f"photon_n_{s.value}", 0))) for s in TileState})
    tiles = photon_tasks = None
    if tiles_hash is not None:
        tiles = [TileInfo(**task_fields(tiles_hash, n)) for n in range(total)]
    if photons_hash is not None and n_photon:
        chunks = max(1, int(h.get("photon_chunks", 1)))
        passes = photon_passes(h, n_photon)
        photon_tasks = [photon_task_info(n, passes, chunks, task_fields(photons_hash, n)) for n in range(n_photon)]
    rs = h.get("render_seconds")
    return Job(
        id=h["id"],
        name=h.get("name", ""),
        state=h["state"],
        priority=int(h.get("priority", 0)),
        client_token=h.get("client_token"),
        owner=owner_name(h.get("owner")),
        scene_sha256=h.get("scene_sha256", ""),
        width=int(h.get("width", 0)),
        height=int(h.get("height", 0)),
        spp=int(h.get("spp", 0)),
        refines=int(h.get("refines", 0)),
        first_sample=int(h.get("first_sample", 0)),
        tile_size=int(h.get("tile_size", 0)),
        counts=counts,
        stage=JobStage.preparing if _preparing(h, counts, photon_counts) else h.get("stage") or None,
        photon_counts=photon_counts,
        created_at=ms_to_s(h.get("created_at")) or 0.0,
        **cast("dict[str, Any]", {f"{s.value}_at": ms_to_s(h.get(f"{s.value}_at")) for s in JobState}),
        error=h.get("error"),
        log=log,
        blocklist=blocklist,
        render_seconds=float(rs) if rs else None,
        require_tags=[t for t in (h.get("require_tags") or "").split(",") if t],
        suspended=h.get("suspended") == "1",
        waiting_for=None,  # set by JobControl.explain_waits, from the live workers
        warnings=json.loads(h.get("warnings") or "[]"),
        tiles=tiles,
        photon_tasks=photon_tasks,
        frames=int(h.get("frames") or 1),
        frame_start=int(h.get("frame_start") or 1),
        frame_step=int(h.get("frame_step") or 1),
        frame_tiles=int(h.get("frame_tiles") or 0),
        frames_done=int(h.get("frames_done") or 0),
        frames_gathering=int(h.get("frames_gathering") or 0),
        bvh_builds=int(h.get("bvh_builds") or 0),
        bvh_refits=int(h.get("bvh_refits") or 0),
        frames_prepared=int(h.get("frames_prepared") or 0),
        frames_reused=int(h.get("frames_reused") or 0),
        prepare_seconds=float(h.get("prepare_seconds") or 0.0),
    )


def _preparing(h: dict, counts: TileCounts, photon_counts: TileCounts | None) -> bool:
    """A running job whose first claims are still preparing the scene: a worker reported a
    preparation step, and no task has rendered a sample or finished yet."""
    started = counts.done or (photon_counts.done if photon_counts else 0)
    return h.get("state") == "running" and bool(h.get("preparing_at")) and not h.get("sampling_at") and not started


def worker_from(wid: str, score: float, h: dict, now: float, lease_ms: int, mark: str | None = None) -> WorkerInfo:
    """A worker from its heartbeat hash; ``score`` is its last heartbeat (ms), ``now`` the Redis clock (s),
    ``mark`` its control mark (draining, disabled: see `worker_control`)."""
    last = score / 1000.0
    alive = now - last < lease_ms / 1000.0
    state = WorkerState.offline if not alive else WorkerState(mark) if mark in ("draining", "disabled") else None
    busy = bool(h.get("job"))
    return WorkerInfo(
        id=wid,
        host=h.get("host", ""),
        pid=int(h["pid"]) if h.get("pid") else None,
        device=h.get("device", ""),
        compute_units=int(h["compute_units"]) if h.get("compute_units") else None,
        alive=alive,
        last_seen=last,
        seen_ago=max(0.0, now - last),
        started_at=ms_to_s(h.get("started_at")),
        job=h.get("job") or None,
        tile=int(h["tile"]) if h.get("tile") else None,
        photon_task=int(h["photon_task"]) if h.get("photon_task") else None,
        tiles_done=int(h.get("tiles_done", 0)),
        tiles_failed=int(h.get("tiles_failed", 0)),
        scenes_built=int(h.get("scenes_built", 0)),
        bvh_built=int(h.get("bvh_built", 0)),
        bvh_fetched=int(h.get("bvh_fetched", 0)),
        tags=[t for t in (h.get("tags") or "").split(",") if t],
        state=state or (WorkerState.busy if busy else WorkerState.idle),
        hung_recoveries=int(h.get("hung_recoveries", 0)),
        bvh_builds=int(h.get("bvh_builds", 0)),
        bvh_refits=int(h.get("bvh_refits", 0)),
        scene_reuses=int(h.get("scene_reuses", 0)),
        frames_prepared=int(h.get("frames_prepared", 0)),
        prepare_seconds=float(h.get("prepare_seconds") or 0.0),
    )
