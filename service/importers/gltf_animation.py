"""glTF 2.0 animations → clfarm animation tracks (`service.scene.animation`).

glTF animates a node's translation, rotation and scale through channels, each
read off a sampler: key times in seconds (``input``), values (``output``) and an
interpolation — ``STEP``, ``LINEAR`` (a slerp for rotations) or ``CUBICSPLINE``
(each key an in-tangent, a value and an out-tangent, in units per second).
clfarm animates fields of the scene at frames. The mapping:

* **Time.** Second t is frame ``1 + t·fps`` (``--fps``, default 24): the
  animation's frames run from ``1 + ⌊t_min·fps⌋`` to ``1 + ⌈t_max·fps⌉``, and keys
  keep their fractional frames. The first animation is imported (others are
  named in a warning).
* **Meshes.** Every primitive of a node that moves (animated itself or below an
  animated node) keeps its vertices in object space with the node's rest
  world matrix as its ``transform``; a ``shapes[i].transform`` track moves it.
* **Exact tracks.** When only the node itself is animated and its parent's
  world matrix is a similarity (rotation, uniform scale, translation), its keys
  become the track's keys in world space — translate ``T_p + s·R_p·t``, rotate
  ``q_p·q``, scale ``s·S`` — a map that commutes with every interpolation: STEP
  → ``step``, LINEAR → ``linear`` (clfarm slerps rotations the short way, as
  glTF), CUBICSPLINE → ``hermite`` with the tangents divided by fps (per frame).
  Channels with different key times merge onto the union of the times when
  their interpolation is STEP or LINEAR (a line, or a slerp, restricted to a
  sub-interval is still one).
* **Resampled tracks** (with a warning naming the node): an animated ancestor,
  a parent that shears or scales unevenly, channels of different
  interpolations, or CUBICSPLINE channels with different times: the node's
  world matrix at every frame of the range, ``linear`` between frames. Exact at
  every frame (all a render without motion blur looks at), approximate between.
* **Cameras.** The chosen camera's node drives ``camera.eye`` and
  ``camera.target`` (and ``camera.up``): exact (as above) when the camera only
  translates; when it turns, resampled at every frame (clfarm's camera is
  eye/target/up, whose linear interpolation is no slerp: a warning).
* **Lights** (KHR_lights_punctual): ``lights[i].position`` exact as above;
  a turning spot or directional light's ``lights[i].direction`` resampled at
  every frame (warning).
* Morph-target ``weights`` channels are dropped (warning).

All counts are checked against the limits (``max_animation_keys``,
``max_frames``) before any key is decoded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..scene import Limits
from ..scene.interpolation import matrix_quaternion, quaternion_matrix, slerp
from .errors import ImportRefused
from .gltf_checks import Layout, accessor_layout, element, integer

PATHS = ("translation", "rotation", "scale")
MODES = {"STEP": "step", "LINEAR": "linear", "CUBICSPLINE": "hermite"}
ROTATION_COMPONENTS = (5126, 5120, 5121, 5122, 5123)
DEFAULT_FPS = 24.0


@dataclass
class Channel:
    path: str  # translation, rotation or scale
    mode: str  # STEP, LINEAR, CUBICSPLINE
    times: np.ndarray  # seconds, strictly increasing
    values: np.ndarray  # (n, 3 or 4)
    in_tangents: np.ndarray | None = None  # CUBICSPLINE: per second
    out_tangents: np.ndarray | None = None

    def at(self, t: float) -> np.ndarray:
        """The channel's value at second ``t`` by glTF's own interpolation (held outside the keys)."""
        x, v = self.times, self.values
        if t <= x[0] or len(x) == 1:
            return v[0].copy()
        if t >= x[-1]:
            return v[-1].copy()
        i = int(np.searchsorted(x, t, side="right") - 1)
        h = x[i + 1] - x[i]
        u = (t - x[i]) / h
        if self.mode == "STEP":
            return v[i].copy()
        if self.mode == "LINEAR":
            if self.path == "rotation":
                return slerp(v[i], v[i + 1], u)
            return v[i] + (v[i + 1] - v[i]) * u
        assert self.in_tangents is not None and self.out_tangents is not None
        u2, u3 = u * u, u * u * u
        p = (
            (2 * u3 - 3 * u2 + 1) * v[i]
            + h * (u3 - 2 * u2 + u) * self.out_tangents[i]
            + (-2 * u3 + 3 * u2) * v[i + 1]
            + h * (u3 - u2) * self.in_tangents[i + 1]
        )
        return p / np.linalg.norm(p) if self.path == "rotation" else p


FLAT_SCALE = 1e-3
"""What an animated node's scale factor of 0 becomes: clfarm's transform keys must be invertible (a scale factor,
and a resampled matrix's determinant, at least 1e-12: 1e-3 on all three axes is 1e-9, under a parent scaled by
down to 0.1 too), and the node that small is a speck (a flattened one a sheet 1e-3 of its size thick)."""


def _unflattened(s: np.ndarray) -> np.ndarray:
    """Scale factors with those under `FLAT_SCALE` in size made ±`FLAT_SCALE` (a zero +)."""
    s = np.asarray(s, np.float64)
    return np.where(np.abs(s) < FLAT_SCALE, np.where(s < 0.0, -FLAT_SCALE, FLAT_SCALE), s)


def _trs(node: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A node's translation, unit rotation and scale, a factor of 0 made `FLAT_SCALE`: only the nodes of a moving
    node's chain are read here, whose matrices become transform keys (a still node's 0 flattens its vertices)."""
    t = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), np.float64)
    r = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), np.float64)
    s = _unflattened(node.get("scale", [1.0, 1.0, 1.0]))
    return t, r / max(float(np.linalg.norm(r)), 1e-30), s


def _matrix(t, q, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quaternion_matrix(q) * np.asarray(s)
    m[:3, 3] = t
    return m


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Hamilton product a·b of quaternions [x, y, z, w] (linear in b: it maps tangents too)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def similarity(m: np.ndarray) -> tuple[float, np.ndarray] | None:
    """(s, unit quaternion of R) when ``m``'s 3×3 is s·R (a rotation and a uniform scale s > 0), else None."""
    a = m[:3, :3]
    s = float(np.cbrt(np.linalg.det(a)))
    if not s > 1e-12:
        return None
    r = a / s
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-9):
        return None
    return s, matrix_quaternion(r)


class AnimationImport:
    """Reads the first animation's channels (checked, then decoded) and makes the clfarm tracks."""

    def __init__(self, doc: dict, limits: Limits, fps: float, warnings: list[str], decode: Callable[[Layout], np.ndarray]):
        self.doc, self.limits, self.fps, self.warnings, self.decode = doc, limits, fps, warnings, decode
        self.channels: dict[int, list[Channel]] = {}  # node -> its channels
        self.t_min, self.t_max = math.inf, -math.inf
        self.layouts: list[tuple[int, str, str, Layout, Layout, str]] = []

    # -- reading -----------------------------------------------------------------------------
    def check(self, drawn: set[int]) -> None:
        """Check the first animation's channels and samplers against the limits; nothing decoded yet."""
        animations = self.doc.get("animations") or []
        if not isinstance(animations, list) or not animations:
            return
        if len(animations) > 1:
            names = ", ".join(
                f"animations[{i}]" + (f" '{a.get('name')}'" if isinstance(a, dict) and a.get("name") else "")
                for i, a in enumerate(animations[1:], 1)
            )
            self.warnings.append(f"animations: only animations[0] is imported; dropped {names}")
        anim = element(self.doc, "animations", 0, "animations[0]")
        channels, samplers = anim.get("channels"), anim.get("samplers")
        if not isinstance(channels, list) or not isinstance(samplers, list):
            raise ImportRefused("animations[0]: needs channels and samplers lists")
        keys = 0
        for c, ch in enumerate(channels):
            where = f"animations[0].channels[{c}]"
            if not isinstance(ch, dict) or not isinstance(ch.get("target"), dict):
                raise ImportRefused(f"{where}.target: must be an object")
            target = ch["target"]
            path = target.get("path")
            if target.get("node") is None:
                self.warnings.append(f"{where}.target: has no node (an extension's target?); dropped")
                continue
            node = integer(target.get("node"), f"{where}.target.node")
            element(self.doc, "nodes", node, f"{where}.target.node")
            if path == "weights":
                self.warnings.append(f"{where}: morph-target weights dropped")
                continue
            if path not in PATHS:
                raise ImportRefused(f"{where}.target.path: {path!r} is not translation, rotation, scale or weights")
            if node not in drawn:
                continue  # a node outside the drawn scene
            if "matrix" in self.doc["nodes"][node]:
                raise ImportRefused(f"nodes[{node}].matrix: an animated node must use translation/rotation/scale (glTF 2.0)")
            s_index = integer(ch.get("sampler"), f"{where}.sampler")
            sampler = element(anim, "samplers", s_index, f"{where}.sampler")
            swhere = f"animations[0].samplers[{s_index}]"
            mode = sampler.get("interpolation", "LINEAR")
            if mode not in MODES:
                raise ImportRefused(f"{swhere}.interpolation: {mode!r} is not STEP, LINEAR or CUBICSPLINE")
            max_keys = self.limits.max_animation_keys
            inp = accessor_layout(self.doc, sampler.get("input"), f"{swhere}.input", ("SCALAR",), (5126,), max_keys)
            per_key = 3 if mode == "CUBICSPLINE" else 1
            kind, comps = ("VEC4", ROTATION_COMPONENTS) if path == "rotation" else ("VEC3", (5126,))
            out = accessor_layout(self.doc, sampler.get("output"), f"{swhere}.output", (kind,), comps, per_key * max_keys)
            if out.count != per_key * inp.count:
                raise ImportRefused(
                    f"{swhere}.output: {out.count} elements, but {mode} needs {per_key} per key of its {inp.count} input times"
                )
            keys += inp.count
            if keys > max_keys:
                raise ImportRefused(f"{swhere}.input: the animation's keys exceed the limit max_animation_keys={max_keys}")
            self.layouts.append((node, path, mode, inp, out, swhere))

    def buffers(self) -> set[int]:
        return {b for item in self.layouts for lay in item[3:5] for b in lay.buffers()}

    def read(self) -> None:
        """Decode the checked channels; key times finite, non-negative and strictly increasing."""
        for node, path, mode, inp, out, where in self.layouts:
            times = self.decode(inp)[:, 0]
            if not np.all(np.isfinite(times)) or times.min() < 0.0 or np.any(np.diff(times) <= 0.0):
                raise ImportRefused(f"{where}.input: key times must be finite, >= 0 and strictly increasing")
            # times closer than the frame numbers (`frame`) tell apart become equal keys, which the scene's check would
            # refuse naming a track of the imported scene (animation.tracks[0].keys[1]), not this sampler
            same = np.nonzero(np.diff(1.0 + times.astype(np.float64) * self.fps) <= 0.0)[0]
            if len(same):
                a, b = float(times[same[0]]), float(times[same[0] + 1])
                raise ImportRefused(f"{where}.input: key times {a:g} s and {b:g} s are the same frame time at {self.fps:g} fps (too close)")
            values = self.decode(out)
            if not np.all(np.isfinite(values)):
                raise ImportRefused(f"{where}.output: the values must be finite")
            ch = Channel(path, mode, times, values)
            if mode == "CUBICSPLINE":
                ch.in_tangents, ch.values, ch.out_tangents = values[0::3], values[1::3], values[2::3]
            if path == "rotation":
                norms = np.linalg.norm(ch.values, axis=1)
                if norms.min() < 1e-6:
                    raise ImportRefused(f"{where}.output: a rotation key is the zero quaternion")
                if mode != "CUBICSPLINE":
                    ch.values = ch.values / norms[:, None]
            if path == "scale" and np.any(np.abs(ch.values) < FLAT_SCALE):
                # (refused before: "a scale key is zero"; a key of 0 is how glTF exporters pop a node in or out)
                ch.values = _unflattened(ch.values)
                self.warnings.append(
                    f"{where}.output: a scale key of 0 (it flattens the node) is imported as {FLAT_SCALE:g}: "
                    f"clfarm's transforms must be invertible (the node is {FLAT_SCALE:g} of its size there, not gone)"
                )
            others = [c for c in self.channels.get(node, []) if c.path == path]
            if others:
                raise ImportRefused(f"{where}: nodes[{node}].{path} is animated by two channels")
            self.channels.setdefault(node, []).append(ch)
            self.t_min, self.t_max = min(self.t_min, float(times[0])), max(self.t_max, float(times[-1]))
        if self.channels:
            frames = self.frame_range()
            count = frames[1] - frames[0] + 1
            if count > self.limits.max_frames:
                raise ImportRefused(
                    f"animations[0]: {self.t_max - self.t_min:g} s at {self.fps:g} fps is {count} frames, "
                    f"beyond the limit max_frames={self.limits.max_frames} (a lower --fps?)"
                )

    # -- the node tree ---------------------------------------------------------------------
    def moving(self, parents: dict[int, int | None]) -> set[int]:
        """The nodes whose world matrix changes: the animated ones and everything below them (a warning names each
        node of their chains whose static scale is 0: it becomes `FLAT_SCALE` in their keys)."""
        out = set()
        for node in parents:
            n: int | None = node
            while n is not None:
                if n in self.channels:
                    out.add(node)
                    break
                n = parents[n]
        chains: set[int] = set()
        for node in out:
            m: int | None = node
            while m is not None:
                chains.add(m)
                m = parents[m]
        for k in sorted(chains):
            node_doc = self.doc["nodes"][k]
            scaled = any(c.path == "scale" for c in self.channels.get(k, []))
            if not scaled and "matrix" not in node_doc and np.any(np.abs(np.asarray(node_doc.get("scale", [1, 1, 1]), float)) < FLAT_SCALE):
                self.warnings.append(
                    f"nodes[{k}].scale: a factor of 0 in a moving node's chain is imported as {FLAT_SCALE:g}: "
                    f"clfarm's transforms must be invertible (the node is {FLAT_SCALE:g} of its size, not flat)"
                )
        return out

    def frame(self, t: float) -> float:
        return 1.0 + t * self.fps

    def frame_range(self) -> tuple[int, int]:
        return 1 + math.floor(self.t_min * self.fps + 1e-9), 1 + math.ceil(self.t_max * self.fps - 1e-9)

    def _local(self, node: int, t: float) -> np.ndarray:
        tr, q, s = _trs(self.doc["nodes"][node])
        for ch in self.channels.get(node, []):
            v = ch.at(t)
            if ch.path == "translation":
                tr = v
            elif ch.path == "rotation":
                q = v
            else:
                s = v
        return _matrix(tr, q, s)

    def world_at(self, node: int, parents: dict[int, int | None], t: float, rest: dict[int, np.ndarray]) -> np.ndarray:
        chain = []
        n: int | None = node
        while n is not None:
            chain.append(n)
            n = parents[n]
        m = np.eye(4)
        for k in reversed(chain):
            m = m @ (self._local(k, t) if k in self.channels else _local_rest(self.doc["nodes"][k], rest, k, parents))
        return m

    def resample_times(self) -> np.ndarray:
        """Seconds of every frame of the range."""
        start, end = self.frame_range()
        return (np.arange(start, end + 1, dtype=np.float64) - 1.0) / self.fps

    # -- tracks ----------------------------------------------------------------------------
    def exact_keys(self, node: int, parent_world: np.ndarray) -> tuple[str, list[dict]] | None:
        """(clfarm interpolation, transform keys in world space) of a node animated alone under a similarity, or None."""
        sim = similarity(parent_world)
        chans = self.channels[node]
        modes = {c.mode for c in chans}
        if sim is None or len(modes) != 1:
            return None
        mode = modes.pop()
        same_times = all(np.array_equal(c.times, chans[0].times) for c in chans)
        if mode == "CUBICSPLINE" and not same_times:
            return None
        s, qp = sim
        rp = quaternion_matrix(qp)
        tp = parent_world[:3, 3]
        times = np.unique(np.concatenate([c.times for c in chans]))
        if np.any(np.diff(1.0 + times * self.fps) <= 0.0):
            return None  # two channels' key times closer than the frame numbers tell apart: equal keys; resampled
        t0, q0, s0 = _trs(self.doc["nodes"][node])
        by_path = {c.path: c for c in chans}
        keys = []
        for k, t in enumerate(times):
            parts = {"translation": t0, "rotation": q0, "scale": s0}
            for path, ch in by_path.items():
                parts[path] = ch.values[k] if same_times else ch.at(float(t))
            key: dict = {
                "frame": self.frame(float(t)),
                "value": {
                    "translate": (tp + s * rp @ parts["translation"]).tolist(),
                    "rotate": _quat_mul(qp, np.asarray(parts["rotation"])).tolist(),
                    "scale": (s * np.asarray(parts["scale"])).tolist(),
                },
            }
            if mode == "CUBICSPLINE":
                zero3, zero4 = np.zeros(3), np.zeros(4)
                for name, attr in (("in_tangent", "in_tangents"), ("out_tangent", "out_tangents")):
                    rates = {p: getattr(by_path[p], attr)[k] / self.fps if p in by_path else None for p in PATHS}
                    key[name] = {
                        "translate": (s * rp @ (zero3 if rates["translation"] is None else rates["translation"])).tolist(),
                        "rotate": _quat_mul(qp, zero4 if rates["rotation"] is None else rates["rotation"]).tolist(),
                        "scale": (s * (zero3 if rates["scale"] is None else rates["scale"])).tolist(),
                    }
            keys.append(key)
        return MODES[mode], keys

    def resampled_keys(self, node: int, parents: dict[int, int | None], rest: dict[int, np.ndarray]) -> list[dict]:
        return [
            {"frame": self.frame(float(t)), "value": {"matrix": self.world_at(node, parents, float(t), rest).tolist()}}
            for t in self.resample_times()
        ]

    def transform_track(self, node: int, parents: dict[int, int | None], rest: dict[int, np.ndarray], target: str) -> dict:
        """The ``shapes[i].transform`` track of a moving mesh node."""
        parent = parents[node]
        exact = None
        if node in self.channels and not self._ancestor_animated(node, parents):
            exact = self.exact_keys(node, np.eye(4) if parent is None else rest[parent])
        if exact is not None:
            return {"target": target, "interpolation": exact[0], "keys": exact[1]}
        self.warnings.append(
            f"nodes[{node}] ({target}): {self._why_resampled(node, parents, rest)}; resampled at every frame "
            "(exact at frames, linear between)"
        )
        return {"target": target, "interpolation": "linear", "keys": self.resampled_keys(node, parents, rest)}

    def camera_tracks(self, node: int, parents: dict[int, int | None], rest: dict[int, np.ndarray]) -> list[dict]:
        """camera.eye / camera.target (/ camera.up) tracks of the camera's moving node."""
        parent = parents[node]
        only_moves = node in self.channels and {c.path for c in self.channels[node]} == {"translation"}
        exact = None
        if only_moves and not self._ancestor_animated(node, parents):
            exact = self.exact_keys(node, np.eye(4) if parent is None else rest[parent])
        if exact is not None:
            mode, keys = exact
            forward = rest[node][:3, :3] @ np.array([0.0, 0.0, -1.0])
            forward /= np.linalg.norm(forward)
            eye, target = [], []
            for k in keys:
                p = np.asarray(k["value"]["translate"])
                e: dict = {"frame": k["frame"], "value": p.tolist()}
                g: dict = {"frame": k["frame"], "value": (p + forward).tolist()}
                if mode == "hermite":
                    for name in ("in_tangent", "out_tangent"):
                        e[name] = g[name] = k[name]["translate"]
                eye.append(e)
                target.append(g)
            return [
                {"target": "camera.eye", "interpolation": mode, "keys": eye},
                {"target": "camera.target", "interpolation": mode, "keys": target},
            ]
        self.warnings.append(
            f"nodes[{node}] (the camera): {'it turns' if node in self.channels else 'an ancestor is animated'}; "
            "camera.eye/target/up resampled at every frame (exact at frames; between them linear, not a slerp)"
        )
        resampled: dict[str, list[dict]] = {"camera.eye": [], "camera.target": [], "camera.up": []}
        for t in self.resample_times():
            m = self.world_at(node, parents, float(t), rest)
            position = m[:3, 3]
            forward = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
            up = m[:3, :3] @ np.array([0.0, 1.0, 0.0])
            f = self.frame(float(t))
            resampled["camera.eye"].append({"frame": f, "value": position.tolist()})
            resampled["camera.target"].append({"frame": f, "value": (position + forward / np.linalg.norm(forward)).tolist()})
            resampled["camera.up"].append({"frame": f, "value": (up / np.linalg.norm(up)).tolist()})
        return [{"target": name, "interpolation": "linear", "keys": keys} for name, keys in resampled.items()]

    def light_tracks(self, node: int, parents: dict[int, int | None], rest: dict[int, np.ndarray], index: int, kind: str) -> list[dict]:
        """``lights[i].position`` (point, spot) and ``lights[i].direction`` (spot, directional: the node's −z) tracks."""
        where = f"lights[{index}]"
        turns = any(c.path == "rotation" for c in self.channels.get(node, [])) or self._ancestor_animated(node, parents)
        exact = None
        parent = parents[node]
        if node in self.channels and not self._ancestor_animated(node, parents):
            exact = self.exact_keys(node, np.eye(4) if parent is None else rest[parent])
        tracks = []
        if kind != "directional" and exact is not None:
            mode, keys = exact
            position = []
            for k in keys:
                key: dict = {"frame": k["frame"], "value": k["value"]["translate"]}
                if mode == "hermite":
                    key.update(in_tangent=k["in_tangent"]["translate"], out_tangent=k["out_tangent"]["translate"])
                position.append(key)
            tracks.append({"target": f"{where}.position", "interpolation": mode, "keys": position})
        resample = (["position"] if kind != "directional" and exact is None else []) + (["direction"] if kind != "point" and turns else [])
        if not resample:
            return tracks
        self.warnings.append(
            f"nodes[{node}] ({where}, {kind}): {' and '.join(resample)} resampled at every frame "
            "(exact at frames; between them linear, a direction not slerped)"
        )
        keys_of: dict[str, list[dict]] = {name: [] for name in resample}
        for t in self.resample_times():
            m = self.world_at(node, parents, float(t), rest)
            f = self.frame(float(t))
            if "position" in keys_of:
                keys_of["position"].append({"frame": f, "value": m[:3, 3].tolist()})
            if "direction" in keys_of:
                d = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
                keys_of["direction"].append({"frame": f, "value": (d / np.linalg.norm(d)).tolist()})
        return tracks + [{"target": f"{where}.{name}", "interpolation": "linear", "keys": keys} for name, keys in keys_of.items()]

    def _ancestor_animated(self, node: int, parents: dict[int, int | None]) -> bool:
        n = parents[node]
        while n is not None:
            if n in self.channels:
                return True
            n = parents[n]
        return False

    def _why_resampled(self, node: int, parents: dict[int, int | None], rest: dict[int, np.ndarray]) -> str:
        if self._ancestor_animated(node, parents) or node not in self.channels:
            return "an ancestor node is animated (clfarm's track is one transform per shape)"
        parent = parents[node]
        if parent is not None and similarity(rest[parent]) is None:
            return "its parent shears or scales unevenly (no translate/rotate/scale in world space)"
        modes = sorted({c.mode for c in self.channels[node]})
        if len(modes) > 1:
            return f"its channels mix the interpolations {', '.join(modes)}"
        return "its CUBICSPLINE channels have different key times"

    def animation_block(self, tracks: list[dict]) -> dict:
        start, end = self.frame_range()
        return {"start": start, "end": end, "fps": self.fps, "tracks": tracks}


def _local_rest(node: dict, rest: dict[int, np.ndarray], index: int, parents: dict[int, int | None]) -> np.ndarray:
    """A static node's local matrix from the rest world matrices (parent⁻¹ · world); from its own TRS where its
    scale or an ancestor's is 0 (the parent's world has no inverse: it was a LinAlgError), a 0 made `FLAT_SCALE`."""
    parent = parents[index]
    flat = "matrix" not in node and bool(np.any(np.abs(np.asarray(node.get("scale", [1.0, 1.0, 1.0]), np.float64)) < FLAT_SCALE))
    if flat or (parent is not None and abs(np.linalg.det(rest[parent][:3, :3])) < 1e-12):
        if "matrix" in node:
            return np.asarray(node["matrix"], np.float64).reshape(4, 4).T
        return _matrix(*_trs(node))
    return rest[index] if parent is None else np.linalg.inv(rest[parent]) @ rest[index]
