"""The files a render writes (``clfarm render -o OUT.exr --preview P.png``), checked before it starts.

A render can take minutes; an output it cannot write (a folder that is a file, a read-only
or pseudo file system) would otherwise be found only at its end, as a traceback, with the
image lost. `check_writable` tries each path's folder as the writers will use it (a
temporary file next to the target, then renamed: service/imaging/exr.py, preview.py) and
says which option cannot be written and why.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class OutputPathError(OSError):
    """An output path that cannot be written: its message names the option and the reason."""


# What OpenImageIO is known to write from a file name's suffix without asking it (its import costs ~50 ms of
# a render's start-up): the frame's float channels (RGBA, depth, normal, albedo...) and the 8-bit preview.
_FRAME_SUFFIXES = (".exr",)
_PREVIEW_SUFFIXES = (".png", ".jpg", ".jpeg", ".exr", ".tif", ".tiff")


# What the farm sends (GET .../image.exr, .../preview.png): files written as they come, never converted.
FETCHED_SUFFIXES = {"frame": ".exr", "preview": ".png"}


def give_to_user(path: Path) -> None:
    """Give a file the CLI wrote for its user (``render --in-process -o``/``--preview``, ``denoise -o``) the
    mode a file they made would have: 0666 less the umask. The writers are the farm's own
    (service/atomicfile.py: 0600, the storage's files being only the farm's to read), so these were
    0600 while ``fetch`` and ``import`` wrote 0644: a compositor on the shared disk could not read
    the frame."""
    os.chmod(path, 0o666 & ~_umask())


def _umask() -> int:
    try:  # read, not set and put back: os.umask would change it under the render's other threads
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_writable(option: str, path: Path, image: str | None = None, fetched: bool = False) -> None:
    """Raise `OutputPathError` naming ``option`` (e.g. ``-o``) unless a file can be written in
    ``path``'s folder (created if missing, as the writers do) and ``path`` is not a folder.
    ``image``: ``"frame"`` (the multi-channel float EXR) or ``"preview"`` (an 8-bit RGB image): the
    file name must also name a format OpenImageIO writes that way (a render wrote ``-o out.png`` or
    ``-o out`` only to fail at its end, the image lost). ``fetched``: the image is the farm's file,
    downloaded as it is (`check_fetched_format`)."""
    folder = path.parent if str(path.parent) else Path(".")
    try:
        if path.is_dir():
            raise IsADirectoryError(21, "is a folder", str(path))
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(20, f"{folder} is not a folder", str(folder))
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputPathError(f"{option} {path}: cannot be written ({e.strerror or e})") from None
    if image is not None:
        check_image_format(option, path, image)
        if fetched:
            check_fetched_format(option, path, image)


def check_fetched_format(option: str, path: Path, image: str) -> None:
    """`OutputPathError` unless ``path`` ends in the suffix of the file the farm sends for ``image``
    (``frame``: .exr, ``preview``: .png): the download is written as it comes, so ``fetch -o x.png``
    wrote EXR bytes into a .png. Checked before anything is downloaded."""
    want = FETCHED_SUFFIXES[image]
    if path.suffix.lower() != want:
        what = "the frame as OpenEXR" if image == "frame" else "the preview as PNG"
        raise OutputPathError(f"{option} {path}: the farm sends {what}, written as it comes: name the file *{want}")


def check_image_format(option: str, path: Path, image: str) -> None:
    """`OutputPathError` unless ``path``'s suffix names a format that holds a ``frame`` (any number of
    float channels) or a ``preview`` (8-bit RGB); OpenImageIO is asked only for a suffix not known here."""
    suffix = path.suffix.lower()
    if suffix in (_FRAME_SUFFIXES if image == "frame" else _PREVIEW_SUFFIXES):
        return
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path)) if suffix else None
    if out is None:
        oiio.geterror()  # (read, or OpenImageIO prints it at exit)
        example = ".exr" if image == "frame" else ".png"
        raise OutputPathError(f"{option} {path}: no image format is known by that file name (e.g. {example})")
    if image == "frame" and not out.supports("nchannels"):
        raise OutputPathError(f"{option} {path}: {out.format_name()} cannot hold the frame's float channels (use .exr)")
