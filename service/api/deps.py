"""What routes depend on, in one place: the farm's state, auth, and the error type.

`Farm` is built once per app (`app.state.farm`) and holds the settings, the
Redis queue, the storage directory and the assembler. Routes take it through
`Depends(get_farm)`, and the user directory (`service.users`). Auth is a bearer
token per user: named users from ``CLFARM_TOKENS_FILE``, ``CLFARM_TOKEN`` (the
user ``default``), ``CLFARM_WORKER_TOKEN`` for workers (with none set, the API is
open, as a laptop farm on loopback is); see the auth section below.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from dataclasses import dataclass, field

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer

from ..events import AsyncEvents
from ..protocol.queue import Queue
from ..settings import Settings
from ..storage import Storage
from ..users import ANONYMOUS, User, UserDirectory
from .assembly import Assembler
from .enqueuer import Enqueuer


class ApiError(Exception):
    """An HTTP error; its body is problem details with ``detail`` and ``errors`` (see `service.api.problem_details`)."""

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
    users: UserDirectory = field(init=False)
    enqueuer: Enqueuer = field(init=False)  # a big job's tiles after the first chunk (service/api/enqueuer.py)
    _session_key: bytes | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        # Read here, when the app is built: a broken tokens file stops the API at start-up.
        self.users = UserDirectory.from_settings(self.settings)
        self.enqueuer = Enqueuer(self.queue)

    def session_key(self) -> bytes:
        if self._session_key is None:
            secret = self.settings.session_secret
            self._session_key = secret.encode() if secret else self.queue.session_secret()
        return self._session_key


async def get_farm(request: Request) -> Farm:
    # async (it only reads app state): FastAPI runs a sync dependency in its threadpool,
    # a thread hand-off per request that cost a tile upload more than its Redis calls.
    return request.app.state.farm


# -- auth ---------------------------------------------------------------------------------
#
# Every token is a user of the directory (`service.users`): the named users of the
# tokens file (CLFARM_TOKENS_FILE, role client or admin), ``default`` (CLFARM_TOKEN)
# and ``worker`` (CLFARM_WORKER_TOKEN). Client routes take a client or an admin;
# worker routes (tile and photon uploads) the worker token; what a worker reads to
# render (a job's scene, assets, photon maps) and /readyz either. A token of the
# other role gets 403, no or a wrong token 401. With no token at all the API is open
# (the anonymous user may do everything). Tokens are matched by sha256 in constant time
# against every user's hash (see `UserDirectory.match`).
#
# Ownership: a job belongs to the user who submitted it (its ``owner``; jobs from
# before users are default's), an asset to every user who uploaded it. A client sees,
# cancels, retries and deletes its own jobs and reads its own assets; another user's
# is a 404 exactly like a job that does not exist (a 403 would say that it does). An
# admin sees everything; the worker token reads what it renders, whoever owns it.
#
# The dashboard cannot put a header on EventSource or <img> requests, and the raw
# token must never appear in a URL (URLs end up in access logs and browser history).
# So the page exchanges the token once (POST /v1/session, Bearer) for a cookie
# ``clfarm_session=v2.<user>.<expiry>.<HMAC-SHA256(key, "clfarm-session|v2|<user>|<token sha256>|<expiry>")>``:
# HttpOnly (page scripts cannot read it), SameSite=Strict, Secure over https, valid
# ``session_seconds``. ``key`` is the farm's session secret (CLFARM_SESSION_SECRET, or
# a random key kept in Redis), which no token holder knows. It is stateless (any API
# instance verifies it) and names its user: the user is looked up on every request and
# the MAC covers the user's current token hash, so removing the user or rotating its
# token revokes every session of that user. It reveals nothing of the token. It
# authorizes only GET and HEAD, so a forged cross-site request can never cancel,
# retry, delete or submit: state changes need the bearer header, which the page sends
# from sessionStorage.

SESSION_COOKIE = "clfarm_session"
_SESSION_VERSION = "v2"

client_bearer = HTTPBearer(
    auto_error=False, scheme_name="clientToken", description="a user's token (CLFARM_TOKEN or the tokens file): submit, read, cancel"
)
worker_bearer = HTTPBearer(auto_error=False, scheme_name="workerToken", description="CLFARM_WORKER_TOKEN: upload tile results")
session_cookie = APIKeyCookie(
    name=SESSION_COOKIE,
    auto_error=False,
    scheme_name="sessionCookie",
    description="set by POST /v1/session (the dashboard); authorizes GET and HEAD only",
)


def auth_enabled(s: Settings) -> bool:
    return bool(s.token or s.worker_token or s.tokens_file)


def _session_mac(key: bytes, user: User, expiry: int) -> str:
    msg = f"clfarm-session|{_SESSION_VERSION}|{user.name}|{user.token_sha256}|{expiry}"
    return hmac.new(key, msg.encode(), hashlib.sha256).hexdigest()


def make_session(key: bytes, user: User, seconds: float, now: float | None = None) -> tuple[str, int]:
    """A session cookie value for ``user`` and its expiry (epoch seconds), under the farm's session key."""
    expiry = int((time.time() if now is None else now) + seconds)
    return f"{_SESSION_VERSION}.{user.name}.{expiry}.{_session_mac(key, user, expiry)}", expiry


def _session_user(value: str | None, farm: Farm) -> User | None:
    """The user a session cookie names, if its MAC holds for that user as the directory stands now."""
    if not value:
        return None
    parts = value.split(".")
    # isascii too: a header is latin-1 text, whose superscripts ("\xb2") are isdigit() but no int() (that was a 500).
    if len(parts) != 4 or parts[0] != _SESSION_VERSION or not (parts[2].isascii() and parts[2].isdigit()) or len(parts[2]) > 12:
        return None
    name, expiry, mac = parts[1], int(parts[2]), parts[3]
    user = farm.users.get(name)
    if user is None or "client" not in user.roles or expiry <= time.time():
        return None
    good = _session_mac(farm.session_key(), user, expiry)
    return user if hmac.compare_digest(mac.encode("latin-1", "replace"), good.encode()) else None


def current_user(request: Request) -> User:
    """The user the route's auth dependency found (routes take it with ``Depends(current_user)``)."""
    user = getattr(request.state, "user", None)
    if user is None:  # a route without an auth dependency: refuse rather than guess
        raise _unauthorized("a token")
    return user


def client_identity(request: Request) -> str:
    """Who a request is, for per-client limits: its user, else (a farm without tokens) its address."""
    user = getattr(request.state, "user", None)
    if user is not None and user is not ANONYMOUS:
        return user.name
    return "addr:" + (request.client.host if request.client else "unknown")


def owner_filter(user: User) -> str | None:
    """Whose jobs the user lists: their own (the name), or everyone's (None: admins)."""
    return None if user.sees_everything else user.name


def may_read_job(user: User, owner: str | None, *, as_worker: bool = False) -> bool:
    """Whether ``user`` may see a job of ``owner`` (None: no such job); ``as_worker``: a worker's read."""
    if owner is None:
        return False
    return user.sees_everything or owner == user.name or (as_worker and "worker" in user.roles)


def check_job_owner(farm: Farm, user: User, job_id: str, *, as_worker: bool = False) -> None:
    """404 unless the job exists and ``user`` may see it (the same 404 either way)."""
    if user.sees_everything or (as_worker and "worker" in user.roles):
        return  # existence is the route's own concern
    if not may_read_job(user, farm.queue.job_owner(job_id), as_worker=as_worker):
        raise ApiError(404, f"job {job_id} not found")


def may_use_asset(farm: Farm, user: User | None, sha256: str) -> bool:
    """Whether ``user`` uploaded the asset (admins and workers: any asset; None: no users)."""
    if user is None or user.sees_everything or "worker" in user.roles:
        return True
    return farm.queue.asset_owned_by(sha256, user.name)


def _unauthorized(what: str) -> ApiError:
    return ApiError(401, f"missing or wrong bearer token: this route needs {what}", headers={"WWW-Authenticate": "Bearer"})


def _authorize(
    request: Request, farm: Farm, bearer: HTTPAuthorizationCredentials | None, allowed: set[str], what: str, cookie: str | None = None
) -> None:
    if not farm.users.enabled:
        request.state.user = ANONYMOUS
        return
    token = bearer.credentials if bearer is not None else None
    user = farm.users.match(token)
    if user is not None and user.roles & allowed:
        request.state.user = user
        return
    if "client" in allowed and token is None and request.method in ("GET", "HEAD"):
        session = _session_user(cookie, farm)
        if session is not None:
            request.state.user = session
            return
    if user is not None:
        raise ApiError(403, f"this token may not do that: this route needs {what}")
    raise _unauthorized(what)


_CLIENT = "a user's client token (CLFARM_TOKEN or the tokens file)"


def require_client(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    cookie: str | None = Security(session_cookie),
    farm: Farm = Depends(get_farm),
) -> None:
    """Client routes: submit, read, cancel (the session cookie counts for GET and HEAD)."""
    _authorize(request, farm, bearer, {"client"}, _CLIENT, cookie)


def require_client_bearer(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    farm: Farm = Depends(get_farm),
) -> None:
    """The client token itself, in the header (POST /v1/session)."""
    _authorize(request, farm, bearer, {"client"}, _CLIENT)


async def require_worker(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(worker_bearer),
    farm: Farm = Depends(get_farm),
) -> None:
    """Worker routes: tile uploads (async like `get_farm`: a token check is no blocking work)."""
    _authorize(request, farm, bearer, {"worker"}, "the worker token (CLFARM_WORKER_TOKEN)")


def require_reader(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    _worker: HTTPAuthorizationCredentials | None = Security(worker_bearer),
    farm: Farm = Depends(get_farm),
) -> None:
    """What both roles read: a job's scene, assets, readiness."""
    _authorize(request, farm, bearer, {"client", "worker"}, "a client or the worker token")


def require_anyone(
    request: Request,
    bearer: HTTPAuthorizationCredentials | None = Security(client_bearer),
    _worker: HTTPAuthorizationCredentials | None = Security(worker_bearer),
    cookie: str | None = Security(session_cookie),
    farm: Farm = Depends(get_farm),
) -> None:
    """Any valid token, or the session cookie (GET /v1/me)."""
    _authorize(request, farm, bearer, {"client", "worker"}, "a client or the worker token", cookie)


def error_responses(*codes: int) -> dict:
    """OpenAPI response entries for the error codes a route can return (401 brings 403 along)."""
    from .problem_details import ProblemDetails

    if 401 in codes and 403 not in codes:
        codes = tuple(sorted((*codes, 403)))
    return {code: {"model": ProblemDetails} for code in codes}
