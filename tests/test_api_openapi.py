"""openapi.yaml is the app's contract: it must equal app.openapi() (regenerate with python -m service.api.openapi)."""

from __future__ import annotations

import yaml
from farm_fixtures import REPO

from service.api.openapi import document


def test_openapi_yaml_matches_the_app():
    on_disk = yaml.safe_load((REPO / "openapi.yaml").read_text())
    assert on_disk == document(), "openapi.yaml is stale: run `python -m service.api.openapi`"


def test_the_job_submission_is_described_as_a_scene_body():
    doc = document()
    body = doc["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    # a clfarm scene, or an import request naming an uploaded glTF / Mitsuba XML scene (service/importers/farm.py)
    assert body == {"oneOf": [{"$ref": "#/components/schemas/Scene"}, {"$ref": "#/components/schemas/ImportRequest"}]}
    assert "import" in doc["components"]["schemas"]["ImportRequest"]["properties"]
    scene = doc["components"]["schemas"]["Scene"]
    assert {"camera", "film"} <= set(scene["required"])
    assert "Sphere" in doc["components"]["schemas"]
