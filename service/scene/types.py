"""Scalar and vector field types shared by every part of the scene contract.

Every number in a scene is finite (no NaN, no infinity): `ContractModel`
forbids them for all plain float fields, and the vector types below check
each component. Unknown keys are rejected so that a typo (`"radious"`) is a
clear error instead of a silently ignored setting.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict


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


def _broadcast_scalar(value: Any) -> Any:
    # A single number stands for a grey colour: 0.5 == [0.5, 0.5, 0.5].
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (value, value, value)
    return value


Vec3 = Annotated[tuple[float, float, float], AfterValidator(_finite_components)]
"""A finite 3-vector (a point or a direction in world units)."""

RGB = Annotated[
    tuple[float, float, float],
    BeforeValidator(_broadcast_scalar),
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
