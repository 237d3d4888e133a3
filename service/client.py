"""The API's HTTP client, as the CLI (and the benchmarks) use it.

`prepare_scene` turns a scene file into a farm scene: every mesh and the
volume's density grid named by ``file`` (a path relative to the scene file)
is uploaded as an asset and named by its sha256 instead. Only files inside the
scene file's folder, once ``..`` and symlinks are resolved (`resolve_named_file`),
unless the caller allows the others: a scene from elsewhere must not make the
CLI upload ``../../.ssh/id_rsa`` or ``/etc/shadow``. `FarmClient.events` follows a job's SSE stream
(parsed by httpx-sse) and reconnects with ``Last-Event-ID`` (backing off) when the API restarts.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import tenacity
from httpx_sse import EventSource, connect_sse

from .backoff import exponential
from .jobs import TERMINAL_STATES
from .scene import validate_scene
from .scene.limits import Limits
from .scene.shapes import Mesh, Terrain
from .scene_files import check_named_files, read_named_file

_TERMINAL = frozenset(state.value for state in TERMINAL_STATES)


class FarmError(RuntimeError):
    def __init__(self, status: int, detail: str, errors: list[str] | None = None):
        self.status = status
        self.detail = detail
        self.errors = errors or []
        super().__init__(f"HTTP {status}: {detail}")


def _raise_for(resp: httpx.Response) -> None:
    if resp.status_code < 400:
        return
    try:
        body = resp.json()
        detail, errors = str(body.get("detail", resp.text)), list(body.get("errors") or [])
    except ValueError:
        detail, errors = resp.text[:500], []
    if resp.status_code == 404 and detail.strip() in ("Not Found", ""):
        # no route of the farm's: every 404 of one names what is missing ("job J not found"). A URL with
        # a path (CLFARM_URL=http://host:8000/v1) printed a bare "Not Found" for every command.
        detail = (
            f"{resp.request.url.copy_with(query=None)} is no route of the farm's (404 Not Found): "
            "CLFARM_URL (or --url) is the farm's address without a path, e.g. http://127.0.0.1:8000"
        )
    raise FarmError(resp.status_code, detail, errors)


def _seg(value: object) -> str:
    """``value`` as one path segment: percent-encoded, dots too, so that an id such as ``../jobs/ID``
    stays inside its route (``clfarm workers remove ../jobs/ID`` was DELETE /v1/jobs/ID: the job deleted)."""
    from urllib.parse import quote

    return quote(str(value), safe="").replace(".", "%2E")


class FarmClient:
    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.url = url.rstrip("/")
        self.http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> FarmClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _json(self, method: str, url: str, **kw) -> Any:
        resp = self.http.request(method, url, **kw)
        _raise_for(resp)
        if not resp.content:
            return None
        try:
            return resp.json()
        except ValueError:  # (a JSONDecodeError traceback in the CLI)
            kind = resp.headers.get("content-type", "no content type")
            raise FarmError(502, f"{self.url} answered {method} {resp.url.path} with {kind}, not JSON: is it a clfarm API?") from None

    # -- assets and jobs -----------------------------------------------------------------
    def upload_asset(self, data: bytes) -> str:
        sha = hashlib.sha256(data).hexdigest()
        if self.http.head(f"/v1/assets/{_seg(sha)}").status_code == 200:
            return sha
        return self._json("POST", "/v1/assets", params={"sha256": sha}, content=data, headers={"content-type": "application/octet-stream"})[
            "sha256"
        ]

    def submit(
        self, scene: dict, priority: int = 50, client_token: str | None = None, no_cache: bool = False, require_tags: str | None = None
    ) -> dict:
        params: dict[str, Any] = {"priority": priority}
        if client_token:
            params["client_token"] = client_token
        if no_cache:
            params["no_cache"] = "true"
        if require_tags:
            params["require_tags"] = require_tags
        return self._json("POST", "/v1/jobs", params=params, content=json.dumps(scene), headers={"content-type": "application/json"})

    def job(self, job_id: str, tiles: bool = True, tiles_from: int = 0, tiles_limit: int | None = None) -> dict:
        """The job; with ``tiles``, a page of its tiles (every tile of a job of up to 10000; ``tiles_next``
        names the next page). ``tiles=False`` is what a poll needs: its size does not grow with the job's."""
        params: dict[str, Any] = {"tiles": "true" if tiles else "false"}
        if tiles and tiles_from:
            params["tiles_from"] = int(tiles_from)
        if tiles and tiles_limit is not None:
            params["tiles_limit"] = int(tiles_limit)
        return self._json("GET", f"/v1/jobs/{_seg(job_id)}", params=params)

    def jobs(self, status: str | None = None, limit: int = 50, cursor: int | None = None) -> dict:
        params: dict[str, Any] = {"limit": limit}
        if status:
            params["status"] = status
        if cursor is not None:
            params["cursor"] = cursor
        return self._json("GET", "/v1/jobs", params=params)

    def cancel(self, job_id: str) -> dict:
        return self._json("POST", f"/v1/jobs/{_seg(job_id)}/cancel")

    def retry(self, job_id: str) -> dict:
        return self._json("POST", f"/v1/jobs/{_seg(job_id)}/retry")

    def tile_log(self, job_id: str, tile: int) -> dict:
        """The failed attempts of a tile, each with what its worker logged (GET /v1/jobs/{id}/tiles/{n}/log)."""
        return self._json("GET", f"/v1/jobs/{_seg(job_id)}/tiles/{_seg(tile)}/log")

    def refine(self, job_id: str, add_spp: int) -> dict:
        """Render a done job on by ``add_spp`` samples per pixel (the job, running again)."""
        return self._json("POST", f"/v1/jobs/{_seg(job_id)}/refine", json={"add_spp": add_spp})

    def delete(self, job_id: str) -> None:
        self._json("DELETE", f"/v1/jobs/{_seg(job_id)}")

    def patch_job(self, job_id: str, priority: int | None = None, suspended: bool | None = None) -> dict:
        """Change a job's priority and/or suspend (True) or resume (False) it."""
        body: dict[str, Any] = {}
        if priority is not None:
            body["priority"] = priority
        if suspended is not None:
            body["suspended"] = suspended
        return self._json("PATCH", f"/v1/jobs/{_seg(job_id)}", json=body)

    def workers(self) -> list[dict]:
        return self._json("GET", "/v1/workers")

    def control_worker(self, worker_id: str, action: str) -> dict | None:
        """``drain``, ``disable``, ``enable`` (the worker as it is now) or ``remove`` (None)."""
        if action == "remove":
            return self._json("DELETE", f"/v1/workers/{_seg(worker_id)}")
        return self._json("POST", f"/v1/workers/{_seg(worker_id)}/{action}")

    def download(self, path: str, out: Path) -> int:
        """Stream a result to ``out`` atomically; returns its size."""
        out = Path(out)
        tmp = out.with_name(f".{out.name}.part")
        with self.http.stream("GET", path) as resp:
            if resp.status_code >= 400:
                resp.read()
                _raise_for(resp)
            size = 0
            with open(tmp, "wb") as f:
                for chunk in resp.iter_bytes():
                    f.write(chunk)
                    size += len(chunk)
        tmp.replace(out)
        return size

    def fetch_image(self, job_id: str, out: Path) -> int:
        return self.download(f"/v1/jobs/{_seg(job_id)}/image.exr", out)

    def fetch_preview(self, job_id: str, out: Path) -> int:
        return self.download(f"/v1/jobs/{_seg(job_id)}/preview.png", out)

    # -- a sequence's frames (a still is a one-frame job) ------------------------------------
    def frames(self, job_id: str, start: int | None = None, limit: int | None = None) -> dict:
        """A page of the job's frames from frame number ``start`` (the first by default); ``next`` starts the next."""
        params: dict[str, Any] = {}
        if start is not None:
            params["from"] = int(start)
        if limit is not None:
            params["limit"] = int(limit)
        return self._json("GET", f"/v1/jobs/{_seg(job_id)}/frames", params=params)

    def frame(self, job_id: str, frame: int) -> dict:
        return self._json("GET", f"/v1/jobs/{_seg(job_id)}/frames/{int(frame)}")

    def fetch_frame(self, job_id: str, frame: int, out: Path) -> int:
        return self.download(f"/v1/jobs/{_seg(job_id)}/frames/{int(frame)}/image.exr", out)

    def fetch_frame_preview(self, job_id: str, frame: int, out: Path) -> int:
        return self.download(f"/v1/jobs/{_seg(job_id)}/frames/{int(frame)}/preview.png", out)

    def retry_frame(self, job_id: str, frame: int) -> dict:
        return self._json("POST", f"/v1/jobs/{_seg(job_id)}/frames/{int(frame)}/retry")

    def fetch_photons(self, job_id: str, pass_index: int, out: Path) -> int:
        """A photon job's photon map of one pass (.npy of the photon dtype)."""
        return self.download(f"/v1/jobs/{_seg(job_id)}/photons/{_seg(pass_index)}.npy", out)

    # -- events ------------------------------------------------------------------------------
    def events(self, job_id: str, reconnect_for: float = 120.0, after: str | None = None) -> Iterator[tuple[str, dict]]:
        """(event type, data) until the job ends; survives API restarts for ``reconnect_for`` seconds.

        ``after`` (an event id; ``"0-0"``: the job's whole history) replays the events
        after it instead of starting with a snapshot.
        """
        last_id: str | None = after
        dropped: httpx.TransportError | None = None  # what ended the last connection: an outage begins
        while True:
            # Reconnect while the API is down or answers 5xx, backing off from 0.2 s up to 5 s, for
            # reconnect_for seconds from the first failure (then its error is raised); a 4xx is final.
            for attempt in tenacity.Retrying(
                retry=tenacity.retry_if_exception(_worth_reconnecting),
                stop=tenacity.stop_after_delay(reconnect_for),
                wait=exponential(0.2, 5.0),
                reraise=True,
            ):
                with attempt:
                    if dropped is not None:  # the outage's first failure: back off before reconnecting
                        failed, dropped = dropped, None
                        raise failed
                    connection, source = self._connect_events(job_id, last_id)
            with connection:
                try:
                    for message in source.iter_sse():
                        if not message.data:
                            continue
                        if message.id:
                            last_id = message.id
                        kind, payload = message.event, json.loads(message.data)
                        yield kind, payload
                        if kind in ("state", "snapshot") and payload.get("state") in _TERMINAL:
                            return
                        job_gone = "tile" not in payload and "task" not in payload and "not found" in payload.get("message", "")
                        if kind == "error" and job_gone:
                            return
                except httpx.TransportError as e:
                    dropped = e
                    continue
            # The server ended the stream cleanly before the job ended: an API shutting down closes
            # its streams so, and so does a deleted job's. Ask which; go on following a live job.
            try:
                job = self.job(job_id, tiles=False)
            except FarmError as e:
                if e.status == 404:
                    return  # deleted
                raise
            except httpx.TransportError as e:
                dropped = e  # the API is going down: back off and reconnect
                continue
            if job["state"] in _TERMINAL:
                yield "snapshot", job
                return

    def _connect_events(self, job_id: str, last_id: str | None) -> tuple[contextlib.ExitStack, EventSource]:
        """An open event stream (FarmError for an error status) and what closes it."""
        headers = {"Last-Event-ID": last_id} if last_id else {}
        connection = contextlib.ExitStack()
        try:
            source = connection.enter_context(
                connect_sse(self.http, "GET", f"/v1/jobs/{_seg(job_id)}/events", headers=headers, timeout=httpx.Timeout(60.0, read=60.0))
            )
            if source.response.status_code >= 400:
                source.response.read()
                _raise_for(source.response)
        except BaseException:
            connection.close()
            raise
        return connection, source


def _worth_reconnecting(e: BaseException) -> bool:
    """The API is unreachable or failing (5xx): it may be restarting."""
    return isinstance(e, httpx.TransportError) or (isinstance(e, FarmError) and e.status >= 500)


def prepare_scene(data: dict, base_dir: Path, client: FarmClient, limits: Limits, allow_outside: bool = False) -> dict:
    """Validate locally, upload the mesh, texture and volume files the scene names by path, and name them by hash instead.

    Files outside the scene's folder are refused (every such field named) unless ``allow_outside``.
    """
    scene = validate_scene(data, limits)  # SceneError with field-naming messages
    check_named_files(scene, base_dir, allow_outside)  # every bad file at once, before anything is uploaded
    data = copy.deepcopy(data)
    for i, name in scene.file_refs():
        blob = read_named_file(base_dir, name, f"shapes[{i}].file", allow_outside)
        shape = data["shapes"][i]
        shape.pop("file", None)
        shape["asset"] = client.upload_asset(blob)
        named = scene.shapes[i]
        assert isinstance(named, (Mesh, Terrain)), "file_refs names meshes and terrains only"
        shape["format"] = named.format
    formats = {w: getattr(t, "format", None) for w, _, t in scene.textures()}  # image textures have one
    formats.update({w: x.format for w, _, x in scene.environment_images()})
    for where, keys, name in scene.texture_file_refs():
        blob = read_named_file(base_dir, name, f"{where}.file", allow_outside)
        texture = data
        for k in keys:
            texture = texture[k]
        texture.pop("file", None)
        texture["asset"] = client.upload_asset(blob)
        texture["format"] = formats[where]
    volume = scene.volume
    if volume is not None and volume.file is not None:
        blob = read_named_file(base_dir, volume.file, "volume.file", allow_outside)
        data["volume"].pop("file", None)
        data["volume"]["asset"] = client.upload_asset(blob)
        data["volume"]["format"] = volume.format
    return data
