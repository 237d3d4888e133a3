"""Worker tags (pools): what a worker offers (``clfarm worker --tags big-mem,avx512``) and what a job requires.

A tag is 1-64 characters of letters, digits, ``.``, ``_`` and ``-``, starting with a
letter or digit; a list of them is written comma-separated. A job that requires tags
(``POST /v1/jobs?require_tags=big-mem``, ``clfarm submit --require-tags big-mem``) is
only ever claimed by a worker that has every one of them; a worker without tags
renders only jobs that require none.
"""

from __future__ import annotations

import re

TAG_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
MAX_TAGS = 32


def parse_tags(text: str | None, field: str) -> tuple[str, ...]:
    """The sorted, distinct tags of a comma-separated list (blank: none), or ValueError naming ``field``."""
    tags = [t.strip() for t in (text or "").split(",") if t.strip()]
    for t in tags:
        if not TAG_PATTERN.match(t):
            raise ValueError(f"{field}: {t!r} is not a tag (1-64 letters, digits, '.', '_' or '-', starting with a letter or digit)")
    if len(set(tags)) > MAX_TAGS:
        raise ValueError(f"{field}: at most {MAX_TAGS} tags")
    return tuple(sorted(set(tags)))


def tags_text(tags: tuple[str, ...] | list[str]) -> str:
    """Tags as the queue stores them: comma-separated."""
    return ",".join(tags)
