"""Importers: users' glTF 2.0 and Mitsuba 3 XML scenes → clfarm scenes (the control plane; no OpenCL).

`import_bytes` is the one entry point the CLI and the API share: the format
(``gltf`` for .gltf/.glb, ``mitsuba`` for .xml, ``obj`` for .obj with its .mtl), the file's bytes, the
`sources` source its references are read through (the scene's folder, or
the job's uploaded files), the farm's `Limits` and the user's `Options`. It
returns an `ImportResult` (the clfarm scene dict, the files it needs, the
warnings) or raises `ImportRefused` (a `SceneError`) naming the element.

`write_imported` puts a result in a folder (the scene JSON and its files);
`import_path` imports a file on this machine. Feature tables: docs/import.md.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..scene import DEFAULT_LIMITS, Limits
from ..scene_files import read_regular_file
from .errors import ImportRefused
from .gltf import import_gltf
from .mitsuba import import_mitsuba
from .obj import import_obj
from .result import FileEntry, ImportResult, Options, parse_defines, parse_resolution
from .sources import FolderSource, Source, UploadedSource

FORMATS = {".gltf": "gltf", ".glb": "gltf", ".xml": "mitsuba", ".obj": "obj"}

__all__ = [
    "FORMATS",
    "MAX_WARNINGS",
    "FileEntry",
    "FolderSource",
    "ImportRefused",
    "ImportResult",
    "Options",
    "UploadedSource",
    "format_of",
    "import_bytes",
    "import_path",
    "parse_defines",
    "parse_resolution",
    "write_imported",
]


def format_of(path: str | Path) -> str | None:
    """``gltf``, ``mitsuba`` or ``obj`` for an importable file name, else None (a clfarm scene JSON)."""
    return FORMATS.get(Path(path).suffix.lower())


MAX_WARNINGS = 100
"""Warnings an import reports, at most: the rest are counted in the last one. A job keeps its import's warnings in
its record, which every read of the job, every page of the job list and every event stream's snapshot sends: an OBJ
of 10^5 usemtl names without their MTL (2 MB) had 10^5 warnings, an 8 MB record."""


def capped_warnings(warnings: list[str], most: int = MAX_WARNINGS) -> list[str]:
    """``warnings``, or its first ``most - 1`` and one that counts the others."""
    if len(warnings) <= most:
        return warnings
    return warnings[: most - 1] + [f"... and {len(warnings) - most + 1} more warnings ({len(warnings)} in all; the first {most - 1} shown)"]


def import_bytes(
    fmt: str,
    data: bytes,
    label: str,
    source: Source,
    limits: Limits = DEFAULT_LIMITS,
    options: Options | None = None,
    key: str | None = None,
) -> ImportResult:
    options = options or Options()
    if fmt not in ("gltf", "mitsuba", "obj"):
        raise ImportRefused(f"import.format: '{fmt}' is not gltf, mitsuba or obj")
    try:
        if fmt == "gltf":
            result = import_gltf(data, label, source, limits, options)
        elif fmt == "obj":
            result = import_obj(data, label, source, limits, options)
        else:
            result = import_mitsuba(data, label, source, limits, options, key)
        result.warnings = capped_warnings(result.warnings)
        return result
    except ImportRefused:
        raise
    except (TypeError, ValueError, KeyError, IndexError, AttributeError, OverflowError, np.linalg.LinAlgError) as e:
        # The checks name the element wherever a value is read; a value of a type no check expected
        # (a string where glTF has a number) still gets a refusal, not a crash.
        raise ImportRefused(f"{label}: a malformed value ({type(e).__name__}: {e})") from None


def import_path(path: Path, limits: Limits = DEFAULT_LIMITS, options: Options | None = None) -> tuple[ImportResult, FolderSource]:
    """Import a file on this machine; its references are confined to its folder."""
    path = Path(path)
    fmt = format_of(path)
    if fmt is None:
        raise ImportRefused(f"{path}: not a .gltf, .glb, .xml or .obj file")
    try:
        data = read_regular_file(path)
    except OSError as e:
        raise FileNotFoundError(f"cannot read {path}: {e.strerror}") from None
    source = FolderSource(path.parent)
    return import_bytes(fmt, data, path.name, source, limits, options, key=str(path.resolve())), source


def write_imported(result: ImportResult, source: Source, scene_path: Path) -> list[Path]:
    """Write the scene JSON at ``scene_path`` and every file it needs beside it; returns the files written."""
    scene_path = Path(scene_path)
    folder = scene_path.parent
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, entry in result.files.items():
        target = folder / name
        data = entry.data if entry.data is not None else source.read(entry.source_uri or name, name)
        if isinstance(source, FolderSource) and entry.source_uri is not None:
            if source.path(entry.source_uri, name) == target.resolve():
                continue  # written beside the original: the file is already there
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        written.append(target)
    scene_path.write_text(json.dumps(result.scene, indent=1) + "\n")
    return [scene_path, *written]
