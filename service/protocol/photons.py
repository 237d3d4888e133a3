"""A photon task's result on the wire: the ``.npy`` bytes of a structured photon array.

This is the one definition of the format: `worker.photon_map` writes and reads
photon lists with `PHOTON_DTYPE`, `photons_to_bytes` and `photons_from_bytes` from
here, and the API validates and concatenates them (it must not import the worker).
A photon is (position, octahedral surface normal, incoming direction, power), 40 bytes.

`check_photon_upload` is what the API accepts from a photon task that traced
``count`` photons with ``max_depth`` bounces: a 1-D array of this dtype with
finite values and at most ``count × max_depth`` entries (a photon is stored at
most once per bounce). `concat_photon_lists` joins the chunks of a pass in
chunk order, which is exactly how the in-process render builds a pass.

A photon job of F frames (an animation's sequence: F > 1) has F × passes × photon_tasks
photon tasks, frame-major: task ``n`` is chunk ``c`` of pass ``p`` of frame index ``i`` with
``n = (i × passes + p) × photon_tasks + c`` (`photon_task_index`, `photon_task_of`); a still
is frame index 0, so its task numbers are the ``pass × photon_tasks + chunk`` they always were.
Each frame's pass is a photon map of its own (the frame's lights, shapes and seed), stored
and served under (frame index, pass).
"""

from __future__ import annotations

import io

import numpy as np

# pos, the surface normal (octahedral, 2x16 bits, as the kernels encode it), the incoming direction, power.
PHOTON_DTYPE = np.dtype([("pos", np.float32, 3), ("normal", np.uint32), ("dir", np.float32, 3), ("power", np.float32, 3)])

# Slack for the .npy header (a few hundred bytes in practice).
NPY_HEADER_BYTES = 4096


def photon_task_index(frame_index: int, pass_index: int, chunk: int, passes: int, chunks: int) -> int:
    """The photon task number of chunk ``chunk`` of pass ``pass_index`` of frame index ``frame_index``."""
    return (frame_index * passes + pass_index) * chunks + chunk


def photon_task_of(task: int, passes: int, chunks: int) -> tuple[int, int, int]:
    """(frame index, pass, chunk) of photon task ``task`` (`photon_task_index` undone)."""
    frame_pass, chunk = divmod(task, chunks)
    frame_index, pass_index = divmod(frame_pass, passes)
    return frame_index, pass_index, chunk


class PhotonUploadError(ValueError):
    """The bytes are not an acceptable photon list (the message says why)."""


def photons_to_bytes(photons: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(photons, PHOTON_DTYPE), allow_pickle=False)
    return buf.getvalue()


def photons_from_bytes(data: bytes) -> np.ndarray:
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as e:  # np.load raises ValueError, OSError, EOFError, ... on junk
        raise PhotonUploadError(f"not a .npy file: {e}") from None
    if not isinstance(arr, np.ndarray) or arr.dtype != PHOTON_DTYPE or arr.ndim != 1:
        raise PhotonUploadError(
            f"not a photon list (wrong dtype or shape: {getattr(arr, 'dtype', '?')} {getattr(arr, 'shape', '?')}; "
            f"expected a 1-D array of {PHOTON_DTYPE.descr})"
        )
    return arr


def max_upload_bytes(count: int, max_depth: int) -> int:
    """The largest photon list a task of ``count`` photons can produce, in bytes."""
    return count * max_depth * PHOTON_DTYPE.itemsize + NPY_HEADER_BYTES


def check_photon_upload(data: bytes, count: int, max_depth: int) -> np.ndarray:
    arr = photons_from_bytes(data)
    if len(arr) > count * max_depth:
        raise PhotonUploadError(
            f"{len(arr)} photons from a task of {count} photons with max_depth {max_depth} (at most {count * max_depth})"
        )
    for field in ("pos", "dir", "power"):
        if not np.isfinite(arr[field]).all():
            raise PhotonUploadError(f"photon {field} values must be finite")
    return arr


def concat_photon_lists(chunks: list[bytes]) -> bytes:
    """One pass's photon map: its chunks' photons concatenated in chunk order."""
    arrays = [photons_from_bytes(c) for c in chunks]
    return photons_to_bytes(np.concatenate(arrays) if arrays else np.empty(0, PHOTON_DTYPE))
