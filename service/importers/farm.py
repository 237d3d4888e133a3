"""A REST import: ``{"import": {...}, "overrides": {...}}`` → a farm scene naming assets by sha256.

The body of ``POST /v1/jobs`` may be, instead of a scene::

    {"import": {"format": "gltf" | "mitsuba", "asset": SHA, "files": {"relative/uri": SHA, ...}, "name": "scene.glb"},
     "overrides": {"spp": 64, "resolution": "640x480", "camera": "Main", "integrator": "path", "defines": {"n": "1"}}}

``asset`` is the uploaded .gltf/.glb/.xml; ``files`` the uploaded files it
references, by the URI it uses (nothing else can be read); ``name``
(optional) the original's file name, for messages and the scene's name. `convert_import`
runs the same importer as the CLI (`import_bytes` over an `UploadedSource`),
then names every file of the result by asset: a referenced one by its
uploaded sha256, one the importer made (an image a .glb embeds) by storing it
as a new asset (``store(bytes) -> sha256``). It returns the scene document,
the warnings, and the sha256s it stored (which the submitter may use though
they did not upload them).
"""

from __future__ import annotations

import hashlib
import posixpath
from collections.abc import Callable
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from ..scene import Limits
from . import import_bytes
from .errors import ImportRefused
from .result import Options
from .sources import UploadedSource

MAX_FILES = 10_000


# -- the request's documentation (OpenAPI); `convert_import` checks the body itself, naming each field ------------
class ImportSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    format: Literal["gltf", "mitsuba", "obj"] = Field(
        description="gltf: a .gltf or .glb; mitsuba: a Mitsuba 3 .xml; obj: a Wavefront .obj (its .mtl files and textures in files)"
    )
    asset: str = Field(pattern="^[0-9a-f]{64}$", description="sha256 of the uploaded scene file")
    files: dict[str, str] = Field(default_factory=dict, description="every file it references: its relative URI -> the upload's sha256")
    name: str | None = Field(default=None, max_length=200, description="the original file's name (messages, the scene's name)")


class ImportOverrides(BaseModel):
    model_config = ConfigDict(extra="forbid")
    spp: int | None = Field(default=None, ge=1, description="samples per pixel")
    resolution: str | list[int] | None = Field(default=None, description="the film's size: 'WxH' or [W, H]")
    camera: str | None = Field(default=None, description="the camera (glTF: its or its node's name; Mitsuba: the sensor's id)")
    integrator: Literal["path", "photon"] | None = Field(default=None, description="instead of the file's integrator")
    defines: dict[str, str] = Field(default_factory=dict, description="Mitsuba parameters ($name), as -D name=value")
    fps: float | None = Field(
        default=None,
        gt=0.0,
        le=1000.0,
        description="a glTF animation's frames per second, as --fps (default 24: second t is frame 1 + t·fps)",
    )


class ImportRequest(BaseModel):
    """POST /v1/jobs with a glTF or Mitsuba scene instead of a clfarm scene."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)
    import_: ImportSpec = Field(alias="import", description="the uploaded scene file and the files it references")
    overrides: ImportOverrides | None = Field(default=None, description="the CLI's --spp, --resolution, --camera, --integrator, -D, --fps")


_SHA = set("0123456789abcdef")
FORMATS = ("gltf", "mitsuba", "obj")


def is_import(doc) -> bool:
    return isinstance(doc, dict) and "import" in doc


def _sha(value, where: str) -> str:
    if not isinstance(value, str) or len(value) != 64 or not set(value) <= _SHA:
        raise ImportRefused(f"{where}: must be an asset's sha256 (64 lowercase hex digits)")
    return value


def convert_import(
    doc: dict,
    limits: Limits,
    read_asset: Callable[[str], bytes],
    usable: Callable[[str], bool],
    store: Callable[[bytes], str],
) -> tuple[dict, list[str], set[str]]:
    """(farm scene document, warnings, sha256s of assets made here) of an import request."""
    extra = sorted(set(doc) - {"import", "overrides"})
    if extra:
        raise ImportRefused(f"{extra[0]}: unknown key of an import request (import, overrides)")
    req = doc["import"]
    if not isinstance(req, dict):
        raise ImportRefused("import: must be an object with format, asset and files")
    unknown = sorted(set(req) - {"format", "asset", "files", "name"})
    if unknown:
        raise ImportRefused(f"import.{unknown[0]}: unknown key (format, asset, files, name)")
    fmt = req.get("format")
    if fmt not in FORMATS:
        raise ImportRefused(f"import.format: must be one of {', '.join(FORMATS)}")
    asset = _sha(req.get("asset"), "import.asset")
    files = req.get("files", {})
    if not isinstance(files, dict):
        raise ImportRefused("import.files: must be an object of relative URI -> sha256")
    if len(files) > MAX_FILES:
        raise ImportRefused(f"import.files: {len(files)} files exceed the limit of {MAX_FILES}")
    for uri, sha in [("import.asset", asset)] + [(f"import.files['{u}']", _sha(s, f"import.files['{u}']")) for u, s in files.items()]:
        if not usable(sha):
            raise ImportRefused(f"{uri}: unknown asset {sha} (upload it with POST /v1/assets)")
    source = UploadedSource(files, read_asset)
    label = req.get("name", {"gltf": "scene.glb", "obj": "scene.obj"}.get(fmt, "scene.xml"))
    if not isinstance(label, str) or not 0 < len(label) <= 200 or "/" in label or "\\" in label:
        raise ImportRefused("import.name: must be a file name (1-200 characters, no slashes)")
    result = import_bytes(fmt, read_asset(asset), label, source, limits, Options.from_overrides(doc.get("overrides")))
    by_name: dict[str, str] = {}
    made: set[str] = set()
    for name, entry in result.files.items():
        if entry.data is not None:
            sha = hashlib.sha256(entry.data).hexdigest()
            if store(entry.data) != sha:
                raise RuntimeError("the stored asset's sha256 differs")
            made.add(sha)
        else:
            sha = source.sha(entry.source_uri or name, name)
        by_name[name] = sha
    return _name_assets(result.scene, by_name), result.warnings, made


def _name_assets(node, by_name: dict[str, str]):
    """Every ``"file": name`` of the scene becomes ``"asset": sha256`` with its ``format``."""
    if isinstance(node, list):
        return [_name_assets(v, by_name) for v in node]
    if not isinstance(node, dict):
        return node
    out = {k: _name_assets(v, by_name) for k, v in node.items()}
    name = out.get("file")
    if isinstance(name, str) and name in by_name:
        out.pop("file")
        out["asset"] = by_name[name]
        out.setdefault("format", posixpath.splitext(name)[1].lower().lstrip("."))
    return out
