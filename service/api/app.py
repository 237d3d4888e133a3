"""The app factory: `create_app(settings)` wires the queue, storage and routes together.

The API never imports the worker or pyopencl: it starts fast and runs on a
machine without OpenCL. Every error body is an RFC 9457 problem details
object, ``application/problem+json`` with ``type``, ``title``, ``status``,
``detail``, ``instance`` and ``errors`` (`service.api.problem_details`); request validation errors are 422 with one message per
wrong field (``query.priority: ...``); Redis being unreachable is 503, so a
client (or a worker) knows to retry; so is storage that cannot be written (a full or
read-only disk, a quota: 507, or 503), which names the system's error. No error body names a file of the
server's: paths in an error's text are replaced by ``<path>``
(`service.api.redaction`).

``/openapi.json``, ``/docs`` and ``/redoc`` need the client token (or the
dashboard's session cookie, so a signed-in browser opens ``/docs``) when the
farm has tokens, as every client route does; without tokens they are open,
as everything is. The contract is also ``openapi.yaml`` in the repository.

Request bodies have an idle deadline (`service.api.request_body`); the
headers' deadline is the server's (`service.api.server`, what `clfarm serve`
runs).
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
import tempfile
from collections.abc import Mapping
from contextlib import asynccontextmanager
from pathlib import Path

import redis
from fastapi import APIRouter, Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse, JSONResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from ..atomicfile import remove_abandoned
from ..events import AsyncEvents
from ..prepared_store import PreparedStore
from ..protocol.connection import password_refused, refusal
from ..protocol.queue import Queue, connect
from ..scene import Scene
from ..settings import Settings, get_settings
from ..storage import JobDeleted, Storage
from .access_log import AccessLog
from .assembly import Assembler
from .deps import ApiError, Farm, require_client
from .head_requests import HeadAsGet
from .http_caching import ConditionalGet
from .http_metrics import HttpMetrics
from .job_retention import RetentionSweep
from .problem_details import document_problems, problem_response
from .range_requests import IgnoreBadRanges
from .redaction import Redactor
from .redis_outage import RedisOutage
from .request_body import BodyIdleTimeout
from .response_headers import NoSniff
from .routes import assets, dashboard, events, frames, health, jobs, me, metrics, photons, prepared, refine, results, tile_logs, workers

log = logging.getLogger("clfarm.api")


def _field(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (("." if out else "") + str(part))
    return out


_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")


def _allowed_methods(request: Request) -> str:
    """The ``Allow`` of a 405: each method some route of the request's path takes in full (Starlette names
    only the first route's, and a path such as /v1/jobs/{id} has one route per method). Asked of the
    router as a request would, method by method: only a 405 pays for it."""
    from starlette.routing import Match

    def takes(method: str) -> bool:
        scope = {**request.scope, "method": method}
        return any(route.matches(scope)[0] == Match.FULL for route in request.app.router.routes)

    allowed = {m for m in _METHODS if takes(m)}
    if "GET" in allowed:
        allowed.add("HEAD")  # every GET answers HEAD (service/api/head_requests.py)
    return ", ".join(m for m in _METHODS if m in allowed)


def _install_error_handlers(app: FastAPI, redact: Redactor) -> None:
    def body(request: Request, status: int, detail: str, errors: list[str], headers: Mapping[str, str] | None = None) -> JSONResponse:
        """Every error body (problem details), with the server's paths taken out (whoever raised it)."""
        return problem_response(status, redact(detail), [redact(e) for e in errors], headers, request.url.path)

    @app.exception_handler(ApiError)
    async def api_error(request: Request, e: ApiError):
        return body(request, e.status, e.detail, e.errors, e.headers)

    @app.exception_handler(RequestValidationError)
    async def request_invalid(request: Request, e: RequestValidationError):
        errors = [f"{_field(tuple(err['loc']))}: {err['msg']}" for err in e.errors()]
        return body(request, 422, "the request is invalid", errors)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, e: StarletteHTTPException):
        if e.status_code == 400 and isinstance(e.__cause__, ValueError):
            # FastAPI's body parse: a JSON integer past Python's 4300 digits (or bytes not UTF-8) is a
            # ValueError that is no JSONDecodeError, which FastAPI answers with a bare 400; a 422 as for any bad body
            return body(request, 422, "the request is invalid", [f"body: not valid JSON: {e.__cause__}"])
        headers = e.headers
        if e.status_code == 405:
            headers = {**(headers or {}), "Allow": _allowed_methods(request)}
        return body(request, e.status_code, str(e.detail), [str(e.detail)], headers)

    @app.exception_handler(redis.RedisError)
    async def redis_down(request: Request, e: redis.RedisError):
        outage = getattr(request.app.state, "redis_outage", None)
        if outage is None:  # (one per app: the first error creates it, with the farm's ping)
            outage = request.app.state.redis_outage = RedisOutage(request.app.state.farm.queue.writable)
        outage.failed(e)  # one line when Redis goes, one when it is back: not one per request
        msg = refusal(e) or password_refused(e) or f"Redis is unavailable: {e}"  # out of memory, MISCONF...: the reason, to fix
        return body(request, 503, msg, [msg], {"Retry-After": "1"})

    @app.exception_handler(JobDeleted)
    async def job_deleted(request: Request, e: JobDeleted):
        # An upload (or a frame preview's first GET) whose job was deleted while it was on its way: its write found
        # the folder gone (Storage.delete_job), as a later request finds the job gone.
        return body(request, 410, str(e), [str(e)])

    @app.exception_handler(OSError)
    async def storage_unwritable(request: Request, e: OSError):
        # A full disk (or quota, or file-size limit) or a storage directory that cannot be written was a
        # bare 500: the uploader retries (a worker keeps its tile), and the reply says what to fix.
        status = _STORAGE_ERRNOS.get(e.errno or 0)
        if status is None:
            log.error("%s %s failed", request.method, request.url.path, exc_info=e)
            return body(request, 500, "Internal Server Error", ["Internal Server Error"])
        where = _outside_storage(e, request.app.state.farm.storage.root)
        if where is not None:  # not the storage's: a file of its own (a temporary one), named as such
            log.error("%s %s: %s", request.method, request.url.path, e)
            msg = f"the API could not use {where}: {e.strerror or e} (fix it on the API's machine; then retry)"
            return body(request, status, msg, [msg], {"Retry-After": "5"})
        what = "is full" if status == 507 else "cannot be used"  # (EACCES may come from a read)
        log.error("the farm's storage %s (%s %s): %s", what, request.method, request.url.path, e)
        msg = f"the farm's storage {what}: {e.strerror or e} (free space on, or fix, the API's data directory; then retry)"
        return body(request, status, msg, [msg], {"Retry-After": "5"})


def _outside_storage(e: OSError, storage_root: Path) -> str | None:
    """What the error's file is when it names one outside the storage directory (its temporary
    directory's files: "its temporary directory <path>"), else None: the storage's own paths, and an
    error with no file name (a write to a file the storage opened), are the storage's."""
    names = [f for f in (e.filename, e.filename2) if isinstance(f, (str, os.PathLike))]
    if not names:
        return None
    root = os.path.realpath(storage_root)
    for name in names:
        path = os.path.realpath(name)
        if path == root or path.startswith(root.rstrip(os.sep) + os.sep):
            return None
    path = os.fspath(names[0])
    tmp = os.path.realpath(tempfile.gettempdir())
    if os.path.realpath(path).startswith(tmp.rstrip(os.sep) + os.sep):
        return f"its temporary directory (TMPDIR) {tmp}"
    return f"the file {path}"


_STORAGE_ERRNOS = {
    errno.ENOSPC: 507,
    errno.EDQUOT: 507,
    errno.EFBIG: 507,
    errno.EROFS: 503,
    errno.EACCES: 503,
    errno.EPERM: 503,
}
"""The storage errors an operator fixes (507 Insufficient Storage for space, 503 for a directory not writable)."""


def _install_docs(app: FastAPI) -> None:
    """The contract and its two viewers, behind the client token when the farm has tokens."""
    docs = APIRouter(include_in_schema=False, dependencies=[Depends(require_client)])

    @docs.get("/openapi.json")
    def openapi_json() -> JSONResponse:
        return JSONResponse(app.openapi())

    @docs.get("/docs")
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url="/openapi.json", title=f"{app.title} - API")

    @docs.get("/redoc")
    def redoc() -> HTMLResponse:
        return get_redoc_html(openapi_url="/openapi.json", title=f"{app.title} - API")

    app.include_router(docs)


def _openapi(app: FastAPI):
    """The generated document plus the Scene schema that POST /v1/jobs takes (validated by hand)."""

    def build() -> dict:
        if app.openapi_schema:
            return app.openapi_schema
        doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        schema = Scene.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas = doc.setdefault("components", {}).setdefault("schemas", {})
        schemas.update(schema.pop("$defs", {}))
        schemas["Scene"] = schema
        from ..importers.farm import ImportRequest

        imported = ImportRequest.model_json_schema(ref_template="#/components/schemas/{model}", by_alias=True)
        schemas.update(imported.pop("$defs", {}))
        schemas["ImportRequest"] = imported
        document_problems(doc)
        # The session cookie authorizes only GET and HEAD (see deps): say so per operation.
        for ops in doc.get("paths", {}).values():
            for method, op in ops.items():
                if method not in ("get", "head") and "security" in op:
                    op["security"] = [r for r in op["security"] if "sessionCookie" not in r]
        app.openapi_schema = doc
        return doc

    return build


async def _recovery_loop(farm: Farm) -> None:
    """Finish assemblies whose API instance died (their guard lapsed); continue enqueueing the tiles of
    big jobs whose API stopped between chunks (service/api/enqueuer.py), first at start-up; fail the
    active jobs whose task records Redis evicted, and enqueue again the tasks whose queue entries it lost
    (`Queue.fail_lost_jobs`, a page of them a period); remove the jobs that ended more than job_retention_days
    ago (service/api/job_retention.py, a page a period)."""
    period = max(0.5, min(10.0, farm.settings.lease_seconds / 3))
    lost_cursor = 0
    retention = RetentionSweep(farm)
    try:
        await run_in_threadpool(farm.enqueuer.recover)
    except redis.RedisError:
        pass  # Redis is down at start-up: the next period tries again
    except Exception:
        log.exception("continuing the enqueueing of big jobs failed")
    while True:
        await asyncio.sleep(period)
        try:
            await run_in_threadpool(farm.enqueuer.recover)
            await run_in_threadpool(farm.assembler.recover)
            lost_cursor, failed, requeued = await run_in_threadpool(farm.queue.fail_lost_jobs, lost_cursor)
            for job_id in failed:
                log.warning("job %s failed: Redis has lost the records of its tasks (a key evicted?)", job_id)
            for job_id, tasks in requeued.items():
                log.warning("job %s: %d task(s) enqueued again: Redis lost their queue entries (a task stream evicted?)", job_id, tasks)
            await run_in_threadpool(retention.run)
        except redis.RedisError:
            pass  # Redis is down: try again next period
        except Exception:
            log.exception("assembly recovery failed")


def _warn_of_eviction(queue: Queue) -> None:
    """A WARNING at start when Redis may evict keys (a ``maxmemory-policy`` other than noeviction, with a
    ``maxmemory``): the farm's records are not a cache, and a job that loses one fails (claim.lua) or vanishes."""
    try:
        memory = queue.r.info("memory")
    except redis.RedisError:
        return  # Redis is down at start-up: requests say so
    policy, limit = memory.get("maxmemory_policy", "noeviction"), int(memory.get("maxmemory", 0) or 0)
    if policy != "noeviction" and limit > 0:
        log.warning(
            "Redis evicts keys when full (maxmemory-policy %s, maxmemory %d bytes): a job whose records it evicts fails "
            "or is lost; set maxmemory-policy noeviction (a full Redis then refuses writes, and the farm waits)",
            policy,
            limit,
        )


def _remove_abandoned_uploads(settings: Settings) -> None:
    """The temporary files of uploads cut short by an API killed mid-write (assets in ``DATA/tmp``, prepared BVHs
    in ``DATA/prepared``): never served (they are renamed into place only when whole) and, before, never removed.
    Idle ten times the body timeout (a live upload writes more often: a stalled one is dropped after one)."""
    idle = max(600.0, 10 * settings.body_idle_timeout_seconds)
    for folder in (settings.data / "tmp", settings.data / "prepared"):
        removed = remove_abandoned(folder, idle)
        if removed:
            log.info("removed %d abandoned upload file(s) from %s (an API stopped mid-upload)", len(removed), folder.name)


def _remove_abandoned_results(settings: Settings, storage: Storage) -> None:
    """The temporary files of results an API killed mid-write left in the jobs' folders (a frame as big as the frame,
    its preview, a tile, a photon map: `Storage.remove_abandoned_results`), idle as long as an abandoned upload."""
    idle = max(600.0, 10 * settings.body_idle_timeout_seconds)
    try:
        removed = storage.remove_abandoned_results(idle)
    except OSError as e:  # (the storage's own errors are the requests' to report)
        log.warning("could not look for abandoned result files in the jobs' folders: %s", e)
        return
    if removed:
        log.info("removed %d abandoned result file(s) from the jobs' folders (an API stopped mid-write)", removed)


def _remove_unfinished_submits(settings: Settings, storage: Storage, queue: Queue) -> None:
    """The scene folders of submits whose outcome their API never learnt (Redis unreachable mid-submit, or the API
    killed then: `Storage.begin_submit`): removed where Redis has no such job, kept (the marker dropped) where it has.
    Idle as long as an abandoned upload, far longer than a submit takes; Redis down at start: the next start asks."""
    idle = max(600.0, 10 * settings.body_idle_timeout_seconds)
    pending = storage.idle_submits(idle)
    try:
        states = queue.job_states(pending)
    except redis.RedisError:
        return
    removed = 0
    for job_id, state in zip(pending, states, strict=True):
        if state is None:
            storage.delete_job(job_id)
            removed += 1
        storage.end_submit(job_id)
    if removed:
        log.info("removed the files of %d submit(s) that Redis never took (it was unreachable, or an API stopped mid-submit)", removed)


def _fit_prepared_store(settings: Settings) -> None:
    """The prepared-BVH store fitted to ``prepared_cache_bytes`` at the start (it is evicted after each store, so a
    cap lowered since the last one held only from the next store on)."""
    removed = PreparedStore(settings.data / "prepared", settings.prepared_cache_bytes).evict()
    if removed:
        log.info("removed %d least recently used prepared BVHs to fit prepared_cache_bytes=%d", len(removed), settings.prepared_cache_bytes)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    if not settings.redis_url:
        raise RuntimeError("the API needs a Redis: set CLFARM_REDIS_URL (clfarm up starts one for you)")
    client = connect(settings.redis_url)
    queue = Queue.from_settings(settings, client)
    storage = Storage(settings.data)
    farm = Farm(
        settings=settings,
        queue=queue,
        events=AsyncEvents(connect(settings.redis_url, asyncio=True), prefix=queue.prefix),
        storage=storage,
        assembler=Assembler(queue, storage, settings),
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        storage.ensure()
        _remove_abandoned_uploads(settings)
        if storage.remove_deleted_leftovers():
            log.info("finished removing the folders of deleted jobs (an API stopped while it removed them)")
        _fit_prepared_store(settings)
        await run_in_threadpool(_remove_unfinished_submits, settings, storage, queue)
        await run_in_threadpool(_warn_of_eviction, queue)
        task = asyncio.create_task(_recovery_loop(farm))
        # In the background: a walk over every job's folder, which a big farm's start need not wait for.
        sweep = asyncio.create_task(run_in_threadpool(_remove_abandoned_results, settings, storage))
        try:
            yield
        finally:
            task.cancel()
            sweep.cancel()
            farm.assembler.close()
            await farm.events.r.aclose()
            client.close()

    app = FastAPI(
        title="clfarm",
        version=__version__,
        description="A distributed render farm: submit scenes, watch tiles render, download the OpenEXR.",
        lifespan=lifespan,
        openapi_url=None,  # served by _install_docs, behind the client token
        docs_url=None,
        redoc_url=None,
    )
    app.state.farm = farm
    _install_error_handlers(app, Redactor(settings.data))
    app.add_middleware(BodyIdleTimeout, seconds=settings.body_idle_timeout_seconds)
    # HTTP conventions and observability (added last = outermost): 304s, HEAD, the access log and latency.
    app.state.http_metrics = HttpMetrics()
    app.add_middleware(ConditionalGet)
    app.add_middleware(IgnoreBadRanges)
    app.add_middleware(HeadAsGet)
    app.add_middleware(NoSniff)  # outside HeadAsGet and the 304s: their replies too
    app.add_middleware(AccessLog, metrics=app.state.http_metrics, enabled=settings.access_log)
    for module in (assets, jobs, refine, results, frames, photons, prepared, events, workers, health, metrics, me, tile_logs):
        app.include_router(module.router)
    app.include_router(jobs.reader_router)
    app.include_router(dashboard.session_router)
    app.include_router(dashboard.router)
    _install_docs(app)
    dashboard.mount_static(app)
    # FastAPI's documented way to customise the schema ("Extending OpenAPI"); its types declare a method.
    app.openapi = _openapi(app)  # type: ignore[method-assign]
    return app
