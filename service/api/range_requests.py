"""``Range`` headers the file downloads cannot honour are ignored: the whole file, 200.

Downloads (the frame, previews, tiles, assets, photon maps) are Starlette file responses, which
honour ``Range: bytes=...`` (206, or 416 when no range starts inside the file). A Range they cannot
parse (``bytes=5-2``, ``bytes=abc``, another unit such as ``items=0-1``, over 100 ranges) was a 400 in plain text,
outside the farm's problem-details errors; RFC 9110 (section 14.2) has the server ignore such a
field (it MUST for a unit it does not know). `IgnoreBadRanges` takes it out of the request before
the app sees it, so the answer is the file, whole.

A valid Range that no byte of the file satisfies stays a 416 with ``Content-Range: bytes */SIZE``, but its
body is the farm's problem details like every other error (Starlette answers it in empty text/plain).
"""

from __future__ import annotations

import json
import re

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .problem_details import PROBLEM_JSON, problem

MAX_RANGES = 100
"""Ranges one request may ask for (Starlette's ``FileResponse.max_ranges``: more was a 400)."""
_RANGE = re.compile(r"\s*(\d{1,20}-\d{0,20}|-\d{1,20})\s*")  # first-last, first- or -suffix (RFC 9110 int-range, suffix-range)
# (at most 20 digits a number: past any file's size, and int() of a 4301-digit one raises, a 500)


def valid_byte_ranges(value: str) -> bool:
    """Whether ``value`` is ``bytes=`` and a list of ranges, each whose last (if any) is not before its first."""
    unit, eq, ranges = value.partition("=")
    if not eq or unit.strip().lower() != "bytes":
        return False
    parts = ranges.split(",")
    if len(parts) > MAX_RANGES:
        return False
    for part in parts:
        m = _RANGE.fullmatch(part)
        if m is None:
            return False
        first, _, last = m.group(1).partition("-")
        if first and last and int(last) < int(first):
            return False
    return True


def unsatisfiable_body(path: str, content_range: str) -> bytes:
    """The problem details of a 416: which size the ranges missed (``bytes */1000``)."""
    size = content_range.rpartition("/")[2]
    detail = f"no range of the Range header starts inside the file ({size} bytes)"
    return json.dumps(problem(416, detail, [f"header.range: {detail}"], path)).encode()


class IgnoreBadRanges:
    """ASGI middleware: a GET or HEAD whose Range header is not valid byte ranges goes on without it;
    a 416 (valid ranges, none inside the file) gets a problem-details body."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] in ("GET", "HEAD"):
            headers = scope["headers"]
            kept = [(k, v) for k, v in headers if k != b"range" or valid_byte_ranges(v.decode("latin-1"))]
            if len(kept) != len(headers):
                scope = {**scope, "headers": kept}
            send = _problem_416(scope["path"], send)
        await self.app(scope, receive, send)


def _problem_416(path: str, send: Send) -> Send:
    """``send``, with a 416's empty text/plain body replaced by problem details (headers made to match)."""
    body: bytes | None = None

    async def sending(message: Message) -> None:
        nonlocal body
        if message["type"] == "http.response.start" and message["status"] == 416:
            headers = dict((k.lower(), v) for k, v in message.get("headers", []))
            body = unsatisfiable_body(path, headers.get(b"content-range", b"").decode("latin-1"))
            kept = [(k, v) for k, v in message.get("headers", []) if k.lower() not in (b"content-type", b"content-length")]
            kept += [(b"content-type", PROBLEM_JSON.encode()), (b"content-length", str(len(body)).encode())]
            message = {**message, "headers": kept}
        elif message["type"] == "http.response.body" and body is not None:
            if message.get("more_body", False):
                return  # the (empty) original body, in parts: the problem goes with the last one
            message = {**message, "body": body}
        await send(message)

    return sending
