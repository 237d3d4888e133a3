"""Evaluating an animated scene at a time: ``scene_at(scene, k)`` is frame k as a still scene.

The invariant: an animated scene evaluated at time t is a still scene, and
frame k of a sequence is a still render of ``scene_at(scene, k)``. So every
part of the farm that renders a frame (the CLI's ``render --frame K``, and the
farm's (frame, tile) tasks to come) calls this one function and then the
still path it already has; nothing else knows about tracks.

``scene_at`` sets every track's target to the track's value at k
(`interpolation`), re-validates what changed, sets ``integrator.seed`` to
`frame_seed` (unless ``animation.static_noise``) and reduces the ``animation``
block to that frame. A scene without an ``animation`` block is the same at
every frame.

Target paths (`resolve`): ``camera.FIELD``, ``shapes[i].FIELD``,
``shapes[i].material.FIELD`` (an inline material), ``lights[i].FIELD`` and
``materials.NAME.FIELD``. A field is animatable when it holds a number, a
vector or colour of numbers, or is a shape's ``transform``; the keys must be of
that kind (a number for a number, a list as long as the vector). A field
that is unset (a shape's ``emission``) takes whatever its type accepts.

Validation (`check_animation`, run by `Scene`): every track's target exists
and fits its keys, and every frame of the range evaluates to a valid scene
(a cubic track can overshoot its keys: a reflectance above 1, a field of view
of 180°), so nothing a farm will render is refused later. The values are
re-checked by the field's own type (bounds, finiteness) and the object that
holds them by its model (a camera's ``up`` not along its view, a sphere's
uniform scale); an inline mesh only by its transform's and emission's types,
since its own checks are about its vertices, which do not move.
"""

from __future__ import annotations

import functools
import hashlib
import numbers
import re
from collections.abc import Container, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import BaseModel, TypeAdapter, ValidationError

from .animation import Animation, Track, TransformKey
from .errors import SceneError, format_validation_error
from .interpolation import (
    affine_matrix,
    interpolate,
    normalize_quaternion,
    polar_decomposition,
    quaternion_matrices,
    segments,
    slerp,
    slerp_between,
    slerp_keys,
    slerp_rows,
)
from .limits import DEFAULT_LIMITS, Limits
from .transforms import Matrix

if TYPE_CHECKING:
    from .scene import Scene

_ROOTS = ("camera", "shapes", "lights", "materials")
_INDEXED = re.compile(r"^(shapes|lights)\[(\d+)\]\.(.+)$")
_FIELD = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


# -- the per-frame seed ----------------------------------------------------------------------------
def frame_seed(seed: int, frame: int) -> int:
    """The sample seed of frame ``frame``: the first 4 bytes (little-endian) of
    sha256("clfarm-frame-seed" ‖ seed as u32 LE ‖ frame as i64 LE), an integer in [0, 2³²)."""
    blob = b"clfarm-frame-seed" + int(seed).to_bytes(4, "little") + int(frame).to_bytes(8, "little", signed=True)
    return int.from_bytes(hashlib.sha256(blob).digest()[:4], "little")


# -- target paths -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Target:
    """Where a track writes: the object that holds the field (by its steps from the scene) and the field."""

    owner: tuple  # ("camera",), ("shapes", 3), ("shapes", 3, "material"), ("lights", 0), ("materials", "red")
    field: str
    kind: str  # "number", "vector" (with `length`), "transform" or "any" (an unset field: its type decides)
    length: int = 0


def _owner_name(owner: tuple) -> str:
    out = ""
    for step in owner:
        if isinstance(step, int):
            out += f"[{step}]"
        else:
            out += ("." if out else "") + step
    return out


def _walk(scene: Scene, owner: tuple) -> BaseModel:
    obj: Any = scene
    for step in owner:
        if isinstance(step, int):
            obj = obj[step]
        elif isinstance(obj, dict):
            obj = obj[step]
        else:
            obj = getattr(obj, step)
    return obj


def resolve(scene: Scene, path: str) -> Target:
    """The `Target` a track's ``target`` names; ValueError saying what is wrong with the path."""
    owner: tuple
    if path.startswith("camera."):
        owner, field = ("camera",), path[len("camera.") :]
    elif path.startswith("materials."):
        name, _, field = path[len("materials.") :].rpartition(".")
        if not name:
            raise ValueError(f"{path}: name a material's field, as materials.NAME.FIELD")
        if name not in scene.materials:
            known = ", ".join(sorted(scene.materials)) or "none defined"
            raise ValueError(f"materials.{name} does not exist (known: {known})")
        owner = ("materials", name)
    elif m := _INDEXED.match(path):
        root, index, field = m.group(1), int(m.group(2)), m.group(3)
        items = getattr(scene, root)
        if index >= len(items):
            raise ValueError(f"{root}[{index}] does not exist (the scene has {len(items)} {root})")
        owner = (root, index)
        if field.startswith("material."):
            material = items[index].material
            if isinstance(material, str):
                raise ValueError(f"{root}[{index}].material is the named material '{material}': animate materials.{material}.FIELD instead")
            owner, field = (root, index, "material"), field[len("material.") :]
    else:
        if path == "volume" or path.startswith("volume."):
            # the volume integrator's medium holds still, under an open shutter too (kernels/integrators/volume.cl)
            raise ValueError(f"{path}: the volume cannot be keyed (its grid, bounds and transform hold still over the animation)")
        raise ValueError(f"{path}: a target starts with camera., shapes[i]., lights[i]. or materials.NAME.")
    if not _FIELD.match(field):
        raise ValueError(f"{path}: '{field}' is not a field name")
    obj = _walk(scene, owner)
    where = _owner_name(owner)
    if field not in type(obj).model_fields:
        kind = getattr(obj, "type", None)
        what = f"a {kind}" if isinstance(kind, str) else f"the {type(obj).__name__.lower()}"
        raise ValueError(f"{where}.{field} does not exist ({what} has no field '{field}')")
    value = getattr(obj, field)
    if field == "transform" and owner[0] == "shapes" and len(owner) == 2:
        return Target(owner, field, "transform")
    if value is None:
        return Target(owner, field, "any")
    if isinstance(value, float):
        return Target(owner, field, "number")
    if isinstance(value, tuple) and value and all(isinstance(c, float) for c in value):
        return Target(owner, field, "vector", len(value))
    what = "a texture" if isinstance(value, BaseModel) else type(value).__name__
    raise ValueError(f"{where}.{field} is not animatable (it holds {what}; a track animates numbers, vectors, colours and transforms)")


def _kind_problem(target: Target, track: Track) -> str | None:
    """Why the track's keys do not fit its target, or None."""
    key = track.keys[0]
    kind = key.kind()
    if target.kind == "any":
        return None if kind != "transform" else "only a shape's transform takes transform keys"
    if target.kind == "transform":
        return None if kind == "transform" else "a transform takes transform keys ({translate, rotate, scale} or {matrix})"
    if kind == "transform":
        return f"takes a {'number' if target.kind == 'number' else f'list of {target.length} numbers'}, not a transform"
    if target.kind == "number" and kind != "number":
        return f"takes a number, not a list of {len(key.value)}"  # type: ignore[arg-type]
    if target.kind == "vector":
        if kind == "number":
            return f"takes a list of {target.length} numbers, not a number"
        if len(key.value) != target.length:  # type: ignore[arg-type]
            return f"takes a list of {target.length} numbers, not {len(key.value)}"  # type: ignore[arg-type]
    return None


# -- evaluating a track ----------------------------------------------------------------------------------
def _transform_parts(key: TransformKey) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if key.matrix is not None:
        return polar_decomposition(key.matrix)
    translate = np.asarray(key.translate if key.translate is not None else (0.0, 0.0, 0.0), dtype=np.float64)
    rotate = normalize_quaternion(key.rotate if key.rotate is not None else (0.0, 0.0, 0.0, 1.0))
    return translate, rotate, np.diag(key.scale if key.scale is not None else (1.0, 1.0, 1.0)).astype(np.float64)


def track_array(track: Track, ts) -> np.ndarray:
    """A number or vector track's values at the times ``ts`` (frames), (len(ts), its length) float64: those of
    `track_values`, bit for bit (it converts these rows), for the checks that take many times at once."""
    times = track.times()
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    kind = track.keys[0].kind()
    assert kind != "transform"
    tangents: dict[str, Any] = {}
    if track.interpolation == "hermite":
        shape = (lambda v: [v]) if kind == "number" else (lambda v: v)
        tangents = {
            "in_tangents": [shape(k.in_tangent) for k in track.keys],
            "out_tangents": [shape(k.out_tangent) for k in track.keys],
        }
    values: list[Any] = [[k.value] for k in track.keys] if kind == "number" else [k.value for k in track.keys]
    return interpolate(track.interpolation, times, values, ts, **tangents)


def track_values(track: Track, ts) -> list[Any]:
    """The track's values at the times ``ts`` (frames): floats, tuples of floats, or transform steps."""
    times = track.times()
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    kind = track.keys[0].kind()
    if kind == "number":
        return [float(v[0]) for v in track_array(track, ts)]
    if kind == "vector":
        return [tuple(float(c) for c in v) for v in track_array(track, ts)]
    if track.interpolation == "hermite":
        return _hermite_transforms(track, times, ts)
    parts = [_transform_parts(k.value) for k in track.keys]  # type: ignore[arg-type]
    translate = interpolate(track.interpolation, times, [p[0] for p in parts], ts)
    stretch = interpolate(track.interpolation, times, [p[2].ravel() for p in parts], ts)
    rotation = slerp_keys(times, [p[1] for p in parts], ts, hold=track.interpolation == "step")
    out = []
    for t3, q, s9 in zip(translate, rotation, stretch, strict=True):
        m = affine_matrix(t3, q, s9.reshape(3, 3))
        out.append([{"matrix": tuple(tuple(float(c) for c in row) for row in m)}])
    return out


def tracks_values(tracks: list[Track], ts) -> list[list[Any]]:
    """`track_values` of each track at the times ``ts``, bit for bit: the linear transform tracks that share their key
    times have their translations and stretches interpolated together (the same element-wise operations) and
    their slerps and matrices made by the same scalar functions, without each track's own small-array calls."""
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    out: list[list[Any] | None] = [None] * len(tracks)
    groups: dict[tuple, list[int]] = {}
    for j, track in enumerate(tracks):
        if track.interpolation == "linear" and len(track.keys) > 1 and track.keys[0].kind() == "transform":
            groups.setdefault(tuple(float(k.frame) for k in track.keys), []).append(j)
        else:
            out[j] = track_values(track, ts)
    for key_times, members in groups.items():
        x = np.asarray(key_times, np.float64)
        parts = [[_transform_parts(k.value) for k in tracks[j].keys] for j in members]  # type: ignore[arg-type]
        translate = interpolate("linear", x, np.concatenate([[p[0] for p in ps] for ps in parts], axis=1), ts)
        stretch = interpolate("linear", x, np.concatenate([[p[2].ravel() for p in ps] for ps in parts], axis=1), ts)
        i, u = segments(x, ts)
        for g, (j, ps) in enumerate(zip(members, parts, strict=True)):
            q = np.asarray([p[1] for p in ps], np.float64)
            values = []
            for n in range(len(ts)):
                m = affine_matrix(
                    translate[n, 3 * g : 3 * g + 3], slerp(q[i[n]], q[i[n] + 1], u[n]), stretch[n, 9 * g : 9 * g + 9].reshape(3, 3)
                )
                values.append([{"matrix": tuple(tuple(float(c) for c in row) for row in m)}])
            out[j] = values
    return [o for o in out if o is not None]


def track_matrices(track: Track, ts) -> np.ndarray:
    """A transform track's matrices at the times ``ts`` (frames), (len(ts), 4, 4) float64: `track_values`' matrices
    (to rounding: the same operations, vectorised over the times), for the shutter's probes (worker/motion_blur.py),
    which evaluate hundreds of tracks at 33 times per frame."""
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    if track.interpolation == "hermite":
        return np.array([v[0]["matrix"] for v in _hermite_transforms(track, track.times(), ts)], np.float64)
    times = track.times()
    parts = [_transform_parts(k.value) for k in track.keys]  # type: ignore[arg-type]
    translate = interpolate(track.interpolation, times, [p[0] for p in parts], ts)
    stretch = interpolate(track.interpolation, times, [p[2].ravel() for p in parts], ts).reshape(-1, 3, 3)
    rotation = slerp_rows(times, [p[1] for p in parts], ts, hold=track.interpolation == "step")
    out = np.zeros((len(ts), 4, 4))
    out[:, :3, :3] = np.einsum("nij,njk->nik", quaternion_matrices(rotation), stretch)
    out[:, :3, 3] = translate
    out[:, 3, 3] = 1.0
    return out


def tracks_matrices(tracks: list[Track], ts) -> list[np.ndarray]:
    """`track_matrices` of each of the transform ``tracks``; the linear and step tracks that share their key times
    are evaluated together, one array operation for all of them (hundreds of moving shapes: one per track costs
    ~1 ms of small-array calls each)."""
    ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
    out: list[np.ndarray | None] = [None] * len(tracks)
    groups: dict[tuple, list[int]] = {}
    for j, track in enumerate(tracks):
        if track.interpolation in ("linear", "step") and len(track.keys) > 1:
            groups.setdefault((track.interpolation, tuple(float(k.frame) for k in track.keys)), []).append(j)
        else:
            out[j] = track_matrices(track, ts)
    for (mode, key_times), members in groups.items():
        x = np.asarray(key_times, np.float64)
        parts = [[_transform_parts(k.value) for k in tracks[j].keys] for j in members]  # type: ignore[arg-type]
        translate = np.array([[p[0] for p in ps] for ps in parts], np.float64)  # (tracks, keys, 3)
        stretch = np.array([[p[2].ravel() for p in ps] for ps in parts], np.float64)  # (tracks, keys, 9)
        rotate = np.array([[p[1] for p in ps] for ps in parts], np.float64)  # (tracks, keys, 4)
        rotate = rotate / np.sqrt((rotate * rotate).sum(-1))[..., None]
        if mode == "step":
            at = np.clip(np.searchsorted(x, ts, side="right") - 1, 0, len(x) - 1)
            t3, s9, q = translate[:, at], stretch[:, at], rotate[:, at]
        else:
            i, u = segments(x, ts)
            below, above = (u <= 0.0)[None, :, None], (u >= 1.0)[None, :, None]
            t3, s9 = (
                np.where(below, y[:, i], np.where(above, y[:, i + 1], y[:, i] + (y[:, i + 1] - y[:, i]) * u[None, :, None]))
                for y in (translate, stretch)
            )
            q = slerp_between(rotate[:, i], rotate[:, i + 1], u)
        m = np.zeros((len(members), len(ts), 4, 4))
        m[..., :3, :3] = np.einsum("tnij,tnjk->tnik", quaternion_matrices(q), s9.reshape(len(members), len(ts), 3, 3))
        m[..., :3, 3] = t3
        m[..., 3, 3] = 1.0
        for j, mj in zip(members, m, strict=True):
            out[j] = mj
    return [o for o in out if o is not None]


def _hermite_parts(track: Track, part: str, default: tuple[float, ...]) -> tuple[list, list, list]:
    """(values, in-tangents, out-tangents) of one part (translate, rotate or scale) of a hermite track's transform keys."""
    zero = (0.0,) * len(default)

    def rate(t) -> tuple[float, ...]:
        v = getattr(t, part) if t is not None else None
        return zero if v is None else tuple(v)

    values = [getattr(k.value, part) or default for k in track.keys]
    return values, [rate(k.in_tangent) for k in track.keys], [rate(k.out_tangent) for k in track.keys]


def _hermite_transforms(track: Track, times: np.ndarray, ts: np.ndarray) -> list[Any]:
    """A hermite track's transforms: translate and scale by their cubics, the rotation by the cubic of its
    quaternion's components (as the keys give them), normalised (glTF's CUBICSPLINE rule)."""
    parts = {}
    for part, default in (("translate", (0.0, 0.0, 0.0)), ("rotate", (0.0, 0.0, 0.0, 1.0)), ("scale", (1.0, 1.0, 1.0))):
        values, ins, outs = _hermite_parts(track, part, default)
        parts[part] = interpolate("hermite", times, values, ts, in_tangents=ins, out_tangents=outs)
    out = []
    for t3, q, s3 in zip(parts["translate"], parts["rotate"], parts["scale"], strict=True):
        m = affine_matrix(t3, normalize_quaternion(q), np.diag(s3))
        out.append([{"matrix": tuple(tuple(float(c) for c in row) for row in m)}])
    return out


def track_value(track: Track, t: float) -> Any:
    """The track's value at time ``t`` (frames)."""
    return track_values(track, [t])[0]


@functools.cache
def _field_adapter(model: type[BaseModel], field: str) -> TypeAdapter:
    info = model.model_fields[field]
    annotation: Any = info.annotation
    if info.metadata:
        annotation = Annotated.__class_getitem__((annotation, *info.metadata))  # type: ignore[attr-defined]
    return TypeAdapter(annotation)


def _revalidated(obj: BaseModel, updates: dict[str, Any], limits: Limits) -> BaseModel:
    """``obj`` with ``updates`` applied, checked by its model (an inline mesh: by the fields' types only)."""
    cls = type(obj)
    if getattr(obj, "type", None) == "mesh":
        return obj.model_copy(update=updates)
    data = {name: getattr(obj, name) for name in cls.model_fields}
    data.update(updates)
    return cls.model_validate(data, context={"limits": limits})


def _with_objects(scene: Scene, objects: dict[tuple, BaseModel], limits: Limits) -> Scene:
    """The scene with the objects in ``objects`` (by their owner path) in place; inline materials go into their shapes."""
    objects = dict(objects)
    for owner in [o for o in objects if len(o) == 3]:  # shapes[i].material
        shape = objects.get(owner[:2]) or _walk(scene, owner[:2])
        objects[owner[:2]] = shape.model_copy(update={"material": objects.pop(owner)})
    shapes: list[Any] = list(scene.shapes)
    lights: list[Any] = list(scene.lights)
    materials: dict[str, Any] = dict(scene.materials)
    top: dict[str, Any] = {}
    for owner, obj in objects.items():
        if owner[0] == "camera":
            top["camera"] = obj
        elif owner[0] == "shapes":
            shapes[owner[1]] = obj
        elif owner[0] == "lights":
            lights[owner[1]] = obj
        else:
            materials[owner[1]] = obj
    top.update(shapes=shapes, lights=lights, materials=materials)
    return scene.model_copy(update=top)


def _frame_updates(scene: Scene, targets: list[Target], values: list[Any]) -> dict[tuple, dict[str, Any]]:
    """The fields to set (by owner) to the tracks' ``values``, as the tracks give them."""
    updates: dict[tuple, dict[str, Any]] = {}
    for target, value in zip(targets, values, strict=True):
        updates.setdefault(target.owner, {})[target.field] = value
    return updates


def _field_problems(scene: Scene, targets: list[Target], values: list[Any], t: float, limits: Limits, owner: tuple) -> list[str]:
    """The messages of the tracks on ``owner`` whose value its field's type refuses, each naming its track."""
    animation = scene.animation
    assert animation is not None
    obj = _walk(scene, owner)
    errors = []
    for i, (track, target, value) in enumerate(zip(animation.tracks, targets, values, strict=True)):
        if target.owner != owner:
            continue
        try:
            _field_adapter(type(obj), target.field).validate_python(value, context={"limits": limits})
        except ValidationError as e:
            for msg in format_validation_error(e, value):
                sep = "" if msg.startswith("[") else ": "
                errors.append(f"animation.tracks[{i}]: at frame {t:g}, {track.target}{sep}{msg}")
    return errors


def _checked_updates(
    scene: Scene,
    targets: list[Target],
    values: list[Any],
    t: float,
    limits: Limits,
    skip: dict[tuple, dict[str, Any]] | None = None,
    trusted: Container[tuple] = (),
) -> tuple[dict[tuple, BaseModel], list[str]]:
    """({owner: the object with its new fields}, []) or ({}, the messages naming the tracks whose values are refused).

    Each owner is validated whole by its model (which checks its fields' types as
    well); only when that fails are the fields checked one by one, to name the
    track at fault. Owners whose fields equal those in ``skip`` (the previous
    frame's, already checked) are not validated again; the owners in ``trusted`` (their new fields known to be
    valid by array math: `_trusted_owners`) take them without validation.
    """
    updates = _frame_updates(scene, targets, values)
    objects: dict[tuple, BaseModel] = {}
    errors: list[str] = []
    for owner, fields in updates.items():
        if skip is not None and skip.get(owner) == fields:
            continue
        obj = _walk(scene, owner)
        if owner in trusted:
            objects[owner] = obj.model_copy(update=_constructed(fields))
            continue
        try:
            if getattr(obj, "type", None) == "mesh":  # checked by the fields' types (see `_revalidated`)
                fields = {f: _field_adapter(type(obj), f).validate_python(v, context={"limits": limits}) for f, v in fields.items()}
            objects[owner] = _revalidated(obj, fields, limits)
        except ValidationError as e:
            problems = _field_problems(scene, targets, values, t, limits, owner)
            if not problems:  # the object's own check (a camera's up along its view): name every track on it
                names = ", ".join(f"animation.tracks[{i}]" for i, target in enumerate(targets) if target.owner == owner)
                problems = [f"{names}: at frame {t:g}, {_owner_name(owner)}.{msg}" for msg in format_validation_error(e, fields)]
            errors += problems
    return ({}, errors) if errors else (objects, [])


def targets_of(scene: Scene) -> tuple[list[Target], list[str]]:
    """Every track's `Target`, and the messages of the tracks whose target is wrong or does not fit."""
    animation = scene.animation
    targets: list[Target] = []
    errors: list[str] = []
    first: dict[tuple, int] = {}
    for i, track in enumerate(animation.tracks if animation is not None else ()):
        try:
            target = resolve(scene, track.target)
        except ValueError as e:
            errors.append(f"animation.tracks[{i}].target: {e}")
            continue
        problem = _kind_problem(target, track)
        if problem:
            errors.append(f"animation.tracks[{i}].keys[0].value: {track.target} {problem}")
            continue
        other = first.setdefault((target.owner, target.field), i)
        if other != i:
            errors.append(f"animation.tracks[{i}].target: {track.target} is animated by animation.tracks[{other}] already")
            continue
        targets.append(target)
    return targets, errors


def check_animation(scene: Scene, limits: Limits = DEFAULT_LIMITS) -> list[str]:
    """The problems of the scene's animation (empty when none): targets, the keys' fit, every frame's values,
    and what an open shutter would move (`shutter_problems`)."""
    animation = scene.animation
    if animation is None or not animation.tracks:
        return shutter_problems(scene, limits)
    targets, errors = targets_of(scene)
    if errors:
        return errors
    frames = np.array(animation.frames(), dtype=np.float64)
    try:
        values = tracks_values(animation.tracks, frames)  # (every track once for all frames, bit for bit track_values)
    except ValueError:  # a hermite rotation that reaches no rotation at a frame: name its track
        for i, track in enumerate(animation.tracks):
            try:
                track_values(track, frames)
            except ValueError as e:
                return [f"animation.tracks[{i}]: {e} (at one of the frames {animation.start}-{animation.end})"]
        raise
    # the owners that surely pass their models at each frame (array math over all frames: the camera, moving
    # spheres and disks) are not validated one by one: 100 moving spheres over 1000 frames took ~50 s
    trusted_at = _trusted_owners(scene, targets, values, frames, limits)
    previous: dict[tuple, dict[str, Any]] | None = None
    for j, t in enumerate(frames):
        now = [v[j] for v in values]
        trusted = trusted_at[j]
        _, problems = _checked_updates(scene, targets, now, float(t), limits, skip=previous, trusted=trusted)
        if problems:
            return problems  # the first frame that fails: one frame's messages say what to fix
        previous = _frame_updates(scene, targets, now)
    return shutter_problems(scene, limits)


# -- the still at frame k ---------------------------------------------------------------------------------
def _check_frame(animation: Animation, frame: int) -> int:
    if isinstance(frame, bool) or not isinstance(frame, numbers.Integral):
        raise SceneError([f"frame: must be an integer frame number (got {frame!r})"])
    frame = int(frame)
    if not animation.start <= frame <= animation.end:
        raise SceneError([f"frame: {frame} is outside the animation's frames {animation.start}-{animation.end}"])
    return frame


def scene_at(scene: Scene, frame: int, limits: Limits = DEFAULT_LIMITS) -> Scene:
    """Frame ``frame`` of the scene as a still: every track evaluated, the frame's seed, a one-frame block.

    Raises `SceneError` for a frame outside the range (any integer from start
    to end is a frame, also one between the steps), or one whose values, or
    camera keys over an open shutter (`shutter_keys.camera_keys`), are refused.
    Evaluating the result again at the same frame gives it back unchanged.
    """
    animation = scene.animation
    if animation is None:
        return scene.model_copy()
    frame = _check_frame(animation, frame)
    still = scene
    if animation.tracks:
        targets, errors = targets_of(scene)
        if errors:
            raise SceneError(errors)
        t = float(frame)
        objects, problems = _checked_updates(scene, targets, [track_value(track, t) for track in animation.tracks], t, limits)
        if problems:
            raise SceneError(problems)
        still = _with_objects(scene, objects, limits)
    integrator = still.integrator
    if not animation.static_noise:
        integrator = integrator.model_copy(update={"seed": frame_seed(integrator.seed, frame)})
    # an open shutter keeps the tracks: the worker evaluates them at the shutter's ends (scene_at_time)
    tracks = animation.tracks if shutter_open(scene) else []
    if tracks and scene.integrator.type == "path":  # the camera's keys, also at a frame between the steps
        from .shutter_keys import camera_keys

        keys = camera_keys(scene, frame, limits)
        if keys.problem:
            raise SceneError([f"camera.shutter: at frame {frame} {keys.problem}"])
    reduced = Animation(start=frame, end=frame, step=1, fps=animation.fps, static_noise=True, tracks=tracks)
    return still.model_copy(update={"integrator": integrator, "animation": reduced})


# -- motion blur: the scene at the shutter's ends ---------------------------------------------------------
def shutter_open(scene: Scene) -> bool:
    """Whether the camera's shutter stays open for a while (close > open): motion blur."""
    shutter = scene.camera.shutter
    return shutter is not None and shutter.close > shutter.open


def _scene_with_values(
    scene: Scene, targets: list[Target], values: list[Any], t: float, limits: Limits, trusted: Container[tuple] = ()
) -> Scene:
    """The scene with the tracks' ``values`` (at time ``t``) in place, each changed object validated (`SceneError`;
    but the owner ``trusted``, `_checked_updates`)."""
    objects, problems = _checked_updates(scene, targets, values, t, limits, trusted=trusted)
    if problems:
        raise SceneError(problems)
    return _with_objects(scene, objects, limits)


def scene_at_time(scene: Scene, t: float, limits: Limits = DEFAULT_LIMITS) -> Scene:
    """The scene with every track evaluated at time ``t`` (a fraction of a frame allowed), nothing else changed:
    what the worker takes the shutter's ends from (`worker.motion_blur`)."""
    animation = scene.animation
    if animation is None or not animation.tracks:
        return scene
    targets, errors = targets_of(scene)
    if errors:
        raise SceneError(errors)
    return _scene_with_values(scene, targets, [track_value(track, t) for track in animation.tracks], t, limits)


def _constructed(fields: dict[str, Any]) -> dict[str, Any]:
    """The tracks' values of a trusted owner as its model holds them: a transform's matrix step as a `Matrix`."""
    out = dict(fields)
    if "transform" in out:
        out["transform"] = [Matrix.model_construct(matrix=step["matrix"]) for step in out["transform"]]
    return out


# how clearly a shape's moved transform must pass its model's thresholds to be taken without it (the same
# operations batched may round by an ulp)
_MARGIN = 1.0 + 1e-6


def _trusted_owners(scene: Scene, targets: list[Target], values: list[list[Any]], ts: np.ndarray, limits: Limits) -> list[set[tuple]]:
    """Per time, the owners whose new fields surely pass their models, found by array math over all the times: the
    camera (`shutter_keys.ends_clear`), and each disk or non-emitting sphere whose one animated field is its
    transform, where the matrix is finite, affine (last row exactly [0, 0, 0, 1]), clearly invertible, within
    max_coordinate, and (a disk) its axes clearly not parallel, (a sphere) not flattened. The others are validated
    by their models, which give the messages."""
    from .shutter_keys import ends_clear  # (it reads the tracks through this module)

    out: list[set[tuple]] = [set() for _ in ts]
    for j in np.flatnonzero(ends_clear(scene, ts, limits)):
        out[j].add(("camera",))
    per_owner: dict[tuple, list[int]] = {}
    for i, target in enumerate(targets):
        per_owner.setdefault(target.owner, []).append(i)
    for owner, members in per_owner.items():
        if owner[0] != "shapes" or len(owner) != 2 or len(members) != 1 or targets[members[0]].field != "transform":
            continue
        shape = scene.shapes[owner[1]]
        if shape.type not in ("disk", "sphere") or shape.is_emitter():
            continue
        steps = values[members[0]]
        if any(len(v) != 1 or "matrix" not in v[0] for v in steps):
            continue
        m = np.array([v[0]["matrix"] for v in steps], np.float64)
        with np.errstate(all="ignore"):
            ok = np.isfinite(m).all(axis=(1, 2)) & (m[:, 3] == np.array([0.0, 0.0, 0.0, 1.0])).all(axis=1)
            m = np.where(ok[:, None, None], m, np.eye(4))
            ok &= np.abs(np.linalg.det(m[:, :3, :3])) >= 1e-12 * _MARGIN
            ok &= np.abs(m).max(axis=(1, 2)) * _MARGIN <= limits.max_coordinate
            if shape.type == "disk":
                a, b = m[:, :3, 0] * shape.radius, m[:, :3, 1] * shape.radius
                cross = np.cross(a, b)
                area = np.sqrt((cross * cross).sum(1))
                ok &= area > 1e-12 * _MARGIN * np.maximum((a * a).sum(1) + (b * b).sum(1), 1e-300)
            else:
                sv = np.linalg.svd(m[:, :3, :3], compute_uv=False)
                ok &= sv.min(axis=1) > 1e-9 * _MARGIN * sv.max(axis=1)
        for j in np.flatnonzero(ok):
            out[j].add(owner)
    return out


def scenes_at_times(scene: Scene, ts, limits: Limits = DEFAULT_LIMITS, arrays: bool = False) -> Iterator[Scene]:
    """`scene_at_time` at each of the times ``ts``, the same scenes bit for bit (`track_values` does the same
    operations per time), with every track evaluated once for all of them rather than once per time. Each scene is
    built (its changed objects validated) only when it is asked for, so that the first problem stops the rest.
    ``arrays``: the camera and the moving disks and spheres that array math over all the times shows valid
    (`_trusted_owners`) are not validated by their models (the contract, which reads only the shapes' matrices and
    types from these scenes; the worker's ends are validated whole)."""
    animation = scene.animation
    ts = np.atleast_1d(np.asarray(ts, np.float64))
    if animation is None or not animation.tracks:
        yield from (scene for _ in ts)
        return
    targets, errors = targets_of(scene)
    if errors:
        raise SceneError(errors)
    values = tracks_values(animation.tracks, ts)
    trusted = _trusted_owners(scene, targets, values, ts, limits) if arrays else [set() for _ in ts]
    for j, t in enumerate(ts):
        yield _scene_with_values(scene, targets, [v[j] for v in values], float(t), limits, trusted[j])


def _emits_light(scene: Scene, target: Target) -> bool:
    """Whether ``target`` is an emitter's radiance that the open shutter takes as its mean: a shape's ``emission``,
    or any number or colour field of the environment light (its ``radiance`` or ``scale``)."""
    from .lights import EnvironmentLight

    if target.owner[0] == "shapes" and len(target.owner) == 2:
        return target.field == "emission"
    return target.owner[0] == "lights" and isinstance(scene.lights[target.owner[1]], EnvironmentLight)


# the intervals of the trapezoid rule that takes a radiance track's mean over a shutter (`shutter_mean_radiance`)
EMISSION_INTERVALS = 128


def _radiance_means(track: Track, frames: np.ndarray, shutter) -> np.ndarray:
    """(len(frames), its length) float64: the track's mean over each frame's shutter, by the trapezoid rule over
    EMISSION_INTERVALS + 1 even times (exact for a linear track; a spike narrower than 1/128 of the shutter is
    weighed by its samples)."""
    u = np.linspace(0.0, 1.0, EMISSION_INTERVALS + 1)
    ts = (frames[:, None] + shutter.open) + u[None, :] * (shutter.close - shutter.open)
    values = track_array(track, ts.ravel()).reshape(len(frames), len(u), -1)
    return (values[:, 1:] + values[:, :-1]).sum(axis=1) / (2 * EMISSION_INTERVALS)


def shutter_mean_radiance(scene: Scene) -> Scene:
    """The frame's scene (`scene_at` with the shutter open keeps its tracks) with each keyed emitter's radiance (a
    shape's ``emission``, the environment's ``radiance`` and ``scale``) set to its mean over the frame's shutter:
    the image is linear in an emitter's radiance, so that is its blur where the light it sheds reaches the film the
    same way all through the shutter (nothing it lights, nor what sees it, moves); a flash within the shutter is
    its mean, a shape dark at the frame but lit within the shutter emits. The scene itself where the shutter is
    closed or no such track changes over it (the same object: its bits)."""
    animation, shutter = scene.animation, scene.camera.shutter
    if not shutter_open(scene) or animation is None or not animation.tracks:
        return scene
    assert shutter is not None
    targets, _ = targets_of(scene)
    frame = np.array([float(animation.start)])
    updates: dict[tuple, dict[str, Any]] = {}
    for track, target in zip(animation.tracks, targets, strict=True):
        if not _emits_light(scene, target):
            continue
        mean = _radiance_means(track, frame, shutter)[0]
        if np.array_equal(mean, track_array(track, frame)[0]):
            continue
        vector = track.keys[0].kind() == "vector"
        updates.setdefault(target.owner, {})[target.field] = tuple(float(c) for c in mean) if vector else float(mean[0])
    if not updates:
        return scene
    shapes, lights = list(scene.shapes), list(scene.lights)
    for owner, fields in updates.items():
        items = shapes if owner[0] == "shapes" else lights
        items[owner[1]] = items[owner[1]].model_copy(update=fields)
    return scene.model_copy(update={"shapes": shapes, "lights": lights})


def emission_problem(scene: Scene, targets: list[Target], frames: Sequence[int]) -> str | None:
    """Why an emission cannot be blurred under some frame's open shutter, or None. A keyed emitter's radiance is
    rendered as its mean over the shutter (`shutter_mean_radiance`): an emitting shape that also moves while its
    ``emission`` changes (its transform's track changes over the same shutter) would streak with its mean radiance
    all along instead of brightening or fading along its path; it is refused, naming the emission's track and the
    first such frame. The changes are probed at PROBE_INTERVALS + 1 even times over every frame's shutter at once."""
    from .shutter_keys import PROBE_INTERVALS

    animation, shutter = scene.animation, scene.camera.shutter
    assert animation is not None and shutter is not None
    u = np.linspace(0.0, 1.0, PROBE_INTERVALS + 1)
    ks = np.asarray(frames, np.float64)
    ts = ((ks[:, None] + shutter.open) + u[None, :] * (shutter.close - shutter.open)).ravel()
    transforms = {
        tg.owner[1]: track
        for track, tg in zip(animation.tracks, targets, strict=True)
        if tg.kind == "transform" and tg.field == "transform"
    }

    def changes(values: np.ndarray) -> np.ndarray:  # (frames,) whether the values at the probes differ
        v = values.reshape(len(ks), len(u), -1)
        return np.any(v != v[:, :1], axis=(1, 2))

    for i, (track, target) in enumerate(zip(animation.tracks, targets, strict=True)):
        if target.owner[0] != "shapes" or target.field != "emission" or target.owner[1] not in transforms:
            continue
        both = changes(track_array(track, ts))
        if both.any():
            both &= changes(track_matrices(transforms[target.owner[1]], ts))
        if both.any():
            frame = int(ks[np.argmax(both)])
            return (
                f"animation.tracks[{i}]: {track.target} changes while the shutter is open at frame {frame}, while the "
                f"shape moves (an emitting shape's radiance is blurred as its mean over the shutter, which a moving "
                "shape would streak with all along its path: key the change outside the shutter, or close camera.shutter)"
            )
    return None


def shutter_problems(scene: Scene, limits: Limits = DEFAULT_LIMITS) -> list[str]:
    """What motion blur cannot render yet: the path, bdpt and volume integrators draw it (the volume's grid holds
    still: a track cannot target it); the camera's keys over each frame's
    shutter, exactly those the worker renders between (`shutter_keys.camera_keys`), must be valid cameras whose
    chords pass through no degenerate one (refused by camera.shutter, naming the frame); of the shapes that move
    while the shutter is open, spheres and ellipsoids, disks and triangle shapes (meshes, rectangles, quads, boxes,
    tessellated shapes), emitting ones too (next-event estimation samples them at the sample's time:
    worker/light_motion.py); each end's objects valid (an emitting ellipsoid is refused there by the sphere's
    own model, naming the track and the frame). The photon integrator gives each pass one time over the
    shutter (worker/photon_time.py): its photons and its gather are at it, the passes average. An emitting shape's or
    the environment's keyed radiance is blurred as its mean over the shutter (`shutter_mean_radiance`), refused by
    its track where the shape also moves over the shutter (`emission_problem`); the point, spot and directional
    lights' states are blurred (worker/light_keys.py); the materials are the frame's."""
    from .shutter_keys import camera_keys, frames_to_check  # it reads the tracks through this module

    if not shutter_open(scene):
        return []
    if scene.integrator.type not in ("path", "bdpt", "volume", "photon"):
        return [
            "camera.shutter: motion blur is rendered by the path, bdpt, volume and photon integrators only "
            f"(integrator.type is {scene.integrator.type})"
        ]
    animation = scene.animation
    if animation is None or not animation.tracks:
        return []
    shutter = scene.camera.shutter
    assert shutter is not None
    targets, errors = targets_of(scene)
    if errors:
        raise SceneError(errors)  # (as scene_at_time would)
    frames = animation.frames()
    unblurred = emission_problem(scene, targets, frames)
    if unblurred:
        return [unblurred]
    changing = _shape_fields_in_shutter(scene, targets, frames)
    if changing:
        return [changing]
    # every track once at all the shutters' ends (`scenes_at_times`), each end's objects validated
    ends = np.array([[f + shutter.open, f + shutter.close] for f in frames], np.float64).ravel()
    scenes = scenes_at_times(scene, ends, limits, arrays=True)
    # the frames whose camera keys may be refused, found for all frames at once; only those take camera_keys
    check = frames_to_check(scene, frames, limits)
    for frame in frames:
        keys = camera_keys(scene, frame, limits) if check is None or frame in check else None
        if keys is not None and keys.problem:
            return [f"camera.shutter: at frame {frame} {keys.problem}"]
        next(scenes), next(scenes)  # (each end's changed objects are validated as they are made: a refusal raises)
    return []


# a shape's fields an open shutter may see change without moving it (an emitter's radiance: its shutter mean, emission_problem)
_UNBLURRED_SHAPE_FIELDS = frozenset({"transform", "emission"})
_SHUTTER_PROBES = 9  # times per frame's shutter at which a track on a shape's geometry must hold still


def _shape_fields_in_shutter(scene: Scene, targets: list[Target], frames: range) -> str | None:
    """The message of the first track on a shape's geometry other than its transform (a sphere's ``center`` or
    ``radius``, a box's ``min``...) whose value changes during a frame's open shutter, or None. Only a shape's
    transform is motion blurred (worker/motion_blur.py reads the shapes' matrices): such a track was rendered at
    frame k's value, a sharp frame where a blurred one was asked for."""
    animation, shutter = scene.animation, scene.camera.shutter
    assert animation is not None and shutter is not None
    u = np.linspace(0.0, 1.0, _SHUTTER_PROBES)
    ts = (np.asarray(frames, np.float64)[:, None] + shutter.open + u[None, :] * (shutter.close - shutter.open)).ravel()
    for j, (track, target) in enumerate(zip(animation.tracks, targets, strict=True)):
        if len(target.owner) != 2 or target.owner[0] != "shapes" or target.field in _UNBLURRED_SHAPE_FIELDS:
            continue
        alike = track.interpolation != "hermite" and all(k.value == track.keys[0].value for k in track.keys[1:])
        if alike or track.keys[0].kind() == "transform":
            continue  # (keys all alike: the same value at every time)
        rows = track_array(track, ts).reshape(len(frames), _SHUTTER_PROBES, -1)
        moved = np.nonzero(~np.all(rows == rows[:, :1], axis=(1, 2)))[0]
        if len(moved):
            name = f"{_owner_name(target.owner)}"
            return (
                f"animation.tracks[{j}]: {name}.{target.field} changes while the shutter is open (at frame {frames[int(moved[0])]}); "
                f"only a shape's transform is motion blurred: animate {name}.transform instead (e.g. a translate)"
            )
    return None
