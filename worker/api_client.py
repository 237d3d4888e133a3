"""The worker's HTTP client of the API: scenes, assets (cached on disk), photon maps, task uploads.

The worker reaches storage only through here. Every call retries with
exponential backoff while the API is unreachable or answers 5xx (an API
restart, a Redis outage behind it), until ``keep_trying()`` says stop (the
lease was lost, the job cancelled, the worker is shutting down).
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NoReturn, TypeVar

import httpx
import numpy as np
import tenacity

from service.atomicfile import atomic_path, make_private, write_atomic
from service.backoff import exponential, failure, next_sleep

from .cache_pruning import asset_entries, prune, prune_in_background, touch
from .zero_copy import aligned_empty

log = logging.getLogger("clfarm.worker.api")
T = TypeVar("T")


class ApiRefused(RuntimeError):
    """The API answered with a 4xx: retrying will not help."""

    def __init__(self, status: int, detail: str):
        self.status = status
        super().__init__(f"HTTP {status}: {detail}")


class GaveUp(RuntimeError):
    """keep_trying() returned False before the API answered."""


class _Unavailable(Exception):
    """The API did not answer, or answered 5xx: worth retrying (the reason is the message)."""


def _check_status(resp: httpx.Response) -> None:
    if resp.status_code >= 500:
        raise _Unavailable(f"HTTP {resp.status_code}: {_detail(resp)}")
    if resp.status_code >= 400:
        raise ApiRefused(resp.status_code, _detail(resp))


class _TooLarge(Exception):
    """A body over the size its caller takes: not read (the caller does without it)."""


def _aligned_body(resp: httpx.Response, max_bytes: int) -> memoryview:
    """A streamed response's body read into an ALIGN-aligned buffer of its Content-Length
    (worker/zero_copy.py), chunk by chunk: no list of chunks joined into a second copy. A body
    without a length (or encoded) is read as bytes. Over max_bytes (announced or read):
    `_TooLarge`, before any buffer of that size is made (the API's answer is not trusted)."""
    length = resp.headers.get("content-length", "")
    if not length.isdigit() or resp.headers.get("content-encoding", "identity") != "identity":
        body = bytearray()
        for chunk in resp.iter_bytes():
            body += chunk
            if len(body) > max_bytes:
                raise _TooLarge(f"the body is over {max_bytes} bytes")
        return memoryview(bytes(body))
    if int(length) > max_bytes:
        raise _TooLarge(f"its Content-Length {length} is over {max_bytes} bytes")
    buf = aligned_empty(int(length), np.uint8)
    at = 0
    for chunk in resp.iter_raw():
        if at + len(chunk) > len(buf):
            raise _Unavailable("the body is longer than its Content-Length")
        buf[at : at + len(chunk)] = np.frombuffer(chunk, np.uint8)
        at += len(chunk)
    if at != len(buf):
        raise _Unavailable(f"the body ended after {at} of {len(buf)} bytes")
    return buf.data


class _NotTheAsset(Exception):
    """The bytes received do not hash to the asset's name."""


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


class _Slices:
    """A request body of several buffers, sent in 1 MiB slices (no joined copy); iterable again
    for a retry."""

    SLICE = 1 << 20

    def __init__(self, parts: list[bytes | memoryview]):
        self.parts = [memoryview(p).cast("B") for p in parts]

    def __iter__(self) -> Iterator[bytes]:
        for part in self.parts:
            for at in range(0, len(part), self.SLICE):
                yield bytes(part[at : at + self.SLICE])


def _detail(resp: httpx.Response) -> str:
    try:
        return str(resp.json().get("detail", resp.text))
    except ValueError:
        return resp.text[:500]


class ApiClient:
    def __init__(
        self,
        base_url: str,
        token: str | None,
        asset_cache: Path,
        backoff_max: float = 5.0,
        timeout: float = 60.0,
        patience: float | None = None,
        asset_cache_bytes: int | None = None,
    ):
        """``asset_cache_bytes``: the asset cache's cap (worker/cache_pruning.py), pruned now and after each asset
        stored; None: never pruned."""
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout)
        self.asset_cache = Path(asset_cache)
        self._cache_warned = False  # the asset cache unwritable: said once
        self.asset_cache_bytes = asset_cache_bytes
        if asset_cache_bytes is not None:  # (before any task: nothing of this process's is in use yet)
            prune(self.asset_cache, asset_entries, asset_cache_bytes, what="the asset cache", setting="asset_cache_bytes")
        self.backoff_max = backoff_max
        # a call retried this long (s) gives up (`GaveUp`) even while keep_trying() holds (the worker's
        # api_patience_seconds: a task's scene, assets or result); None: until keep_trying() is false
        self.patience = patience

    def close(self) -> None:
        self.http.close()

    def _call(self, method: str, url: str, keep_trying: Callable[[], bool] = lambda: True, **kw) -> httpx.Response:
        """The response to a request, retried while the API is unreachable or answers 5xx:
        backing off from 0.1 s, doubling up to ``backoff_max``, until ``keep_trying()`` is false
        (`GaveUp`). A 4xx is `ApiRefused` at once."""

        def attempt() -> httpx.Response:
            try:
                resp = self.http.request(method, url, **kw)
            except httpx.TransportError as e:
                raise _Unavailable(f"{type(e).__name__}: {e}") from None
            _check_status(resp)
            return resp

        return self._retrying(method, url, keep_trying, attempt)

    def _retrying(self, method: str, url: str, keep_trying: Callable[[], bool], attempt: Callable[[], T], patient: bool = True) -> T:
        """``attempt()`` until it does not raise `_Unavailable` (`_call`'s backoff and `GaveUp`: ``keep_trying()``
        false, or, where ``patient``, `patience` seconds of retries)."""
        patience = self.patience if patient else None

        def log_retry(state: tenacity.RetryCallState) -> None:
            log.warning("API %s %s failed (%s); retrying in %.1f s", method, url, failure(state), next_sleep(state))

        def gave_up(state: tenacity.RetryCallState) -> NoReturn:
            raise GaveUp(str(failure(state)))

        retrying = tenacity.Retrying(
            retry=tenacity.retry_if_exception_type(_Unavailable),
            stop=lambda state: not keep_trying() or (patience is not None and (state.seconds_since_start or 0.0) > patience),
            wait=exponential(0.1, self.backoff_max),
            before_sleep=log_retry,
            retry_error_callback=gave_up,
        )
        return retrying(attempt)

    def wait_ready(self, keep_trying: Callable[[], bool]) -> None:
        """Until the API answers /readyz (for as long as ``keep_trying()``: a worker holds no task meanwhile)."""

        def attempt() -> None:
            try:
                _check_status(self.http.get("/readyz"))
            except httpx.TransportError as e:
                raise _Unavailable(f"{type(e).__name__}: {e}") from None

        self._retrying("GET", "/readyz", keep_trying, attempt, patient=False)

    def scene_json(self, job_id: str, keep_trying: Callable[[], bool]) -> bytes:
        return self._call("GET", f"/v1/jobs/{job_id}/scene", keep_trying).content

    def asset(self, sha256: str, keep_trying: Callable[[], bool] = lambda: True) -> bytes:
        """An asset's bytes, from the disk cache or the API (then cached atomically)."""
        path = self.asset_cache / sha256[:2] / sha256
        try:
            data = path.read_bytes()
            if hashlib.sha256(data).hexdigest() == sha256:
                touch(path)  # (used: the pruning keeps it longest)
                return data
        except OSError:
            pass
        data = self._call("GET", f"/v1/assets/{sha256}", keep_trying).content
        if hashlib.sha256(data).hexdigest() == sha256:
            try:
                make_private(self.asset_cache)
                write_atomic(path, data, durable=False)  # a torn cache file fails its hash and is fetched again
                self._prune_asset_cache()
            except OSError as e:  # a cache: the worker's disk full or read-only is no reason to fail the tile
                if not self._cache_warned:
                    self._cache_warned = True
                    log.warning("the asset cache %s cannot be written (%s); assets are fetched, not kept", self.asset_cache, e)
        return data

    def asset_file(self, sha256: str, keep_trying: Callable[[], bool] = lambda: True) -> Path | None:
        """The path of an asset in the disk cache (hashed there, or streamed into it from the API and
        hashed as it comes, never held whole in memory), or None where the cache cannot be written
        (`asset`'s bytes then). For the largest assets (a volume grid), which the worker maps."""
        path = self.asset_cache / sha256[:2] / sha256
        if path.is_file() and _file_sha256(path) == sha256:
            touch(path)  # (in use from now: the pruning leaves it for an hour at least)
            return path
        url = f"/v1/assets/{sha256}"

        def attempt() -> bool:
            h = hashlib.sha256()
            try:
                with self.http.stream("GET", url) as resp:
                    if resp.status_code >= 400:
                        resp.read()  # (the detail)
                        _check_status(resp)
                    make_private(self.asset_cache)
                    with atomic_path(path) as tmp, open(tmp, "wb") as f:
                        for chunk in resp.iter_bytes(1 << 20):
                            h.update(chunk)
                            f.write(chunk)
                        if h.hexdigest() != sha256:
                            raise _NotTheAsset  # (not renamed into the cache)
            except httpx.TransportError as e:
                raise _Unavailable(f"{type(e).__name__}: {e}") from None
            except _NotTheAsset:
                return False
            return True

        try:
            if self._retrying("GET", url, keep_trying, attempt):
                self._prune_asset_cache()
                return path
        except OSError as e:  # the cache cannot be written: the bytes, as `asset` fetches them
            if not self._cache_warned:
                self._cache_warned = True
                log.warning("the asset cache %s cannot be written (%s); assets are fetched, not kept", self.asset_cache, e)
        return None  # (bytes that do not match: `asset`'s caller refuses them, naming the asset)

    def _prune_asset_cache(self) -> None:
        """The asset cache's least recently used assets removed past its cap, on a thread of its own (at most once a minute)."""
        if self.asset_cache_bytes is not None:
            prune_in_background(
                self.asset_cache, asset_entries, self.asset_cache_bytes, what="the asset cache", setting="asset_cache_bytes"
            )

    def photon_pass(self, job_id: str, pass_index: int, keep_trying: Callable[[], bool], frame_index: int = 0) -> bytes:
        """One pass's photon map (.npy bytes): every photon task of the pass, in chunk order (of a
        sequence's frame ``frame_index``: its index in the job)."""
        params = {"frame_index": frame_index} if frame_index else None
        return self._call("GET", f"/v1/jobs/{job_id}/photons/{pass_index}.npy", keep_trying, params=params).content

    def upload_photons(
        self,
        job_id: str,
        pass_index: int,
        chunk: int,
        fence: str,
        worker: str,
        npy: bytes,
        seconds: float,
        keep_trying: Callable[[], bool],
        frame_index: int = 0,
    ) -> dict:
        params: dict = {"fence": fence, "worker": worker, "seconds": round(max(0.0, seconds), 6)}
        if frame_index:
            params["frame_index"] = frame_index
        resp = self._call(
            "PUT",
            f"/v1/jobs/{job_id}/photons/{pass_index}/{chunk}.npy",
            keep_trying,
            params=params,
            content=npy,
            headers={"content-type": "application/octet-stream"},
        )
        return resp.json()

    def upload_tile(self, job_id: str, tile: int, fence: str, worker: str, exr: bytes, keep_trying: Callable[[], bool]) -> dict:
        resp = self._call(
            "PUT",
            f"/v1/jobs/{job_id}/tiles/{tile}.exr",
            keep_trying,
            params={"fence": fence, "worker": worker},
            content=exr,
            headers={"content-type": "image/x-exr"},
        )
        return resp.json()

    def upload_tiles(self, job_id: str, worker: str, tiles: list[tuple[int, str, bytes]], keep_trying: Callable[[], bool]) -> list[dict]:
        """Several tile EXRs ((task, fence, bytes)) of one job in one request: each tile's outcome,
        in order ({"status": ok|frame|finalize|duplicate}, or {"status": "refused", "error": HTTP status, "detail"})."""
        resp = self._call(
            "PUT",
            f"/v1/jobs/{job_id}/tile-batch",
            keep_trying,
            params={
                "worker": worker,
                "tiles": ",".join(str(t) for t, _, _ in tiles),
                "fences": ",".join(f for _, f, _ in tiles),
                "sizes": ",".join(str(len(exr)) for _, _, exr in tiles),
            },
            content=b"".join(exr for _, _, exr in tiles),
            headers={"content-type": "application/octet-stream"},
        )
        return resp.json()["results"]

    def prepared(self, key: str, keep_trying: Callable[[], bool], max_bytes: int = 2 * 1024**3) -> memoryview | None:
        """A prepared BVH's bytes (untrusted: worker/bvh/prepared.py checks them), or None when the
        API has none, or one over max_bytes (the settings' max_prepared_bytes: the BVH is then
        built here): streamed into an aligned buffer, which the BVH's arrays then are views of."""
        url = f"/v1/prepared/{key}"

        def attempt() -> memoryview:
            try:
                with self.http.stream("GET", url) as resp:
                    if resp.status_code >= 400:
                        resp.read()  # (the detail)
                        _check_status(resp)
                    return _aligned_body(resp, max_bytes)
            except httpx.TransportError as e:
                raise _Unavailable(f"{type(e).__name__}: {e}") from None

        try:
            return self._retrying("GET", url, keep_trying, attempt)
        except _TooLarge as e:
            log.warning("prepared BVH %s refused: %s (it is built here instead)", key, e)
            return None
        except ApiRefused as e:
            if e.status == 404:
                return None
            raise

    def put_prepared(self, key: str, parts: list[bytes | memoryview], keep_trying: Callable[[], bool]) -> None:
        """Store a prepared BVH: its pieces (worker/bvh/prepared.py: `to_parts`) sent one after the other."""
        size = sum(memoryview(p).nbytes for p in parts)
        headers = {"content-type": "application/octet-stream", "content-length": str(size)}
        self._call("PUT", f"/v1/prepared/{key}", keep_trying, content=_Slices(parts), headers=headers)
