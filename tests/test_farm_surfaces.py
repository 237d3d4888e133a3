"""The smooth shapes and spectra through the real farm (Redis, API, workers) give the in-process image."""

from __future__ import annotations

import json
from pathlib import Path

from farm_fixtures import assert_same_image, render_in_process, shared_farm  # noqa: F401

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_curves_example_through_the_farm_equals_the_in_process_render(shared_farm, tmp_path):
    """Every new shape but the teapot (bspline_surface, Bézier and B-spline curves, tubes, camera-facing ribbons),
    spectral emission and reflectance, tiled on the farm's workers."""
    scene = json.loads((EXAMPLES / "curves.json").read_text())
    scene["film"].update(width=48, height=32, tile_size=16)
    scene["integrator"].update(spp=4)
    res = shared_farm.client.submit(scene, priority=60)
    job = shared_farm.wait_job(res["id"])
    assert job["state"] == "done", job
    out = tmp_path / "farm.exr"
    shared_farm.client.fetch_image(res["id"], out)
    assert_same_image(out, render_in_process(scene))
