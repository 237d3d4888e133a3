"""Refining a finished render: ``POST /v1/jobs/{id}/refine`` with ``{"add_spp": N}`` (``clfarm refine JOB --spp +N``).

A done job of spp S is rendered on to S + N samples per pixel without
rendering its first S again: every tile renders samples [S, S + N) only, and
the assembly adds them to the stored sums of samples [0, S). Sample i of a
pixel draws the same random numbers however and whenever it is rendered (the
RNG is keyed by pixel and sample index), so the refined image equals a fresh
render of S + N samples up to float summation order.

The steps, each safe to repeat:

1. the sums of samples [0, S) (Σ f·L, Σ f, the AOV sums and counts over the
   film window: the stored sums of an earlier refine plus the job's tiles) are
   written to ``film/S.exr`` in the job's folder (a whole-window tile-result
   EXR: `film_sums_path`), once: a repeated or racing refine finds it there;
2. one atomic queue step (`service.protocol.refine`) takes the job from done
   to running, with ``spp`` S + N and ``first_sample`` S, and queues every
   tile again; a racing refine of the same job finds the spp changed (409);
3. the stored scene gets ``integrator.spp`` S + N (the job's scene, its status
   and the EXR's ``clfarm:spp`` show the new spp; should the API die before
   writing it, the assembly writes it: `refined_scene`), and the job's render
   cache entry (for spp S) is dropped: the old scene is no cache hit any more,
   and once done, the job answers the refined scene's.

A worker renders the range the queue names (`Queue.sample_range`) and stamps
it on the tile (``clfarm:sample_range``); an upload for another range (a
worker that rendered the previous round) is refused (`check_tile_samples`).

Not refinable (409 with the reason): photon mapping (each progressive pass's
gather uses that pass's photon map: more samples per pass would trace every
pass again) and adaptive sampling (``noise_threshold``: each block decided its
own sample count, so there is no common next sample).
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from .atomicfile import write_atomic
from .imaging.assemble import FilmAccumulator
from .jobs import Job, JobState
from .protocol.queue import Queue
from .protocol.tile_result import TileResult
from .scene import Scene, tile_grid, validate_scene
from .scene.limits import Limits
from .storage import Storage


@dataclass
class RefineRefused(Exception):
    status: int
    detail: str
    errors: list[str] = field(default_factory=list)


def film_sums_path(storage: Storage, job_id: str, samples: int) -> Path:
    """The stored sums of samples [0, samples) of every pixel of a refined job."""
    return storage.job_dir(job_id) / "film" / f"{int(samples)}.exr"


def not_refinable(scene: Scene) -> str | None:
    """Why the scene's integrator cannot refine, or None."""
    integ = scene.integrator
    if integ.type == "photon":
        return (
            "integrator.type: photon mapping cannot be refined (each progressive pass gathers from its own photon map, "
            "so more samples would trace every pass again); submit it with more spp or passes"
        )
    if getattr(integ, "noise_threshold", None) is not None:
        return (
            "integrator.noise_threshold: an adaptively sampled job cannot be refined (each pixel block chose its own "
            "sample count); submit it with a lower noise_threshold"
        )
    if integ.type == "bdpt":
        return (
            "integrator.type: a bdpt job cannot be refined yet (its light image is normalised by the job's spp as a whole); "
            "submit it with more spp"
        )
    if scene.animation is not None and scene.animation.frame_count() > 1:
        return "animation: a sequence of frames cannot be refined yet (refine renders a still's film on); submit it with more spp"
    return None


def with_spp(scene: Scene, spp: int) -> Scene:
    return scene.model_copy(update={"integrator": scene.integrator.model_copy(update={"spp": spp})})


def refined_scene(storage: Storage, job_id: str, scene: Scene, job: Job) -> Scene:
    """The job's scene with the job's spp (stored again if a refine's API died before storing it)."""
    if job.refines == 0 or scene.integrator.spp == job.spp:
        return scene
    scene = with_spp(scene, job.spp)
    storage.put_scene(job_id, scene.canonical_json())
    return scene


def load_base(acc: FilmAccumulator, storage: Storage, job_id: str, first_sample: int) -> None:
    """Add the stored sums of samples [0, first_sample) (nothing for 0) to a fresh accumulator."""
    if first_sample <= 0:
        return
    path = film_sums_path(storage, job_id, first_sample)
    if not path.is_file():
        raise ValueError(f"the stored sums of the first {first_sample} samples per pixel are missing")
    acc.add_base(TileResult.read_exr(path))


def store_sums(storage: Storage, job_id: str, scene: Scene, first_sample: int, spp: int) -> None:
    """Write the sums of samples [0, spp): those of [0, first_sample) plus the job's tiles.

    Written once: spp only grows, so the file of a given spp never changes, and a
    second writer (a racing refine, which may read tiles that the winner's round has
    already replaced) must not replace it: the file is linked into place only if absent."""
    target = film_sums_path(storage, job_id, spp)
    if target.is_file():
        return
    acc = FilmAccumulator(scene.film)
    load_base(acc, storage, job_id, first_sample)
    for tile in tile_grid(scene.film):
        path = storage.tile_path(job_id, tile.index)
        if not path.is_file():
            raise RefineRefused(409, f"job {job_id}: the result of tile {tile.index} is missing from storage; cannot refine")
        acc.add(TileResult.read_exr(path))
    film = scene.film
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(6)}")
    sums = acc.as_result((0, spp))
    del acc  # the float64 sums (104 bytes a pixel) go before the file's pixels and bytes are made
    write_atomic(tmp, sums.to_exr_bytes(film.width, film.height))
    del sums
    try:
        os.link(tmp, target)
    except FileExistsError:
        pass  # another refine stored them first (from the tiles of the round before)
    finally:
        tmp.unlink(missing_ok=True)


def check_add_spp(add: int, spp: int, limits: Limits) -> None:
    """422 naming ``add_spp`` unless it is a whole number >= 1 that keeps the spp within max_spp."""
    if isinstance(add, bool) or not isinstance(add, int) or add < 1:
        msg = f"add_spp: must be a whole number >= 1, not {add!r}"
        raise RefineRefused(422, msg, [msg])
    if spp + add > limits.max_spp:
        msg = f"add_spp: {spp} + {add} samples per pixel exceeds the limit max_spp={limits.max_spp}"
        raise RefineRefused(422, msg, [msg])


def refine(queue: Queue, storage: Storage, limits: Limits, job: Job, add_spp: int) -> None:
    """Take a done job on by ``add_spp`` samples per pixel (RefineRefused with the status and reason)."""
    text = storage.scene_text(job.id)
    if text is None:
        raise RefineRefused(404, f"job {job.id} not found")
    scene = validate_scene(text, limits)
    reason = not_refinable(scene)
    if reason:
        raise RefineRefused(409, f"job {job.id}: {reason}", [reason])
    check_add_spp(add_spp, job.spp, limits)
    add = add_spp
    if job.state != JobState.done:
        raise RefineRefused(409, f"job {job.id} is {job.state.value}; only a done job can be refined")
    new_spp = job.spp + add
    store_sums(storage, job.id, scene, job.first_sample, job.spp)
    refined = with_spp(scene, new_spp)
    status, _ = queue.refine(job.id, job.spp, new_spp, refined.sha256())
    if status == "missing":
        raise RefineRefused(404, f"job {job.id} not found")
    if status == "changed":
        raise RefineRefused(409, f"job {job.id} was refined by another request meanwhile; read it and refine again")
    if status != "ok":
        raise RefineRefused(409, f"job {job.id} is {status}; only a done job can be refined")
    storage.put_scene(job.id, refined.canonical_json())
    queue.forget_render(job.id)  # the spp-S scene is no cache hit now; the refined one will be once done


def check_tile_samples(queue: Queue, job_id: str, result: TileResult) -> str | None:
    """Why a tile upload's samples are not those of the job's current round, or None."""
    return samples_mismatch(queue.sample_range(job_id), result)


def samples_mismatch(expected: tuple[int, int] | None, result: TileResult) -> str | None:
    """Why the tile's samples are not ``expected`` (the round's range; None: the job is gone), or None."""
    if expected is None:
        return None  # the job is gone: the completion step says so
    got = result.sample_range
    if got is None:
        return None if expected[0] == 0 else f"the tile states no sample range; this round renders samples {expected}"
    if tuple(got) != expected:
        return f"the tile holds samples [{got[0]}, {got[1]}); this round renders [{expected[0]}, {expected[1]})"
    return None
