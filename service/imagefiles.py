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


# the last chunk of every PNG file (length 0, "IEND", its CRC); a JPEG's end-of-image marker
_PNG_END = b"\0\0\0\0IEND\xaeB`\x82"
_JPEG_END = b"\xff\xd9"


def _closed(out, tmp: Path, ok: bool, path: Path) -> None:
    """``out.close()``, and `_write_error` unless the writes (``ok``), the close and the file are whole.

    OpenImageIO's writers do not all report a write that fails at the end, where the last buffered
    bytes go out with the close (a full disk, a file-size limit): the PNG and OpenEXR writers return
    True from write_image and close() and set no error. Such a file cut short was renamed into place: a
    done job's image.exr or preview.png, or a tile's result, broken for good. So the farm's formats are
    checked: a PNG must end with its IEND chunk, a JPEG with its end-of-image marker, an EXR's last
    chunk of each part must read (`_exr_is_whole`), and any other format (a TIFF preview: its writer's
    error text after the close is set after a whole write too, "failed TIFFWriteCustomDirectory() of
    the Exif data", so it cannot be trusted) must read back whole (`_reads_back`; previews are small)."""
    import OpenImageIO as oiio

    reason = out.geterror()  # (close() clears it: read first)
    closed = out.close()
    if not (ok and closed):
        why = (reason or out.geterror() or oiio.geterror()).strip()
        raise _write_error(path, why.splitlines()[0] if why else "")
    suffix = tmp.suffix.lower()
    if suffix == ".png" and not _ends_with(tmp, _PNG_END):
        raise _write_error(path, "the PNG was cut short (no IEND chunk at its end)")
    elif suffix in (".jpg", ".jpeg") and not _ends_with(tmp, _JPEG_END):
        raise _write_error(path, "the JPEG was cut short (no end-of-image marker at its end)")
    elif suffix == ".exr" and (missing := _exr_is_whole(tmp)) is not None:
        raise _write_error(path, f"the EXR was cut short ({missing})")
    elif suffix not in (".png", ".jpg", ".jpeg", ".exr") and (missing := _reads_back(tmp)) is not None:
        raise _write_error(path, f"the {suffix.lstrip('.').upper() or 'image'} file was cut short ({missing})")


def _ends_with(file: Path, end: bytes) -> bool:
    try:
        with open(file, "rb") as f:
            f.seek(-len(end), os.SEEK_END)
            return f.read() == end
    except OSError:
        return False


def _exr_is_whole(file: Path) -> str | None:
    """None where the last chunk of each part of an EXR file reads (OpenEXR writes the chunks in order,
    so a file cut short at its end has lost those), else OpenEXR's error. One chunk a part is read."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(file))
    if inp is None:
        return oiio.geterror() or "it does not open"
    try:
        part = 0
        while True:
            spec = inp.spec()
            if spec.tile_width:
                x = spec.x + (spec.width - 1) // spec.tile_width * spec.tile_width
                y = spec.y + (spec.height - 1) // spec.tile_height * spec.tile_height
                x_end, y_end = min(x + spec.tile_width, spec.x + spec.width), min(y + spec.tile_height, spec.y + spec.height)
                last = inp.read_tiles(part, 0, x, x_end, y, y_end, spec.z, spec.z + 1, 0, spec.nchannels, oiio.UNKNOWN)
            else:
                last = inp.read_scanlines(part, 0, spec.y + spec.height - 1, spec.y + spec.height, spec.z, 0, spec.nchannels, oiio.UNKNOWN)
            if last is None:
                return inp.geterror() or "its last chunk does not read"
            part += 1
            if not inp.seek_subimage(part, 0):
                return None
    finally:
        inp.close()


def _check_jpeg_room(path: Path, spec) -> None:
    """Refuse a JPEG that may not fit: libjpeg's writer, as OpenImageIO 3 uses it, ends the whole process
    (exit status 1, "Output file write error --- out of disk space?") when a write fails, with no
    error returned and the temporary file left. So its room is checked first: three bytes a pixel per
    channel and 64 KiB (JPEG's worst case measured here is 1.6: grey noise at quality 100), against the
    disk's free space and the process's file-size limit. (A disk that fills in between still ends the
    process: the one race left.)"""
    if path.suffix.lower() not in (".jpg", ".jpeg"):
        return
    import resource
    import shutil

    need = 3 * spec.width * spec.height * max(spec.nchannels, 1) * max(spec.depth, 1) + (64 << 10)
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    over_limit = limit != resource.RLIM_INFINITY and need > limit
    try:
        free = shutil.disk_usage(path.parent).free
    except OSError:
        return  # (the open that follows names what is wrong with the folder)
    if need > free or over_limit:
        why = f" (the process's file-size limit is {limit} bytes)" if over_limit else ""
        raise _write_error(path, f"a {spec.width}x{spec.height} JPEG may need up to {need} bytes{why}")


def _reads_back(file: Path) -> str | None:
    """None where every subimage of the file reads whole with OpenImageIO, else its error (a TIFF cut
    at its end has lost its directory or its last strips, which the open or the read then misses)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(file))
    if inp is None:
        return (oiio.geterror() or "it does not open").strip().splitlines()[0]
    try:
        part = 0
        while True:
            if inp.read_image(part, 0, 0, inp.spec().nchannels, oiio.UNKNOWN) is None:
                return (inp.geterror() or "its pixels do not read").strip().splitlines()[0]
            part += 1
            if not inp.seek_subimage(part, 0):
                return None
    finally:
        inp.close()


def write_image(path: str | os.PathLike, spec, pixels: np.ndarray) -> None:
    """Write `pixels` with the OpenImageIO ImageSpec `spec`, atomically."""
    import OpenImageIO as oiio

    path = Path(path)
    _check_jpeg_room(path, spec)
    with atomic_path(path, suffix=path.suffix) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise _write_error(path, (out.geterror() if out is not None else "") or oiio.geterror())
        ok = out.write_image(pixels)
        _closed(out, tmp, ok, path)


def write_image_bands(path: str | os.PathLike, spec, bands: Iterable[tuple[int, np.ndarray]]) -> None:
    """Write an image with the OpenImageIO ImageSpec `spec` (scanlines), atomically, from its bands of
    rows: (first row, counted from the top of the data window; (rows, width, channels) pixels), in order."""
    import OpenImageIO as oiio

    path = Path(path)
    _check_jpeg_room(path, spec)
    with atomic_path(path, suffix=path.suffix) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise _write_error(path, (out.geterror() if out is not None else "") or oiio.geterror())
        ok = True
        for y, pixels in bands:
            ok = ok and out.write_scanlines(spec.y + y, spec.y + y + pixels.shape[0], spec.z, pixels)
        _closed(out, tmp, ok, path)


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
        _closed(out, tmp, ok, path)


def image_bytes(write: Callable[[str], None], suffix: str) -> bytes:
    """The bytes `write(path)` puts in a file (suffix chooses the format)."""
    fd, tmp = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)
