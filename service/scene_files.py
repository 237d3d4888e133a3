"""A scene file and the files it names, read from disk: no HTTP, no farm.

`load_scene_file` reads the JSON, `apply_overrides` sets ``--spp`` and ``--resolution``, and
`check_named_files` refuses (naming each field) every mesh, texture or volume
file that resolves outside the scene file's folder (``..``, an absolute path,
a symlink) or cannot be read, unless the caller allows the outside ones. The
CLI's ``render --in-process`` needs only this module; the farm client
(service/client.py) uploads what it names.
"""

from __future__ import annotations

import copy
import errno
import json
import os
import stat
from pathlib import Path
from typing import Any


def read_regular_file(path: Path) -> bytes:
    """The bytes of the regular file at ``path``; any other (a device such as ``/dev/zero``, a FIFO, a socket,
    a link to one) is an OSError "not a regular file" without a byte read: ``/dev/zero`` as a scene was read
    without end (10 GiB in 8 s), a FIFO waited on for ever. A folder is the OSError of its open or read."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # (a FIFO opens at once, without a writer)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
            raise OSError(errno.EINVAL, "not a regular file (a device, a FIFO or a socket)")
        with os.fdopen(fd, "rb", closefd=False) as f:
            return f.read()
    finally:
        os.close(fd)


def load_scene_file(path: Path) -> dict:
    """The JSON of a scene file; a SceneError naming the file where it is not JSON (``scene is not valid JSON`` did not
    say which, where a script rendered several)."""
    try:
        return json.loads(read_regular_file(path).decode())
    except OSError as e:
        raise FileNotFoundError(f"cannot read {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        from .scene import SceneError

        raise SceneError([f"{path} is not valid JSON: {e.msg} at line {e.lineno} column {e.colno}"]) from None
    except UnicodeDecodeError as e:  # (a traceback, exit 1, before)
        from .scene import SceneError

        raise SceneError([f"{path} is not UTF-8 text (byte {e.start}: {e.reason})"]) from None
    except ValueError as e:  # an integer of more than 4300 digits (Python's int_max_str_digits): a traceback before
        from .scene import SceneError

        raise SceneError([f"{path} is not valid JSON: {e}"]) from None


def apply_overrides(data: dict, spp: int | None = None, resolution: str | None = None) -> dict:
    """The scene with the CLI's ``--spp`` and ``--resolution WxH`` (a film ``crop`` scaled with it, so that
    a quick look at a lower resolution is of the same region); the result is validated as any scene."""
    data = copy.deepcopy(data)
    if spp is not None:
        integrator = data.setdefault("integrator", {})
        if isinstance(integrator, dict):
            integrator["spp"] = spp
    film = data.get("film")
    if resolution is not None and isinstance(film, dict):
        width, height = parse_resolution(resolution)
        crop, w0, h0 = film.get("crop"), film.get("width"), film.get("height")
        film["width"], film["height"] = width, height
        box: list[Any] = [crop.get(k) for k in ("x0", "y0", "x1", "y1")] if isinstance(crop, dict) else []
        if isinstance(crop, dict) and _ints(box, 0) and isinstance(w0, int) and isinstance(h0, int) and _ints([w0, h0], 1):
            # outward to whole pixels, at least one (a crop the scene has wrong is left as it is, for validation to name)
            b = [int(v) for v in box]
            x0, y0 = min(b[0] * width // w0, width - 1), min(b[1] * height // h0, height - 1)
            x1, y1 = min(-(-b[2] * width // w0), width), min(-(-b[3] * height // h0), height)
            crop.update(x0=x0, y0=y0, x1=max(x1, x0 + 1), y1=max(y1, y0 + 1))
    return data


def _ints(values: list, least: int) -> bool:
    return len(values) > 0 and all(isinstance(v, int) and not isinstance(v, bool) and v >= least for v in values)


def parse_resolution(text: str, where: str = "--resolution") -> tuple[int, int]:
    """``WxH`` as (width, height), or a SceneError naming ``where``."""
    import re

    # ASCII digits only: int() also takes '６４', '6_4' and '+64'
    match = re.fullmatch(r"([0-9]{1,9})[xX]([0-9]{1,9})", text.strip())
    if match is None or int(match[1]) < 1 or int(match[2]) < 1:
        from .scene import SceneError

        raise SceneError([f"{where}: '{text}' is not WxH (e.g. 640x480)"]) from None
    return int(match[1]), int(match[2])


def outside_folder_message(where: str, name: str, folder: Path, resolved: Path) -> str:
    shown = f"{name} (which resolves to {resolved})" if str(resolved) != name else name
    return f"{where}: {shown} is outside the scene's folder {folder}; pass --allow-outside-files to use it anyway"


def resolve_named_file(base_dir: Path, name: str, where: str, allow_outside: bool = False) -> Path:
    """The real path of a file a scene names (relative to the scene file's folder), or a SceneError
    naming the field when it resolves (``..``, an absolute path, symlinks) outside that folder."""
    from .scene import SceneError

    folder = Path(base_dir).resolve()
    try:
        path = (folder / name).resolve()  # an absolute name replaces the folder
    except (OSError, RuntimeError) as e:  # a symlink loop is Python 3.11's RuntimeError (a traceback before)
        raise SceneError([f"{where}: cannot read {name}: {getattr(e, 'strerror', None) or e}"]) from None
    if not allow_outside and not path.is_relative_to(folder):
        raise SceneError([outside_folder_message(where, name, folder, path)])
    return path


def read_named_file(base_dir: Path, name: str, where: str, allow_outside: bool = False) -> bytes:
    """The bytes of a file a scene names (relative to the scene file), or a SceneError naming the field."""
    path = resolve_named_file(base_dir, name, where, allow_outside)
    try:
        return read_regular_file(path)
    except OSError as e:
        from .scene import SceneError

        raise SceneError([f"{where}: cannot read {name}: {e.strerror}"]) from None


def named_files(scene) -> list[tuple[str, str]]:
    """(field, path) of every file the scene names: meshes, texture images, the volume grid."""
    out = [(f"shapes[{i}].file", name) for i, name in scene.file_refs()]
    out += [(f"{where}.file", name) for where, _, name in scene.texture_file_refs()]
    if scene.volume_file_ref() is not None:
        out.append(("volume.file", scene.volume_file_ref()))
    return out


def check_named_files(scene, base_dir: Path, allow_outside: bool = False) -> None:
    """A SceneError naming each field whose file is outside the scene's folder or cannot be read (before anything renders)."""
    import os

    from .scene import SceneError

    bad = []
    for where, name in named_files(scene):
        try:
            path = resolve_named_file(base_dir, name, where, allow_outside)
        except SceneError as e:
            bad += e.messages
            continue
        try:
            if not path.is_file() or not os.access(path, os.R_OK):
                bad.append(f"{where}: cannot read {name}: {'not a readable file' if path.exists() else 'no such file'}")
        except OSError as e:  # a name the file system refuses (a component past 255 bytes: ENAMETOOLONG)
            bad.append(f"{where}: cannot read {name}: {e.strerror}")
    if bad:
        raise SceneError(bad)
