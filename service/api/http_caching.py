"""Caching of results: ``ETag``, ``If-None-Match`` → ``304 Not Modified``, ``Cache-Control``.

Every download of a result has an ``ETag``: the final EXR, the stored
preview, tile EXRs, photon maps and assets get one from their file (size and
modification time, Starlette's `FileResponse`); a running job's preview from
its bytes (`etag_of`). A ``GET`` (or ``HEAD``) whose ``If-None-Match`` names
the current ETag (or ``*``; weak or strong, RFC 9110 §13.1.2) is answered
``304 Not Modified`` with the ETag and ``Cache-Control`` and no body; a stale
ETag gets the ``200`` and the new one (`ConditionalGet`, for every route).

``Cache-Control`` says how long a copy stays good:

* `IMMUTABLE` (``private, max-age=31536000, immutable``): a photon map, an
  asset (content-addressed). They do not change under their URL once they
  exist. ``private``: they are a user's, behind a token; no shared cache keeps them.
* `RESULT` (``private, no-cache``): a finished job's EXR and preview and its
  stored tiles. They stay the same until the job is refined (``POST
  .../refine`` renders more samples into the same URLs), so a client keeps
  its copy and revalidates it with its ETag: a ``304`` costs no body.
* `REVALIDATE` (``no-cache``): a running job's preview, which changes with
  every finished tile: a client may keep it but asks (with its ETag) each
  time, and gets a ``304`` until a tile lands.
"""

from __future__ import annotations

import hashlib

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .head_requests import send_start_only

IMMUTABLE = "private, max-age=31536000, immutable"
RESULT = "private, no-cache"
REVALIDATE = "no-cache"

# Sent with a 304 as they would be with the 200 (RFC 9110 §15.4.5); the body's own headers are not.
_KEPT_ON_304 = {b"etag", b"cache-control", b"content-location", b"date", b"expires", b"vary", b"last-modified"}


def etag_of(data: bytes) -> str:
    """A strong ETag of bytes held in memory (a quoted sha256 prefix)."""
    return '"' + hashlib.sha256(data).hexdigest()[:32] + '"'


def etag_matches(if_none_match: str, etag: str) -> bool:
    """Whether an ``If-None-Match`` value names ``etag`` (weak comparison, as RFC 9110 asks for GET)."""
    if if_none_match.strip() == "*":
        return True
    bare = etag.removeprefix("W/")
    return any(tag.strip().removeprefix("W/") == bare for tag in if_none_match.split(","))


class ConditionalGet:
    """ASGI middleware: a GET or HEAD whose If-None-Match names the 200's ETag gets a 304 instead."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("GET", "HEAD"):
            await self.app(scope, receive, send)
            return
        wanted = Headers(scope=scope).get("if-none-match")
        if wanted is None:
            await self.app(scope, receive, send)
            return

        def not_modified(start: Message) -> Message | None:
            etag = Headers(raw=start.get("headers", [])).get("etag")
            if start["status"] != 200 or etag is None or not etag_matches(wanted, etag):
                return None  # the response as it is
            headers = [(k, v) for k, v in start.get("headers", []) if k.lower() in _KEPT_ON_304]
            return {"type": "http.response.start", "status": 304, "headers": headers}

        await send_start_only(self.app, scope, receive, send, not_modified)
