"""The CLI's import logic: ``clfarm import`` and the hook that lets ``submit``/``render`` take a .gltf/.glb/.xml.

`import_to` converts a file and writes the clfarm scene and the files it needs
(copied from beside the original, or extracted from a .glb) next to the output
JSON, printing the warnings. `importable` is the hook: a context manager that,
for an importable file, imports it into a temporary folder and yields the
converted scene's path (for a clfarm JSON it yields the path unchanged), so that
``submit`` and ``render`` then proceed exactly as for a JSON scene.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from pathlib import Path

from rich.console import Console

from ..scene import Limits, validate_scene
from . import Options, format_of, import_path, parse_defines, parse_resolution, write_imported

console = Console(stderr=True)


def options_of(spp: int | None, resolution: str | None, camera: str | None, integrator: str | None, defines: list[str] | None) -> Options:
    return Options(
        spp=spp,
        resolution=parse_resolution(resolution) if resolution else None,
        camera=camera,
        integrator=integrator,
        defines=parse_defines(defines),
    )


def show_warnings(warnings: list[str]) -> None:
    for w in warnings:
        console.print(f"[yellow]warning:[/] {w}", highlight=False)


def import_to(file: Path, output: Path, options: Options, limits: Limits) -> list[Path]:
    """Convert ``file``, validate the result, write it at ``output`` with its files; returns what was written."""
    result, source = import_path(file, limits, options)
    validate_scene(result.scene, limits)  # SceneError naming the field, before anything is written
    show_warnings(result.warnings)
    return write_imported(result, source, output)


@contextlib.contextmanager
def importable(scene: Path, options: Options, limits: Limits) -> Iterator[Path]:
    """The path of a clfarm scene JSON for ``scene``: itself, or its import in a temporary folder."""
    if format_of(scene) is None:
        yield scene
        return
    with tempfile.TemporaryDirectory(prefix="clfarm-import-") as tmp:
        out = Path(tmp) / (Path(scene).stem + ".json")
        import_to(Path(scene), out, options, limits)
        yield out
