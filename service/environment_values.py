"""A settings class's values from the environment: ``PREFIX<FIELD>`` variables, as pydantic-settings read them.

`service.settings.Settings` was a pydantic-settings ``BaseSettings``; importing pydantic-settings costs
~60 ms of every `clfarm` command's start-up (its command-line source builds pydantic models at import,
and it imports asyncio and every provider: AWS, Azure, GCP, TOML, YAML, dotenv), for the one source
clfarm uses, the environment. `environment_values` is that source, with pydantic-settings' defaults
for it (what ``SettingsConfigDict(env_prefix=...)`` alone configured):

* the names are case-insensitive: ``CLFARM_URL`` and ``clfarm_url`` are the field ``url``;
* a value is the variable's text, validated by the field as any input is (``"8000"`` for an int,
  ``"true"`` / ``"1"`` / ``"yes"`` for a bool; an empty text is an empty text, never None);
* a field whose type is a model or a container (``limits: Limits``) takes the variable as JSON
  (``CLFARM_LIMITS='{"max_spp": 64}'``); text that is no JSON is an error naming the variable;
* a variable that names no field is ignored.

No .env file, secrets directory or nested delimiter: clfarm never configured them.
"""

from __future__ import annotations

import json
import os
import types
import typing
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

_CONTAINERS = (list, tuple, set, frozenset, dict)


def environment_values(fields: Mapping[str, FieldInfo], prefix: str, environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The values of ``fields`` that ``environ`` (default: ``os.environ``) sets, by field name."""
    lowered = {k.lower(): v for k, v in (os.environ if environ is None else environ).items()}
    values: dict[str, Any] = {}
    for name, field in fields.items():
        raw = lowered.get(f"{prefix}{name}".lower())
        if raw is None:
            continue
        if _is_complex(field.annotation):
            try:
                values[name] = json.loads(raw)
            except ValueError:
                raise ValueError(f"{prefix}{name.upper()}: {raw!r} is not JSON (the field {name!r} takes a JSON value)") from None
        else:
            values[name] = raw
    return values


def _is_complex(annotation: Any) -> bool:
    """Whether a field of this type reads its variable as JSON: a model or a container, or an
    optional one (pydantic-settings' rule)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:
        return any(_is_complex(a) for a in typing.get_args(annotation) if a is not type(None))
    if origin is typing.Annotated:
        return _is_complex(typing.get_args(annotation)[0])
    target = origin if origin is not None else annotation
    return isinstance(target, type) and (issubclass(target, BaseModel) or issubclass(target, _CONTAINERS))
