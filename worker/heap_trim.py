"""Giving the memory a preparation freed back to the system (glibc's ``malloc_trim``).

A scene's preparation makes and frees hundreds of MB of temporaries (the mesh
file's arrays, float64 world transforms, the BVH builder's working memory, on
two threads: two malloc arenas). glibc keeps freed heap memory for reuse and
returns only what lies at the top of an arena, so a worker's resident memory
after a preparation kept tens of MB that no array used (measured on the
1.3M-triangle statue: 420-470 MiB from one run to the next, 404 with every large
block mapped on its own). ``malloc_trim(0)`` releases the free pages of every
arena. `trim_heap` does that where glibc is the allocator, and nothing
elsewhere; it takes milliseconds.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _malloc_trim():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to call
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def trim_heap() -> bool:
    """Return the heap's free pages to the system; whether glibc did (False elsewhere)."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False
