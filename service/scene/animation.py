"""Animation: a frame range and keyframe tracks; a still is a one-frame animation.

```json
"animation": {
  "start": 1, "end": 24, "step": 1, "fps": 24,
  "tracks": [
    {"target": "camera.eye", "interpolation": "cubic",
     "keys": [{"frame": 1, "value": [0, 0, 3.9]}, {"frame": 12, "value": [0.5, 0.2, 2]}, {"frame": 24, "value": [0, 0, 1]}]},
    {"target": "shapes[3].transform", "interpolation": "linear",
     "keys": [{"frame": 1, "value": {"translate": [0, 0, 0]}},
              {"frame": 24, "value": {"translate": [0, 1, 0], "rotate": [0, 0.7071068, 0, 0.7071068]}}]},
    {"target": "materials.red.reflectance", "interpolation": "step",
     "keys": [{"frame": 1, "value": [0.6, 0.05, 0.05]}, {"frame": 13, "value": [0.05, 0.05, 0.6]}]}
  ]
}
```

The frames are ``start, start + step, …`` up to ``end`` (inclusive), in the
scene's frame numbers; ``fps`` says how fast they play. A **track** names one
field of the scene by its path (``target``) and gives its value at some frames
(``keys``, in increasing frame order; a key's frame may lie outside the range
and may be fractional). At any time the field takes the value that
``interpolation`` reads off the keys (`interpolation`): ``step``, ``linear``,
``cubic`` (the natural cubic spline: value, first and second derivative
continuous) or ``catmull_rom`` (through every key, first derivative
continuous). Before the first key and after the last a track holds that key's
value.

Targets (see `timeline`): ``camera.<field>`` (``eye``, ``target``, ``up``,
``fov``, and any other number or vector field the camera has);
``shapes[i].<field>`` (``transform``, ``emission``, a sphere's ``center`` and
``radius``, …) and ``shapes[i].material.<field>`` for an inline material;
``lights[i].<field>`` (``position``, ``intensity``, ``radiance``);
``materials.<name>.<field>`` (``reflectance``, ``ior``, ``tint``, …). A track
sets a number field from number keys, a vector or colour field from lists of as
many numbers, and a shape's ``transform`` from transform keys:
``{"translate", "rotate", "scale"}`` (each optional; applied scale first, then
rotate, then translate; ``rotate`` is a quaternion ``[x, y, z, w]``) or
``{"matrix": 4×4}``; the evaluated transform replaces the shape's own. A
transform's rotation is interpolated by quaternion slerp (shortest path; held
under ``step``), its translation and scale by the track's interpolation; a
matrix key is split into translation, rotation and stretch first (polar
decomposition) and interpolated the same way.

Every frame's noise is its own: frame k renders with the sample seed
`timeline.frame_seed` (a hash of ``integrator.seed`` and k), unless
``static_noise`` asks for the same noise (the seed as written) on every frame.

The evaluated scene at frame k (`timeline.scene_at`) is a still scene: every
track set to its value at k, ``integrator.seed`` set to the frame's seed, and
this block reduced to that one frame, with no tracks and ``static_noise`` true
(its seed is already the frame's), so evaluating it again changes nothing and
its render is frame k's.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Discriminator, Field, Tag, ValidationInfo, model_validator

from .interpolation import MODES
from .limits import limits_of
from .transforms import Row4, _invertible_affine
from .types import ContractModel, Vec3, broadcast_scalar

Interpolation = Literal["step", "linear", "cubic", "catmull_rom", "hermite"]
assert tuple(Interpolation.__args__) == MODES  # type: ignore[attr-defined]


def _finite(values: tuple[float, ...]) -> tuple[float, ...]:
    for i, c in enumerate(values):
        if not np.isfinite(c):
            raise ValueError(f"[{i}]: must be a finite number")
    return values


def _unit_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    # the squared length as the interpolations compute it: one that overflows (components ~1e155 and up) would
    # normalise to NaN and be refused later by a message naming no field
    with np.errstate(over="ignore"):
        squared = float(np.dot(q, q))
    if not squared > 1e-12:
        raise ValueError("rotate: a rotation quaternion [x, y, z, w] must be non-zero (it is normalised)")
    if not np.isfinite(squared):
        raise ValueError("rotate: a rotation quaternion's squared length overflows (give it with components of about 1)")
    return q


def _nonzero_scale(s: tuple[float, float, float]) -> tuple[float, float, float]:
    if any(abs(c) < 1e-12 for c in s):
        raise ValueError("scale: factors must be non-zero (a zero scale flattens the object)")
    return s


Quaternion = Annotated[tuple[float, float, float, float], AfterValidator(_finite), AfterValidator(_unit_quaternion)]


class TransformKey(ContractModel):
    """A shape's transform at a key: scale, then rotate, then translate (glTF's TRS), or a matrix."""

    translate: Vec3 | None = Field(default=None, description="offset added to every point (world units); none: no offset")
    rotate: Quaternion | None = Field(
        default=None, description="rotation as a quaternion [x, y, z, w] (glTF's order; normalised, any non-zero length); none: no rotation"
    )
    scale: Annotated[Vec3, BeforeValidator(broadcast_scalar), AfterValidator(_nonzero_scale)] | None = Field(
        default=None, description="per-axis factors, or one number for a uniform scale; none: 1"
    )
    matrix: Annotated[tuple[Row4, Row4, Row4, Row4], AfterValidator(_invertible_affine)] | None = Field(
        default=None,
        description="instead of translate, rotate and scale: a row-major 4x4 affine matrix (interpolated through its polar decomposition)",
    )

    @model_validator(mode="after")
    def _one_form(self) -> TransformKey:
        if self.matrix is not None and (self.translate is not None or self.rotate is not None or self.scale is not None):
            raise ValueError("matrix: give either matrix or translate/rotate/scale, not both")
        return self


Vector = Annotated[list[float], Field(min_length=2, max_length=16), AfterValidator(_finite)]


MAX_QUATERNION_RATE = 1e6  # a unit quaternion's components change by 2 at most: faster rates are no rotation


def _quaternion_rate(rate: tuple[float, ...]) -> tuple[float, ...]:
    # huge finite rates overflowed the hermite quaternion (to inf, then NaN) between keys: a message naming no field
    for i, c in enumerate(rate):
        if abs(c) > MAX_QUATERNION_RATE:
            raise ValueError(f"[{i}]: {c:g} is beyond {MAX_QUATERNION_RATE:g} per frame (a quaternion's components lie in [-1, 1])")
    return rate


class TransformTangent(ContractModel):
    """A transform key's tangent under ``hermite``: the rate of change of each part, per frame (none: 0)."""

    translate: Annotated[Vec3, AfterValidator(_finite)] | None = Field(
        default=None, description="d translate / d frame (world units per frame)"
    )
    rotate: Annotated[tuple[float, float, float, float], AfterValidator(_finite), AfterValidator(_quaternion_rate)] | None = Field(
        default=None,
        description=f"d rotate / d frame: the rate of the quaternion's [x, y, z, w] components per frame (at most {MAX_QUATERNION_RATE:g})",
    )
    scale: Annotated[Vec3, AfterValidator(_finite)] | None = Field(default=None, description="d scale / d frame, per axis")


def _value_kind(v) -> str | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return "number"
    if isinstance(v, (list, tuple)):
        return "vector"
    if isinstance(v, (dict, TransformKey, TransformTangent)):
        return "transform"
    return None


KeyValue = Annotated[
    Annotated[float, Tag("number")] | Annotated[Vector, Tag("vector")] | Annotated[TransformKey, Tag("transform")],
    Discriminator(
        _value_kind,
        custom_error_type="key_value",
        custom_error_message="a key's value is a number, a list of numbers, or a transform object",
    ),
]


TangentValue = Annotated[
    Annotated[float, Tag("number")] | Annotated[Vector, Tag("vector")] | Annotated[TransformTangent, Tag("transform")],
    Discriminator(
        _value_kind,
        custom_error_type="key_tangent",
        custom_error_message="a tangent is a number, a list of numbers, or a transform-tangent object, like the key's value",
    ),
]


class Key(ContractModel):
    frame: float = Field(
        ge=-1_000_000,
        le=1_000_000,
        description="the time of this key, in the scene's frame numbers (may be fractional or outside the range)",
    )
    value: KeyValue = Field(
        description="the target's value at this frame: a number, a list of numbers (a vector or colour), "
        "or for a shape's transform an object of translate/rotate/scale or matrix"
    )
    in_tangent: TangentValue | None = Field(
        default=None,
        description="hermite tracks only: the value's rate of change (per frame) arriving at this key; "
        "for a transform an object of translate/rotate/scale rates",
    )
    out_tangent: TangentValue | None = Field(
        default=None, description="hermite tracks only: the value's rate of change (per frame) leaving this key"
    )

    def kind(self) -> str:
        return _value_kind(self.value) or "number"


class Track(ContractModel):
    target: str = Field(
        min_length=1,
        max_length=300,
        description="the field this track animates, by its path in the scene: `camera.eye`, `shapes[3].transform`, "
        "`lights[0].intensity`, `materials.red.reflectance`, `shapes[2].material.ior`",
    )
    interpolation: Interpolation = Field(
        default="linear",
        description="how values between keys are read: `step` (hold the last key), `linear`, `cubic` (natural cubic spline: "
        "value, first and second derivative continuous), `catmull_rom` (through the keys, first derivative continuous) "
        "or `hermite` (each key's own in_tangent and out_tangent: glTF's CUBICSPLINE); "
        "rotations are slerped (held under `step`; under `hermite` the quaternion's cubic, normalised)",
    )
    keys: list[Key] = Field(min_length=1, description="the keyframes, in strictly increasing frame order")

    @model_validator(mode="after")
    def _ordered_keys(self) -> Track:
        for i in range(1, len(self.keys)):
            if not self.keys[i].frame > self.keys[i - 1].frame:
                raise ValueError(
                    f"keys[{i}].frame: {self.keys[i].frame:g} is not after keys[{i - 1}].frame {self.keys[i - 1].frame:g} "
                    "(keys are in strictly increasing frame order)"
                )
        first = self.keys[0]
        for i, key in enumerate(self.keys[1:], 1):
            if key.kind() != first.kind():
                raise ValueError(f"keys[{i}].value: is a {key.kind()} but keys[0].value is a {first.kind()} (a track's keys are alike)")
            if key.kind() == "vector" and len(key.value) != len(first.value):  # type: ignore[arg-type]
                raise ValueError(
                    f"keys[{i}].value: has {len(key.value)} components but keys[0].value has {len(first.value)}"  # type: ignore[arg-type]
                )
        self._check_tangents()
        return self

    def _check_tangents(self) -> None:
        hermite = self.interpolation == "hermite"
        for i, key in enumerate(self.keys):
            for name in ("in_tangent", "out_tangent"):
                tangent = getattr(key, name)
                if not hermite:
                    if tangent is not None:
                        raise ValueError(f"keys[{i}].{name}: only a hermite track takes tangents (this one is {self.interpolation})")
                    continue
                if tangent is None:
                    raise ValueError(f"keys[{i}].{name}: a hermite track needs every key's in_tangent and out_tangent")
                kind = _value_kind(tangent)
                if kind != key.kind():
                    raise ValueError(f"keys[{i}].{name}: is a {kind} but the key's value is a {key.kind()}")
                if kind == "vector" and len(tangent) != len(key.value):  # type: ignore[arg-type]
                    raise ValueError(f"keys[{i}].{name}: has {len(tangent)} components, the value {len(key.value)}")  # type: ignore[arg-type]
                if kind == "transform" and key.value.matrix is not None:  # type: ignore[union-attr]
                    raise ValueError(f"keys[{i}].value: a hermite track's transform keys are translate/rotate/scale, not a matrix")

    def times(self) -> np.ndarray:
        return np.array([k.frame for k in self.keys], dtype=np.float64)


class Animation(ContractModel):
    start: int = Field(default=1, ge=-1_000_000, le=1_000_000, description="the first frame (the scene's frame numbers)")
    end: int = Field(default=1, ge=-1_000_000, le=1_000_000, description="the last frame, inclusive (>= start)")
    step: int = Field(default=1, ge=1, description="render every step-th frame from start: start, start + step, … up to end")
    fps: float = Field(default=24.0, gt=0.0, le=1000.0, description="frames per second when the sequence plays")
    static_noise: bool = Field(
        default=False,
        description="the same noise on every frame (the seed as written); false: each frame's seed is a hash of the seed and the frame",
    )
    tracks: list[Track] = Field(default_factory=list, description="keyframe tracks, each animating one field of the scene")

    @model_validator(mode="after")
    def _range(self, info: ValidationInfo) -> Animation:
        limits = limits_of(info)
        if self.end < self.start:
            raise ValueError(f"end: {self.end} is before start {self.start}")
        if self.frame_count() > limits.max_frames:
            raise ValueError(f"end: {self.frame_count()} frames exceed the limit max_frames={limits.max_frames}")
        keys = sum(len(t.keys) for t in self.tracks)
        if keys > limits.max_animation_keys:
            raise ValueError(f"tracks: {keys} keys exceed the limit max_animation_keys={limits.max_animation_keys}")
        return self

    def frame_count(self) -> int:
        return (self.end - self.start) // self.step + 1

    def frames(self) -> range:
        """The frames a sequence renders, in order."""
        return range(self.start, self.end + 1, self.step)

    def is_still(self) -> bool:
        return not self.tracks and self.start == self.end


class Shutter(ContractModel):
    """When the camera's shutter is open, in frames relative to the frame: frame k sees times [k + open, k + close].

    A shutter that is open for a while (close > open) blurs what moves (docs/animation.md: the camera, spheres and
    triangle shapes, with the path integrator, followed through ``steps`` time steps; anything else that moves
    while it is open is refused by its field, so that no farm renders a sharp frame that was asked to be blurred).
    """

    open: float = Field(default=0.0, ge=-1.0, le=1.0, description="when the shutter opens, in frames relative to the frame (e.g. -0.25)")
    close: float = Field(default=0.0, ge=-1.0, le=1.0, description="when it closes, in frames relative to the frame (>= open; e.g. 0.25)")
    steps: int | None = Field(
        default=None,
        ge=2,
        le=64,
        description="motion blur's time steps per frame (2..64): the animation is evaluated at this many evenly spaced "
        "times over the open shutter and what moves goes linearly between consecutive steps (multi-segment linear "
        "motion blur; docs/animation.md). Default: chosen per frame, the fewest steps (2 for a linear motion, at most "
        "16) for which every moving shape's path stays within 1e-3 of its size of the chords (turns, cubic tracks); "
        "the camera chooses its own number of keys the same way (within 1e-3 radians of its look-at path, as seen "
        "from the eye); a value given here applies to the shapes and the camera",
    )

    @model_validator(mode="after")
    def _order(self) -> Shutter:
        if self.close < self.open:
            raise ValueError(f"close: {self.close:g} is before open {self.open:g}")
        return self
