"""What routes depend on, in one place: the farm's state, auth, and the error type.

`Farm` is built once per app (`app.state.farm`) and holds the settings, the
Redis queue, the storage directory and the assembler. Routes take it through
`Depends(get_farm)`. Auth is a bearer token per role: ``CLFARM_TOKEN`` for
clients, ``CLFARM_WORKER_TOKEN`` for workers (with none set, the API is open,
as a laptop farm on loopback is); see the auth section below.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from dataclasses import dataclass

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer

from ..protocol.queue import AsyncEvents, Queue
from ..settings import Settings
from ..storage import Storage
from .assembly import Assembler


class ApiError(Exception):
    """An HTTP error whose body is ``{"detail": ..., "errors": [...]}`` (see `jobs.ErrorBody`)."""

    def __init__(self, status: int, detail: str, errors: list[str] | None = None, headers: dict | None = None):
        self.status = status
        self.detail = detail
        self.errors = errors if errors is not None else [detail]
        self.headers = headers
        super().__init__(detail)


@dataclass
class Farm:
    settings: Settings
    queue: Queue
    events: AsyncEvents
    storage: Storage
    assembler: Assembler


def get_farm(request: Request) -> Farm:
    return request.app.state.farm


# -- auth ---------------------------------------------------------------------------------
#
# Two roles. The *client* token (CLFARM_TOKEN) submits, reads, cancels; the *worker*
# token (CLFARM_WORKER_TOKEN) uploads tile results. Both may read what a worker needs
# to render (a job's scene, assets) and /readyz. A token of the other role gets 403,
# no or a wrong token 401. With only one of the two set, that one secret serves both
# roles (a small farm with one shared secret); with neither, the API is open.
# Every comparison is hmac.compare_digest over bytes, against both secrets always.
#
# The dashboard cannot put a header on EventSource or <img> requests, and the raw
# token must never appear in a URL (URLs end up in access logs and browser history).
# So the page exchanges the token once (POST /v1/session, Bearer) for a cookie
# ``clfarm_session=v1.<expiry>.<HMAC-SHA256(client token, "clfarm-session|v1|<expiry>")>``:
# HttpOnly (page scripts cannot read it), SameSite=Strict, Secure over https, valid
# ``session_seconds``. It is stateless (any API instance verifies it; rotating the token
# revokes every session) and it reveals nothing of the token. It authorizes only GET
# and HEAD, so a forged cross-site request can never cancel, retry, delete or submit:
# state changes need the bearer header, which the page sends from sessionStorage.

SESSION_COOKIE = "clfarm_session"
_SESSION_VERSION = "v1"

client_bearer = HTTPBearer(auto_error=False, scheme_name="clientToken", description="CLFARM_TOKEN: submit, read, cancel")
worker_bearer = HTTPBearer(auto_error=False, scheme_name="workerToken", description="CLFARM_WORKER_TOKEN: upload tile results")
session_cookie = APIKeyCookie(
    name=SESSION_COOKIE,
    auto_error=False,
    scheme_name="sessionCookie",
    description="set by POST /v1/session (the dashboard); authorizes GET and HEAD only",
)


def _secrets(s: Settings) -> tuple[bytes | None, bytes | None]:
    """(client secret, worker secret); one configured token serves both roles."""
    client = s.token or s.worker_token
    worker = s.worker_token or s.token
    return (client.encode() if client else None), (worker.encode() if worker else None)


def auth_enabled(s: Settings) -> bool:
    return bool(s.token or s.worker_token)


def _eq(given: bytes, expected: bytes | None) -> bool:
    return expected is not None and hmac.compare_digest(given, expected)


def _roles(given: str | None, s: Settings) -> set[str]:
    if not given:
        return set()
    # Starlette decodes headers as latin-1: encoding back gives the bytes sent.
    raw = given.encode("latin-1", "replace")
    client, worker = _secrets(s)
    is_client, is_worker = _eq(raw, client), _eq(raw, worker)  # both compared, always
    return {r for r, ok in (("client", is_client), ("worker", is_worker)) if ok}


def _session_mac(secret: bytes, expiry: int) -> str:
    return hmac.new(secret, f"clfarm-session|{_SESSION_VERSION}|{expiry}".encode(), hashlib.sha256).hexdigest()


def make_session(s: Settings, now: float | None = None) -> tuple[str, int]:
    """A session cookie value for the client role and its expiry (epoch seconds)."""
    client, _ = _secrets(s)
    assert client is not None
    expiry = int((time.time() if now is None else now) + s.session_seconds)
    return f"{_SESSION_VERSION}.{expiry}.{_session_mac(client, expiry)}", expiry


def _session_valid(value: str | None, s: Settings) -> bool:
    client, _ = _secrets(s)
    if not value or client is None:
        return False
    version, _, rest = value.partition(".")
    expiry, _, mac = rest.partition(".")
    if version != _SESSION_VERSION or not expiry.isdigit() or len(expiry) > 12:
        return False
    good = hmac.compare_digest(mac.encode("latin-1", "replace"), _session_mac(client, int(expiry)).encode())
    return good and int(expiry) > time.time()


def client_identity(request: Request) -> str:
    """Who a request is, for per-client limits: a digest of its token, else its address."""
    who = getattr(request.state, "client_id", None)
    if who:
        return who
    return "addr:" + (request.client.host if request.client else "unknown")


def _token_id(token: str) -> str:
    return "token:" + hashlib.sha256(token.encode("latin-1", "replace")).hexdigest()[:16]


def _unauthorized(what: str) -> ApiError:
    return ApiError(401, f"missing or wrong bearer token: this route needs {what}", headers={"WWW-Authenticate": "Bearer"})


def _authorize(
    request: Request, s: Settings, bearer: HTTPAuthorizationCredentials | None, allowed: set[str], what: str, cookie: str | None = None
) -> None:
    if not auth_enabled(s):
        return
    token = bearer.credentials if bearer is not None else None
    roles = _roles(token, s)
    if roles & allowed:
        if "client" in roles:
            request.state.client_id = _token_id(token)
        return
    if "client" in allowed and token is None and request.method in ("GET", "HEAD") and _session_valid(cookie, s):
        request.state.client_id = _token_id(s.token or s.worker_token)
        return
    if roles:
        raise ApiError(403, f"this token may not do that: this route needs {what}")
    raise _unauthorized(what)


def require_client(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    cookie: str | None = Security(session_cookie),
    farm: Farm = Depends(get_farm),
) -> None:
    """Client routes: submit, read, cancel (the session cookie counts for GET and HEAD)."""
    _authorize(request, farm.settings, bearer, {"client"}, "the client token (CLFARM_TOKEN)", cookie)


def require_client_bearer(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    farm: Farm = Depends(get_farm),
) -> None:
    """The client token itself, in the header (POST /v1/session)."""
    _authorize(request, farm.settings, bearer, {"client"}, "the client token (CLFARM_TOKEN)")


def require_worker(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(worker_bearer),
    farm: Farm = Depends(get_farm),
) -> None:
    """Worker routes: tile uploads."""
    _authorize(request, farm.settings, bearer, {"worker"}, "the worker token (CLFARM_WORKER_TOKEN)")


def require_reader(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    _worker: HTTPAuthorizationCredentials | None = Security(worker_bearer),
    farm: Farm = Depends(get_farm),
) -> None:
    """What both roles read: a job's scene, assets, readiness."""
    _authorize(request, farm.settings, bearer, {"client", "worker"}, "the client or the worker token")


def error_responses(*codes: int) -> dict:
    """OpenAPI response entries for the error codes a route can return (401 brings 403 along)."""
    from ..jobs import ErrorBody

    if 401 in codes and 403 not in codes:
        codes = tuple(sorted((*codes, 403)))
    return {code: {"model": ErrorBody} for code in codes}
