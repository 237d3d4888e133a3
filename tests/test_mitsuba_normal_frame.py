"""Mitsuba's normalmap frame is (dp/du, N × dp/du, N) whatever the uv layout's handedness, so the importer sets
`normal_bitangent: cross`. bench/scene_fuzz.py round 5 found every PLY's normal map tilted the wrong way in v: the
importer turns a PLY's v for a bitmap's rows (docs/import.md), which flipped clfarm's uv-handed bitangent (a quad
tilted toward its light rendered at 0.57 of Mitsuba's mean).

Mitsuba-free reference: the same quad as a `rectangle` (which the importer meshes with explicit tangents in
Mitsuba's frame) and as a PLY, under one normal map tilted along v, render the same image in clfarm."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio

from service.importers import Options, import_path, write_imported
from tests.test_lights_closed_form import render
from worker.assets import AssetSource

QUAD_PLY = (
    "ply\nformat ascii 1.0\nelement vertex 4\n"
    + "".join(f"property float {p}\n" for p in "x y z nx ny nz u v".split())
    + "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    + "-1 -1 0 0 0 1 0 0\n1 -1 0 0 0 1 1 0\n1 1 0 0 0 1 1 1\n-1 1 0 0 0 1 0 1\n3 0 1 2\n3 0 2 3\n"
)


def _scene(shape: str) -> str:
    head = '<string name="filename" value="quad.ply"/>' if shape == "ply" else ""
    return f"""<scene version="3.0.0">
      <integrator type="path"><integer name="max_depth" value="2"/></integrator>
      <sensor type="perspective"><float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0.3, 0.2, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/><rfilter type="box"/></film></sensor>
      <shape type="{shape}">{head}<transform name="to_world"><rotate z="1" angle="30"/></transform>
        <bsdf type="normalmap"><texture type="bitmap" name="normalmap"><string name="filename" value="tilt.png"/>
          <boolean name="raw" value="true"/></texture><bsdf type="diffuse"/></bsdf></shape>
      <emitter type="point"><point name="position" x="0.5" y="1.5" z="1.5"/><rgb name="intensity" value="5"/></emitter>
    </scene>"""


def _render(tmp_path, shape: str) -> np.ndarray:
    folder = tmp_path / shape
    folder.mkdir()
    (folder / "quad.ply").write_text(QUAD_PLY)
    tilt = np.array([0.0, 0.6, 1.0]) / np.linalg.norm([0.0, 0.6, 1.0])  # toward +v, the light's side
    img = np.tile(((tilt + 1) / 2 * 255 + 0.5).astype(np.uint8), (4, 4, 1))
    out = oiio.ImageOutput.create(str(folder / "tilt.png"))
    out.open(str(folder / "tilt.png"), oiio.ImageSpec(4, 4, 3, oiio.UINT8))
    out.write_image(img)
    out.close()
    (folder / "s.xml").write_text(_scene(shape))
    result, source = import_path(folder / "s.xml", options=Options())
    write_imported(result, source, folder / "out" / "scene.json")
    return render(result.scene, AssetSource(base_dir=folder / "out"))[..., :3]


def test_a_ply_normal_map_tilts_as_the_rectangles_in_mitsubas_frame(tmp_path):
    rect, ply = _render(tmp_path, "rectangle"), _render(tmp_path, "ply")
    lit = rect.mean(-1) > 0
    assert lit.sum() > 40  # the quad covers a good part of the film
    np.testing.assert_allclose(ply.mean(), rect.mean(), rtol=0.01)
    np.testing.assert_allclose(ply[lit].mean(0), rect[lit].mean(0), rtol=0.01)
