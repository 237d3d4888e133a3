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

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, ValidationInfo

from .limits import limits_of


class ContractModel(BaseModel):
    """Base of every scene model: strict about unknown keys and non-finite numbers."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=False)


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


Albedo = Annotated[RGB, AfterValidator(_unit_interval)]
"""A reflectance: linear RGB, each component in [0, 1]."""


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
    suffix is not one of ``allowed`` needs it too.
    """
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
