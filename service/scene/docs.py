"""Writes ``docs/scene-format.md`` (the scene reference) from the contract: ``python -m service.scene.docs [PATH]``.

The reference is generated, never written by hand: one section per model
reachable from `Scene` (walked through every field, union and alias, in
declaration order), grouped by the module that holds it, with the module's
docstring as the manual and a table of the model's fields: type, default,
limits and description. Constraints come from the fields' metadata
(``gt``, ``ge``, ``lt``, ``le``, ``min_length``, ``max_length``, ``pattern``);
the scene-size limits a farm enforces from `Limits` (`FIELD_LIMITS` says
which field each one bounds). A test fails when the committed file differs
from `render()`, and when any field has no description; rerun this after
changing a scene model.
"""

from __future__ import annotations

import ast
import inspect
import json
import sys
import types
import typing
from collections.abc import Iterator
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import annotated_types as at
from pydantic import BaseModel, Tag
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined, to_jsonable_python

from . import textures as _textures
from . import types as _types
from .limits import DEFAULT_LIMITS, Limits
from .scene import Scene

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "docs" / "scene-format.md"

ENV_PREFIX = "CLFARM_LIMIT_"  # service.settings reads CLFARM_LIMIT_<NAME> into Limits

# Which scene-size limit bounds which field ("Model.field"; a model's subclasses inherit
# the entry). The validators that enforce them are in the models (and the submit route
# for what only the uploaded files tell: loaded triangles, voxels, texels).
FIELD_LIMITS: dict[str, tuple[str, ...]] = {
    "Film.width": ("max_width", "max_pixels"),
    "Film.height": ("max_height", "max_pixels"),
    "Film.tile_size": ("max_tasks",),
    "IntegratorBase.spp": ("max_spp",),
    "PathIntegrator.max_depth": ("max_depth",),
    "PhotonIntegrator.max_depth": ("max_depth",),
    "PhotonIntegrator.photons": ("max_photons",),
    "PhotonIntegrator.photon_tasks": ("max_tasks",),
    # The whole document's nesting depth is counted on its JSON text (service/scene/json_limits.py).
    "Scene.shapes": ("max_shapes", "max_spheres", "max_triangles", "max_json_depth"),
    "Scene.lights": ("max_lights",),
    "Scene.materials": ("max_materials",),
    "Mesh.vertices": ("max_inline_vertices", "max_coordinate"),
    "Mesh.file": ("max_triangles", "max_coordinate"),
    "Mesh.asset": ("max_triangles", "max_coordinate"),
    "Mesh.quads": ("max_triangles",),
    "Mesh.subdivide": ("max_triangles",),
    "BezierPatches.tolerance": ("max_triangles",),
    "BSplineSurface.tolerance": ("max_triangles",),
    "Curve.tolerance": ("max_triangles",),
    "BezierPatches.patches": ("max_inline_vertices", "max_coordinate"),
    "BezierPatches.vertices": ("max_inline_vertices", "max_coordinate"),
    "BSplineSurface.control_points": ("max_inline_vertices", "max_coordinate"),
    "Curve.control_points": ("max_inline_vertices", "max_coordinate"),
    "Terrain.points": ("max_inline_vertices", "max_triangles", "max_coordinate"),
    "Sphere.center": ("max_coordinate",),
    "Sphere.radius": ("max_coordinate",),
    "Curve.width": ("max_coordinate",),
    "Camera.eye": ("max_coordinate",),
    "Camera.target": ("max_coordinate",),
    "PointLight.position": ("max_coordinate",),
    "Quad.vertices": ("max_coordinate",),
    "Box.min": ("max_coordinate",),
    "Box.max": ("max_coordinate",),
    "Translate.translate": ("max_coordinate",),
    "Volume.dims": ("max_volume_voxels",),
    "Volume.file": ("max_volume_voxels",),
    "Volume.asset": ("max_volume_voxels",),
    "ImageTexture.file": ("max_texture_texels",),
    "ImageTexture.asset": ("max_texture_texels",),
    "Animation.end": ("max_frames", "max_tasks"),
    "Animation.tracks": ("max_animation_keys",),
}

# Modules whose documented aliases (``Name = Annotated[...]`` followed by a docstring) the
# reference names and links instead of spelling out.
_ALIAS_MODULES = (_types, _textures)


# -- walking the contract ---------------------------------------------------------------------
def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _args(tp: Any) -> tuple:
    return typing.get_args(tp)


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (Union, types.UnionType)


def field_hints(model: type[BaseModel]) -> dict[str, Any]:
    """The fields' annotations as written (aliases and their metadata kept), in declaration order."""
    hints = typing.get_type_hints(model, include_extras=True)
    return {name: hints[name] for name in model.model_fields}


def _models_in(tp: Any) -> Iterator[type[BaseModel]]:
    if _is_model(tp):
        yield tp
        return
    for arg in _args(tp) if typing.get_origin(tp) is not Literal else ():
        if isinstance(arg, FieldInfo) or not (isinstance(arg, type) or typing.get_origin(arg) is not None):
            continue  # metadata of an Annotated, or a literal value
        yield from _models_in(arg)


def models(root: type[BaseModel] = Scene) -> list[type[BaseModel]]:
    """Every model reachable from ``root``, depth first in field order: a stable order."""
    seen: list[type[BaseModel]] = []

    def visit(model: type[BaseModel]) -> None:
        if model in seen:
            return
        seen.append(model)
        for hint in field_hints(model).values():
            for inner in _models_in(hint):
                visit(inner)

    visit(root)
    return seen


def _alias_docstrings(module: types.ModuleType) -> dict[str, str]:
    """``{name: docstring}`` of the module-level assignments followed by a string literal."""
    tree = ast.parse(inspect.getsource(module))
    out = {}
    for stmt, nxt in zip(tree.body, tree.body[1:], strict=False):
        targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target] if isinstance(stmt, ast.AnnAssign) else []
        if (
            len(targets) == 1
            and isinstance(targets[0], ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            out[targets[0].id] = inspect.cleandoc(nxt.value.value)
    return out


def aliases() -> list[tuple[str, Any, str]]:
    """(name, annotation, docstring) of each documented value type, in source order."""
    out = []
    for module in _ALIAS_MODULES:
        for name, doc in _alias_docstrings(module).items():
            value = getattr(module, name, None)
            if typing.get_origin(value) is Annotated:
                out.append((name, value, doc))
    return out


# -- rendering one field ------------------------------------------------------------------------
def _anchor(name: str) -> str:
    return name.lower()


def _link(name: str) -> str:
    return f"[{name}](#{_anchor(name)})"


def _json(value: Any) -> str:
    return json.dumps(to_jsonable_python(value), ensure_ascii=False)


def _number(value: Any) -> str:
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


_SCALARS = {bool: "bool", int: "int", float: "float", str: "string", type(None): "null"}


def type_text(tp: Any, named: list[tuple[str, Any, str]] | None = None) -> str:
    """A readable type: ``float``, ``[float, float, float]``, ``one of: "box" | "tent"``, model links."""
    named = aliases() if named is None else named
    for name, alias, _ in named:
        if _untagged(tp) == alias:
            return _link(name)
    origin = typing.get_origin(tp)
    if tp in _SCALARS:
        return _SCALARS[tp]
    if isinstance(tp, type) and issubclass(tp, Enum):
        return "one of: " + " | ".join(f"`{_json(v.value)}`" for v in tp)
    for scalar, text in _SCALARS.items():
        if isinstance(tp, type) and issubclass(tp, scalar) and scalar is not bool:
            return text  # a subclass of a scalar (a strict or constrained number type) reads as the scalar
    if _is_model(tp):
        return _link(tp.__name__)
    if origin is Annotated:
        return type_text(_args(tp)[0], named)
    if origin is Literal:
        values = [f"`{_json(v)}`" for v in _args(tp)]
        return values[0] if len(values) == 1 else "one of: " + " | ".join(values)
    if _is_union(tp):
        members = [a for a in _args(tp) if a is not type(None)]
        texts = [type_text(a, named) for a in members]
        if len(members) > 1 and all(_is_model(_strip(a)) for a in members):
            text = "one of: " + " | ".join(texts)
        else:
            text = (", or " if any("|" in t for t in texts) else " or ").join(texts)
        if type(None) in _args(tp):
            text += ", or null" if "|" in text else " or null"
        return text
    if origin is tuple:
        args = _args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"[{type_text(args[0], named)}, ...]"
        return "[" + ", ".join(type_text(a, named) for a in args) + "]"
    if origin is list:
        return f"list of {type_text(_args(tp)[0], named)}"
    if origin is dict:
        key, value = _args(tp)
        return f"map of {type_text(key, named)} to {type_text(value, named)}"
    raise TypeError(f"no readable form for the annotation {tp!r}")


def _untagged(tp: Any) -> Any:
    """``tp`` without the `Tag`s of a callable-discriminated union (``Annotated[Albedo, Tag("rgb")]`` is Albedo)."""
    if typing.get_origin(tp) is not Annotated:
        return tp
    base, *metadata = _args(tp)
    kept = tuple(m for m in metadata if not isinstance(m, Tag))
    if len(kept) == len(metadata):
        return tp
    return Annotated[(base, *kept)] if kept else base


def _strip(tp: Any) -> Any:
    while typing.get_origin(tp) is Annotated:
        tp = _args(tp)[0]
    return tp


def _metadata_constraints(metadata: list | tuple) -> list[str]:
    out = []
    for m in metadata:
        for cls, attr, op in ((at.Gt, "gt", ">"), (at.Ge, "ge", "≥"), (at.Lt, "lt", "<"), (at.Le, "le", "≤")):
            if isinstance(m, cls):
                out.append(f"{op} {_number(getattr(m, attr))}")
        if isinstance(m, at.MinLen):
            out.append(f"at least {m.min_length} items")
        if isinstance(m, at.MaxLen):
            out.append(f"at most {m.max_length} items")
        pattern = getattr(m, "pattern", None)
        if isinstance(pattern, str):
            out.append(f"matches `{pattern}`")
        if isinstance(m, FieldInfo):
            out += _metadata_constraints(m.metadata)
    return out


def _item_constraints(tp: Any) -> list[str]:
    """Constraints on a tuple's items (``tuple[Annotated[float, Field(gt=0)], ...]``)."""
    tp = _strip(tp)
    if _is_union(tp):
        return [c for a in _args(tp) if a is not type(None) for c in _item_constraints(a)]
    if typing.get_origin(tp) is not tuple:
        return []
    per_item = [_metadata_constraints(_args(a)[1:]) if typing.get_origin(a) is Annotated else [] for a in _args(tp)]
    if not any(per_item):
        return []
    if all(p == per_item[0] for p in per_item):
        return ["each " + ", ".join(per_item[0])]
    return [f"[{i}] " + ", ".join(p) for i, p in enumerate(per_item) if p]


def limits_of_field(model: type[BaseModel], field: str) -> tuple[str, ...]:
    for cls in model.__mro__:
        names = FIELD_LIMITS.get(f"{cls.__name__}.{field}")
        if names is not None:
            return names
    return ()


def _limit_text(name: str) -> str:
    return f"{_link_to_limit(name)} (default {_number(getattr(DEFAULT_LIMITS, name))}, `{ENV_PREFIX}{name.upper()}`)"


def _link_to_limit(name: str) -> str:
    return f"[`{name}`](#limits)"


def constraints_text(model: type[BaseModel], field: str, hint: Any) -> str:
    info = model.model_fields[field]
    parts = _metadata_constraints(info.metadata)
    if _is_string_field(hint):
        parts = [p.replace(" items", " characters") for p in parts]
    parts += _item_constraints(hint)
    parts += ["limit " + _limit_text(name) for name in limits_of_field(model, field)]
    return "; ".join(parts)


def _is_string_field(hint: Any) -> bool:
    tp = _strip(hint)
    if _is_union(tp):
        return any(_strip(a) is str for a in _args(tp))
    return tp is str


def default_text(info: FieldInfo) -> str:
    if info.default_factory is not None:
        value = info.default_factory()  # type: ignore[call-arg]
        if isinstance(value, BaseModel):
            shown = value.model_dump(mode="json", exclude_defaults=True)
            if "type" in type(value).model_fields:
                shown = {"type": value.type, **shown}  # type: ignore[attr-defined]
            return f"`{_json(shown)}`"
        return f"`{_json(value)}`"
    if info.default is PydanticUndefined:
        return "required"
    return f"`{_json(info.default)}`"


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


# -- the document -------------------------------------------------------------------------------
def _module_path(module_name: str) -> str:
    return module_name.replace(".", "/") + ".py"


def _used_in(all_models: list[type[BaseModel]]) -> dict[type[BaseModel], list[str]]:
    used: dict[type[BaseModel], list[str]] = {}
    for model in all_models:
        for field, hint in field_hints(model).items():
            for inner in dict.fromkeys(_models_in(hint)):
                used.setdefault(inner, []).append(f"{_link(model.__name__)}.`{field}`")
    return used


def _model_section(model: type[BaseModel], used_in: list[str], named: list) -> list[str]:
    lines = [f"### {model.__name__}", ""]
    doc = model.__dict__.get("__doc__")
    if doc:
        lines += [inspect.cleandoc(doc), ""]
    if used_in:
        lines += ["Used in: " + ", ".join(dict.fromkeys(used_in)) + ".", ""]
    lines += ["| field | type | default | limits | description |", "|---|---|---|---|---|"]
    for field, hint in field_hints(model).items():
        info = model.model_fields[field]
        cells = [f"`{field}`", type_text(hint, named), default_text(info), constraints_text(model, field, hint), info.description or ""]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return lines + [""]


def _aliases_section(named: list) -> list[str]:
    lines = [
        "## Value types",
        "",
        "Named types the tables link to. Every number in a scene is finite (no NaN, no infinity),",
        "and unknown keys are rejected (`service/scene/types.py`).",
        "",
    ]
    for name, alias, doc in named:
        shown = type_text(_args(alias)[0], [n for n in named if n[0] != name])
        lines += [f"### {name}", "", f"Type: {shown}.", "", doc, ""]
    return lines


def _limits_section() -> list[str]:
    lines = [
        "## Limits",
        "",
        inspect.cleandoc(sys.modules[Limits.__module__].__doc__ or ""),
        "",
        "| limit | default | environment variable | must be | description |",
        "|---|---|---|---|---|",
    ]
    for name, info in Limits.model_fields.items():
        cells = [
            f"`{name}`",
            _number(getattr(DEFAULT_LIMITS, name)),
            f"`{ENV_PREFIX}{name.upper()}`",
            "; ".join(_metadata_constraints(info.metadata)),
            info.description or "",
        ]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return lines + [""]


def render() -> str:
    all_models = models()
    named = aliases()
    used = _used_in(all_models)
    by_module: dict[str, list[type[BaseModel]]] = {}
    for model in all_models:
        by_module.setdefault(model.__module__, []).append(model)
    contents = [_link(m.__name__) for members in by_module.values() for m in members]
    lines = [
        "<!-- Generated by `python -m service.scene.docs` from the scene models; do not edit by hand. -->",
        "",
        "# The scene format",
        "",
        "A job is one JSON document, the [Scene](#scene) (examples in `examples/`). The API validates it",
        "completely before any worker sees it, and every error names the field",
        "(`shapes[3].material.ior: must be > 1`). Each table below lists a model's fields: the type",
        "(links lead to nested models and [value types](#value-types)), the default (`required` when",
        "there is none), the constraints and the farm's [limits](#limits) that apply, and what the field",
        "means. Units: lengths and positions in world units, angles in degrees, colours in linear RGB.",
        "",
        "Contents: " + ", ".join([*contents, "[value types](#value-types)", "[limits](#limits)"]) + ".",
        "",
    ]
    for module_name, members in by_module.items():
        module = sys.modules[module_name]
        lines += [f"## `{_module_path(module_name)}`", "", inspect.cleandoc(module.__doc__ or ""), ""]
        for model in members:
            lines += _model_section(model, used.get(model, []), named)
    lines += _aliases_section(named)
    lines += _limits_section()
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    path = Path(argv[0]) if argv else DEFAULT_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render())
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
