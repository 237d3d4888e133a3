"""Writing image files with OpenImageIO: always atomically, and to bytes.

`write_image` writes to a temporary file in the target's folder and renames
it over the target (`service.atomicfile.atomic_path`: 0600), so a reader never
sees half a file (the storage directory's invariant). `image_bytes` runs a writer into a temporary file and
returns its bytes (OpenImageIO's Python binding has no in-memory output).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .atomicfile import atomic_path


def _write_error(path: Path, reason: str) -> OSError:
    """The error of a failed write: OpenImageIO's reason (the job's failure read "cannot write <path>: "
    with none, as the image object's error was read after close() had cleared it) and the free space
    of the disk, the usual cause."""
    import shutil

    try:
        free = f"; {shutil.disk_usage(path.parent).free} bytes free on its disk"
    except OSError:
        free = ""
    return OSError(f"cannot write {path}: {reason or 'OpenImageIO gave no reason'}{free}")


def write_image(path: str | os.PathLike, spec, pixels: np.ndarray) -> None:
    """Write `pixels` with the OpenImageIO ImageSpec `spec`, atomically."""
    import OpenImageIO as oiio

    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise _write_error(path, (out.geterror() if out is not None else "") or oiio.geterror())
        ok = out.write_image(pixels)
        reason = out.geterror()  # (close() clears it: read first)
        out.close()
        if not ok:
            raise _write_error(path, reason or oiio.geterror())


def write_image_bands(path: str | os.PathLike, spec, bands: Iterable[tuple[int, np.ndarray]]) -> None:
    """Write an image with the OpenImageIO ImageSpec `spec` (scanlines), atomically, from its bands of
    rows: (first row, counted from the top of the data window; (rows, width, channels) pixels), in order."""
    import OpenImageIO as oiio

    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise _write_error(path, (out.geterror() if out is not None else "") or oiio.geterror())
        ok = True
        for y, pixels in bands:
            ok = ok and out.write_scanlines(spec.y + y, spec.y + y + pixels.shape[0], spec.z, pixels)
        reason = out.geterror()  # (close() clears it: read first)
        out.close()
        if not ok:
            raise _write_error(path, reason or oiio.geterror())


def write_images(path: str | os.PathLike, parts: list[tuple[Any, np.ndarray]]) -> None:
    """Write several subimages (OpenImageIO spec, pixels) into one file (a multi-part EXR), atomically."""
    import OpenImageIO as oiio

    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), [spec for spec, _ in parts]):
            raise _write_error(path, (out.geterror() if out is not None else "") or oiio.geterror())
        ok = True
        for k, (spec, pixels) in enumerate(parts):
            if k > 0:
                ok = ok and out.open(str(tmp), spec, "AppendSubimage")
            ok = ok and out.write_image(pixels)
        reason = out.geterror()  # (close() clears it: read first)
        out.close()
        if not ok:
            raise _write_error(path, reason or oiio.geterror())


def image_bytes(write: Callable[[str], None], suffix: str) -> bytes:
    """The bytes `write(path)` puts in a file (suffix chooses the format)."""
    fd, tmp = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)
