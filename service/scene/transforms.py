"""Object-to-world transforms.

A transform is a list of steps applied to the object in the order written:
`[{"scale": 2}, {"rotate_y": 30}, {"translate": [0, 1, 0]}]` scales first,
then rotates, then translates, i.e. ``M = T · R_y · S`` acting on column
vectors ``p_world = M @ [x, y, z, 1]``. The matrices are the usual homogeneous
ones (translation, scale, right-handed rotations about x, y, z by an angle in degrees,
counter-clockwise looking down the axis: Marschner & Shirley, Fundamentals of Computer
Graphics, §7.1). A step
may also be a full row-major 4×4 ``matrix``.

Normals do not transform with ``M`` when the scale is not uniform; they take
the inverse transpose of its upper 3×3 (``normal_matrix``), which keeps them
perpendicular to the transformed surface.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Discriminator, Field, Tag, ValidationInfo

from .limits import limits_of
from .types import ContractModel, Vec3, broadcast_scalar


def translation(d: tuple[float, float, float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = d
    return m


def scaling(s: tuple[float, float, float]) -> np.ndarray:
    return np.diag([s[0], s[1], s[2], 1.0])


def rotation(axis: str, degrees: float) -> np.ndarray:
    t = math.radians(degrees)
    c, s = math.cos(t), math.sin(t)
    m = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    # R_x, R_y, R_z: the plane (i, j) rotates by +t (x: (y, z), y: (z, x), z: (x, y)).
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def _nonzero_scale(value: tuple[float, float, float]) -> tuple[float, float, float]:
    if any(abs(c) < 1e-12 for c in value):
        raise ValueError("scale factors must be non-zero (a zero scale flattens the object)")
    return value


class Translate(ContractModel):
    translate: Vec3 = Field(description="offset added to every point (world units)")


class Scale(ContractModel):
    scale: Annotated[Vec3, BeforeValidator(broadcast_scalar), AfterValidator(_nonzero_scale)] = Field(
        description="per-axis factors, or one number for a uniform scale"
    )


class RotateX(ContractModel):
    rotate_x: float = Field(description="degrees about the x axis")


class RotateY(ContractModel):
    rotate_y: float = Field(description="degrees about the y axis")


class RotateZ(ContractModel):
    rotate_z: float = Field(description="degrees about the z axis")


def _invertible_affine(rows: tuple) -> tuple:
    m = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(m)):
        raise ValueError("matrix entries must be finite numbers")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("the last row must be [0, 0, 0, 1] (affine transforms only)")
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        raise ValueError("matrix is singular (its upper 3x3 has zero determinant)")
    return rows


Row4 = tuple[float, float, float, float]


class Matrix(ContractModel):
    matrix: Annotated[tuple[Row4, Row4, Row4, Row4], AfterValidator(_invertible_affine)] = Field(
        description="row-major 4x4 affine matrix applied to column vectors"
    )


_STEP_KINDS = ("translate", "scale", "rotate_x", "rotate_y", "rotate_z", "matrix")


def _step_kind(value) -> str | None:
    if isinstance(value, dict):
        keys = [k for k in _STEP_KINDS if k in value]
        return keys[0] if len(keys) == 1 else None
    for kind, cls in zip(_STEP_KINDS, (Translate, Scale, RotateX, RotateY, RotateZ, Matrix), strict=False):
        if isinstance(value, cls):
            return kind
    return None


TransformStep = Annotated[
    Annotated[Translate, Tag("translate")]
    | Annotated[Scale, Tag("scale")]
    | Annotated[RotateX, Tag("rotate_x")]
    | Annotated[RotateY, Tag("rotate_y")]
    | Annotated[RotateZ, Tag("rotate_z")]
    | Annotated[Matrix, Tag("matrix")],
    Discriminator(
        _step_kind,
        custom_error_type="transform_step",
        custom_error_message="a transform step has exactly one of translate, scale, rotate_x, rotate_y, rotate_z, matrix",
    ),
]


def step_matrix(step: TransformStep) -> np.ndarray:
    if isinstance(step, Translate):
        return translation(step.translate)
    if isinstance(step, Scale):
        return scaling(step.scale)
    if isinstance(step, RotateX):
        return rotation("x", step.rotate_x)
    if isinstance(step, RotateY):
        return rotation("y", step.rotate_y)
    if isinstance(step, RotateZ):
        return rotation("z", step.rotate_z)
    return np.asarray(step.matrix, dtype=np.float64)


def compose(steps: list[TransformStep] | None) -> np.ndarray:
    """The 4×4 object-to-world matrix of a list of steps (identity for none)."""
    m = np.eye(4)
    for step in steps or []:
        m = step_matrix(step) @ m
    return m


def _bounded_composition(steps: list, info: ValidationInfo) -> list:
    """The composed matrix stays within ``max_coordinate``: 100 steps of scale 1e6 are not a transform."""
    bound = limits_of(info).max_coordinate
    with np.errstate(all="ignore"):
        m = compose(steps)
    worst = float(np.max(np.abs(m))) if np.all(np.isfinite(m)) else math.inf
    if worst > bound:
        raise ValueError(f"the steps compose to a matrix entry of {worst:g}, beyond the limit max_coordinate={bound}")
    return steps


MAX_TRANSFORM_STEPS = 1024
"""Steps of one transform: a million of them (~60 MB of JSON) took the API 97 s and 3.5 GiB to accept."""

Transform = Annotated[list[TransformStep], Field(max_length=MAX_TRANSFORM_STEPS), AfterValidator(_bounded_composition)]
"""Transform steps (at most ``MAX_TRANSFORM_STEPS``), applied in order; their composed matrix's entries are bounded by
``max_coordinate``."""


def normal_matrix(m: np.ndarray) -> np.ndarray:
    """mat3(transpose(inverse(M))): the matrix that keeps normals perpendicular."""
    return np.linalg.inv(m[:3, :3]).T


def transform_points(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    out = p @ m[:3, :3].T
    out += m[:3, 3]  # (in place: the same sums, without a second array the size of the points)
    return out


def transform_normals(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    out = n @ normal_matrix(m).T
    length = np.linalg.norm(out, axis=-1, keepdims=True)
    return out / np.maximum(length, 1e-30)
