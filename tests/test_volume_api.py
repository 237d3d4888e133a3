"""A farm scene names its volume grid by asset: the API refuses paths, unknown
assets and grids that do not parse or are too large, naming ``volume.asset``
(the grid is read completely, as a worker reads it), and accepts a good one."""

from __future__ import annotations

import io

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


def volume_scene(**volume) -> dict:
    d = tiny_scene()
    d["integrator"] = {"type": "volume", "spp": 1}
    d["volume"] = {"step": 0.05, "transfer": {"points": [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]}, **volume}
    return d


def npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def errors(http, scene) -> list[str]:
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    return r.json()["errors"]


def test_a_volume_file_path_and_an_unknown_asset_are_refused(http):
    assert any(
        e.startswith("volume.file: a farm scene names volume grids by asset sha256") for e in errors(http, volume_scene(file="grid.npy"))
    )
    assert any(e.startswith("volume.asset: unknown asset " + "cd" * 32) for e in errors(http, volume_scene(asset="cd" * 32, format="npy")))


def test_grids_that_do_not_parse_or_fit_are_refused(http):
    flat = http.post("/v1/assets", content=npy(np.zeros((4, 4), np.float32))).json()["sha256"]
    assert any(e.startswith("volume.asset: the .npy array has shape (4, 4)") for e in errors(http, volume_scene(asset=flat, format="npy")))
    raw = http.post("/v1/assets", content=bytes(100)).json()["sha256"]
    assert any(
        e.startswith("volume.asset: the raw file has 100 bytes")
        for e in errors(http, volume_scene(asset=raw, format="raw", dims=[4, 4, 4], dtype="uint16"))
    )


def test_a_good_grid_asset_is_accepted(http):
    sha = http.post("/v1/assets", content=npy(np.ones((4, 5, 6), np.float32))).json()["sha256"]
    r = http.post("/v1/jobs", json=volume_scene(asset=sha, format="npy"))
    assert r.status_code == 201, r.text
    http.delete(f"/v1/jobs/{r.json()['id']}")
