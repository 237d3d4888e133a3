"""Turning pydantic's validation errors into messages that name the field.

``shapes[3].material.ior: must be > 1`` rather than a loc tuple with union
tags in it: the location is walked against the submitted document so that
discriminator tags (``sphere``, ``dielectric``) drop out and list indices
print as ``[3]``.
"""

from __future__ import annotations

import re
from typing import Any

from pydantic import ValidationError
from pydantic_core import ErrorDetails

# A validator message may begin with the sub-field it is about: "indices[0][2]: ...".
_SUBFIELD = re.compile(r"^((?:[A-Za-z_][A-Za-z0-9_]*|\[\d+\])(?:\[\d+\])*(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])*)*): (.+)$", re.S)


class SceneError(ValueError):
    """A scene failed validation; ``messages`` each name the wrong field."""

    def __init__(self, messages: list[str]):
        self.messages = list(messages)
        super().__init__("; ".join(self.messages))


def field_path(loc: tuple, data: Any, keep_last: bool = True) -> str:
    parts: list[str] = []
    cursor = data
    for k, comp in enumerate(loc):
        last = k == len(loc) - 1
        if isinstance(comp, int) and isinstance(cursor, (list, tuple)):
            parts.append(f"[{comp}]")
            cursor = cursor[comp] if 0 <= comp < len(cursor) else None
        elif isinstance(comp, str) and isinstance(cursor, dict) and comp in cursor:
            parts.append(("." if parts else "") + comp)
            cursor = cursor[comp]
        elif isinstance(comp, int):
            parts.append(f"[{comp}]")
            cursor = None
        elif last and keep_last and isinstance(cursor, dict):
            # A key that is absent (a required field) or not allowed.
            parts.append(("." if parts else "") + comp)
        # anything else is a union tag or a validator name: not part of the path
    return "".join(parts)


def _message(err: ErrorDetails) -> str:
    t = err["type"]
    ctx = err.get("ctx") or {}
    if t == "greater_than":
        return f"must be > {ctx.get('gt')}"
    if t == "greater_than_equal":
        return f"must be >= {ctx.get('ge')}"
    if t == "less_than":
        return f"must be < {ctx.get('lt')}"
    if t == "less_than_equal":
        return f"must be <= {ctx.get('le')}"
    if t in ("finite_number",):
        return "must be a finite number"
    if t == "missing":
        return "is required"
    if t == "extra_forbidden":
        return "is not a known field"
    if t in ("union_tag_invalid", "literal_error"):
        expected = ctx.get("expected_tags") or ctx.get("expected")
        got = ctx.get("tag")
        return f"must be one of {expected}" + (f" (got '{got}')" if got is not None else "")
    if t == "union_tag_not_found":
        return f"needs a '{ctx.get('discriminator', 'type').strip(chr(39))}' field"
    if t in ("too_short", "too_long"):
        return err["msg"].replace("Tuple", "list").replace("List", "list")
    if t == "value_error":
        return str(ctx.get("error", err["msg"]))
    return err["msg"][0].lower() + err["msg"][1:] if err["msg"] else t


def format_validation_error(e: ValidationError, data: Any) -> list[str]:
    out: list[str] = []
    for err in e.errors(include_url=False):
        inner = (err.get("ctx") or {}).get("error")
        if isinstance(inner, SceneError):
            # Cross-field checks already carry their own paths.
            prefix = field_path(tuple(err["loc"]), data)
            out.extend(f"{prefix}.{m}" if prefix else m for m in inner.messages)
            continue
        keep_last = err["type"] in ("missing", "extra_forbidden")
        path = field_path(tuple(err["loc"]), data, keep_last)
        msg = _message(err)
        sub = _SUBFIELD.match(msg) if err["type"] == "value_error" else None
        if sub:
            sep = "" if sub.group(1).startswith("[") or not path else "."
            path = f"{path}{sep}{sub.group(1)}"
            msg = sub.group(2)
        out.append(f"{path}: {msg}" if path else msg)
    # Keep the order, drop repeats (a union can report the same thing twice).
    return list(dict.fromkeys(out))
