"""A scene file and the files it names, read from disk: no HTTP, no farm.

`load_scene_file` reads the JSON, `apply_overrides` sets ``--spp``, and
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
    try:
        return json.loads(read_regular_file(path).decode())
    except OSError as e:
        raise FileNotFoundError(f"cannot read {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        from .scene import SceneError

        raise SceneError([f"scene is not valid JSON: {e.msg} at line {e.lineno} column {e.colno}"]) from None
    except UnicodeDecodeError as e:  # (a traceback, exit 1, before)
        from .scene import SceneError

        raise SceneError([f"scene is not UTF-8 text (byte {e.start}: {e.reason})"]) from None
    except ValueError as e:  # an integer of more than 4300 digits (Python's int_max_str_digits): a traceback before
        from .scene import SceneError

        raise SceneError([f"scene is not valid JSON: {e}"]) from None


def apply_overrides(data: dict, spp: int | None = None) -> dict:
    data = copy.deepcopy(data)
    if spp is not None:
        integrator = data.setdefault("integrator", {})
        if isinstance(integrator, dict):
            integrator["spp"] = spp
    return data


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
