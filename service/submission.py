"""Submitting a job: the use case behind ``POST /v1/jobs``, kept out of the route.

`Submission.submit` takes the raw body and does, in order, what makes a job:

1. a client over ``max_queued_jobs_per_client`` is refused first (429), so it
   costs no validation;
2. the scene is validated completely (`service.scene.validate_scene`): depth
   and counts on the parsed JSON before any model is built, then the models in
   strict mode;
3. every asset it names is read as a worker would read it (`asset_checks`);
4. unless the submit opts out (``no_cache``), a done job of the same owner
   with the same render key (scene, assets, renderer version: see
   `service.render_cache`) is the answer: its id, ``cached: true``, and
   nothing is stored or enqueued;
5. the scene is stored, split into tasks (frames × tiles for a sequence:
   `service.protocol.frames`) and enqueued, under a lock that
   counts the client's jobs again, so one API process never lets a client past
   its limit; an idempotency key (``client_token``) that names an earlier job
   returns that job (or 409 when the scene or priority differ).

An import request (``{"import": {"format", "asset", "files"}, "overrides"}``,
see `service.importers.farm`) is converted first, by the same importer as the
CLI, into a scene that then goes through 2-4 like any other; its warnings
are stored on the job and returned with the submit result.

A refusal is a `Refused` carrying the HTTP status and the messages that name
the fields; the route turns it into its error body. Nothing invalid is stored
or enqueued, so nothing invalid reaches a worker. One `Submission` serves one
farm; it holds the asset checks' cache and the submit lock.
"""

from __future__ import annotations

import hashlib
import json
import logging
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import redis

from . import render_cache
from .asset_checks import AssetChecks
from .imaging import denoise
from .jobs import JobStage, JobState, SubmitResult
from .protocol.connection import refusal
from .protocol.frames import sequence_fields
from .protocol.queue import Queue, Stage
from .scene import Scene, SceneError, tile_grid, validate_scene
from .scene.timeline import scene_at
from .settings import Settings
from .storage import Storage, write_atomic

log = logging.getLogger(__name__)


class Refused(Exception):
    """A submit that is refused: ``status`` (409, 422, 429), ``detail`` and field-naming ``errors``."""

    def __init__(self, status: int, detail: str, errors: list[str] | None = None, headers: dict | None = None):
        self.status = status
        self.detail = detail
        self.errors = errors
        self.headers = headers
        super().__init__(detail)


@dataclass
class Submitted:
    result: SubmitResult
    location: str | None  # the new job's URL; None when an idempotency key or the render cache named an earlier job


class Submission:
    def __init__(self, settings: Settings, queue: Queue, storage: Storage, on_enqueue: Callable[[str], None] | None = None):
        """``on_enqueue(job id)``: called after a submit that left tiles to enqueue (service/protocol/enqueueing.py)."""
        self.on_enqueue = on_enqueue
        self.settings = settings
        self.queue = queue
        self.storage = storage
        self.assets = AssetChecks(storage, settings.limits)
        # Count and submit under one lock, so that one API process never lets a client past its limit.
        self._owner_lock = threading.Lock()

    def submit(
        self,
        body: bytes,
        priority: int,
        client_token: str | None,
        owner: str,
        may_use: Callable[[str], bool] | None = None,
        no_cache: bool = False,
        require_tags: tuple[str, ...] = (),
    ) -> Submitted:
        """Validate, store and enqueue; ``owner`` is whose job it is (and whose limit it counts against),
        ``may_use(sha256)`` says whether the submitter may name that asset (None: any); ``no_cache``
        renders again even when the owner has a done job of the same render key."""
        if not body.strip():
            raise Refused(422, "body: a scene (JSON) is required")
        self._check_queued_limit(owner)  # early: a client over its limit costs no validation
        scene, warnings = self.validate_with_warnings(body, may_use)
        if not no_cache:
            hit = render_cache.lookup(self.queue, self.storage, owner, render_cache.render_key(scene))
            if hit is not None:
                n_photon = hit.photon_counts.total if hit.photon_counts else 0
                result = SubmitResult(id=hit.id, state=hit.state, tiles=hit.counts.total, photon_tasks=n_photon, created=False, cached=True)
                return Submitted(result, None)
        tiles = tile_grid(scene.film)
        job_id = secrets.token_hex(6)
        stages, fields, frames, n_photon = self._job_of(scene, len(tiles), owner, warnings, require_tags)
        self.storage.begin_submit(job_id)
        try:
            self.storage.put_scene(job_id, scene.canonical_json())
        except BaseException:
            self._abandon_files(job_id, None)
            raise
        with self._owner_lock:
            sent = False  # whether Redis may have the job (the submit script was sent)
            try:
                self._check_queued_limit(owner)
                sent = True
                jid, created = self.queue.submit(job_id, priority=priority, stages=stages, fields=fields, client_token=client_token)
            except BaseException as e:
                self._abandon_files(job_id, e if sent else None)
                raise
            if created:
                self.storage.end_submit(job_id)  # Redis has the job: the files are its own now
                self.queue.own(jid, owner)
        if not created:
            self.storage.delete_job(job_id)
            self.storage.end_submit(job_id)
            existing = self.queue.get_job(jid, tiles=False)
            if existing is None:
                raise Refused(404, f"job {jid} not found")
            if existing.scene_sha256 != fields["scene_sha256"] or existing.priority != priority:
                raise Refused(409, f"client_token: already used by job {jid} for a different scene or priority")
            n_existing = existing.photon_counts.total if existing.photon_counts else 0
            result = SubmitResult(id=jid, state=existing.state, tiles=existing.counts.total, photon_tasks=n_existing, created=False)
            return Submitted(result, None)
        if self.on_enqueue is not None and len(tiles) * len(frames) > self.queue.enqueue_chunk:
            self.on_enqueue(jid)  # the tiles after the first chunk, in the background
        result = SubmitResult(
            id=jid, state=JobState.queued, tiles=len(tiles) * len(frames), photon_tasks=n_photon, created=True, warnings=warnings
        )
        return Submitted(result, f"/v1/jobs/{jid}")

    def _job_of(
        self, scene: Scene, n_tiles: int, owner: str, warnings: list[str], require_tags: tuple[str, ...]
    ) -> tuple[list[Stage], dict[str, Any], range, int]:
        """The job's stages and fields in Redis: (stages, fields, frames, photon tasks)."""
        fields: dict[str, Any] = {
            "name": scene.name,
            "scene_sha256": scene.sha256(),
            "width": scene.film.width,
            "height": scene.film.height,
            "spp": scene.integrator.spp,
            "tile_size": scene.film.tile_size,
            "owner": owner,
        }
        if warnings:
            fields["warnings"] = json.dumps(warnings)
        if require_tags:
            fields["require_tags"] = ",".join(require_tags)  # only workers with all of them claim its tasks
        frames = scene.animation.frames() if scene.animation is not None else range(1, 2)
        fields.update(sequence_fields(frames, n_tiles))
        stages, n_photon = stages_of(scene, n_tiles * len(frames), fields, len(frames))
        return stages, fields, frames, n_photon

    def _abandon_files(self, job_id: str, error: BaseException | None) -> None:
        """The scene's folder of a submit that failed (``error``: what the submit script's call raised; None: it was
        never sent), removed where Redis surely has no such job: the script was not sent, Redis refused it (out of
        memory, MISCONF: it writes nothing then), or Redis answers now that it has no such job. Where Redis cannot
        say (unreachable), the folder and its marker stay: a later API start removes it (`Storage.idle_submits`).
        Before, the folder of every submit Redis refused stayed for good."""
        if error is not None and refusal(error) is None:
            try:
                if self.queue.job_states([job_id])[0] is not None:  # the script ran: only what followed failed
                    self.storage.end_submit(job_id)
                    return
            except redis.RedisError:
                log.warning("job %s: Redis did not answer its submit; its files stay until an API's start can ask", job_id)
                return
        self.storage.delete_job(job_id)
        self.storage.end_submit(job_id)

    def validate(self, body: bytes, may_use: Callable[[str], bool] | None = None) -> Scene:
        """The scene in ``body``, checked completely (contract and assets), or `Refused` (422)."""
        return self.validate_with_warnings(body, may_use)[0]

    def validate_with_warnings(self, body: bytes, may_use: Callable[[str], bool] | None = None) -> tuple[Scene, list[str]]:
        """The scene in ``body`` (or the one an import request converts to) and the import's warnings."""
        try:
            text = body.decode("utf-8")  # JSON is UTF-8; json.loads would raise UnicodeDecodeError (a 500)
        except UnicodeDecodeError as e:
            raise Refused(422, "the scene is invalid", [f"body: not UTF-8 text (byte {e.start}: {e.reason})"]) from None
        warnings: list[str] = []
        if '"import"' in text:
            text, warnings, may_use = self._imported(text, may_use)
        try:
            scene = validate_scene(text, self.settings.limits)
        except SceneError as e:
            raise Refused(422, "the scene is invalid", e.messages) from None
        errors = self.assets.problems(scene, may_use, warnings)
        if scene.film.denoise and not denoise.available():
            errors.append(f"film.denoise: {denoise.DenoiserMissing()}")
        if errors:
            raise Refused(422, "the scene is invalid", errors)
        return self._one_frame(scene), warnings

    def _one_frame(self, scene: Scene) -> Scene:
        """An animation's only frame becomes its still (tracks applied: the job is a still, as
        ever); a sequence stays animated, and each worker evaluates its frames (docs/animation.md)."""
        anim = scene.animation
        if anim is None or anim.is_still():
            return scene
        if anim.frame_count() > 1:  # (a photon-mapping sequence traces every frame's passes: `stages_of`)
            return scene
        try:
            return scene_at(scene, anim.start, self.settings.limits)
        except SceneError as e:
            raise Refused(422, "the scene is invalid", e.messages) from None

    def _imported(self, text: str, may_use: Callable[[str], bool] | None) -> tuple[str, list[str], Callable[[str], bool] | None]:
        """An import request converted to a scene's JSON text, its warnings, and who may use which asset
        (the assets the conversion made too); any other body comes back unchanged."""
        from .importers.farm import convert_import, is_import

        try:
            doc = json.loads(text)
        except (ValueError, RecursionError):  # (JSONDecodeError, or an integer of more than 4300 digits)
            return text, [], may_use  # not JSON: validate_scene says so
        if not is_import(doc):
            return text, [], may_use

        def usable(sha: str) -> bool:
            return self.storage.has_asset(sha) and (may_use is None or may_use(sha))

        try:
            scene, warnings, made = convert_import(doc, self.settings.limits, self.storage.asset_bytes, usable, self._store_asset)
        except SceneError as e:
            raise Refused(422, "the import is refused", e.messages) from None
        return json.dumps(scene), warnings, (None if may_use is None else lambda sha: sha in made or may_use(sha))

    def _store_asset(self, data: bytes) -> str:
        """Store bytes an import made (an image a .glb embeds) as an asset; its sha256."""
        sha = hashlib.sha256(data).hexdigest()
        if not self.storage.has_asset(sha):
            target = self.storage.asset_path(sha)
            target.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(target, data)
        return sha

    def _check_queued_limit(self, owner: str) -> None:
        limit = self.settings.max_queued_jobs_per_client
        active = self.queue.active_jobs_of(owner)
        if active >= limit:
            raise Refused(
                429,
                f"max_queued_jobs_per_client: this client has {active} queued or running jobs, the limit is {limit}; "
                "wait for some to finish or cancel them",
                headers={"Retry-After": "5"},
            )


def stages_of(scene: Scene, n_tiles: int, fields: dict, n_frames: int = 1) -> tuple[list[Stage], int]:
    """The job's task kinds: a photon job's gather tiles wait on its frames x passes x photon_tasks photon
    tasks (each frame's passes are maps of their own: service/protocol/photons.py numbers them). A
    sequence's frame gathers once its own photon tasks are done (the queue's per-frame gate,
    lua/photon_frames.lua, reads ``photon_passes`` and ``photon_chunks`` set here)."""
    integ = scene.integrator
    if integ.type != "photon":
        return [Stage("tile", n_tiles, JobStage.tiles.value)], 0
    n_photon = n_frames * integ.passes * integ.photon_tasks
    fields["photon_chunks"] = integ.photon_tasks
    fields["photon_passes"] = integ.passes
    return [
        Stage("photon", n_photon, JobStage.photons.value),
        Stage("tile", n_tiles, JobStage.gather.value, after="photon"),
    ], n_photon
