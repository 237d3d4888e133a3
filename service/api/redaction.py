"""Server paths taken out of what the API tells clients.

An error's text often names a file: an ``OSError`` names the path it failed
on, OpenImageIO names the temporary file it was handed, a Redis connection
error names the unix socket. A client has no use for the API machine's
layout and an attacker has, so every error body (`service.api.app`'s
handlers) and every job error the API records (`service.api.assembly`) goes
through `Redactor`: each path under the storage directory, the temporary
directory, the home directory, the Python installation or the code is
replaced by ``<path>``. The full text still goes to the API's log.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from pathlib import Path

PLACEHOLDER = "<path>"

_CODE_ROOT = Path(__file__).resolve().parents[2]


def _forms(path: str | os.PathLike) -> set[str]:
    """The spellings of a folder a message may use: as given, absolute, resolved (symlinks)."""
    p = Path(path).expanduser()
    out = {str(p), os.path.abspath(p)}
    try:
        out.add(str(p.resolve()))
    except OSError:
        pass
    # "/" or a one-letter root would match everything: only folders with a name.
    return {f.rstrip("/") for f in out if len(f.rstrip("/")) > 1}


class Redactor:
    """``redactor(text)``: the text with every path under the server's folders replaced by ``<path>``."""

    def __init__(self, storage_root: str | os.PathLike):
        roots: set[str] = set()
        for folder in (storage_root, tempfile.gettempdir(), Path.home(), sys.prefix, sys.base_prefix, _CODE_ROOT):
            roots |= _forms(folder)
        alternatives = "|".join(re.escape(r) for r in sorted(roots, key=len, reverse=True))
        # A root, then the rest of the path up to a space, a quote, a closing bracket or a
        # colon that ends a phrase; the root must end at a separator (``/data`` is not a
        # prefix of ``/database``).
        self._pattern = re.compile(rf"(?:{alternatives})(?=$|[/\s'\"`),;:\]])(?:[^\s'\"`),;:\]]|:(?=[^\s]))*")

    def __call__(self, text: str) -> str:
        return self._pattern.sub(PLACEHOLDER, text)
