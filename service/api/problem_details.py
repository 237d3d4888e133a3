"""Error bodies as RFC 9457 problem details: ``application/problem+json``.

Every 4xx and 5xx answer of the API is one object::

    {"type": "about:blank", "title": "Unprocessable Content", "status": 422,
     "detail": "the request is invalid", "instance": "/v1/jobs",
     "errors": ["query.priority: Input should be less than or equal to 100"]}

``type`` is ``about:blank`` (RFC 9457 §4.2.1: the problem is what the status code
says), so ``title`` is the status code's phrase; ``detail`` says what went wrong in
one line and ``instance`` is the request's path. ``errors`` is the extension
member that clients relied on before problem details: one message per wrong
field, each naming it (``shapes[3].material.ior: must be > 1``), kept as it was.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from http import HTTPStatus

from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

PROBLEM_JSON = "application/problem+json"


class ProblemDetails(BaseModel):
    """Every 4xx/5xx body (RFC 9457): ``errors`` lists field-naming messages (``shapes[3].material.ior: must be > 1``)."""

    type: str = Field(default="about:blank", description="the problem type; about:blank: the status code says it all")
    title: str = Field(description="the status code's phrase (Not Found, Unprocessable Content, ...)")
    status: int = Field(description="the HTTP status code, repeated")
    detail: str = Field(description="what went wrong, in one line")
    instance: str | None = Field(default=None, description="the request's path")
    errors: list[str] = Field(default_factory=list, description="one message per wrong field, each naming it")


# RFC 9110's names, whatever this Python's http module says (3.11 still has "Unprocessable Entity", "Requested Range Not Satisfiable").
_RFC9110_TITLES = {413: "Content Too Large", 416: "Range Not Satisfiable", 422: "Unprocessable Content"}


def title(status: int) -> str:
    """The status code's phrase (RFC 9110)."""
    if status in _RFC9110_TITLES:
        return _RFC9110_TITLES[status]
    try:
        return HTTPStatus(status).phrase
    except ValueError:
        return "Error"


def problem(status: int, detail: str, errors: list[str], instance: str | None = None) -> dict:
    """The problem details object of an error."""
    body: dict = {"type": "about:blank", "title": title(status), "status": status, "detail": detail}
    if instance is not None:
        body["instance"] = instance
    body["errors"] = errors
    return body


def problem_response(
    status: int, detail: str, errors: list[str], headers: Mapping[str, str] | None = None, instance: str | None = None
) -> JSONResponse:
    return JSONResponse(problem(status, detail, errors, instance), status_code=status, headers=headers, media_type=PROBLEM_JSON)


def problem_bytes(status: int, detail: str) -> bytes:
    """A problem body written by hand (below the app: the server's and the body reader's timeouts)."""
    return json.dumps(problem(status, detail, [detail])).encode()


def document_problems(doc: dict) -> None:
    """In the OpenAPI document, error responses are ``application/problem+json`` (FastAPI writes application/json)."""
    ref = "#/components/schemas/ProblemDetails"
    for ops in doc.get("paths", {}).values():
        for op in ops.values():
            for code, response in op.get("responses", {}).items():
                content = response.get("content", {})
                if str(code)[:1] in "45" and content.get("application/json", {}).get("schema", {}).get("$ref") == ref:
                    content[PROBLEM_JSON] = content.pop("application/json")
