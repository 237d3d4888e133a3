"""Hostile scenes and requests found by red-teaming the farm: each is a clear 4xx naming the field over
real HTTP (never a 500 or a dropped connection), and nothing is queued for a worker."""

from __future__ import annotations

import httpx
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

HUGE = 2**64  # JSON allows any integer; numpy's int64 and the kernels' int32 do not


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


def jobs_total(http) -> int:
    return len(http.get("/v1/jobs", params={"limit": 500}).json()["jobs"])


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
        (lambda s: s.update(integrator={"type": "photon", "photons": 1000, "rr_depth": HUGE}), "integrator.rr_depth: must be <= 2147483647"),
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
