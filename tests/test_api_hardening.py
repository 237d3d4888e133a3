"""Hostile scenes and requests found by red-teaming the farm: each is a clear 4xx naming the field over
real HTTP (never a 500 or a dropped connection), and nothing is queued for a worker."""

from __future__ import annotations

import json

import numpy as np
import pytest
from farm_fixtures import REPO, api_farm, tiny_scene  # noqa: F401

from tests.test_api_validation import http, jobs_total  # noqa: F401  (the API's client fixture and job count)

HUGE = 2**64  # JSON allows any integer; numpy's int64 and the kernels' int32 do not


def triangle(**fields) -> dict:
    return {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "indices": [[0, 1, 2]], **fields}


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda s: s["shapes"].append(triangle(indices=[[0, 1, HUGE]])), "shapes[3].indices[0][2]: 18446744073709551616 is out of range"),
        (lambda s: s["shapes"].append(triangle(indices=[[0, 1, -HUGE]])), "shapes[3].indices[0][2]: -18446744073709551616 is out of range"),
        (lambda s: s["shapes"].append(triangle(indices=None, quads=[[0, 1, 3, HUGE]])), "shapes[3].quads[0][3]:"),
        (lambda s: s["shapes"].append(triangle(quads=[[0, 1, 3, 2]], subdivide=1, creases=[[0, HUGE]])), "shapes[3].creases[0][1]:"),
        (
            lambda s: s["shapes"].append({"type": "bezier_patches", "vertices": [[0, 0, 0]] * 16, "patch_indices": [[0] * 15 + [HUGE]]}),
            "shapes[3].patch_indices[0][15]:",
        ),
        (lambda s: s["integrator"].update(rr_depth=HUGE), "integrator.rr_depth: must be <= 2147483647"),
        (lambda s: s["integrator"].update(rr_depth=2**31), "integrator.rr_depth: must be <= 2147483647"),
        (lambda s: s.update(integrator={"type": "photon", "photons": 1000, "rr_depth": HUGE}), "integrator.rr_depth: must be <="),
    ],
)
def test_integers_past_int64_or_int32_are_422_naming_the_field(http, edit, field):
    scene = tiny_scene()
    edit(scene)
    before = jobs_total(http)
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any(e.startswith(field) for e in r.json()["errors"]), r.json()["errors"]
    assert jobs_total(http) == before


CURVE = {"type": "curve", "control_points": [[0, 0, 0], [0, 0.3, 0], [0, 0.6, 0], [0, 1, 0]], "width": 0.02}


@pytest.mark.parametrize(
    "edit, field",
    [
        # "> 0" let these through; they underflowed to 0 (or overflowed to inf) in the worker and every tile failed
        (lambda s: s["film"].update(filter={"type": "gaussian", "sigma": 1e-300}), "film.filter.sigma: must be >= 0.001"),
        (lambda s: s["film"].update(filter={"type": "box", "radius": 1e-300}), "film.filter.radius: must be >= 0.001"),
        (lambda s: s.update(integrator={"type": "photon", "photons": 1000, "radius": 1e-300}), "integrator.radius: must be >= 1e-30"),
        (lambda s: s["shapes"].append({**CURVE, "width": 1e300}), "shapes[3].width: 1e+300 is beyond the limit max_coordinate"),
        (lambda s: s["shapes"].append(triangle(uvs=[[0, 0], [1e300, 0], [0, 1], [1, 1]])), "shapes[3].uvs: must be finite numbers"),
    ],
)
def test_sizes_that_vanish_or_overflow_in_the_worker_are_422(http, edit, field):
    scene = tiny_scene()
    edit(scene)
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any(e.startswith(field) for e in r.json()["errors"]), r.json()["errors"]


def test_the_smallest_sizes_allowed_still_render(tmp_path):
    """The bounds' own values are accepted and render to finite pixels in-process (the same code as a worker)."""
    from service.scene import Limits, validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    scene = tiny_scene(width=8, height=8, tile=8, spp=1)
    scene["film"]["filter"] = {"type": "gaussian", "sigma": 1e-3, "radius": 1e-3}
    scene["shapes"].append({**CURVE, "width": 1e-30})
    image, _ = render_frame(validate_scene(json.dumps(scene), Limits()), AssetSource(base_dir=tmp_path))
    assert np.isfinite(image.rgba).all()


@pytest.mark.parametrize("import_request", [False, True], ids=["scene", "import-request"])
def test_an_integer_of_thousands_of_digits_is_422_not_500(http, import_request):
    """Python's json refuses integers past 4300 digits with a plain ValueError (it was a 500 and a reset connection)."""
    text = json.dumps(tiny_scene()).replace('"spp": 8', '"spp": ' + "9" * 5000)
    if import_request:  # a body that mentions "import" is first read as an import request
        text = text[:-1] + ', "import": 1}'
    r = http.post("/v1/jobs", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert any(e.startswith("scene is not valid JSON:") and "4300 digits" in e for e in r.json()["errors"]), r.json()


@pytest.mark.parametrize(
    "content, message",
    [
        (json.dumps({"name": "x"}).replace('"x"', "9" * 5000).encode(), "scene.json is not valid JSON"),
        ('{"name": "t\xe9"}'.encode("latin-1"), "scene.json is not UTF-8 text (byte 11"),
    ],
    ids=["huge-integer", "latin-1"],
)
def test_a_scene_file_json_cannot_read_is_exit_2_naming_it(tmp_path, content, message):
    from inprocess_cli import clfarm_in_process

    scene = tmp_path / "scene.json"
    scene.write_bytes(content)
    result = clfarm_in_process("render", scene, "-o", tmp_path / "out.exr", "--in-process")
    assert result.exit_code == 2, result.stdout
    assert message in " ".join(result.output.split()), result.output


@pytest.mark.parametrize(
    "overrides, error",
    [
        ([], "overrides: must be an object"),  # ([], "" and 0 were taken as "no overrides")
        ("", "overrides: must be an object"),
        ({"resolution": [True, True]}, "overrides.resolution: must be"),  # (was a 1x1 render)
        ({"defines": []}, "overrides.defines: must be an object"),
    ],
)
def test_import_overrides_of_the_wrong_type_are_422(http, overrides, error):
    xml = (REPO / "examples" / "import" / "spheres.xml").read_bytes()
    sha = http.post("/v1/assets", content=xml).json()["sha256"]
    r = http.post("/v1/jobs", json={"import": {"format": "mitsuba", "asset": sha, "name": "s.xml"}, "overrides": overrides})
    assert r.status_code == 422, r.text
    assert any(e.startswith(error) for e in r.json()["errors"]), r.json()["errors"]


@pytest.mark.parametrize("content_type", ["text/plain", None, "application/x-www-form-urlencoded"])
def test_a_scene_sent_without_the_json_type_is_read_as_json(http, content_type):
    """The body is the scene whatever its Content-Type says (curl -d sends a form type, a bare requests.post none):
    a client that forgot the header is served, not refused; what is not JSON is a 422 as before."""
    headers = {"content-type": content_type} if content_type else {}
    ok = http.post("/v1/jobs", content=json.dumps(tiny_scene()), headers=headers)
    assert ok.status_code == 201, ok.text
    http.delete(f"/v1/jobs/{ok.json()['id']}")
    bad = http.post("/v1/jobs", content="film=1", headers=headers)
    assert bad.status_code == 422 and any("JSON" in e for e in bad.json()["errors"]), bad.text


def test_an_integer_of_thousands_of_digits_on_the_refine_route_is_422(http):
    """FastAPI answered a JSON integer past Python's 4300 digits with a bare 400 (json.loads raises a plain ValueError).
    (The other JSON body route, PATCH /v1/jobs/{id}, reads at most 4096 bytes: 413 before any parse.)"""
    jid = http.post("/v1/jobs", json=tiny_scene()).json()["id"]
    r = http.post(f"/v1/jobs/{jid}/refine", content='{"add_spp": ' + "9" * 5000 + "}", headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert any(e.startswith("body: not valid JSON: ") and "4300 digits" in e for e in r.json()["errors"]), r.json()
    http.delete(f"/v1/jobs/{jid}")


@pytest.mark.parametrize(
    "method, path, allowed",
    [
        ("PUT", "/v1/jobs", {"GET", "POST"}),  # (two routes of one path: Starlette names the first one's methods)
        ("POST", "/v1/jobs/abcdef", {"GET", "PATCH", "DELETE"}),
        ("GET", "/v1/jobs/abcdef/refine", {"POST"}),
        ("GET", "/v1/session", {"POST", "DELETE"}),
    ],
)
def test_405_names_the_allowed_methods(http, method, path, allowed):
    """RFC 9110: a 405 carries Allow, listing every method of every route of that path."""
    r = http.request(method, path)
    assert r.status_code == 405, (r.status_code, r.text)
    assert "Allow" in r.headers, dict(r.headers)
    assert set(r.headers["Allow"].split(", ")) == allowed | ({"HEAD"} if "GET" in allowed else set()), r.headers["Allow"]


@pytest.mark.parametrize("content_type", ["text/plain", None, "application/x-www-form-urlencoded"])
def test_a_refine_sent_without_the_json_type_is_read_as_json(http, content_type):
    """`curl -X POST -d '{"add_spp": 4}' .../refine` (a form type) was a 422 `body: Input should be a valid
    dictionary`, while POST /v1/jobs and PATCH /v1/jobs/{id} read their JSON whatever the type (docs/operations.md).
    Checked on a queued job: past the body, the refine answers 409 (only a done job can be refined)."""
    headers = {"content-type": content_type} if content_type else {}
    jid = http.post("/v1/jobs", json=tiny_scene()).json()["id"]
    r = http.post(f"/v1/jobs/{jid}/refine", content='{"add_spp": 4}', headers=headers)
    assert r.status_code == 409 and "only a done job can be refined" in r.json()["detail"], r.text
    bad = http.post(f"/v1/jobs/{jid}/refine", content="add_spp=4", headers=headers)
    assert bad.status_code == 422 and bad.json()["errors"][0].startswith("body: not valid JSON"), bad.text
    wrong = http.post(f"/v1/jobs/{jid}/refine", content='{"add_spp": 0}', headers=headers)
    assert wrong.status_code == 422 and wrong.json()["errors"][0].startswith("body.add_spp: "), wrong.text
    http.delete(f"/v1/jobs/{jid}")
