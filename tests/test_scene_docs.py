"""docs/scene-format.md is generated from the scene models (python -m service.scene.docs), and every
field of the scene contract and every property of the HTTP contract says what it means."""

from __future__ import annotations

import re

from farm_fixtures import REPO
from pydantic import BaseModel

from service.api.openapi import document
from service.scene import docs
from service.scene.limits import Limits
from service.scene.scene import Scene


def test_scene_format_md_matches_the_models():
    on_disk = (REPO / "docs" / "scene-format.md").read_text()
    assert on_disk == docs.render(), "docs/scene-format.md is stale: run `python -m service.scene.docs`"


def test_the_walk_reaches_every_kind_of_every_union():
    names = {m.__name__ for m in docs.models()}
    expected = {
        "Scene", "Camera", "Film", "Crop", "BoxFilter", "TentFilter", "GaussianFilter", "MitchellFilter",
        "PathIntegrator", "PhotonIntegrator", "VolumeIntegrator",
        "Diffuse", "BlinnPhong", "Mirror", "Conductor", "Dielectric", "ImageTexture", "CheckerTexture",
        "Mesh", "Sphere", "Rectangle", "Quad", "Box",
        "Translate", "Scale", "RotateX", "RotateY", "RotateZ", "Matrix",
        "PointLight", "EnvironmentLight",
        "Volume", "Bounds", "PointsTransfer", "ColormapTransfer", "VolumeShading",
    }  # fmt: skip
    assert expected <= names, f"not reached: {sorted(expected - names)}"


def test_every_scene_field_has_a_description():
    missing = [f"{m.__name__}.{name}" for m in docs.models() for name, f in m.model_fields.items() if not (f.description or "").strip()]
    missing += [f"Limits.{name}" for name, f in Limits.model_fields.items() if not (f.description or "").strip()]
    assert not missing, f"fields without a description: {missing}"


def test_every_openapi_property_has_a_description():
    schemas = document()["components"]["schemas"]
    missing = [
        f"{name}.{prop}"
        for name, schema in schemas.items()
        for prop, spec in schema.get("properties", {}).items()
        if not spec.get("description")
    ]
    assert not missing, f"openapi.yaml properties without a description: {missing}"


def _rows(text: str) -> dict[tuple[str, str], str]:
    """(model, field) -> its table row."""
    rows, model = {}, ""
    for line in text.splitlines():
        if line.startswith("### "):
            model = line[4:]
        elif line.startswith("| `"):
            rows[(model, line.split("|")[1].strip().strip("`"))] = line
    return rows


def test_each_table_row_shows_the_fields_type_default_and_limits():
    rows = _rows(docs.render())
    assert rows[("Camera", "fov")].startswith("| `fov` | float or null | `null` | > 0; < 180 |")  # required by type, not always
    assert rows[("Camera", "eye")].startswith("| `eye` | [Vec3](#vec3) | required |")
    assert "[Vec3](#vec3)" in rows[("Camera", "eye")]
    assert "one of: [BoxFilter](#boxfilter) \\| [TentFilter](#tentfilter)" in rows[("Film", "filter")]
    assert '`{"type": "gaussian"}`' in rows[("Film", "filter")]  # a default factory's model, as the JSON that makes it
    assert 'one of: `"bilinear"` \\| `"nearest"`' in rows[("ImageTexture", "filter")]
    assert "each > 0, ≤ 1000000" in rows[("ImageTexture", "scale")]  # constraints of a tuple's items
    width = rows[("Film", "width")]
    assert "≥ 1" in width and "`CLFARM_LIMIT_MAX_WIDTH`" in width and "16384" in width
    assert "`CLFARM_LIMIT_MAX_SPP`" in rows[("VolumeIntegrator", "spp")]  # a limit of a base class's field
    assert "[Albedo](#albedo)" in rows[("Mirror", "reflectance")] and "[RGB](#rgb)" in rows[("Conductor", "eta")]


def test_every_limit_is_attached_to_the_field_it_bounds():
    attached = {name for names in docs.FIELD_LIMITS.values() for name in names}
    assert attached == set(Limits.model_fields), "a limit is not attached to a field in docs.FIELD_LIMITS (or names no limit)"
    by_name: dict[str, type[BaseModel]] = {m.__name__: m for m in docs.models()}
    from service.scene.integrator import IntegratorBase

    by_name["IntegratorBase"] = IntegratorBase
    for key in docs.FIELD_LIMITS:
        model, field = key.split(".")
        assert model in by_name and field in by_name[model].model_fields, f"FIELD_LIMITS names no field: {key}"


def test_every_link_leads_to_a_section():
    text = docs.render()
    headings = {re.sub(r"[^a-z0-9_ -]", "", h.lower()).replace(" ", "-") for h in re.findall(r"^#+ (.+)$", text, re.M)}
    targets = set(re.findall(r"\]\(#([^)]+)\)", text))
    assert targets, "the reference links nothing"
    assert targets <= headings, f"links to no section: {sorted(targets - headings)}"


def test_scene_is_the_root():
    assert docs.models()[0] is Scene


def test_the_command_writes_the_reference_to_the_path_given(tmp_path, capsys):
    out = tmp_path / "sub" / "scene-format.md"
    docs.main([str(out)])
    assert out.read_text() == docs.render()
    assert str(out) in capsys.readouterr().out
