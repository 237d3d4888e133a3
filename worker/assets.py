"""Where a worker finds the files a scene names.

A scene given on the command line names meshes by path (``file``, relative to
the scene file's folder); a scene submitted to the farm names them by sha256
(``asset``), and a worker fetches those from the API (and caches them on
disk). `AssetSource` is what the renderer asks, whichever it is.

With ``confine`` (what ``clfarm render --in-process`` uses unless
``--allow-outside-files``), a named file must resolve (``..``, absolute paths,
symlinks) inside ``base_dir``: the CLI checks every field before rendering, and
this refuses a file swapped for a symlink in between.

`AssetSource.prefetch_meshes` starts loading a scene's mesh files on a thread
of their own (``clfarm render --in-process``: while the worker's modules import
and the device opens, before compile_scene asks for them); `AssetSource.mesh`
hands compile_scene each one, loaded there or here, with the same values and
the same errors.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING

from service.startup_timeline import mark

if TYPE_CHECKING:
    from service.scene.meshfile import MeshData

MeshKey = tuple[str | None, str | None, str]  # a mesh shape's (file, asset, format)


class AssetError(RuntimeError):
    pass


class AssetSource:
    """Resolves the files a scene names (meshes, textures, volume grids) by path, relative to
    ``base_dir``, and assets by sha256 (``fetch``)."""

    def __init__(
        self,
        base_dir: str | Path | None = None,
        fetch: Callable[[str], bytes] | None = None,
        confine: bool = False,
        fetch_file: Callable[[str], Path | None] | None = None,
    ):
        """``fetch_file(sha256)``: the path of the asset in a verified local cache (None: not there, use
        ``fetch``), for `source_view`."""
        self.base_dir = Path(base_dir) if base_dir is not None else None
        self._fetch = fetch
        self._fetch_file = fetch_file
        self.confine = confine
        self._meshes: dict[MeshKey, Future[MeshData]] = {}  # prefetch_meshes' loads, each taken once by `mesh`

    def file_bytes(self, name: str) -> bytes:
        path = self._resolve(name)
        try:
            return path.read_bytes()
        except OSError as e:
            raise AssetError(f"cannot read {path}: {e.strerror}") from None

    def _resolve(self, name: str) -> Path:
        """The path a scene's ``file`` names (relative to base_dir; inside it, with ``confine``)."""
        path = Path(name)
        if not path.is_absolute():
            if self.base_dir is None:
                raise AssetError(f"relative path {name!r} but no scene folder to resolve it against")
            path = self.base_dir / path
        if self.confine:
            folder = (self.base_dir or Path("/nonexistent")).resolve()
            if not path.resolve().is_relative_to(folder):
                raise AssetError(f"{name} is outside the scene's folder {folder}")
        return path

    def asset_bytes(self, sha256: str) -> bytes:
        if self._fetch is None:
            raise AssetError(f"scene references asset {sha256} but no farm is connected to fetch it")
        data = self._fetch(sha256)
        if hashlib.sha256(data).hexdigest() != sha256:
            raise AssetError(f"asset {sha256}: fetched bytes do not match their hash")
        return data

    def source_bytes(self, file: str | None, asset: str | None) -> bytes:
        """The bytes of a scene item's source: its ``file`` when it names one, else its ``asset``
        (the scene contract requires exactly one of the two)."""
        if file:
            return self.file_bytes(file)
        if asset is None:
            raise AssetError("names neither a file nor an asset")
        return self.asset_bytes(asset)

    def source_path(self, file: str | None, asset: str | None) -> Path | None:
        """The file holding a scene's ``file`` or ``asset`` where there is one on this machine (the scene's
        file, the asset in a verified local cache), else None (the caller fetches its bytes): a reader
        that opens files (OpenImageIO) then needs no copy of them in memory."""
        if file:
            path = self._resolve(file)
            return path if path.is_file() else None  # (file_bytes then says why it cannot be read)
        return self._fetch_file(asset) if asset and self._fetch_file else None

    def source_view(self, file: str | None, asset: str | None) -> bytes | memoryview:
        """`source_bytes`, as a read-only mapping of the file where there is one (the scene's file, or the
        asset in a verified local cache: ``fetch_file``): no copy in memory, its pages read as they are
        touched, and let go by a reader that is done with them (service/scene/volumefile.py)."""
        from .zero_copy import map_file

        path = self._resolve(file) if file else self._fetch_file(asset) if asset and self._fetch_file else None
        if path is None:
            return self.source_bytes(file, asset)
        try:
            return map_file(path)
        except OSError as e:
            raise AssetError(f"cannot read {file or f'asset {asset}'}: {e.strerror}") from None

    def mesh(self, file: str | None, asset: str | None, fmt: str) -> MeshData:
        """A mesh shape's file loaded (service/scene/meshfile.py ``load_mesh``): the one
        `prefetch_meshes` loaded, waited for (its error raised here, as loading it here would
        raise it), else loaded now. A prefetched mesh is handed out once: a second shape naming
        the same file loads it again, and nothing keeps it once compile_scene lets it go."""
        from service.scene.meshfile import load_mesh

        pending = self._meshes.pop((file, asset, fmt), None)
        if pending is not None:
            return pending.result()
        return self._load_mesh(load_mesh, file, asset, fmt)

    def _load_mesh(self, load_mesh, file: str | None, asset: str | None, fmt: str) -> MeshData:
        """``load_mesh`` of the source, its error naming the file (or asset) it is about: the bytes
        reach the loader without their name."""
        from service.scene.meshfile import MeshFileError

        try:
            return load_mesh(self.source_bytes(file, asset), fmt)
        except MeshFileError as e:
            raise MeshFileError(f"{file or f'asset {asset}'}: {e}") from None

    def prefetch_meshes(self, keys: Iterable[MeshKey]) -> None:
        """Start loading these (file, asset, format) meshes, one after another, on a daemon
        thread (reading and numpy's parsing let the GIL go, the OBJ scanner too): `mesh` then
        takes each. For a process that renders one scene at once (``render --in-process``)."""
        todo = [k for k in dict.fromkeys(keys) if k not in self._meshes]
        if not todo:
            return
        # imported here, by the caller: a thread importing while the main thread imports the worker's
        # modules can be handed a partially initialised module (worker/device_preload.py's docstring)
        from service.scene.meshfile import load_mesh

        futures: dict[MeshKey, Future[MeshData]] = {k: Future() for k in todo}
        self._meshes.update(futures)

        def load_all() -> None:
            for (file, asset, fmt), future in futures.items():
                if not future.set_running_or_notify_cancel():
                    continue
                try:
                    future.set_result(self._load_mesh(load_mesh, file, asset, fmt))
                    mark(f"mesh {file or asset} loaded")
                except BaseException as e:  # handed to `mesh`'s caller, raised there
                    future.set_exception(e)

        threading.Thread(target=load_all, daemon=True, name="clfarm-mesh-prefetch").start()

    def prefetched_warnings(self, keys: Iterable[MeshKey]) -> dict[MeshKey, tuple[str, ...]]:
        """The reader's warnings (``MeshData.warnings``: an OBJ's ignored lines, concave polygons) of
        each of these meshes that `prefetch_meshes` is loading, waited for and left for `mesh` to take:
        what ``render --in-process`` prints before it renders. A load that failed is left out (`mesh`
        raises its error, naming the file)."""
        found: dict[MeshKey, tuple[str, ...]] = {}
        for key in dict.fromkeys(keys):
            pending = self._meshes.get(key)
            if pending is None or pending.cancelled() or pending.exception() is not None:
                continue
            found[key] = pending.result().warnings
        return found

    def keep_prefetched(self, keys: Iterable[MeshKey]) -> None:
        """Let go of the prefetched meshes whose keys are not in ``keys`` (a load not started yet
        is not started): what `mesh_files_of_document` guessed and the validated scene does not name."""
        wanted = set(keys)
        for key in [k for k in self._meshes if k not in wanted]:
            self._meshes.pop(key).cancel()


def mesh_files_of_document(data) -> list[MeshKey]:
    """`mesh_files` of a scene document not validated yet (``json.loads``' dicts and lists): what
    ``render --in-process`` starts loading while the scene validates. A guess, made the way the
    Mesh model makes them: `AssetSource.keep_prefetched` then keeps only what `mesh_files` of the
    validated scene names (anything odd here is left out, not raised)."""
    from service.scene.types import external_format

    keys: list[MeshKey] = []
    shapes = data.get("shapes") if isinstance(data, dict) else None
    for shape in shapes if isinstance(shapes, list) else ():
        if not isinstance(shape, dict) or shape.get("type") != "mesh" or shape.get("vertices") is not None:
            continue
        file, asset, fmt = shape.get("file"), shape.get("asset"), shape.get("format")
        if not all(v is None or isinstance(v, str) for v in (file, asset, fmt)) or (file is None) == (asset is None):
            continue
        try:
            fmt = external_format(file, asset, fmt, ("obj", "ply"))
        except ValueError:
            continue
        if fmt in ("obj", "ply"):
            keys.append((file, asset, fmt))
    return keys


def mesh_files(scene) -> list[MeshKey]:
    """The (file, asset, format) of each mesh file compile_scene loads as it is (a Mesh with a
    file, not tessellated): what ``render --in-process`` prefetches (`AssetSource.prefetch_meshes`)."""
    from service.scene.shapes import Mesh

    from .tessellation import needs_tessellation

    return [
        (shape.file, shape.asset, shape.format)
        for shape in scene.shapes
        if isinstance(shape, Mesh) and shape.vertices is None and shape.format is not None and not needs_tessellation(shape)
    ]
