"""The app factory: `create_app(settings)` wires the queue, storage and routes together.

The API never imports the worker or pyopencl: it starts fast and runs on a
machine without OpenCL. Every error body is ``{"detail", "errors"}``
(`jobs.ErrorBody`); request validation errors are 422 with one message per
wrong field (``query.priority: ...``); Redis being unreachable is 503, so a
client (or a worker) knows to retry.
"""

from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager

import redis
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from ..protocol.queue import AsyncEvents, Queue, connect
from ..scene import Scene
from ..settings import Settings, get_settings
from ..storage import Storage
from .assembly import Assembler
from .deps import ApiError, Farm
from .routes import assets, dashboard, events, health, jobs, me, metrics, photons, results, workers

log = logging.getLogger("clfarm.api")


def _field(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (("." if out else "") + str(part))
    return out


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def api_error(_: Request, e: ApiError):
        return JSONResponse({"detail": e.detail, "errors": e.errors}, status_code=e.status, headers=e.headers)

    @app.exception_handler(RequestValidationError)
    async def request_invalid(_: Request, e: RequestValidationError):
        errors = [f"{_field(tuple(err['loc']))}: {err['msg']}" for err in e.errors()]
        return JSONResponse({"detail": "the request is invalid", "errors": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, e: StarletteHTTPException):
        return JSONResponse({"detail": str(e.detail), "errors": [str(e.detail)]}, status_code=e.status_code, headers=e.headers)

    @app.exception_handler(redis.RedisError)
    async def redis_down(_: Request, e: redis.RedisError):
        log.warning("Redis error: %s", e)
        msg = f"Redis is unavailable: {e}"
        return JSONResponse({"detail": msg, "errors": [msg]}, status_code=503, headers={"Retry-After": "1"})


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
        # The session cookie authorizes only GET and HEAD (see deps): say so per operation.
        for ops in doc.get("paths", {}).values():
            for method, op in ops.items():
                if method not in ("get", "head") and "security" in op:
                    op["security"] = [r for r in op["security"] if "sessionCookie" not in r]
        app.openapi_schema = doc
        return doc

    return build


async def _recovery_loop(farm: Farm) -> None:
    """Finish assemblies whose API instance died (their guard lapsed)."""
    period = max(0.5, min(10.0, farm.settings.lease_seconds / 3))
    while True:
        await asyncio.sleep(period)
        try:
            await run_in_threadpool(farm.assembler.recover)
        except redis.RedisError:
            pass  # Redis is down: try again next period
        except Exception:
            log.exception("assembly recovery failed")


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
        task = asyncio.create_task(_recovery_loop(farm))
        try:
            yield
        finally:
            task.cancel()
            farm.assembler.close()
            await farm.events.r.aclose()
            client.close()

    app = FastAPI(
        title="clfarm",
        version=__version__,
        description="A distributed render farm: submit scenes, watch tiles render, download the OpenEXR.",
        lifespan=lifespan,
    )
    app.state.farm = farm
    _install_error_handlers(app)
    for module in (assets, jobs, results, photons, events, workers, health, metrics, me):
        app.include_router(module.router)
    app.include_router(jobs.reader_router)
    app.include_router(dashboard.session_router)
    app.include_router(dashboard.router)
    dashboard.mount_static(app)
    app.openapi = _openapi(app)
    return app
