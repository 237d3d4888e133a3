"""Reading bytes through a library that only opens files (OpenImageIO's Python binding has
no in-memory input): `bytes_to_file` hands the reader a temporary file holding them.

It lives in the contract's package because the contract's own loaders (texture images)
need it and the contract imports nothing else of ours; `service.imagefiles` uses it too.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def bytes_to_file(data: bytes, read: Callable[[str], T], suffix: str) -> T:
    """`read(path)` of a temporary file holding `data`."""
    fd, tmp = tempfile.mkstemp(suffix=suffix)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        return read(tmp)
    finally:
        os.unlink(tmp)
