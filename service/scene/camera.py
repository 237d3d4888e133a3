"""The camera: look-at placement, and a perspective, thin-lens or orthographic projection.

``type``:

* ``perspective`` (the default) a pinhole: ``fov`` degrees along ``fov_axis``
  (``y``, the default: top to bottom edge; ``x``: left to right; ``diagonal``;
  ``smaller`` / ``larger``: of width and height, as Mitsuba 3's ``fov_axis``).
* ``thin_lens``   the pinhole's frame with a lens of ``aperture_radius`` (world
  units) focused at ``focus_distance`` along the viewing direction, or on the
  point ``focus_on`` (its distance along the viewing direction): depth of field.
  A point at distance z is spread over a circle of angular diameter
  2·aperture_radius·|z − focus_distance| / (z·focus_distance). Mitsuba 3's
  ``thinlens``.
* ``orthographic`` a parallel projection: every ray travels along the viewing
  direction from a film rectangle centred on ``eye``, ``film_width`` ×
  ``film_height`` world units (give one; the other follows from the image's
  aspect), or ``scale``: Mitsuba 3's ``orthographic`` with a uniform to_world
  scale s, whose film is 2s wide. No ``fov``.

The view matrix is ``M_v = R^{-1} T^{-1}`` (Marschner & Shirley, Fundamentals of Computer Graphics, §7.1.3): translate the eye to
the origin, then rotate so that the gaze ``g`` maps to −z, the up vector
``t`` to +y and ``g × t`` to +x. The camera looks down −z in camera space.
The perspective projection is OpenGL's ``M_p`` (glFrustum) with
``t = n·tan(fovY/2)``, ``r = aspect·t``, ``l = −r``, ``b = −t``.

Image conventions: pixel (0, 0) is the top-left corner, row 0 is the first
(top) row of the EXR, image right is camera +x and image up is camera +y.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from .animation import Shutter
from .types import ContractModel, Vec3

FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")


def tan_half_fov_y(fov_deg: float, axis: str, aspect: float) -> float:
    """tan(fov_y / 2) for a field of view of fov_deg degrees along `axis` of a film of aspect
    width / height (y: tan(fov/2); x: that / aspect; diagonal: that / sqrt(1 + aspect²);
    smaller / larger: x or y, whichever side of the film is the smaller / larger)."""
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov: must be in (0, 180) degrees, got {fov_deg}")
    if not aspect > 0.0:
        raise ValueError(f"aspect: must be > 0, got {aspect}")
    t = math.tan(math.radians(fov_deg) / 2.0)
    if axis == "smaller":
        axis = "x" if aspect < 1.0 else "y"
    elif axis == "larger":
        axis = "x" if aspect > 1.0 else "y"
    if axis == "y":
        return t
    if axis == "x":
        return t / aspect
    if axis == "diagonal":
        return t / math.sqrt(1.0 + aspect * aspect)
    raise ValueError(f"fov_axis: must be one of {', '.join(FOV_AXES)}, got {axis!r}")


class Camera(ContractModel):
    eye: Vec3 = Field(description="camera position in world space (world units)")
    target: Vec3 = Field(description="point the camera looks at (world units); must differ from `eye`")
    up: Vec3 = Field(
        default=(0.0, 1.0, 0.0),
        description="world-space up direction: image up is its part perpendicular to `target - eye` "
        "(any length, not parallel to the viewing direction)",
    )
    type: Literal["perspective", "thin_lens", "orthographic"] = Field(
        default="perspective", description="`perspective` (a pinhole), `thin_lens` (depth of field) or `orthographic` (parallel rays)"
    )
    fov: float | None = Field(
        default=None,
        gt=0.0,
        lt=180.0,
        description="field of view in degrees along `fov_axis` (by default vertical: from the top to the bottom edge of the film; "
        "the horizontal one follows from width / height); required by perspective and thin_lens, not taken by orthographic",
    )
    fov_axis: Literal["x", "y", "diagonal", "smaller", "larger"] = Field(
        default="y", description="the film axis `fov` spans: x (width), y (height), diagonal, or the smaller / larger of width and height"
    )
    aperture_radius: float | None = Field(
        default=None, ge=0.0, le=1.0e6, description="thin_lens: the lens radius in world units (0: a pinhole)"
    )
    focus_distance: float | None = Field(
        default=None,
        gt=0.0,
        description="thin_lens: distance in world units from the lens, along the viewing direction, of the plane in focus; "
        "give this or `focus_on`",
    )
    focus_on: Vec3 | None = Field(
        default=None, description="thin_lens: a point (world units) to focus on: the plane in focus passes through it"
    )
    film_width: float | None = Field(
        default=None, gt=0.0, description="orthographic: the film's width in world units (the height follows from the aspect)"
    )
    film_height: float | None = Field(
        default=None, gt=0.0, description="orthographic: the film's height in world units (the width follows from the aspect)"
    )
    scale: float | None = Field(
        default=None, gt=0.0, description="orthographic: Mitsuba's to_world scale s: the film is 2·s world units wide"
    )
    shift: tuple[float, float] = Field(
        default=(0.0, 0.0),
        description="perspective and thin_lens: the film's shift in its own plane (an architect's shift lens), as "
        "fractions (x, y) of the film's width and height: +x moves the view right, +y up (an off-axis frustum; "
        "Mitsuba's principal_point_offset_x / _y is (x, -y)); each within [-4, 4]",
    )
    near: float = Field(
        default=1e-3,
        gt=0.0,
        description="near clip distance (world units): camera rays start on the plane this far along the viewing "
        "direction (Mitsuba's near_clip), so geometry nearer is not seen (bdpt: not clipped); also the EXR's `worldToNDC` "
        "near plane",
    )
    far: float = Field(
        default=1e4, gt=0.0, description="far clip distance (world units) of the EXR's `worldToNDC` matrix only; rays are not clipped"
    )
    shutter: Shutter | None = Field(
        default=None,
        description="motion blur's shutter interval, in frames relative to each frame (docs/animation.md); "
        "while it is open the camera, moving spheres, ellipsoids, disks and triangle shapes, moving emitters and keyed "
        "lights blur (path, bdpt and volume integrators: the volume's grid holds still; photon: one time per pass)",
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
        ortho = self.type == "orthographic"
        if ortho and self.fov is not None:
            raise ValueError("fov: an orthographic camera has none (give film_width, film_height or scale)")
        if not ortho and self.fov is None:
            raise ValueError(f"fov: is required by a {self.type} camera")
        sizes = [n for n in ("film_width", "film_height", "scale") if getattr(self, n) is not None]
        if ortho and len(sizes) != 1:
            raise ValueError("give exactly one of film_width, film_height or scale (an orthographic camera's film)")
        if not ortho and sizes:
            raise ValueError(f"{sizes[0]}: only an orthographic camera takes it")
        if not all(math.isfinite(v) and abs(v) <= 4.0 for v in self.shift):
            raise ValueError(f"shift: each component must be finite and within [-4, 4], got {list(self.shift)}")
        if ortho and any(self.shift):
            raise ValueError("shift: an orthographic camera takes none (perspective and thin_lens only)")
        lens = [n for n in ("aperture_radius", "focus_distance", "focus_on") if getattr(self, n) is not None]
        if self.type == "thin_lens":
            if self.aperture_radius is None:
                raise ValueError("aperture_radius: is required by a thin_lens camera")
            if (self.focus_distance is None) == (self.focus_on is None):
                raise ValueError("give exactly one of focus_distance or focus_on (a thin_lens camera)")
            if self.focus_on is not None and not self.focus_depth() > 1e-9:
                raise ValueError("focus_on: must lie in front of the camera")
        elif lens:
            raise ValueError(f"{lens[0]}: only a thin_lens camera takes it")
        return self

    def focus_depth(self) -> float:
        """The thin lens's focus distance along the viewing direction."""
        if self.focus_distance is not None:
            return float(self.focus_distance)
        g = np.subtract(self.target, self.eye).astype(np.float64)
        focus = np.asarray(self.focus_on, np.float64)
        return float(np.dot(focus - np.asarray(self.eye, np.float64), g / np.linalg.norm(g)))

    def film_size(self, aspect: float) -> tuple[float, float]:
        """The orthographic film's (width, height) in world units, for an image of aspect width / height."""
        if self.film_width is not None:
            return self.film_width, self.film_width / aspect
        if self.film_height is not None:
            return self.film_height * aspect, self.film_height
        w = 2.0 * float(self.scale or 1.0)
        return w, w / aspect

    def pixel_span(self, width: int, height: int) -> tuple[float, float]:
        """(a, b): one pixel of a width × height film spans a·d + b world units at distance d in front of
        the camera: a pinhole's or thin lens's 2·tan(fov_y/2)/height per unit distance, an orthographic
        camera's film height / height at any distance."""
        aspect = width / height
        if self.type == "orthographic":
            return 0.0, self.film_size(aspect)[1] / height
        assert self.fov is not None  # the validator requires it of every other type
        return 2.0 * tan_half_fov_y(self.fov, self.fov_axis, aspect) / height, 0.0

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Orthonormal (right, up, back) = (ĝ×t̂, t̂, −ĝ) in world space."""
        g = np.subtract(self.target, self.eye).astype(np.float64)
        g /= np.linalg.norm(g)
        right = np.cross(g, self.up)
        right /= np.linalg.norm(right)
        up = np.cross(right, g)
        return right, up, -g

    def view_matrix(self) -> np.ndarray:
        """World → camera: M_v = R^{-1} T^{-1} (the look-at view matrix)."""
        right, up, back = self.basis()
        r_inv = np.eye(4)
        r_inv[0, :3], r_inv[1, :3], r_inv[2, :3] = right, up, back
        t_inv = np.eye(4)
        t_inv[:3, 3] = -np.asarray(self.eye, dtype=np.float64)
        return r_inv @ t_inv

    def camera_to_world(self) -> np.ndarray:
        return np.linalg.inv(self.view_matrix())

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """The perspective matrix M_p (OpenGL's glFrustum: clip space, z_ndc in [-1, 1]); for an
        orthographic camera OpenGL's glOrtho (the film rectangle to [-1, 1]²)."""
        n, f = self.near, self.far
        if self.type == "orthographic":
            w, h = self.film_size(aspect)
            return np.array(
                [
                    [2.0 / w, 0.0, 0.0, 0.0],
                    [0.0, 2.0 / h, 0.0, 0.0],
                    [0.0, 0.0, -2.0 / (f - n), -(f + n) / (f - n)],
                    [0.0, 0.0, 0.0, 1.0],
                ]
            )
        t = n * self.tan_half_fov(aspect)
        r = aspect * t
        # the shifted film's window on the near plane: [-r, r] x [-t, t] moved by (2 shift_x r, 2 shift_y t)
        dx, dy = 2.0 * self.shift[0] * r, 2.0 * self.shift[1] * t
        l, r, b, t = -r + dx, r + dx, -t + dy, t + dy
        return np.array(
            [
                [2 * n / (r - l), 0.0, (r + l) / (r - l), 0.0],
                [0.0, 2 * n / (t - b), (t + b) / (t - b), 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )

    def tan_half_fov(self, aspect: float = 1.0) -> float:
        """tan(fov_y / 2): the vertical half-angle, whichever axis `fov` spans (worker/camera_fov.py)."""
        return tan_half_fov_y(float(self.fov or 0.0), self.fov_axis, aspect)
