"""Mitsuba 3 XML elements → plugin objects with typed properties.

An `Obj` is one plugin instance (``<bsdf type="diffuse">``): its properties
by name (``float``, ``integer``, ``boolean``, ``string``, ``rgb``,
``spectrum``, ``point``, ``vector``, ``transform``) and its nested objects
(``<bsdf>``, ``<texture>``, ``<emitter>``, ``<rfilter>``, ``<film>``,
``<sampler>``, or a ``<ref id>`` to an object defined earlier). Transforms are
4×4 matrices composed as Mitsuba does: each step multiplies from the left.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from .errors import ImportRefused
from .mitsuba_xml import XNode

OBJECT_TAGS = ("bsdf", "texture", "emitter", "rfilter", "film", "sampler", "shape", "sensor", "integrator", "medium", "phase", "volume")
_SPLIT = re.compile(r"[,\s]+")


@dataclass
class Obj:
    tag: str
    type: str
    node: XNode
    props: dict[str, tuple[str, object, XNode]] = field(default_factory=dict)
    children: list[tuple[str | None, Obj]] = field(default_factory=list)
    used: set = field(default_factory=set)

    @property
    def id(self) -> str | None:
        return self.node.attrs.get("id")

    def label(self) -> str:
        return self.node.label()

    def get(self, name: str, default=None, kinds: tuple[str, ...] | None = None):
        self.used.add(name)
        if name not in self.props:
            return default
        kind, value, node = self.props[name]
        if kinds is not None and kind not in kinds:
            raise ImportRefused(f"{node.label()}: '{name}' of {self.label()} must be {' or '.join(kinds)}, not {kind}")
        return value

    def number(self, name: str, default: float) -> float:
        return float(self.get(name, default, ("float", "integer")))

    def child(self, tag: str, name: str | None = None) -> Obj | None:
        for n, o in self.children:
            if o.tag == tag and (name is None or n == name):
                return o
        return None

    def children_of(self, tag: str) -> list[Obj]:
        return [o for _, o in self.children if o.tag == tag]


@dataclass
class Spectrum:
    """A ``<spectrum>`` that is not one number: ``wavelength:value`` pairs, or ``type="blackbody"`` (kelvin)."""

    samples: list[list[float]] = field(default_factory=list)
    kelvin: float | None = None


def _spectrum_pairs(value: str, node: XNode) -> Spectrum:
    pairs = []
    for item in (p for p in _SPLIT.split(value.strip()) if p):
        lam, sep, v = item.partition(":")
        if not sep:
            raise ImportRefused(f"{node.label()}: '{item}' is not a wavelength:value pair")
        pairs.append(floats(f"{lam} {v}", node, 2))
    return Spectrum(samples=pairs)


def _spectrum_plugin(node: XNode) -> Spectrum:
    """``<spectrum type="blackbody"><float name="temperature" .../></spectrum>`` (the only spectrum plugin taken)."""
    kind = node.attrs["type"]
    if kind != "blackbody":
        raise ImportRefused(f"{node.label()}: the spectrum plugin '{kind}' is not supported (blackbody, or wavelength:value pairs)")
    kelvin = None
    for child in node.children:
        if child.tag == "float" and child.attrs.get("name") == "temperature":
            kelvin = floats(_attr(child, "value"), child, 1)[0]
        else:
            raise ImportRefused(f'{child.label()}: a blackbody takes only <float name="temperature">')
    if kelvin is None or not 100.0 <= kelvin <= 1.0e5:
        raise ImportRefused(f"{node.label()}: a blackbody needs a temperature in [100, 100000] kelvin")
    return Spectrum(kelvin=kelvin)


def floats(text: str, node: XNode, n: int | None = None) -> list[float]:
    try:
        values = [float(v) for v in _SPLIT.split(text.strip()) if v]
    except ValueError:
        raise ImportRefused(f"{node.label()}: '{text}' is not a list of numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise ImportRefused(f"{node.label()}: '{text}' has a non-finite number")
    if n is not None and len(values) != n:
        raise ImportRefused(f"{node.label()}: '{text}' must be {n} numbers")
    return values


def _attr(node: XNode, name: str) -> str:
    if name not in node.attrs:
        raise ImportRefused(f"{node.label()}: needs the attribute '{name}'")
    return node.attrs[name]


def _xyz(node: XNode, default: float) -> list[float]:
    if "value" in node.attrs:
        v = floats(node.attrs["value"], node)
        if len(v) == 1:
            return v * 3
        if len(v) == 3:
            return v
        raise ImportRefused(f"{node.label()}: value must be 1 or 3 numbers")
    return [float(floats(node.attrs.get(a, str(default)), node, 1)[0]) for a in "xyz"]


def rotation(axis, degrees: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a)
    if n < 1e-12:
        raise ValueError("zero axis")
    x, y, z = a / n
    t = math.radians(degrees)
    c, s = math.cos(t), math.sin(t)
    m = np.eye(4)
    m[:3, :3] = [
        [c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
        [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
        [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)],
    ]
    return m


def lookat(origin, target, up) -> np.ndarray:
    """Mitsuba's look-at: the camera looks along its +z, with +y up and +x = up × dir (to the left)."""
    o, t, u = (np.asarray(v, dtype=np.float64) for v in (origin, target, up))
    d = t - o
    if np.linalg.norm(d) < 1e-12:
        raise ValueError("origin and target coincide")
    d /= np.linalg.norm(d)
    left = np.cross(u, d)
    if np.linalg.norm(left) < 1e-12:
        raise ValueError("up is parallel to the viewing direction")
    left /= np.linalg.norm(left)
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, o
    return m


def transform(node: XNode) -> np.ndarray:
    m = np.eye(4)
    for step in node.children:
        try:
            if step.tag == "translate":
                s = np.eye(4)
                s[:3, 3] = _xyz(step, 0.0) if "value" in step.attrs else [float(step.attrs.get(a, 0)) for a in "xyz"]
            elif step.tag == "scale":
                s = np.diag([*_xyz(step, 1.0), 1.0])
            elif step.tag == "rotate":
                axis = floats(step.attrs["value"], step, 3) if "value" in step.attrs else [float(step.attrs.get(a, 0)) for a in "xyz"]
                s = rotation(axis, float(_attr(step, "angle")))
            elif step.tag == "matrix":
                v = floats(_attr(step, "value"), step)
                if len(v) == 16:
                    s = np.asarray(v).reshape(4, 4)
                elif len(v) == 9:
                    s = np.eye(4)
                    s[:3, :3] = np.asarray(v).reshape(3, 3)
                else:
                    raise ImportRefused(f"{step.label()}: a matrix is 16 (or 9) numbers, row-major")
            elif step.tag == "lookat":
                s = lookat(
                    floats(_attr(step, "origin"), step, 3),
                    floats(_attr(step, "target"), step, 3),
                    floats(step.attrs.get("up", "0, 1, 0"), step, 3),
                )
            else:
                raise ImportRefused(f"{step.label()}: not a transform step (translate, rotate, scale, matrix, lookat)")
        except ValueError as e:
            raise ImportRefused(f"{step.label()}: {e}") from None
        m = s @ m
    if not np.all(np.isfinite(m)):
        raise ImportRefused(f"{node.label()}: the transform is not finite")
    return m


def _property(node: XNode):
    tag = node.tag
    if tag == "spectrum" and "type" in node.attrs:
        return _spectrum_plugin(node)
    if tag == "transform":
        return transform(node)
    if tag in ("point", "vector"):
        if "value" in node.attrs:
            return floats(node.attrs["value"], node, 3)
        return [float(floats(node.attrs.get(a, "0"), node, 1)[0]) for a in "xyz"]
    value = _attr(node, "value")
    if tag == "float":
        return floats(value, node, 1)[0]
    if tag == "integer":
        try:
            return int(value)
        except ValueError:
            raise ImportRefused(f"{node.label()}: '{value}' is not an integer") from None
    if tag == "boolean":
        if value.lower() not in ("true", "false"):
            raise ImportRefused(f"{node.label()}: '{value}' is not true or false")
        return value.lower() == "true"
    if tag == "string":
        return value
    if tag == "rgb":
        v = floats(value, node)
        if len(v) == 1:
            return v * 3
        if len(v) != 3:
            raise ImportRefused(f"{node.label()}: an rgb value is 1 or 3 numbers")
        return v
    if tag == "spectrum":
        if ":" in value:
            return _spectrum_pairs(value, node)
        v = floats(value, node)
        if len(v) != 1:
            raise ImportRefused(f"{node.label()}: a spectrum value is one number (or wavelength:value pairs)")
        return v * 3
    raise ImportRefused(f"{node.label()}: unknown element <{tag}>")


PROPERTY_TAGS = ("float", "integer", "boolean", "string", "rgb", "spectrum", "point", "vector", "transform")


def build(node: XNode, ids: dict[str, Obj]) -> Obj:
    """The plugin object of ``node`` (its ``type``), properties parsed, children built; ids registered."""
    if "type" not in node.attrs:
        raise ImportRefused(f"{node.label()}: needs a plugin type")
    obj = Obj(node.tag, node.attrs["type"], node)
    for child in node.children:
        if child.tag in PROPERTY_TAGS:
            name = _attr(child, "name")
            obj.props[name] = (child.tag, _property(child), child)
        elif child.tag == "ref":
            ref = _attr(child, "id")
            if ref not in ids:
                raise ImportRefused(f"{child.label()}: no object with id '{ref}' is defined before it")
            obj.children.append((child.attrs.get("name"), ids[ref]))
        elif child.tag in OBJECT_TAGS:
            obj.children.append((child.attrs.get("name"), build(child, ids)))
        else:
            raise ImportRefused(f"{child.label()}: unknown element <{child.tag}> inside {node.label()}")
    if obj.id is not None:
        ids[obj.id] = obj
    return obj
