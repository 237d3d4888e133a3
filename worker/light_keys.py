"""The point, spot and directional lights over an open shutter: their keyed state at times of the shutter.

A light whose track (``lights[i].position``, ``intensity``, a spot's ``target``, ``direction``, ``cutoff_angle``
or ``beam_width``, a directional light's ``direction``, ``irradiance`` or ``angular_radius``) changes while the
shutter is open is rendered from its state at the frame's K time steps, linear between them
(kernels/lights/light.cl: light_moving_point_light), as a moving shape is. `light_states` evaluates the lights'
tracks at any times (the steps, and the probes that choose K: worker/motion_blur.py auto_steps) without
evaluating or validating the rest of the scene; `light_bend` measures how far the chords between steps would
stray from those states.

A light's state is three rows (kernels/layout/lights.py: LIGHT_MOTION_POINT_ROWS): (position, outer angle),
(unit axis, inner angle), (intensity or irradiance, 0), the angles in radians (a spot's cutoff and beam width, a
directional light's angular radius; 0 otherwise), the axis a spot's or the direction a directional light travels.
"""

from __future__ import annotations

import math

import numpy as np

from kernels.layout import lights as layout
from service.scene import Scene
from service.scene.lights import DirectionalLight, PointLight, SpotLight
from service.scene.shutter_keys import shutter_times
from service.scene.timeline import targets_of, track_array

POINT_ROWS = layout.MOTION_ROWS["LIGHT_MOTION_POINT_ROWS"]


def keyed_lights(scene: Scene) -> list[int]:
    """The indices (in ``scene.lights``) of the point, spot and directional lights that a track animates."""
    if scene.animation is None or not scene.animation.tracks:
        return []
    owners = {t.owner[1] for t in targets_of(scene)[0] if t.owner[0] == "lights" and len(t.owner) == 2}
    return [i for i in sorted(owners) if isinstance(scene.lights[i], (PointLight, SpotLight, DirectionalLight))]


def record_order(scene: Scene) -> list[int]:
    """The indices of the point, then spot, then directional lights: the order of their light records
    (worker/scene_compile.py: _lights)."""
    return [i for kind in (PointLight, SpotLight, DirectionalLight) for i, x in enumerate(scene.lights) if isinstance(x, kind)]


def _state(light, fallback_axis: np.ndarray) -> np.ndarray:
    """(3, 4) float64: one light's rows (the module's docstring); an axis of zero length (a spot's target passing
    through its position between the validated ends) keeps ``fallback_axis``."""
    out = np.zeros((POINT_ROWS, 4))
    if isinstance(light, DirectionalLight):
        axis = np.asarray(light.direction, np.float64)
        out[0, 3] = math.radians(light.angular_radius)
        le = light.irradiance
    else:
        out[0, :3] = light.position
        le = light.intensity
        axis = np.array([0.0, 0.0, 1.0])
        if isinstance(light, SpotLight):
            axis = (
                np.asarray(light.direction, np.float64)
                if light.direction is not None
                else np.asarray(light.target, np.float64) - np.asarray(light.position, np.float64)
            )
            out[0, 3], out[1, 3] = math.radians(light.cutoff_angle), math.radians(light.beam())
    n = float(np.linalg.norm(axis))
    out[1, :3] = axis / n if n > 1e-12 else fallback_axis
    out[2, :3] = le
    return out


def light_states(scene: Scene, u, lights: list[int]) -> np.ndarray:
    """(len(u), len(lights), 3, 4) float64: the states of the lights ``lights`` (indices in ``scene.lights``) at the
    fractions ``u`` of the frame's shutter, from their own tracks (each track once over all the times, each light's
    rows at all the times at once: `_states`; a light without tracks holds its state)."""
    assert scene.animation is not None
    targets, _ = targets_of(scene)
    ts = shutter_times(scene, np.asarray(u, np.float64))
    wanted = set(lights)
    fields: dict[int, dict[str, np.ndarray]] = {i: {} for i in lights}
    for track, target in zip(scene.animation.tracks, targets, strict=True):
        if target.owner[0] == "lights" and len(target.owner) == 2 and target.owner[1] in wanted:
            fields[target.owner[1]][target.field] = track_array(track, ts)
    out = np.zeros((len(ts), len(lights), POINT_ROWS, 4))
    for j, i in enumerate(lights):
        out[:, j] = _states(scene.lights[i], fields[i], len(ts))
    return out


def _states(light, keyed: dict[str, np.ndarray], n: int) -> np.ndarray:
    """(n, 3, 4) float64: `_state`'s rows of ``light`` at n times, its fields ``keyed`` (name: (n, c) the track's
    values there) replacing its own (the same operations as `_state` on each time's light, element-wise: an axis
    of zero length keeps the frame's)."""

    def field(name: str) -> np.ndarray:  # (n, c)
        if name in keyed:
            return keyed[name]
        return np.broadcast_to(np.atleast_1d(np.asarray(getattr(light, name), np.float64)), (n, np.size(getattr(light, name))))

    out = np.zeros((n, POINT_ROWS, 4))
    if isinstance(light, DirectionalLight):
        axis = field("direction")
        out[:, 0, 3] = np.radians(field("angular_radius")[:, 0])
        le = field("irradiance")
    else:
        out[:, 0, :3] = field("position")
        le = field("intensity")
        axis = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n, 3))
        if isinstance(light, SpotLight):
            axis = field("direction") if "direction" in keyed or light.direction is not None else field("target") - field("position")
            cutoff = field("cutoff_angle")[:, 0]
            beam = field("beam_width")[:, 0] if "beam_width" in keyed or light.beam_width is not None else 0.75 * cutoff
            out[:, 0, 3], out[:, 1, 3] = np.radians(cutoff), np.radians(beam)
    norm = np.linalg.norm(axis, axis=1)[:, None]
    frame = _state(light, np.array([0.0, 0.0, 1.0]))[1, :3]
    out[:, 1, :3] = np.where(norm > 1e-12, axis / np.where(norm > 1e-12, norm, 1.0), frame)
    out[:, 2, :3] = le
    return out


def light_bend(states: np.ndarray, size: float, intervals: int) -> np.ndarray:
    """(m,) float64: each light's largest second difference over ``states`` (the probes' `light_states`, at
    ``intervals`` + 1 even times of the shutter) per unit of the shutter squared, relative: the position over
    ``size`` (the frame's geometry: what it lights is that far at most), the axis and the angles as radians, the
    intensity over its largest component. The chord between steps h apart is off by h² bend / 8 of that (the
    shapes' rule, worker/motion_blur.py auto_steps)."""
    d2 = (states[2:] - 2 * states[1:-1] + states[:-2]) * intervals**2  # (times - 2, m, 3, 4)
    position = np.linalg.norm(d2[:, :, 0, :3], axis=-1).max(0) / max(size, 1e-12)
    axis = np.linalg.norm(d2[:, :, 1, :3], axis=-1).max(0)
    angles = np.abs(d2[:, :, :2, 3]).max(axis=(0, 2))
    peak = np.abs(states[:, :, 2, :3]).max(axis=(0, 2))
    le = np.where(peak > 0, np.abs(d2[:, :, 2, :3]).max(axis=(0, 2)) / np.where(peak > 0, peak, 1.0), 0.0)
    return np.max(np.stack([position, axis, angles, le]), axis=0)


def mean_power(types: np.ndarray, states: np.ndarray, radius: float) -> np.ndarray:
    """(m,) float64: the mean over the K steps of each light's power, as worker/scene_compile.py `_lights` weighs a
    still one (its selection pmf): a point light 4π lum(I), a spot 2π (1 − (cos cutoff + cos beam) / 2) lum(I), a
    directional light π radius² lum(E) (radius: the scene's bounding sphere's). ``types`` (m,) the LIGHT_* codes,
    ``states`` (m, K, 3, 4) their states at the steps."""
    le = states[:, :, 2, :3]
    lum = 0.2126 * le[..., 0] + 0.7152 * le[..., 1] + 0.0722 * le[..., 2]  # (m, K)
    cone = 2.0 * np.pi * (1.0 - 0.5 * (np.cos(states[:, :, 0, 3]) + np.cos(states[:, :, 1, 3])))
    kind = np.asarray(types, np.int64)[:, None]
    factor = np.where(kind == layout.TYPES["LIGHT_SPOT"], cone, 4.0 * np.pi)
    factor = np.where(kind == layout.TYPES["LIGHT_DIRECTIONAL"], np.pi * radius * radius, factor)
    return (factor * lum).mean(axis=1)
