"""The volume integrator through the farm (real redis-server, uvicorn, worker processes, kernels).

`clfarm submit` uploads the density grid and the meshes a scene names by path
and names them by sha256; the farm's render equals the in-process render of
the scene file. The API refuses a volume it cannot use with the field named:
a grid given by path, an unknown asset, a raw grid of the wrong size.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from farm_fixtures import REPO, assert_same_image, shared_farm  # noqa: F401

FLOOR_OBJ = "v -3 -1 -3\nv 3 -1 -3\nv 3 -1 3\nv -3 -1 3\nf 1 3 2\nf 1 4 3\n"


def shell_grid(n: int = 24) -> np.ndarray:
    """A soft ball with a denser shell: [z, y, x] float32 densities in [0, 1]."""
    c = (np.arange(n) + 0.5) / n * 2 - 1
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    r = np.sqrt(x * x + y * y + z * z)
    return (np.clip(1 - r, 0, 1) + 0.8 * np.exp(-(((r - 0.6) / 0.08) ** 2))).astype(np.float32)


def volume_scene(volume: dict) -> dict:
    return {
        "name": "volume-farm",
        "camera": {"eye": [2.2, 1.2, 3.0], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 32, "height": 32, "tile_size": 16, "filter": {"type": "gaussian"}},
        "integrator": {"type": "volume", "spp": 2, "seed": 5},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.6, 0.6, 0.55]}},
        "shapes": [{"type": "mesh", "file": "floor.obj", "material": "floor"}],
        "lights": [{"type": "point", "position": [2, 3, 2.5], "intensity": [12, 12, 12]}],
        "volume": {
            "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]},
            "transfer": {"points": [[0, 0, 0, 0, 0], [0.3, 0.2, 0.5, 1.0, 0.3], [1.0, 1.0, 0.6, 0.2, 0.9]]},
            "step": 0.03,
            "reference_step": 0.1,
            "shading": {"kd": 0.8, "ks": 0.2, "exponent": 16, "ambient": 0.3},
            **volume,
        },
    }


@pytest.fixture
def scene_dir(tmp_path):
    np.save(tmp_path / "grid.npy", shell_grid())
    (tmp_path / "floor.obj").write_text(FLOOR_OBJ)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(volume_scene({"file": "grid.npy"})))
    return path


def test_a_volume_scene_submitted_by_path_renders_as_in_process(shared_farm, scene_dir, tmp_path):
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    env = {**os.environ, "CLFARM_URL": shared_farm.url, "PYTHONPATH": str(REPO)}
    sub = subprocess.run(
        [sys.executable, "-m", "service.cli", "submit", str(scene_dir), "--wait"], env=env, capture_output=True, text=True, timeout=120
    )
    assert sub.returncode == 0, sub.stderr
    jid = sub.stdout.strip().splitlines()[0]
    job = shared_farm.client.job(jid)
    assert job["state"] == "done" and job["stage"] == "tiles" and job["photon_counts"] is None
    # The farm's scene names the grid and the mesh by the sha256 of the files' bytes.
    stored = shared_farm.client.http.get(f"/v1/jobs/{jid}/scene").json()
    grid_sha = hashlib.sha256((scene_dir.parent / "grid.npy").read_bytes()).hexdigest()
    assert stored["volume"]["asset"] == grid_sha and stored["volume"]["file"] is None and stored["volume"]["format"] == "npy"
    assert stored["shapes"][0]["asset"] == hashlib.sha256(FLOOR_OBJ.encode()).hexdigest()
    shared_farm.client.fetch_image(jid, tmp_path / "farm.exr")
    scene = validate_scene(json.loads(scene_dir.read_text()))
    image, _ = render_frame(scene, AssetSource(base_dir=scene_dir.parent))
    assert image.rgba[..., 3].max() > 0.5, "the volume is in the frame"
    assert_same_image(tmp_path / "farm.exr", image)


def test_the_api_checks_the_volume_it_is_given(shared_farm):
    client = shared_farm.client

    def errors(volume: dict) -> list[str]:
        scene = volume_scene(volume)
        scene["shapes"] = []
        r = client.http.post("/v1/jobs", content=json.dumps(scene), headers={"content-type": "application/json"})
        assert r.status_code == 422, r.text
        return r.json()["errors"]

    assert any(e.startswith("volume.file: a farm scene names volume grids by asset sha256") for e in errors({"file": "grid.npy"}))
    unknown = "ab" * 32
    assert f"volume.asset: unknown asset {unknown} (upload it with POST /v1/assets)" in errors({"asset": unknown, "format": "npy"})
    raw = client.upload_asset(np.zeros(100, np.uint8).tobytes())
    found = errors({"asset": raw, "format": "raw", "dims": [8, 8, 8], "dtype": "uint8"})
    assert any(e.startswith("volume.asset: the raw file has 100 bytes") for e in found), found
