"""What an import makes: a clfarm scene, the files it needs, and the warnings.

`ImportResult.scene` is a clfarm scene document (a dict, validated by the caller
like any scene). It names every external file by ``file`` relative to the
folder the scene will be written to; `ImportResult.files` says where each
comes from: a file the original references (``source_uri``, read through the
import's `sources` source) or bytes the importer made (``data``: an image a
``.glb`` embeds). The CLI copies them next to the written scene; the API
stores them as assets and names them by sha256 (`service.importers.farm`).

`Options` are the user's overrides (``--spp``, ``--resolution``, ``--camera``,
``--integrator``, ``-D``); `apply_options` applies those that act on the
finished scene. ``warnings`` name every feature that was approximated or
dropped, each with the element it came from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..scene import SceneError
from .errors import ImportRefused

INTEGRATORS = ("path", "photon")
DEFAULT_FILM = (640, 480)
DEFAULT_FOV = 45.0


@dataclass
class Options:
    spp: int | None = None
    resolution: tuple[int, int] | None = None
    camera: str | None = None
    integrator: str | None = None
    defines: dict[str, str] = field(default_factory=dict)
    fps: float = 24.0  # a glTF animation's frames per second (seconds → frames)

    @classmethod
    def from_overrides(cls, overrides: dict | None, where: str = "overrides") -> Options:
        """Options from the REST body's ``overrides`` object (the CLI's flags by the same names)."""
        o = {} if overrides is None else overrides  # (not `or {}`: [], "" and 0 were taken as no overrides)
        if not isinstance(o, dict):
            raise ImportRefused(f"{where}: must be an object")
        known = {"spp", "resolution", "camera", "integrator", "defines", "fps"}
        for k in o:
            if k not in known:
                raise ImportRefused(f"{where}.{k}: unknown override (known: {', '.join(sorted(known))})")
        spp = o.get("spp")
        if spp is not None and (not isinstance(spp, int) or isinstance(spp, bool) or spp < 1):
            raise ImportRefused(f"{where}.spp: must be an integer >= 1")
        res = o.get("resolution")
        if res is not None:
            res = parse_resolution(res, f"{where}.resolution") if isinstance(res, str) else res
            ints = isinstance(res, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in res)
            if not (ints and len(res) == 2 and all(v >= 1 for v in res)):  # (not bools: [true, true] was 1x1)
                raise ImportRefused(f"{where}.resolution: must be 'WxH' or [W, H] of integers >= 1")
            res = (int(res[0]), int(res[1]))
        cam = o.get("camera")
        if cam is not None and not isinstance(cam, str):
            raise ImportRefused(f"{where}.camera: must be a string (a camera's name)")
        integ = o.get("integrator")
        if integ is not None and integ not in INTEGRATORS:
            raise ImportRefused(f"{where}.integrator: must be one of {', '.join(INTEGRATORS)}")
        defines = {} if o.get("defines") is None else o["defines"]
        if not isinstance(defines, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in defines.items()):
            raise ImportRefused(f"{where}.defines: must be an object of strings (Mitsuba's -D name=value)")
        fps = 24.0 if o.get("fps") is None else o["fps"]
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0.0 < fps <= 1000.0:
            raise ImportRefused(f"{where}.fps: must be a number in (0, 1000] (frames per second of a glTF animation)")
        return cls(spp=spp, resolution=res, camera=cam, integrator=integ, defines=dict(defines), fps=float(fps))


def parse_resolution(text: str, where: str = "--resolution") -> tuple[int, int]:
    from ..scene_files import parse_resolution as parse  # (one parser: a clfarm scene's --resolution is read there)

    try:
        return parse(text, where)
    except SceneError as e:
        raise ImportRefused(e.messages) from None


def parse_defines(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ImportRefused(f"-D {item}: must be name=value")
        out[name] = value
    return out


@dataclass
class FileEntry:
    source_uri: str | None = None  # a file the original references (read through the import's source)
    data: bytes | None = None  # or bytes the importer made


@dataclass
class ImportResult:
    scene: dict
    files: dict[str, FileEntry] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


class Bounds:
    """The world-space bounding box of what an importer placed (for the framing camera)."""

    def __init__(self) -> None:
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)

    def add(self, points) -> None:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if p.size:
            self.lo = np.minimum(self.lo, p.min(axis=0))
            self.hi = np.maximum(self.hi, p.max(axis=0))

    def empty(self) -> bool:
        return not np.all(np.isfinite(self.lo))


def framing_camera(bounds: Bounds, width: int, height: int, fov: float = DEFAULT_FOV) -> dict:
    """A camera on the +z side of the scene's box, looking down −z at its centre, that sees all of it."""
    if bounds.empty():
        return {"eye": [0.0, 0.0, 5.0], "target": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0], "fov": fov}
    centre = (bounds.lo + bounds.hi) / 2.0
    radius = max(float(np.linalg.norm(bounds.hi - bounds.lo)) / 2.0, 1e-3)
    tan_v = math.tan(math.radians(fov) / 2.0)
    tan_min = min(tan_v, tan_v * width / height)
    distance = radius / math.sin(math.atan(tan_min)) * 1.05
    eye = centre + np.array([0.0, 0.0, distance])
    return {
        "eye": [float(v) for v in eye],
        "target": [float(v) for v in centre],
        "up": [0.0, 1.0, 0.0],
        "fov": fov,
        "near": max(distance - radius, 1e-3) * 0.5,
        "far": (distance + radius) * 2.0,
    }


def ensure_light(scene: dict, warnings: list[str], what: str) -> None:
    """No light at all (no light, no emitting shape): a white constant environment, and a warning."""
    if scene.get("lights") or any(s.get("emission") for s in scene.get("shapes", [])):
        return
    scene.setdefault("lights", []).append({"type": "environment", "radiance": [1.0, 1.0, 1.0]})
    warnings.append(f"{what} has no lights: added a white constant environment (radiance 1)")


def apply_options(scene: dict, options: Options, warnings: list[str]) -> dict:
    """The overrides that act on the finished scene: samples, resolution, integrator."""
    integ = scene.setdefault("integrator", {"type": "path"})
    if options.spp is not None:
        integ["spp"] = options.spp
    if options.resolution is not None:
        film = scene.setdefault("film", {})
        old = (film.get("width"), film.get("height"))
        film["width"], film["height"] = options.resolution
        if film.get("crop") is not None:
            film.pop("crop")
            warnings.append(f"--resolution: the file's crop of its {old[0]}x{old[1]} film was dropped")
    if options.integrator is not None and options.integrator != integ.get("type", "path"):
        keep = {k: integ[k] for k in ("spp", "seed", "max_depth", "rr_depth") if k in integ}
        if integ.get("hide_emitters"):
            warnings.append(f"--integrator {options.integrator}: hide_emitters dropped (the path integrator's alone: emitters visible)")
        scene["integrator"] = {"type": options.integrator, **keep}
    return scene
