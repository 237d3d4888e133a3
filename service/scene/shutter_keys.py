"""The camera's keys over an open shutter: the cameras the worker renders between, and what the contract checks.

With ``camera.shutter`` open, a camera animated by its tracks is rendered from K
**keys**, its look-at inputs at the times u_i = i / (K - 1) of the shutter, each
sample taking the chord between the two keys around its time
(kernels/camera/camera_motion.cl). `camera_keys` picks them, once, for both sides:
the worker uploads them (worker/motion_blur.py: camera_motion) and the contract
(`timeline.shutter_problems`) refuses a frame whose keys the worker could not
render, so what is accepted is exactly what is drawn. A pan of half a turn is
accepted (its 16 keys follow the arc, no chord passes near the eye), while the same
pan with ``camera.shutter.steps`` 2 is refused (its one chord passes through the
eye).

K is ``camera.shutter.steps`` or, unset, the fewest keys whose chords stay within
CHORD_TOLERANCE radians of the camera's path (`camera_steps`), from its inputs at
PROBE_INTERVALS + 1 even times over the shutter. The constants are shared with the
moving shapes' and the keyed lights' steps (worker/motion_blur.py: auto_steps, light_steps).

This module stands on the scene package only (the service never imports the worker).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from .camera import Camera
from .limits import DEFAULT_LIMITS, Limits

if TYPE_CHECKING:
    from .scene import Scene

# the default number of steps: the fewest for which every moving thing's path stays within CHORD_TOLERANCE of
# its size (the camera: radians) from the chords between steps, at most AUTO_MAX_STEPS (an explicit
# camera.shutter.steps: up to 64)
CHORD_TOLERANCE = 1e-3
AUTO_MAX_STEPS = 16
# the times at which the default steps sample a path over the shutter (for its curvature)
PROBE_INTERVALS = 32


@dataclass(frozen=True)
class CameraKeys:
    """The camera over frame ``frame``'s open shutter: ``cameras`` its K keys at u_i = i / (K - 1) (empty: it holds
    still, or the shutter is closed), or ``problem``, why its keys cannot be rendered (then ``cameras`` is empty):
    a camera over the shutter that its model refuses, or a chord between two keys that passes through a
    degenerate camera (`camera_sweep_problem`). The problem reads after "at frame F " ("the camera's eye ...")."""

    frame: int
    cameras: tuple[Camera, ...] = ()
    problem: str | None = None

    @property
    def moving(self) -> bool:
        return bool(self.cameras)


def shutter_times(scene: Scene, u, frame: int | None = None) -> np.ndarray:
    """The scene's times (frames) of the fractions ``u`` of frame ``frame``'s shutter (None: the animation's first
    frame, the frame of a scene reduced to one, `timeline.scene_at`)."""
    shutter = scene.camera.shutter
    assert shutter is not None and scene.animation is not None
    k = scene.animation.start if frame is None else frame
    return k + shutter.open + np.asarray(u, np.float64) * (shutter.close - shutter.open)


def camera_inputs(cam: Camera, aspect: float) -> np.ndarray:
    """One key's look-at inputs (kernels/camera/camera_motion.cl), (4, 4) float64: the eye (w: the vertical
    half-angle, or an orthographic film's half height), the target (w: aperture radius), the up hint (w: focus
    distance), the film's shift in screen units (2 × `Camera.shift`, 0, 0)."""
    view = 0.5 * cam.film_size(aspect)[1] if cam.type == "orthographic" else float(np.arctan(cam.tan_half_fov(aspect)))
    thin = cam.type == "thin_lens"
    aperture, focus = (float(cam.aperture_radius or 0.0), cam.focus_depth()) if thin else (0.0, 0.0)
    shift = [2.0 * cam.shift[0], 2.0 * cam.shift[1], 0.0, 0.0]
    return np.array([[*cam.eye, view], [*cam.target, aperture], [*cam.up, focus], shift], np.float64)


def _camera_tracks(scene: Scene) -> list[tuple[Any, str]]:
    """(track, the camera field it sets) of the scene's camera tracks."""
    from .timeline import targets_of  # timeline imports this module for its contract

    assert scene.animation is not None
    targets, _ = targets_of(scene)
    return [(t, tg.field) for t, tg in zip(scene.animation.tracks, targets, strict=True) if tg.owner == ("camera",)]


def cameras_at(
    scene: Scene, u, frame: int | None = None, check: bool = True, limits: Limits = DEFAULT_LIMITS
) -> tuple[list[Camera], str | None]:
    """(the camera at the fractions ``u`` of frame ``frame``'s shutter, from its own tracks (the rest of the scene is
    not evaluated), each validated by its model; None) — or ([], why the camera at one of these times is not
    valid). ([], None) where the scene has no camera track. ``check`` False: not validated (the probes that only
    measure the path's curvature: the keys are validated, under ``limits``)."""
    from .timeline import track_values

    tracks = _camera_tracks(scene)
    if not tracks:
        return [], None
    ts = shutter_times(scene, u, frame)
    values = [track_values(track, ts) for track, _ in tracks]
    cam = scene.camera
    base = {name: getattr(cam, name) for name in type(cam).model_fields}
    out = []
    for j, t in enumerate(ts):
        fields = {**base, **{field: v[j] for (_, field), v in zip(tracks, values, strict=True)}}
        if not check:
            out.append(type(cam).model_construct(**fields))
            continue
        try:
            out.append(type(cam).model_validate(fields, context={"limits": limits}))
        except ValidationError as e:
            why = "; ".join(str(err.get("msg", "")).removeprefix("Value error, ") for err in e.errors()) or str(e)
            return [], f"the camera at time {float(t):g} (while the shutter is open) is not valid: {why}"
    return out, None


def camera_steps(scene: Scene, rows: np.ndarray) -> int:
    """The camera's number of keys K over the shutter: ``camera.shutter.steps`` if set, else the fewest
    (2..AUTO_MAX_STEPS) for which the chords of its look-at inputs between keys stay within CHORD_TOLERANCE
    radians of their path, from ``rows`` (its inputs at PROBE_INTERVALS + 1 even times, `camera_inputs`).
    The chord of a path p(u) over a key interval h is off by at most h² max|p''| / 8, so K - 1 = ceil(sqrt(B / (8
    tol))), with B the largest second difference, as an angle seen from the eye: of the gaze (target - eye) and
    of the eye itself over the distance to the target, of the up hint over its length, of the field of view's
    half-angle (an orthographic film's half height: relative), of the focus distance (relative) and the aperture
    over the focus distance. A camera moving on straight lines (any linear track): B = 0, K = 2; a pan of θ
    radians over the shutter: B = θ², about 11 θ + 1 keys (60°: 13), as the shapes' turns."""
    shutter = scene.camera.shutter
    if shutter is not None and shutter.steps:
        return int(shutter.steps)

    def bend(x: np.ndarray) -> np.ndarray:
        d2 = (x[2:] - 2 * x[1:-1] + x[:-2]) * PROBE_INTERVALS**2
        return np.linalg.norm(d2, axis=1) if d2.ndim > 1 else np.abs(d2)

    eye, view, target, aperture, hint, focus = rows[:, 0, :3], rows[:, 0, 3], rows[:, 1, :3], rows[:, 1, 3], rows[:, 2, :3], rows[:, 2, 3]
    distance = float(np.linalg.norm(target - eye, axis=1).min())
    tiny = 1e-12
    angles = [
        bend(target - eye).max() / max(distance, tiny),
        bend(eye).max() / max(distance, tiny),
        bend(hint).max() / max(float(np.linalg.norm(hint, axis=1).min()), tiny),
        bend(view).max() / (max(float(view.min()), tiny) if scene.camera.type == "orthographic" else 1.0),
        bend(rows[:, 3, :2]).max(),  # the film's shift, in screen units (tan of an angle, as the view's)
    ]
    if focus.min() > 0:
        angles += [bend(focus).max() / float(focus.min()), bend(aperture).max() / float(focus.min())]
    need = max(angles)
    k = int(np.ceil(np.sqrt(need / (8 * CHORD_TOLERANCE)) - 1e-9)) + 1 if need > 0 else 2
    return int(min(max(k, 2), AUTO_MAX_STEPS))


def camera_keys(scene: Scene, frame: int | None = None, limits: Limits = DEFAULT_LIMITS) -> CameraKeys:
    """The camera's keys over frame ``frame``'s open shutter (None: the animation's first frame, as for a scene
    reduced to one frame), or the problem that keeps them from being rendered (`CameraKeys`).

    The camera holds still (no keys) when the shutter is closed, it has no track, or its inputs are the same at
    every probe time (a swing out and back within the shutter moves). Otherwise K = `camera_steps` keys, the
    camera at u_i = i / (K - 1), and every chord between consecutive keys is checked by `camera_sweep_problem`."""
    shutter = scene.camera.shutter
    animation = scene.animation
    k = (animation.start if frame is None else frame) if animation is not None else 0
    if shutter is None or shutter.close <= shutter.open or animation is None or not animation.tracks:
        return CameraKeys(k)
    aspect = scene.film.width / scene.film.height
    probes, _ = cameras_at(scene, np.linspace(0.0, 1.0, PROBE_INTERVALS + 1), k, check=False)
    if not probes:
        return CameraKeys(k)
    with np.errstate(all="ignore"):  # a probe that is no camera (its eye on its target) gives no finite inputs
        rows = np.stack([camera_inputs(c, aspect) for c in probes])
    ends = probes[0].model_dump(exclude={"shutter"}) == probes[-1].model_dump(exclude={"shutter"})
    if np.all(rows == rows[0]) and ends:  # (with the fields the keys do not carry, near and far)
        return CameraKeys(k)
    steps = camera_steps(scene, np.nan_to_num(rows, nan=0.0, posinf=0.0, neginf=0.0))
    cameras, problem = cameras_at(scene, np.linspace(0.0, 1.0, steps), k, limits=limits)
    if problem:
        return CameraKeys(k, problem=problem)
    clear = chords_clear(cameras)
    for i, (a, b) in enumerate(zip(cameras, cameras[1:], strict=False)):
        sweep = None if clear[i] else camera_sweep_problem(a, b)
        if sweep:
            where = "" if steps == 2 else f" (between its keys {i} and {i + 1} of {steps})"
            return CameraKeys(k, problem=sweep + where)
    return CameraKeys(k, tuple(cameras))


def chords_clear(cameras: list[Camera]) -> np.ndarray:
    """(K - 1,) bool: the chords between consecutive keys that `camera_sweep_problem` would surely pass, by a
    bound cheaper than its closed forms (the others are checked by them). Where the gazes g0, g1 at a chord's
    ends are less than 90° apart, |g(u)|² >= min(|g0|², |g1|²) / 2 along it, and g(u)'s direction stays within
    their angle α_g of g0 (likewise the up hints, α_h); so the angle between gaze and up stays within
    α_g + α_h of its value at the chord's start, and the chord is clear where that keeps it 10⁻³ from 0 and π."""
    eye, target, up = (
        np.array([c.eye for c in cameras], np.float64),
        np.array([c.target for c in cameras]),
        np.array([c.up for c in cameras]),
    )
    return chords_clear_arrays(eye, target, up)


def chords_clear_arrays(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """`chords_clear` of the keys whose eyes, targets and up hints are the rows of these (K, 3) float64 arrays (every
    operation row by row: the keys of many frames in one array give each chord the same answer)."""
    g, h = target - eye, up.astype(np.float64)

    def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        cross = np.stack(
            [a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2], a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], 1
        )
        return np.arctan2(np.sqrt((cross**2).sum(1)), (a * b).sum(1))

    g0, g1, h0, h1 = g[:-1], g[1:], h[:-1], h[1:]
    gn, hn = np.sqrt((g**2).sum(1)), np.sqrt((h**2).sum(1))
    scale = np.maximum(1.0, np.maximum(np.abs(g0).max(1), np.abs(g1).max(1)))
    long_enough = (np.minimum(gn[:-1], gn[1:]) / np.sqrt(2) > 1e-9 * scale) & (np.minimum(hn[:-1], hn[1:]) / np.sqrt(2) > 1e-9)
    a_g, a_h, beta = angle(g0, g1), angle(h0, h1), angle(g0, h0)
    turn = a_g + a_h
    return long_enough & (a_g < np.pi / 2) & (a_h < np.pi / 2) & (beta - turn > 1e-3) & (beta + turn < np.pi - 1e-3)


def camera_sweep_problem(c0: Camera, c1: Camera) -> str | None:
    """Why the camera cannot sweep from key c0 to key c1, or None: each sample takes eye, target and up linearly
    between the keys around its time (kernels/camera/camera_motion.cl), so in between the eye may pass through the
    target, or the gaze through the up direction, although both keys are valid cameras. The gaze g(u) and the
    up hint h(u) are linear in u: |g|² and |h|² are quadratics, |g × h|² a quartic, each checked at its
    minima over [0, 1] (the real roots of its derivative, and the ends)."""
    e0, t0, h0 = (np.asarray(v, np.float64) for v in (c0.eye, c0.target, c0.up))
    e1, t1, h1 = (np.asarray(v, np.float64) for v in (c1.eye, c1.target, c1.up))
    ga, gb, ha, hb = t0 - e0, (t1 - e1) - (t0 - e0), h0, h1 - h0

    def at(u: float) -> tuple[np.ndarray, np.ndarray]:
        return ga + u * gb, ha + u * hb

    # the cross product's components are quadratics c0 + c1 u + c2 u^2; |g x h|^2's derivative is a cubic
    q0, q1, q2 = np.cross(ga, ha), np.cross(ga, hb) + np.cross(gb, ha), np.cross(gb, hb)
    quartic = np.sum([np.convolve([q2[k], q1[k], q0[k]], [q2[k], q1[k], q0[k]]) for k in range(3)], axis=0)
    candidates = [0.0, 1.0]
    for a, b in ((ga, gb), (ha, hb)):
        if b @ b > 0:
            candidates.append(float(np.clip(-(a @ b) / (b @ b), 0.0, 1.0)))
    for r in np.roots(np.polyder(quartic)) if np.any(quartic[:-1]) else []:
        if abs(r.imag) < 1e-12 and 0.0 <= r.real <= 1.0:
            candidates.append(float(r.real))
    scale = max(1.0, float(np.abs(np.concatenate([ga, ga + gb])).max()))
    for u in candidates:
        g, h = at(u)
        if np.linalg.norm(g) < 1e-9 * scale or np.linalg.norm(h) < 1e-9:
            return "the camera's eye passes through its target (or its up vector through zero) while the shutter is open"
        if np.linalg.norm(np.cross(g, h)) < 1e-6 * np.linalg.norm(g) * np.linalg.norm(h):
            return "the camera's viewing direction passes through its up vector while the shutter is open"
    return None


# -- the contract over a whole sequence: every frame's keys at once ------------------------------------------
# the camera fields whose tracks the sequence check evaluates as arrays (the others: `camera_keys` per frame)
_ARRAY_FIELDS = ("eye", "target", "up")
# how clearly a key must pass the camera model's own thresholds to be taken as valid without it (the norms here
# are the same operations row by row, which may round by an ulp otherwise)
_MARGIN = 1.0 + 1e-6


def frames_to_check(scene: Scene, frames: Sequence[int], limits: Limits = DEFAULT_LIMITS) -> set[int] | None:
    """The frames (of ``frames``) whose camera keys `camera_keys` must check, or None: all of them. Every other
    frame's keys are surely accepted by it: the same probes, K and keys, evaluated for all frames at once (the
    camera tracks once over every frame's probe times, then over every frame's key times), each key clearly past
    the camera model's checks (finite, within max_coordinate, the eye off its target, the up hint non-zero and off
    the gaze) and each chord clear by `chords_clear`. So `camera_keys` runs only at the frames that may be refused
    (and at those where the bounds here do not decide), and the sequence's decisions and messages are those of
    `camera_keys` at every frame. None where the camera's tracks set fields other than eye, target and up, or
    its focus follows ``focus_on`` (the keys' other inputs then vary): every frame is checked by `camera_keys`."""
    from .timeline import track_array

    shutter = scene.camera.shutter
    animation = scene.animation
    if shutter is None or shutter.close <= shutter.open or animation is None or not animation.tracks:
        return set()
    tracks = _camera_tracks(scene)
    if not tracks:
        return set()
    cam = scene.camera
    if any(field not in _ARRAY_FIELDS for _, field in tracks) or (cam.type == "thin_lens" and cam.focus_on is not None):
        return None
    ks = np.asarray(frames, np.int64)
    span = shutter.close - shutter.open

    def fields_at(u: np.ndarray) -> dict[str, np.ndarray]:
        """eye, target, up, (len(frames), len(u), 3), at the fractions u of every frame's shutter."""
        ts = (ks[:, None].astype(np.float64) + shutter.open) + u[None, :] * span
        out = {name: np.broadcast_to(np.asarray(getattr(cam, name), np.float64), (*ts.shape, 3)) for name in _ARRAY_FIELDS}
        for track, field in tracks:
            out[field] = track_array(track, ts.ravel()).reshape(*ts.shape, 3)
        return out

    aspect = scene.film.width / scene.film.height
    probe = fields_at(np.linspace(0.0, 1.0, PROBE_INTERVALS + 1))
    rows = np.empty((len(ks), PROBE_INTERVALS + 1, 4, 4))
    rows[...] = camera_inputs(cam, aspect)  # view, aperture, focus and shift: the camera's own, fixed
    rows[..., 0, :3], rows[..., 1, :3], rows[..., 2, :3] = probe["eye"], probe["target"], probe["up"]
    still = (rows == rows[:, :1]).all(axis=(1, 2, 3))
    steps, decided = camera_steps_rows(scene, np.nan_to_num(rows, nan=0.0, posinf=0.0, neginf=0.0))
    check = set(ks[~still & ~decided].tolist())
    moving = ~still & decided
    for k in np.unique(steps[moving]):
        which = np.flatnonzero(moving & (steps == k))
        keys = fields_at(np.linspace(0.0, 1.0, int(k)))
        eye, target, up = (keys[name][which] for name in _ARRAY_FIELDS)
        good = _keys_clear(eye, target, up, limits).all(axis=1)
        n = len(which) * int(k)
        chords = chords_clear_arrays(eye.reshape(n, 3), target.reshape(n, 3), up.reshape(n, 3))
        chords = np.append(chords, True).reshape(len(which), int(k))[:, :-1]  # (the chords across two frames: dropped)
        good &= chords.all(axis=1)
        check.update(ks[which[~good]].tolist())
    return check


def ends_clear(scene: Scene, ts: np.ndarray, limits: Limits = DEFAULT_LIMITS) -> np.ndarray:
    """(len(ts),) bool: the times (the shutters' ends) at which the camera from its tracks is surely accepted by its
    model (`_keys_clear`), so that the ends' scenes need not validate it again (timeline.scenes_at_times); all False
    where the camera's tracks set other fields than eye, target and up, or it focuses on ``focus_on``."""
    tracks = _camera_tracks(scene) if scene.animation is not None else []
    cam = scene.camera
    if any(field not in _ARRAY_FIELDS for _, field in tracks) or (cam.type == "thin_lens" and cam.focus_on is not None):
        return np.zeros(len(ts), bool)
    from .timeline import track_array

    fields = {name: np.broadcast_to(np.asarray(getattr(cam, name), np.float64), (len(ts), 3)) for name in _ARRAY_FIELDS}
    for track, field in tracks:
        fields[field] = track_array(track, ts)
    return _keys_clear(fields["eye"], fields["target"], fields["up"], limits)


def _keys_clear(eye: np.ndarray, target: np.ndarray, up: np.ndarray, limits: Limits) -> np.ndarray:
    """(..., ) bool: the keys (eye, target, up: (..., 3)) that the camera model surely accepts (its other fields
    being the scene's camera's, valid), by its checks with a margin (`_MARGIN`)."""
    with np.errstate(all="ignore"):
        ok = np.ones(eye.shape[:-1], bool)
        for v in (eye, target, up):
            ok &= (np.isfinite(v) & (np.abs(v) <= limits.max_coordinate)).all(axis=-1)
        g = target - eye
        gn, hn = np.sqrt((g * g).sum(-1)), np.sqrt((up * up).sum(-1))
        cross = np.stack(
            [
                g[..., 1] * up[..., 2] - g[..., 2] * up[..., 1],
                g[..., 2] * up[..., 0] - g[..., 0] * up[..., 2],
                g[..., 0] * up[..., 1] - g[..., 1] * up[..., 0],
            ],
            -1,
        )
        cn = np.sqrt((cross * cross).sum(-1))
        return ok & (gn >= 1e-9 * _MARGIN) & (hn >= 1e-9 * _MARGIN) & (cn >= 1e-9 * _MARGIN * gn * hn)


def camera_steps_rows(scene: Scene, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`camera_steps` of many frames at once: ``rows`` (frames, PROBE_INTERVALS + 1, 4, 4), each frame's probes'
    inputs; (K per frame, whether it is decided: False where a bound is not finite, for `camera_steps` to
    decide). The same operations as `camera_steps`, row by row, so the same K."""
    frames = len(rows)
    shutter = scene.camera.shutter
    if shutter is not None and shutter.steps:
        return np.full(frames, int(shutter.steps)), np.ones(frames, bool)

    def bend(x: np.ndarray) -> np.ndarray:
        d2 = (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]) * PROBE_INTERVALS**2
        return (np.linalg.norm(d2, axis=-1) if d2.ndim > 2 else np.abs(d2)).max(axis=1)

    eye, view, target, aperture = rows[..., 0, :3], rows[..., 0, 3], rows[..., 1, :3], rows[..., 1, 3]
    hint, focus = rows[..., 2, :3], rows[..., 2, 3]
    tiny = 1e-12
    with np.errstate(all="ignore"):
        distance = np.maximum(np.linalg.norm(target - eye, axis=-1).min(axis=1), tiny)
        angles = [
            bend(target - eye) / distance,
            bend(eye) / distance,
            bend(hint) / np.maximum(np.linalg.norm(hint, axis=-1).min(axis=1), tiny),
            bend(view) / (np.maximum(view.min(axis=1), tiny) if scene.camera.type == "orthographic" else 1.0),
        ]
        lens = focus.min(axis=1) > 0
        nearest = np.where(lens, focus.min(axis=1), 1.0)
        angles += [np.where(lens, bend(focus) / nearest, 0.0), np.where(lens, bend(aperture) / nearest, 0.0)]
        need = np.stack(angles).max(axis=0)
        decided = np.isfinite(need) & np.isfinite(np.stack(angles)).all(axis=0)
        need = np.where(decided, need, 0.0)
        k = np.where(need > 0, np.ceil(np.sqrt(need / (8 * CHORD_TOLERANCE)) - 1e-9) + 1, 2)
    return np.clip(k, 2, AUTO_MAX_STEPS).astype(np.int64), decided
