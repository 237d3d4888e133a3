"""The web dashboard (static files at ``/`` and ``/static/``) and its session cookie.

The page itself is public: it holds no farm data, and it is what asks for the
client token. Every piece of data it shows comes from the token-checked
``/v1`` routes. ``POST /v1/session`` trades the client token (Bearer) for the
HttpOnly session cookie that the page's EventSource and ``<img>`` requests
carry (they cannot send a header); see the auth notes in `deps`.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Depends, FastAPI, Request, Response
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field

from ...users import User
from ..deps import SESSION_COOKIE, Farm, current_user, error_responses, get_farm, make_session, require_client_bearer

STATIC = Path(__file__).resolve().parent.parent / "static"

# The page loads only its own files: no inline script, no third-party origin, no framing.
_PAGE_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; style-src 'self'; script-src 'self'; "
    "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}

router = APIRouter(include_in_schema=False)
session_router = APIRouter(prefix="/v1/session", tags=["session"])


class Session(BaseModel):
    auth: bool = Field(description="false on a farm without tokens: nothing to remember, no cookie set")
    expires_at: float | None = Field(default=None, description="when the cookie lapses (epoch seconds)")
    user: str | None = Field(default=None, description="who signed in (the cookie carries this user)")
    role: str | None = Field(default=None, description="client (their own jobs) or admin (all jobs)")


@router.get("/")
def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html", headers=_PAGE_HEADERS)


@session_router.post("", response_model=Session, dependencies=[Depends(require_client_bearer)], responses=error_responses(401))
def open_session(request: Request, response: Response, farm: Farm = Depends(get_farm), user: User = Depends(current_user)) -> Session:
    s = farm.settings
    if not farm.users.enabled:
        return Session(auth=False, user=user.name, role=user.role)
    value, expiry = make_session(farm.session_key(), user, s.session_seconds)
    response.set_cookie(
        SESSION_COOKIE,
        value,
        max_age=int(s.session_seconds),
        path="/",
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )
    response.headers["Cache-Control"] = "no-store"
    return Session(auth=True, expires_at=float(expiry), user=user.name, role=user.role)


@session_router.delete("", status_code=204, dependencies=[Depends(require_client_bearer)], responses=error_responses(401))
def close_session() -> Response:
    response = Response(status_code=204)
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return response


class _DashboardFiles(StaticFiles):
    """The page's files with the page's policy: ``/static/index.html`` is the page itself (without the policy it
    could be framed, and would run whatever script an injection put in it), and its script and style sheet too."""

    def file_response(self, *args, **kwargs) -> Response:
        response = super().file_response(*args, **kwargs)
        for name, value in _PAGE_HEADERS.items():
            if name != "Cache-Control":  # files keep StaticFiles' caching (ETag, Last-Modified)
                response.headers[name] = value
        return response


def mount_static(app: FastAPI) -> None:
    # StaticFiles resolves every path inside STATIC (no "..", no symlinks out of it).
    app.mount("/static", _DashboardFiles(directory=STATIC), name="static")
