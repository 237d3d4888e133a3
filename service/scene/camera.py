"""The pinhole camera: look-at placement and a vertical field of view.

The view matrix is the notes' ``M_v = R^{-1} T^{-1}``: translate the eye to
the origin, then rotate so that the gaze ``g`` maps to −z, the up vector
``t`` to +y and ``g × t`` to +x. The camera looks down −z in camera space.
The perspective projection is the notes' ``M_p`` with
``t = n·tan(fovY/2)``, ``r = aspect·t``, ``l = −r``, ``b = −t``.

Image conventions: pixel (0, 0) is the top-left corner, row 0 is the first
(top) row of the EXR, image right is camera +x and image up is camera +y.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator

from .animation import Shutter
from .types import ContractModel, Vec3


class Camera(ContractModel):
    eye: Vec3 = Field(description="camera position in world space (world units)")
    target: Vec3 = Field(description="point the camera looks at (world units); must differ from `eye`")
    up: Vec3 = Field(
        default=(0.0, 1.0, 0.0),
        description="world-space up direction: image up is its part perpendicular to `target - eye` "
        "(any length, not parallel to the viewing direction)",
    )
    fov: float = Field(
        gt=0.0,
        lt=180.0,
        description="vertical field of view in degrees, from the top to the bottom edge of the film; "
        "the horizontal one follows from width / height",
    )
    near: float = Field(
        default=1e-3, gt=0.0, description="near clip distance (world units) of the EXR's `worldToNDC` matrix only; rays are not clipped"
    )
    far: float = Field(
        default=1e4, gt=0.0, description="far clip distance (world units) of the EXR's `worldToNDC` matrix only; rays are not clipped"
    )
    shutter: Shutter | None = Field(
        default=None,
        description="motion blur's shutter interval, in frames relative to each frame (docs/animation.md); "
        "refused until motion blur is implemented, unless it opens and closes at once",
    )

    @model_validator(mode="after")
    def _check_frame(self) -> Camera:
        g = np.subtract(self.target, self.eye)
        if np.linalg.norm(g) < 1e-9:
            raise ValueError("target: must differ from eye")
        up = np.asarray(self.up, dtype=np.float64)
        if np.linalg.norm(up) < 1e-9:
            raise ValueError("up: must be a non-zero vector")
        if np.linalg.norm(np.cross(g, up)) < 1e-9 * np.linalg.norm(g) * np.linalg.norm(up):
            raise ValueError("up: must not be parallel to the viewing direction (target - eye)")
        if self.far <= self.near:
            raise ValueError("far: must be greater than near")
        return self

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Orthonormal (right, up, back) = (ĝ×t̂, t̂, −ĝ) in world space."""
        g = np.subtract(self.target, self.eye).astype(np.float64)
        g /= np.linalg.norm(g)
        right = np.cross(g, self.up)
        right /= np.linalg.norm(right)
        up = np.cross(right, g)
        return right, up, -g

    def view_matrix(self) -> np.ndarray:
        """World → camera: M_v = R^{-1} T^{-1} (the notes' view matrix)."""
        right, up, back = self.basis()
        r_inv = np.eye(4)
        r_inv[0, :3], r_inv[1, :3], r_inv[2, :3] = right, up, back
        t_inv = np.eye(4)
        t_inv[:3, 3] = -np.asarray(self.eye, dtype=np.float64)
        return r_inv @ t_inv

    def camera_to_world(self) -> np.ndarray:
        return np.linalg.inv(self.view_matrix())

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """The notes' perspective matrix M_p (OpenGL clip space, z_ndc in [-1, 1])."""
        n, f = self.near, self.far
        t = n * math.tan(math.radians(self.fov) / 2.0)
        r = aspect * t
        l, b = -r, -t
        return np.array(
            [
                [2 * n / (r - l), 0.0, (r + l) / (r - l), 0.0],
                [0.0, 2 * n / (t - b), (t + b) / (t - b), 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )

    def tan_half_fov(self) -> float:
        return math.tan(math.radians(self.fov) / 2.0)
