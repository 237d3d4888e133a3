"""Scalar and vector field types shared by every part of the scene contract.

Every number in a scene is finite (no NaN, no infinity): `ContractModel`
forbids them for all plain float fields, and the vector types below check
each component; a point or vector is also bounded by the limit
``max_coordinate``. Numbers are strict: `scene.validate_scene` validates in
pydantic's strict JSON mode, so ``"16"`` is not 16 and ``true`` is not 1 (an
integer where a float is expected is fine). Unknown keys are rejected so that a typo (`"radious"`) is a
clear error instead of a silently ignored setting.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, ValidationInfo, WithJsonSchema

from .limits import limits_of


class ContractModel(BaseModel):
    """Base of every scene model: strict about unknown keys and non-finite numbers."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=False, defer_build=True)


def _finite_components(value: tuple[float, ...]) -> tuple[float, ...]:
    for i, c in enumerate(value):
        if not math.isfinite(c):
            raise ValueError(f"[{i}]: must be a finite number")
    return value


def _non_negative_components(value: tuple[float, ...]) -> tuple[float, ...]:
    for i, c in enumerate(value):
        if c < 0.0:
            raise ValueError(f"[{i}]: must be >= 0")
    return value


def broadcast_scalar(value: Any) -> Any:
    """A single number stands for three: 0.5 == [0.5, 0.5, 0.5] (a grey colour, a uniform scale).

    A list comes back as a tuple: after a before-validator the value is checked as
    a Python object, and strict validation takes only a tuple for a tuple field.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (value, value, value)
    if isinstance(value, list):
        return tuple(value)
    return value


def _bounded_components(value: tuple[float, ...], info: ValidationInfo) -> tuple[float, ...]:
    bound = limits_of(info).max_coordinate
    for i, c in enumerate(value):
        if abs(c) > bound:
            raise ValueError(f"[{i}]: {c:g} is beyond the limit max_coordinate={bound} (world units)")
    return value


Vec3 = Annotated[tuple[float, float, float], AfterValidator(_finite_components), AfterValidator(_bounded_components)]
"""A finite 3-vector (a point or a direction in world units), each |component| <= ``max_coordinate``."""

BLACKBODY_KELVIN = (100.0, 100000.0)


def _number(value: Any, where: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: must be a finite number")
    if not lo <= value <= hi:
        raise ValueError(f"{where}: {value:g} must be in [{lo:g}, {hi:g}]")
    return float(value)


def spectral_emission(value: Any) -> Any:
    """``{"blackbody": K, "scale": Y}`` or ``{"spectrum": [[λ, v], ...], "scale": s}`` → linear RGB (`spectra`); else as is."""
    if not isinstance(value, dict):
        return broadcast_scalar(value)
    from . import spectra

    keys = set(value)
    scale = _number(value.get("scale", 1.0), "scale", 0.0, 1e9)
    if keys <= {"blackbody", "scale"} and "blackbody" in keys:
        return spectra.blackbody_rgb(_number(value["blackbody"], "blackbody", *BLACKBODY_KELVIN), scale)
    if keys <= {"spectrum", "scale"} and "spectrum" in keys:
        return spectra.emission_spectrum_rgb(_samples(value["spectrum"]), scale)
    raise ValueError('give an RGB triple, {"blackbody": kelvin, "scale": luminance} or {"spectrum": [[nm, value], ...], "scale": s}')


def spectral_reflectance(value: Any) -> Any:
    """``{"spectrum": [[λ, ρ], ...]}`` → linear RGB in [0, 1] under D65 (`spectra`); else as is."""
    if not isinstance(value, dict):
        return broadcast_scalar(value)
    from . import spectra

    if set(value) != {"spectrum"}:
        raise ValueError('give an RGB triple or {"spectrum": [[nm, reflectance], ...]} (reflectances in [0, 1])')
    return spectra.reflectance_spectrum_rgb(_samples(value["spectrum"]))


def _samples(value: Any) -> list:
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise ValueError("spectrum: give a list of [wavelength nm, value] pairs")
    for i, p in enumerate(value):
        for j, c in enumerate(p):
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                raise ValueError(f"spectrum[{i}][{j}]: must be a number")
    return value


_RGB_SCHEMA = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_SPECTRUM_SCHEMA = {
    "type": "array",
    "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
    "minItems": 2,
    "description": "[wavelength nm, value] pairs, wavelengths increasing within 300–1000 nm",
}
_EMISSION_SCHEMA = {
    "anyOf": [
        {**_RGB_SCHEMA, "items": {"type": "number", "minimum": 0, "maximum": 1e20}},
        {"type": "number", "minimum": 0, "maximum": 1e20},
        {
            "type": "object",
            "properties": {"blackbody": {"type": "number"}, "scale": {"type": "number", "minimum": 0}},
            "required": ["blackbody"],
            "additionalProperties": False,
        },
        {
            "type": "object",
            "properties": {"spectrum": _SPECTRUM_SCHEMA, "scale": {"type": "number", "minimum": 0}},
            "required": ["spectrum"],
            "additionalProperties": False,
        },
    ]
}
_REFLECTANCE_SCHEMA = {
    "anyOf": [
        _RGB_SCHEMA,
        {"type": "number", "minimum": 0, "maximum": 1},
        {"type": "object", "properties": {"spectrum": _SPECTRUM_SCHEMA}, "required": ["spectrum"], "additionalProperties": False},
    ]
}

RGB = Annotated[
    tuple[float, float, float],
    BeforeValidator(broadcast_scalar),
    AfterValidator(_finite_components),
    AfterValidator(_non_negative_components),
]
"""A linear-RGB triple, each component finite and >= 0; a single number means grey."""


def _unit_interval(value: tuple[float, ...]) -> tuple[float, ...]:
    for i, c in enumerate(value):
        if c > 1.0:
            raise ValueError(f"[{i}]: must be <= 1 (a reflectance cannot exceed 1)")
    return value


# The most an emission's component may be. The kernels carry radiance times throughput over a squared distance in
# float32 (at most ~3.4e38) and the light-selection table sums the lights' powers: a light of 1e308 became inf
# there (the table's probabilities NaN: the light dropped from the image) and crashed the step choice of a moving
# light (an int of inf). 1e20 leaves float32 ~1e18 of headroom, far above any physical light (the sun's radiance
# is ~2e7 W·m⁻²·sr⁻¹ per channel).
MAX_EMISSION = 1e20


def _bounded_emission(value: tuple[float, ...]) -> tuple[float, ...]:
    for i, c in enumerate(value):
        if c > MAX_EMISSION:
            raise ValueError(f"[{i}]: {c:.6g} is more than {MAX_EMISSION:.0e}, the most an emission may be")
    return value


Emission = Annotated[RGB, AfterValidator(_bounded_emission), BeforeValidator(spectral_emission), WithJsonSchema(_EMISSION_SCHEMA)]
"""An emitted radiance or intensity: linear RGB (each component >= 0 and at most 1e20; one number: grey), or a spectrum
converted to RGB when the scene is read: ``{"blackbody": kelvin, "scale": luminance}`` or
``{"spectrum": [[nm, value], ...], "scale": s}`` (`service.scene.spectra`; docs/surfaces.md)."""

Albedo = Annotated[RGB, AfterValidator(_unit_interval), BeforeValidator(spectral_reflectance), WithJsonSchema(_REFLECTANCE_SCHEMA)]
"""A reflectance: linear RGB, each component in [0, 1], or a reflectance spectrum ``{"spectrum": [[nm, ρ], ...]}``
(0 <= ρ <= 1) converted to RGB under D65 when the scene is read (`service.scene.spectra`)."""


SHA256 = re.compile(r"^[0-9a-f]{64}$")


def _sha256(value: str) -> str:
    if not SHA256.match(value):
        raise ValueError("must be a lowercase hex sha256 (64 characters)")
    return value


Sha256 = Annotated[str, AfterValidator(_sha256)]
"""The content address of an uploaded asset."""


def external_format(file: str | None, asset: str | None, format: str | None, allowed: tuple[str, ...]) -> str | None:
    """The format of a file or asset a scene names: as given, or from the file's suffix.

    Raises with the sub-field named: an asset needs ``format``; a file whose
    suffix is not one of ``allowed`` needs it too; an empty file name or one with a NUL
    (no path can hold one: the CLI's reader raised ValueError, a traceback) is refused.
    """
    if file is not None and (not file or "\x00" in file):
        raise ValueError("file: must be a non-empty path without NUL characters")
    if format is not None:
        return format

    def either(names):
        return ", ".join(names[:-1]) + f" or {names[-1]}"

    if asset is not None:
        raise ValueError(f"format: is required with asset ({either(allowed)})")
    if file is not None:
        suffix = file.rsplit(".", 1)[-1].lower() if "." in file else ""
        if suffix not in allowed:
            raise ValueError(f"file: must end in {either(['.' + a for a in allowed])}, or give format")
        return suffix
    return None
