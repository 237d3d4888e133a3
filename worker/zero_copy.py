"""Read-only device buffers over host arrays, without a second copy on a CPU device.

A CPU OpenCL device (PoCL) computes in host memory: a buffer made with
``COPY_HOST_PTR`` is a second copy of its array, and a mesh scene's arrays are
most of a worker's memory (a 1.3M-triangle scene held them twice: peak RSS 3.3x
its device buffers). `read_only_buffer` makes the buffer with ``USE_HOST_PTR``
instead, so the device reads the array itself (measured here: no RSS growth on
PoCL 3.0 and 3.1; a GPU driver copies it, as before). The array must then stay
alive and unchanged while the buffer exists: the buffer holds a reference
(``buffer.host_array``) and the array is made read-only.

The kernels load rows as aligned vectors (float8 BVH rows, float16 lane tables),
so the array is placed at an `ALIGN`-byte boundary: `aligned_empty` and
`aligned_zeros` allocate arrays there, so that the big per-triangle arrays are
born aligned; any other array is copied to one once. `read_aligned` reads a
file into such a buffer; `map_file` maps one read-only (page-aligned, and no copy
at all: a prepared BVH from the local store becomes the device's arrays where
the page cache holds it: worker/bvh/prepared.py, worker/bvh_sharing.py).
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path

import numpy as np

# Bytes: PoCL's CL_DEVICE_MEM_BASE_ADDR_ALIGN (1024 bits) and a cache line pair.
ALIGN = 128


def _aligned(shape, dtype, alloc) -> np.ndarray:
    """`alloc(n, uint8)` (np.empty or np.zeros) with ALIGN bytes to spare, cut at an ALIGN-byte boundary."""
    dt = np.dtype(dtype)
    shape = (shape,) if np.ndim(shape) == 0 else tuple(int(s) for s in shape)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
    raw = alloc(nbytes + ALIGN, np.uint8)
    at = (-raw.ctypes.data) % ALIGN
    return raw[at : at + nbytes].view(dt).reshape(shape)


def aligned_empty(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array whose data starts at an ALIGN-byte boundary."""
    return _aligned(shape, dtype, np.empty)


def aligned_zeros(shape, dtype) -> np.ndarray:
    """A zeroed C-contiguous array at an ALIGN-byte boundary. Its memory comes zeroed from the
    system (calloc: fresh pages for a large array), so pages that are never written take no
    RAM: a flat-shaded mesh's shading-normal rows stay zeros the device only reads."""
    return _aligned(shape, dtype, np.zeros)


def is_aligned(array: np.ndarray) -> bool:
    return array.flags.c_contiguous and array.ctypes.data % ALIGN == 0


def aligned(array, dtype) -> np.ndarray:
    """``array`` as a C-contiguous, ALIGN-aligned array of ``dtype``: itself when it is one."""
    a = np.asarray(array)
    if a.dtype == np.dtype(dtype) and is_aligned(a):
        return a
    out = aligned_empty(a.shape, dtype)
    out[...] = a
    return out


def read_aligned(path: str | Path) -> memoryview:
    """A file's bytes in an ALIGN-aligned buffer, read into it directly (no bytes object, no copy).
    A file that shrinks while it is read gives what was there (a blob's checks then refuse it)."""
    with open(path, "rb", buffering=0) as f:
        buf = aligned_empty(os.fstat(f.fileno()).st_size, np.uint8)
        view, at = buf.data, 0
        while at < len(buf):
            n = f.readinto(view[at:])
            if not n:
                break
            at += n
    return view[:at]


def map_file(path: str | Path) -> memoryview:
    """A file's bytes mapped read-only (page-aligned, so ALIGN-aligned): no read, no copy, no fresh
    memory; the pages come from the page cache as they are first touched (~2 ms instead of ~17 ms
    to read a 1.3M-triangle scene's 65 MB blob here). For files that are replaced, never
    rewritten in place (service/prepared_store.py writes a new file and renames it over the old:
    the mapping keeps the old one's pages, and a removed file's too). An empty file gives an empty view."""
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return memoryview(b"")
        return memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))


def read_only_buffer(ctx, array, dtype=None):
    """A READ_ONLY buffer over ``array`` (converted to ``dtype`` and aligned when it is not
    already: then over that copy). OpenCL has no empty buffers: an empty array gets 4 zeros."""
    import pyopencl as cl

    data = aligned(array, dtype or np.asarray(array).dtype)
    if data.nbytes == 0:
        data = aligned_zeros(4, data.dtype)
    data.flags.writeable = False  # the device reads it from now on
    buf = cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.USE_HOST_PTR, hostbuf=data)
    setattr(buf, "host_array", data)  # noqa: B010 (keeps it alive as long as the buffer; pyopencl declares no such field)
    return buf
