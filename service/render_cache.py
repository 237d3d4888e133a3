"""The render cache: a scene a user has rendered before is answered with that job.

A job's *render key* is the sha256 of what decides its pixels:

* the scene's canonical JSON (`Scene.canonical_json`): camera, shapes,
  materials, film (size, filter, crop, half, denoise), integrator (type, spp,
  seed, depths), and every asset by its sha256, which is its content address:
  a changed mesh, texture or volume is another hash, so another key;
* the renderer's version (`service.__version__`), since a new renderer may
  draw other pixels from the same scene.

Farm settings are not in it because none changes pixels: ``samples_per_pass``
and ``local_size`` only split the same counter-keyed samples differently (the
image is the same up to float summation order, the tiled == untiled
invariant), and the priority, the tile lease and the attempts decide when,
not what. ``tile_size`` is in the scene, and so in the key, although it
changes no pixel either: keeping the key "the scene's hash" is simpler to
explain than a list of exempt fields.

The index lives in Redis (`Queue.remember_render`), per user: the assembly
records ``(owner, key) → job`` once the job is done, `lookup` answers a submit
only with a job of the same owner that is still done and whose image is
still stored, and deleting the job drops its entry. Another user's identical
scene is never an answer: a cache hit would tell them what someone else
rendered.
"""

from __future__ import annotations

import hashlib
import json

from . import __version__
from .jobs import Job, JobState
from .protocol.queue import Queue
from .scene import Scene
from .storage import Storage


def render_key(scene: Scene, version: str = __version__) -> str:
    """sha256 of the scene's canonical JSON and the renderer version."""
    doc = json.dumps({"renderer": version, "scene": scene.sha256()}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()


def lookup(queue: Queue, storage: Storage, owner: str, key: str) -> Job | None:
    """``owner``'s done job with render key ``key``, or None (a stale entry is dropped)."""
    jid = queue.cached_render(owner, key)
    if jid is None:
        return None
    job = queue.get_job(jid, tiles=False)
    if job is not None and job.state == JobState.done and job.owner == owner and storage.image_path(jid).is_file():
        return job
    if job is None or job.state != JobState.done:
        queue.forget_render(jid, owner, key)  # deleted, expired, or retried since: not an answer any more
    return None


def remember(queue: Queue, scene: Scene, job: Job) -> None:
    """Record a job that has just become done (the assembly calls it after writing the image)."""
    if job.owner:
        queue.forget_render(job.id)  # a refined job's entry for its earlier spp, should one have come back
        queue.remember_render(job.owner, render_key(scene), job.id)
