"""The farm's storage directory, owned by the API (workers reach it over HTTP).

Layout under the root::

    assets/<aa>/<sha256>          uploaded meshes and volumes, content-addressed
    jobs/<id>/scene.json          the validated scene as submitted
    jobs/<id>/tiles/<n>.exr       tile results (the name is the task: job + tile)
    jobs/<id>/photons/<p>-<c>.npy photon task results (job + pass + chunk)
    jobs/<id>/photons/<p>.npy     pass p's photon map: its chunks concatenated, written once
    jobs/<id>/photons/f<i>-<p>[-<c>].npy  the same of frame index i > 0 of a sequence
    jobs/<id>/image.exr           the final frame
    jobs/<id>/preview.png         the tone-mapped preview
    jobs/<id>/frames/<k>.exr|png  a sequence's frame k (scene frame number) and its preview
    tmp/                          uploads in progress; .deleted.<id>.<hex>: a deleted job's folder being removed
    submitting/<id>               a submit in progress: its scene is written, Redis has not taken the job yet

Every write goes to a temporary file in the same folder and is then renamed
over the target (`service.atomicfile`), so a reader (or a crash) never sees
half a file; a tile written twice (at-least-once delivery) is replaced whole by
identical bytes. The one exception is a tile's first write, which creates its
final name directly: a tile file is read only once Redis marks the tile done,
after the write (see `put_tile`). Assets and scenes are fsync-ed first; tiles
are not. The root and every folder under it are 0700, every file 0600:
scenes and images are only the farm's to read.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import secrets
import shutil
from collections.abc import AsyncIterator, Callable, Iterator
from pathlib import Path
from typing import TypeVar

from .atomicfile import (
    atomic_path,
    filesystem_now,
    idle_files,
    make_child,
    make_private,
    open_private,
    private_dir,
    protect_children,
    remove_abandoned,
    tmp_name,
    write_atomic,
    write_new,
)
from .scene.types import SHA256

T = TypeVar("T")

JOB_ID = re.compile(r"^[0-9a-z]{6,32}$")


class TooLarge(Exception):
    def __init__(self, limit: int):
        self.limit = limit
        super().__init__(f"upload exceeds the limit of {limit} bytes")


class JobDeleted(Exception):
    """A write into a job's folder found it gone: the job was deleted while the write was on its way."""

    def __init__(self, job_id: str):
        self.job_id = job_id
        super().__init__(f"job {job_id} was deleted")


class Storage:
    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        # A job's folder is made by its submit alone (`make_job_dir`); see `delete_job`.
        protect_children(self.root / "jobs")

    def ensure(self) -> None:
        make_private(self.root)
        for sub in ("assets", "jobs", "tmp"):
            private_dir(self.root / sub)

    def writable(self) -> bool:
        """True if a file can be created and removed under the root (readiness)."""
        try:
            self.ensure()
            probe = self.root / "tmp" / f".probe.{os.getpid()}.{secrets.token_hex(4)}"
            with open_private(probe) as f:
                f.write(b"ok")
            probe.unlink()
            return True
        except OSError:
            return False

    # -- assets --------------------------------------------------------------------------
    def asset_path(self, sha256: str) -> Path:
        if not SHA256.match(sha256):
            raise ValueError("not a sha256")
        return self.root / "assets" / sha256[:2] / sha256

    def has_asset(self, sha256: str) -> bool:
        return SHA256.match(sha256) is not None and self.asset_path(sha256).is_file()

    def asset_bytes(self, sha256: str) -> bytes:
        return self.asset_path(sha256).read_bytes()

    async def put_asset_stream(self, chunks: AsyncIterator[bytes], max_bytes: int) -> tuple[str, int, bool]:
        """Store a streamed upload under its sha256: (sha256, size, created). Raises TooLarge past max_bytes."""
        self.ensure()
        tmp = tmp_name(self.root / "tmp" / "upload")
        h = hashlib.sha256()
        size = 0
        try:
            with open_private(tmp) as f:
                async for chunk in chunks:
                    size += len(chunk)
                    if size > max_bytes:
                        raise TooLarge(max_bytes)
                    h.update(chunk)
                    f.write(chunk)
                f.flush()
                os.fsync(f.fileno())
            sha = h.hexdigest()
            target = self.asset_path(sha)
            if target.is_file():
                tmp.unlink()
                return sha, size, False
            private_dir(target.parent)
            os.replace(tmp, target)
            return sha, size, True
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    # -- jobs ------------------------------------------------------------------------------
    def job_dir(self, job_id: str) -> Path:
        if not JOB_ID.match(job_id):
            raise ValueError("not a job id")
        return self.root / "jobs" / job_id

    # -- submits in progress --------------------------------------------------------------
    # A submit writes the scene before Redis takes the job (a worker may claim a tile the moment it does, and
    # fetches the scene then). A submit that Redis refused removes the scene's folder at once; one whose
    # outcome is unknown (Redis unreachable or the reply lost, and Redis still unreachable to ask) leaves its
    # marker, and a later start of an API removes the folder where Redis has no such job (`idle_submits`).
    def submit_marker(self, job_id: str) -> Path:
        if not JOB_ID.match(job_id):
            raise ValueError("not a job id")
        return self.root / "submitting" / job_id

    def begin_submit(self, job_id: str) -> None:
        """Mark the job's submit in progress (before its scene is written)."""
        marker = self.submit_marker(job_id)
        private_dir(marker.parent)
        with open_private(marker):
            pass

    def end_submit(self, job_id: str) -> None:
        """The submit's outcome is known: Redis has the job (its files stay) or its folder is gone."""
        self.submit_marker(job_id).unlink(missing_ok=True)

    def idle_submits(self, idle_seconds: float) -> list[str]:
        """The jobs whose submit began ``idle_seconds`` ago or more and never said how it ended (its API died, or
        lost Redis mid-submit): far longer than a live submit takes (bounded by Redis's timeouts)."""
        return [p.name for p in idle_files(self.root / "submitting", idle_seconds, JOB_ID)]

    def make_job_dir(self, job_id: str) -> Path:
        """The job's folder, made (the one way one is made: no other write makes it again once deleted)."""
        private_dir(self.root / "jobs")
        return make_child(self.root / "jobs", self.job_dir(job_id).name)

    def put_scene(self, job_id: str, canonical_json: str) -> None:
        self.make_job_dir(job_id)
        write_atomic(self.job_dir(job_id) / "scene.json", canonical_json.encode())

    @contextlib.contextmanager
    def into_job(self, job_id: str) -> Iterator[None]:
        """A write into the job's folder: `JobDeleted` where it fails because the folder is gone (the job was deleted
        while the write was on its way: the write does not make the folder again, see `delete_job`)."""
        try:
            yield
        except FileNotFoundError as e:
            if self.job_dir(job_id).is_dir():
                raise
            raise JobDeleted(job_id) from e

    def scene_text(self, job_id: str) -> str | None:
        try:
            return (self.job_dir(job_id) / "scene.json").read_text()
        except (OSError, ValueError):
            return None

    def tile_path(self, job_id: str, tile: int) -> Path:
        return self.job_dir(job_id) / "tiles" / f"{int(tile)}.exr"

    def put_tile(self, job_id: str, tile: int, data: bytes) -> None:
        """Store a vetted tile upload. The first write of a tile creates its final name directly
        (`write_new`: no temporary name, no rename; a repeat replaces the file whole). A tile file
        is read only once Redis marks the tile done, which follows the write: a torn one, left by
        an API killed mid-write, belongs to a tile not done, and its next upload replaces it."""
        # No fsync (it was a third of an upload's cost): a tile lost to a power cut
        # is found missing at assembly and rendered again, so nothing is lost.
        with self.into_job(job_id):
            write_new(self.tile_path(job_id, tile), data)

    def put_tile_checked(self, job_id: str, tile: int, data: bytes, check: Callable[[Path], T]) -> T:
        """Store a tile upload that ``check(path)`` reads and vets first: its answer.

        The bytes are written once, to the temporary file beside the tile's path, which
        ``check`` reads (OpenImageIO opens only files) and which is renamed into place
        only when ``check`` returns; if it raises, nothing is stored. (Writing a temporary
        file to read, then the tile again, was a tenth of an upload's cost.)"""
        with self.into_job(job_id), atomic_path(self.tile_path(job_id, tile), suffix=".exr") as tmp:
            with open_private(tmp) as f:
                f.write(data)
            return check(tmp)

    @staticmethod
    def _photon_name(pass_index: int, frame_index: int) -> str:
        """A pass's file name stem: ``<p>``, a sequence's later frames' ``f<i>-<p>`` (frame index i > 0)."""
        return f"f{int(frame_index)}-{int(pass_index)}" if frame_index else f"{int(pass_index)}"

    def photon_chunk_path(self, job_id: str, pass_index: int, chunk: int, frame_index: int = 0) -> Path:
        return self.job_dir(job_id) / "photons" / f"{self._photon_name(pass_index, frame_index)}-{int(chunk)}.npy"

    def put_photon_chunk(self, job_id: str, pass_index: int, chunk: int, data: bytes, frame_index: int = 0) -> None:
        # Durable (unlike tiles): the gather of every tile depends on it, and the
        # farm cannot yet send a lost photon task back to the queue.
        with self.into_job(job_id):
            write_atomic(self.photon_chunk_path(job_id, pass_index, chunk, frame_index), data)

    def photon_pass_path(self, job_id: str, pass_index: int, frame_index: int = 0) -> Path:
        return self.job_dir(job_id) / "photons" / f"{self._photon_name(pass_index, frame_index)}.npy"

    def put_photon_pass(self, job_id: str, pass_index: int, data: bytes, frame_index: int = 0) -> None:
        with self.into_job(job_id):
            write_atomic(self.photon_pass_path(job_id, pass_index, frame_index), data)

    def image_path(self, job_id: str) -> Path:
        return self.job_dir(job_id) / "image.exr"

    def preview_path(self, job_id: str) -> Path:
        return self.job_dir(job_id) / "preview.png"

    def frame_image_path(self, job_id: str, frame: int) -> Path:
        """A sequence's frame (scene frame number ``frame``); served as ``NAME.####.exr``."""
        return self.job_dir(job_id) / "frames" / f"{int(frame)}.exr"

    def frame_preview_path(self, job_id: str, frame: int) -> Path:
        return self.job_dir(job_id) / "frames" / f"{int(frame)}.png"

    def delete_job(self, job_id: str) -> None:
        """Remove the job's folder. It is renamed away first (atomically), then removed: a write into it that was on
        its way (a tile upload, a frame's assembly, the final preview) fails from the rename on (`into_job`) and makes
        nothing again (`make_job_dir`). Removed in place, a file written meanwhile made the last rmdir fail or the
        write made the folder again: the folder stayed for good. A removal cut short (the API killed) is finished by
        an API's next start (`remove_deleted_leftovers`)."""
        folder = self.job_dir(job_id)
        trash = self.root / "tmp" / f"{_DELETED}{job_id}.{secrets.token_hex(4)}"
        try:
            private_dir(trash.parent)
            os.rename(folder, trash)
        except FileNotFoundError:
            return  # no folder (a submit that never wrote one, or deleted already)
        except OSError:  # (no tmp/ to be made, say): removed in place, as before, rather than not at all
            trash = folder
        shutil.rmtree(trash, ignore_errors=True)

    def remove_abandoned_results(self, idle_seconds: float) -> int:
        """Remove the temporary files that nothing has written for ``idle_seconds`` in the jobs' folders (``jobs/<id>/``
        and its ``tiles/``, ``photons/``, ``frames/``): a frame, a preview, a tile or a photon map being written when its
        API was killed (-9, a crash, a power cut). The recovery loop writes the frame again; its temporary, as big as
        the frame, stayed for good beside it. How many were removed."""
        jobs = self.root / "jobs"
        try:
            now = filesystem_now(jobs)
            folders = [p for p in jobs.iterdir() if p.is_dir()]
        except OSError:  # no jobs yet, or the folder unusable: nothing of ours there
            return 0
        removed = 0
        for job in folders:
            for folder in (job, job / "tiles", job / "photons", job / "frames"):
                removed += len(remove_abandoned(folder, idle_seconds, now))
        return removed

    def remove_deleted_leftovers(self) -> int:
        """Finish the removals of deleted jobs' folders cut short (`delete_job`); how many there were."""
        try:
            left = [p for p in (self.root / "tmp").iterdir() if p.name.startswith(_DELETED) and p.is_dir()]
        except OSError:
            return 0
        for path in left:
            shutil.rmtree(path, ignore_errors=True)
        return len(left)


_DELETED = ".deleted."
"""The name prefix of a deleted job's folder while it is removed (in ``tmp/``)."""
