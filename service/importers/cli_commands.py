"""The CLI's import logic: ``clfarm import`` and the hook that lets ``submit``/``render`` take a .gltf/.glb/.xml.

`import_to` converts a file and writes the clfarm scene and the files it needs
(copied from beside the original, or extracted from a .glb) next to the output
JSON, printing the warnings. `importable` is ``render``'s hook: a context
manager that, for an importable file, imports it into a temporary folder and
yields the converted scene's path (for a clfarm JSON it yields the path
unchanged), so that it then proceeds exactly as for a JSON scene.

`submit_importable` is ``submit``'s: the file is imported here first (so a
refusal or a bad scene costs no upload, and the warnings show at once), then
the original and every file the import read (buffers, images, meshes,
included XML) are uploaded as assets and the farm is sent an import request
(``{"import": ..., "overrides": ...}``): the farm converts it with the same
code and keeps the warnings on the job.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from pathlib import Path

from rich.console import Console
from rich.markup import escape

from ..scene import Limits, validate_scene
from ..scene_files import read_regular_file
from . import Options, format_of, import_bytes, import_path, parse_defines, parse_resolution, write_imported
from .errors import ImportRefused
from .result import INTEGRATORS
from .sources import FolderSource, confine

console = Console(stderr=True)


def options_of(
    spp: int | None, resolution: str | None, camera: str | None, integrator: str | None, defines: list[str] | None, fps: float = 24.0
) -> Options:
    if integrator is not None and integrator not in INTEGRATORS:
        # (`--integrator bdpt` went on to the scene's validation: "integrator.rr_depth: is not a known field")
        raise ImportRefused(f"--integrator: {integrator!r} is not one of {', '.join(INTEGRATORS)}")
    return Options(
        fps=fps,
        spp=spp,
        resolution=parse_resolution(resolution) if resolution else None,
        camera=camera,
        integrator=integrator,
        defines=parse_defines(defines),
    )


def show_warnings(warnings: list[str]) -> None:
    for w in warnings:
        console.print(f"[yellow]warning:[/] {escape(w)}", highlight=False)  # (a file's text may hold [ ])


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


class RecordingSource(FolderSource):
    """A folder source that remembers every file the import read (to upload them)."""

    def __init__(self, root: Path):
        super().__init__(root)
        self.seen: set[str] = set()

    def read(self, uri: str, where: str) -> bytes:
        data = super().read(uri, where)
        self.seen.add(confine(uri, where))
        return data

    def exists(self, uri: str, where: str) -> bool:
        found = super().exists(uri, where)
        if found:
            self.seen.add(confine(uri, where))
        return found


def submit_importable(
    client, scene: Path, options: Options, limits: Limits, priority: int, client_token: str | None, require_tags: str | None = None
) -> dict:
    """Upload a .gltf/.glb/.xml and the files it references and submit it as an import request."""
    fmt = format_of(scene)
    try:
        data = read_regular_file(Path(scene))
    except OSError as e:
        raise FileNotFoundError(f"cannot read {scene}: {e.strerror}") from None
    source = RecordingSource(Path(scene).parent)
    result = import_bytes(fmt or "", data, Path(scene).name, source, limits, options, key=str(Path(scene).resolve()))
    validate_scene(result.scene, limits)
    show_warnings(result.warnings)
    files = {uri: client.upload_asset(source.read(uri, uri)) for uri in sorted(source.seen)}
    overrides: dict = {}
    if options.spp is not None:
        overrides["spp"] = options.spp
    if options.resolution is not None:
        overrides["resolution"] = list(options.resolution)
    if options.camera is not None:
        overrides["camera"] = options.camera
    if options.integrator is not None:
        overrides["integrator"] = options.integrator
    if options.defines:
        overrides["defines"] = options.defines
    if options.fps != 24.0:
        overrides["fps"] = options.fps
    request = {"import": {"format": fmt, "asset": client.upload_asset(data), "files": files, "name": Path(scene).name}}
    if overrides:
        request["overrides"] = overrides
    return client.submit(request, priority=priority, client_token=client_token, require_tags=require_tags)
