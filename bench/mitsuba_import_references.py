"""Mitsuba 3's own renders of the XML scenes the importer's tests compare against.

``python -m bench.mitsuba_import_references`` writes, for every scene in
tests/data/import/mitsuba/*.xml, Mitsuba 3.9.1's render (variant scalar_rgb,
the scene's own film, ``--spp`` samples, 1024 by default; ``rough`` was made with
``--only rough --spp 4096``, its glossy highlights being the noisiest, ``plastic`` with
``--only plastic --spp 4096``, ``rough_plastic`` with ``--only rough_plastic --spp 4096``) as ``NAME.exr`` beside it;
tests/test_import_mitsuba_reference.py imports each XML, renders it with clfarm and
compares. ``cornell_box.xml`` is ``mi.cornell_box()`` written out as XML by
`dict_to_xml` (Mitsuba 3.9.1 has no XML writer of its own), at 64×64; the
other scenes (and the meshes they name) are written by `write_scenes`.
Needs the ``bench`` extra (``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

FOLDER = Path(__file__).resolve().parent.parent / "tests" / "data" / "import" / "mitsuba"


def _value_xml(name: str, value, indent: str) -> str:
    import mitsuba as mi

    if isinstance(value, mi.ScalarTransform4f):
        rows = np.array(value.matrix, dtype=np.float64).reshape(4, 4)
        text = " ".join(f"{v:.9g}" for v in rows.ravel())
        return f'{indent}<transform name="{name}">\n{indent}    <matrix value="{text}"/>\n{indent}</transform>\n'
    if isinstance(value, bool):
        return f'{indent}<boolean name="{name}" value="{str(value).lower()}"/>\n'
    if isinstance(value, int):
        return f'{indent}<integer name="{name}" value="{value}"/>\n'
    if isinstance(value, float):
        return f'{indent}<float name="{name}" value="{value:.9g}"/>\n'
    if isinstance(value, str):
        return f'{indent}<string name="{name}" value="{value}"/>\n'
    if isinstance(value, dict) and value.get("type") == "rgb":
        v = ", ".join(f"{c:.9g}" for c in value["value"])
        return f'{indent}<rgb name="{name}" value="{v}"/>\n'
    raise TypeError(f"{name}: cannot write {value!r}")


TAGS = {"integrator", "sensor", "film", "sampler", "rfilter", "bsdf", "emitter", "texture"}
SHAPES = {"rectangle", "cube", "sphere", "obj", "ply", "disk"}


def _object_xml(key: str, d: dict, indent: str, top: bool) -> str:
    kind = d["type"]
    if kind == "ref":
        return f'{indent}<ref id="{d["id"]}"/>\n'
    tag = "shape" if kind in SHAPES else key if key in TAGS else None
    if tag is None:  # a top-level BSDF named by its key (mi.cornell_box's materials)
        tag = "bsdf"
    ident = f' id="{key}"' if top else ""
    name = f' name="{key}"' if (not top and tag == "texture") else ""
    out = f'{indent}<{tag} type="{kind}"{ident}{name}>\n'
    for k, v in d.items():
        if k == "type":
            continue
        if isinstance(v, dict) and v.get("type") not in (None, "rgb"):
            out += _object_xml(k, v, indent + "    ", False)
        else:
            out += _value_xml(k, v, indent + "    ")
    return out + f"{indent}</{tag}>\n"


def dict_to_xml(scene: dict) -> str:
    """A Mitsuba scene dictionary (as mi.cornell_box() makes) as Mitsuba 3 XML."""
    body = "".join(_object_xml(k, v, "    ", True) for k, v in scene.items() if k != "type")
    return f'<scene version="3.0.0">\n{body}</scene>\n'


def cornell_xml(size: int = 64) -> str:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    d = mi.cornell_box()
    d["sensor"]["film"]["width"] = d["sensor"]["film"]["height"] = size
    d["sensor"].pop("focus_distance", None)  # a thin lens parameter the pinhole perspective sensor ignores
    return dict_to_xml(d)


SENSOR = """    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="{fov}"/>
        <transform name="to_world"><lookat origin="{origin}" target="{target}" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="{rfilter}"/></film>
    </sensor>
"""

METALS = f"""<scene version="3.0.0">
{SENSOR.format(fov=45, origin="0, 1.5, 5", target="0, 0.5, 0", rfilter="box")}
    <bsdf type="diffuse" id="floor"><rgb name="reflectance" value="0.5, 0.5, 0.45"/></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-1.1" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0.3" y="0.5" z="0.5"/><float name="radius" value="0.5"/>
        <bsdf type="conductor"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/></bsdf></shape>
    <shape type="sphere">
        <transform name="to_world"><scale value="0.45"/><translate x="1.4" y="0.45" z="-0.3"/></transform>
        <bsdf type="conductor"/></shape>
    <emitter type="point"><point name="position" x="2" y="4" z="3"/><rgb name="intensity" value="30"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.3, 0.35, 0.4"/></emitter>
</scene>
"""

GLASS = f"""<scene version="3.0.0">
{SENSOR.format(fov=40, origin="0, 2, 5", target="0, 0.4, 0", rfilter="tent")}
    <bsdf type="twosided" id="floor"><bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="3"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-0.8" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="dielectric"><float name="int_ior" value="1.5"/><float name="ext_ior" value="1.0"/></bsdf></shape>
    <shape type="obj"><string name="filename" value="meshes/tetra.obj"/>
        <transform name="to_world"><scale value="0.6"/><rotate y="1" angle="30"/><translate x="0.9" y="0.02"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.3, 0.1"/></bsdf></shape>
    <shape type="ply"><string name="filename" value="meshes/quad.ply"/>
        <transform name="to_world"><translate z="-1.5"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.4, 0.8"/></bsdf></shape>
    <shape type="cube">
        <transform name="to_world"><scale value="0.3"/><translate x="0.1" y="0.32" z="1"/></transform>
        <bsdf type="dielectric"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="12, 11, 9"/></emitter>
    </shape>
</scene>
"""

# Per-corner normals given: without them Mitsuba smooths a mesh's vertex normals, clfarm shades it flat.
TEXTURED = f"""<scene version="3.0.0">
{SENSOR.format(fov=50, origin="0, 0, 4", target="0, 0, 0", rfilter="gaussian")}
    <bsdf type="diffuse" id="picture">
        <texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="filter_type" value="nearest"/></texture>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="-1.1" y="0.5"/></transform>
        <ref id="picture"/>
    </shape>
    <shape type="obj"><string name="filename" value="meshes/uvquad.obj"/>
        <transform name="to_world"><scale value="0.9"/><translate x="1.1" y="0.5"/></transform>
        <ref id="picture"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="2" y="0.5"/><translate y="-1"/></transform>
        <bsdf type="diffuse"><texture type="checkerboard" name="reflectance">
            <rgb name="color0" value="0.9, 0.1, 0.1"/><rgb name="color1" value="0.1, 0.1, 0.9"/>
            <transform name="to_uv"><scale x="4" y="2"/></transform></texture></bsdf>
    </shape>
    <emitter type="constant"/>
</scene>
"""

UVQUAD_OBJ = """v -1 -1 0
v 1 -1 0
v 1 1 0
v -1 1 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
f 1/1/1 2/2/1 3/3/1
f 1/1/1 3/3/1 4/4/1
"""


UVQUAD_PLY = """ply
format ascii 1.0
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
property float u
property float v
element face 2
property list uchar int vertex_indices
end_header
-1 -1 0 0 0 1 0 0
1 -1 0 0 0 1 1 0
1 1 0 0 0 1 1 1
-1 1 0 0 0 1 0 1
3 0 1 2
3 0 2 3
"""


def write_flat_png(path: Path) -> None:
    """A 2×2 flat normal map (128, 128, 255): it makes a material bitmap-textured and leaves its shading alone."""
    import OpenImageIO as oiio

    img = np.zeros((2, 2, 3), np.uint8)
    img[...] = [128, 128, 255]
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(2, 2, 3, oiio.UINT8))
    out.write_image(img)
    out.close()


# One checkerboard material (to_uv scaled and moved off the unit square's symmetries) on every shape kind: an obj and a
# ply with the same file uvs (Mitsuba turns the OBJ's v, not the PLY's), a rectangle and a disk as they are (top row);
# under a flat bitmap normal map, a rectangle imported as a mesh and a ply imported with its v turned (turned_ply),
# and a bitmap on a ply (bottom row). A disk takes no normal map: its mirrored case, v turned as well, is
# tests/test_import_mitsuba.py's. Orthographic from +z, a constant environment: each pixel is its texel's colour.
CHECKERS = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="orthographic">
        <transform name="to_world"><scale x="4" y="4" z="1"/><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="checks"><texture type="checkerboard" name="reflectance">
        <rgb name="color0" value="0.9, 0.6, 0.1"/><rgb name="color1" value="0.1, 0.3, 0.8"/>
        <transform name="to_uv"><scale x="1" y="1.5"/><translate x="0.15" y="0.3"/></transform></texture></bsdf>
    <bsdf type="normalmap" id="flat_checks">
        <texture type="bitmap" name="normalmap"><string name="filename" value="textures/flat.png"/><boolean name="raw" value="true"/>
            <string name="filter_type" value="nearest"/></texture>
        <ref id="checks"/>
    </bsdf>
    <shape type="obj"><string name="filename" value="meshes/uvquad.obj"/>
        <transform name="to_world"><scale value="0.9"/><translate x="-3" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="ply"><string name="filename" value="meshes/uvquad.ply"/>
        <transform name="to_world"><scale value="0.9"/><translate x="-1" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="1" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.9"/><translate x="3" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="-3" y="-1.1"/></transform><ref id="flat_checks"/></shape>
    <shape type="ply"><string name="filename" value="meshes/uvquad.ply"/>
        <transform name="to_world"><scale value="0.9"/><translate x="-1" y="-1.1"/></transform><ref id="flat_checks"/></shape>
    <shape type="ply"><string name="filename" value="meshes/uvquad.ply"/>
        <transform name="to_world"><scale value="0.9"/><translate x="1" y="-1.1"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance">
            <string name="filename" value="textures/corners.png"/><string name="filter_type" value="nearest"/>
            </texture></bsdf></shape>
    <emitter type="constant"/>
</scene>
"""


def write_corners_png(path: Path) -> None:
    """A 4×4 picture whose quadrants differ (red top left, green top right, blue bottom left, white bottom right)."""
    import OpenImageIO as oiio

    img = np.zeros((4, 4, 3), np.uint8)
    img[:2, :2], img[:2, 2:], img[2:, :2], img[2:, 2:] = [230, 20, 20], [20, 230, 20], [20, 20, 230], [230, 230, 230]
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(4, 4, 3, oiio.UINT8))
    out.write_image(img)
    out.close()


TETRA_OBJ = """v 0 0 0
v 1 0 0
v 0 1.4 0
v 0 0 1
vn 0 0 -1
vn 0 -1 0
vn -1 0 0
vn 0.63116874 0.45083482 0.63116874
f 1//1 3//1 2//1
f 1//2 2//2 4//2
f 1//3 4//3 3//3
f 2//4 3//4 4//4
"""

QUAD_PLY = """ply
format ascii 1.0
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
element face 2
property list uchar int vertex_indices
end_header
-1.5 0 0 0 0 1
1.5 0 0 0 0 1
1.5 1.5 0 0 0 1
-1.5 1.5 0 0 0 1
3 0 1 2
3 0 2 3
"""


# The rough conductor and the thin dielectric (GGX named: Mitsuba's default beckmann is rendered as GGX with a
# warning), a thin lens, the mitchell filter and the spot and directional emitters.
ROUGH = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="thinlens">
        <float name="fov" value="40"/><float name="aperture_radius" value="0.02"/><float name="focus_distance" value="4.6"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="mitchell"/></film>
    </sensor>
    <bsdf type="diffuse" id="floor"><rgb name="reflectance" value="0.6, 0.6, 0.55"/></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"><string name="material" value="Cu"/><string name="distribution" value="ggx"/>
            <float name="alpha" value="0.2"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0.2" y="0.5" z="0.1"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/>
            <string name="distribution" value="ggx"/><float name="alpha" value="0.35"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="0.5" y="0.4"/><rotate y="1" angle="20"/><translate x="0.6" y="0.4" z="1.4"/></transform>
        <bsdf type="thindielectric"/></shape>
    <emitter type="spot">
        <transform name="to_world"><lookat origin="1.5, 3.5, 2" target="0, 0, 0" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="40, 36, 30"/><float name="cutoff_angle" value="35"/><float name="beam_width" value="25"/>
    </emitter>
    <emitter type="directional"><vector name="direction" x="-0.4" y="-1" z="-0.3"/><rgb name="irradiance" value="0.8, 0.85, 1"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
</scene>
"""

# The plugins once approximated, and a rough glass sphere, lit by an area light and a constant environment (rough
# glass under delta lights: ROUGH_GLASS): plastic (once a rough_plastic of alpha 1e-4), roughplastic (once lit through
# the smooth coat's Fresnel transmittance; ROUGH_PLASTIC holds more) and an emitting disk (once a 256-triangle fan of
# its area), all exact now.
APPROXIMATED = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.6, 0.55"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.7, 0.2, 0.1"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.5" z="0.3"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><string name="distribution" value="ggx"/><float name="alpha" value="0.1"/>
            <rgb name="diffuse_reflectance" value="0.1, 0.3, 0.7"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughdielectric"><string name="distribution" value="ggx"/><float name="alpha" value="0.15"/>
            <float name="int_ior" value="1.5"/></bsdf></shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="10, 9.5, 9"/></emitter>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
</scene>
"""

# The smooth plastic (clfarm's plastic, exact): Mitsuba's default (linear), nonlinear with another index and a tinted
# coat, and a textured diffuse_reflectance (nonlinear: the series per texel), a bitmap and a twosided checkerboard,
# each on a rectangle (a checkerboard on an OBJ lies turned: its v is not turned as a bitmap's is); an area light
# whose reflection the delta coat shows, a point light (next-event estimation of a delta light on the diffuse lobe)
# and a constant environment.
PLASTIC = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.6, 0.55"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0.2"/><float name="radius" value="0.5"/>
        <bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.7, 0.2, 0.1"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.5" z="0.5"/><float name="radius" value="0.5"/>
        <bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.1, 0.4, 0.8"/><float name="int_ior" value="1.7"/>
            <rgb name="specular_reflectance" value="0.9, 0.8, 0.6"/><boolean name="nonlinear" value="true"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.6"/><translate x="1.2" y="0.7" z="-0.4"/></transform>
        <bsdf type="plastic"><texture type="bitmap" name="diffuse_reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="filter_type" value="nearest"/></texture><boolean name="nonlinear" value="true"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.45"/><rotate y="1" angle="-30"/><translate x="-0.3" y="1.4" z="-1"/></transform>
        <bsdf type="twosided"><bsdf type="plastic"><texture type="checkerboard" name="diffuse_reflectance">
            <rgb name="color0" value="0.9, 0.8, 0.1"/><rgb name="color1" value="0.1, 0.2, 0.3"/>
            <transform name="to_uv"><scale x="4" y="4"/></transform></texture></bsdf></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="8, 7.6, 7.2"/></emitter>
    </shape>
    <emitter type="point"><point name="position" x="2" y="2" z="3"/><rgb name="intensity" value="6, 6, 6"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
</scene>
"""

# roughplastic, exact (worker/rough_coat_transmittance.py tabulates its rough coat as Mitsuba does): the linear and
# the nonlinear series, three roughnesses, two indices and a tinted coat, GGX (Mitsuba's default is beckmann), on a
# diffuse floor under a rectangular area light and a constant environment.
ROUGH_PLASTIC = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><string name="distribution" value="ggx"/><float name="alpha" value="0.05"/>
            <rgb name="diffuse_reflectance" value="0.8, 0.3, 0.1"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.5" z="0.3"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><string name="distribution" value="ggx"/><float name="alpha" value="0.3"/>
            <float name="int_ior" value="1.7"/><boolean name="nonlinear" value="true"/>
            <rgb name="diffuse_reflectance" value="0.2, 0.7, 0.3"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><string name="distribution" value="ggx"/><float name="alpha" value="0.6"/>
            <rgb name="specular_reflectance" value="0.8, 0.8, 0.6"/>
            <rgb name="diffuse_reflectance" value="0.1, 0.3, 0.9"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.7"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="10, 9.5, 9"/></emitter>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
</scene>
"""

# The same rough plastics with Mitsuba's default distribution, beckmann: the coat's tables then are Beckmann's
# (worker/rough_coat_transmittance.py), its specular lobe Beckmann's (kernels/bsdfs/microfacet.cl).
ROUGH_PLASTIC_BECKMANN = ROUGH_PLASTIC.replace('<string name="distribution" value="ggx"/>', "")

# Disks and PLY vertex colours: a disk with a checkerboard at Mitsuba's polar (u, v) (to_uv: 4 x 6 checks), one with a
# bitmap (its rows along v = phi / 2 pi, twice round under to_uv), an
# elliptic disk (a non-uniform scale) as a one-sided area light turned downward by flip_normals, and a PLY quad whose
# float vertex colours are a diffuse reflectance (mesh_attribute vertex_color: linear for both; Mitsuba 3.9.1 takes
# uchar colours raw, 255 a reflectance of 255, where clfarm decodes sRGB bytes).
DISKS = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="6"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 2.2, 4" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    </shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.7"/><rotate z="1" angle="30"/><rotate x="1" angle="-60"/>
            <translate x="-0.9" y="0.7" z="0"/></transform>
        <bsdf type="diffuse"><texture type="checkerboard" name="reflectance">
            <rgb name="color0" value="0.8, 0.1, 0.1"/><rgb name="color1" value="0.1, 0.2, 0.8"/>
            <transform name="to_uv"><scale x="2" y="3"/></transform></texture></bsdf>
    </shape>
    <shape type="disk">
        <boolean name="flip_normals" value="true"/>
        <transform name="to_world"><scale x="0.9" y="0.5" z="1"/><rotate x="1" angle="-90"/><translate y="2.5"/></transform>
        <emitter type="area"><rgb name="radiance" value="8, 7.5, 7"/></emitter>
    </shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.45"/><rotate x="1" angle="-20"/><translate x="-0.1" y="1.2" z="-1"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance">
            <string name="filename" value="textures/corners.png"/><string name="filter_type" value="nearest"/>
            <transform name="to_uv"><scale x="1" y="2"/></transform></texture></bsdf>
    </shape>
    <shape type="ply">
        <string name="filename" value="meshes/colorquad.ply"/>
        <bsdf type="diffuse"><texture type="mesh_attribute" name="reflectance">
            <string name="name" value="vertex_color"/></texture></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.2"/></emitter>
</scene>
"""

COLORQUAD_PLY = """ply
format ascii 1.0
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
property float red
property float green
property float blue
element face 2
property list uchar int vertex_indices
end_header
0.3 0 0.2 0 0 1 0.9 0.05 0.02
1.6 0 0.2 0 0 1 0.03 0.6 0.05
1.6 1.2 0.2 0 0 1 0.05 0.1 0.9
0.3 1.2 0.2 0 0 1 0.8 0.75 0.05
3 0 1 2
3 0 2 3
"""

# Rough glass lit by delta emitters only (a point light behind it, a spot and a sun) in front of a wall: what
# reaches the camera through the glass is next-event estimation on the glass's far side (clfarm's nee_sample
# through a rough dielectric), which BSDF sampling alone can never find. No floor: the caustics a floor would
# catch converge too slowly for a fast test.
ROUGH_GLASS = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="35"/>
        <transform name="to_world"><lookat origin="0, 1.2, 4.5" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><translate z="-2.5"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-0.6" y="0.55" z="0"/><float name="radius" value="0.55"/>
        <bsdf type="roughdielectric"><string name="distribution" value="ggx"/><float name="alpha" value="0.25"/>
            <float name="int_ior" value="1.5"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0.7" y="0.45" z="0.2"/><float name="radius" value="0.45"/>
        <bsdf type="roughdielectric"><string name="distribution" value="ggx"/><float name="alpha" value="0.4"/>
            <float name="int_ior" value="1.33"/></bsdf></shape>
    <emitter type="point"><point name="position" x="-0.5" y="0.9" z="-1.6"/><rgb name="intensity" value="6, 5, 4"/></emitter>
    <emitter type="spot">
        <transform name="to_world"><lookat origin="1.2, 2.8, -1.5" target="0.5, 0.3, 0.2" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="20, 22, 26"/><float name="cutoff_angle" value="30"/><float name="beam_width" value="22"/>
    </emitter>
    <emitter type="directional"><vector name="direction" x="0.3" y="-1" z="0.6"/><rgb name="irradiance" value="0.5, 0.5, 0.45"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.03"/></emitter>
</scene>
"""

# The Beckmann distribution (Mitsuba's default: two plugins leave `distribution` out, one names it) on rough
# conductors and on a rough glass sphere, under an area light and a dim environment. (roughplastic's
# Beckmann coat is left out: its diffuse base differs from Mitsuba's for the coat transmittance, see APPROXIMATED.)
BECKMANN = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.6, 0.55"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"><string name="material" value="Cu"/><float name="alpha" value="0.25"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.5" z="0.3"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"><string name="distribution" value="beckmann"/>
            <rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/><float name="alpha" value="0.45"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughdielectric"><float name="alpha" value="0.2"/><float name="int_ior" value="1.5"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="10, 9.5, 9"/></emitter>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
</scene>
"""

# An orthographic sensor, the catmullrom filter and an EXR environment map turned by to_world.
ORTHO_ENVMAP = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="6"/></integrator>
    <sensor type="orthographic">
        <transform name="to_world"><scale x="1.6" y="1.6"/><lookat origin="0, 3, 3" target="0, 0.3, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/>
            <rfilter type="catmullrom"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-0.6" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.7, 0.3"/></bsdf></shape>
    <shape type="cube">
        <transform name="to_world"><scale value="0.3"/><rotate y="1" angle="30"/><translate x="0.7" y="0.3" z="0.2"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.3, 0.7, 0.4"/></bsdf></shape>
    <emitter type="envmap"><string name="filename" value="textures/sky.exr"/><float name="scale" value="1.5"/>
        <transform name="to_world"><rotate y="1" angle="40"/></transform></emitter>
</scene>
"""

# A normal map (four quadrants tilted toward ±u, ±v) on a rectangle and an OBJ quad, lit by a point light.
NORMALMAP = f"""<scene version="3.0.0">
{SENSOR.format(fov=50, origin="0, 0, 4", target="0, 0, 0", rfilter="box")}
    <bsdf type="normalmap" id="tilted">
        <texture type="bitmap" name="normalmap"><string name="filename" value="textures/tilts.png"/><boolean name="raw" value="true"/>
            <string name="filter_type" value="nearest"/></texture>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="-1.1"/></transform>
        <ref id="tilted"/>
    </shape>
    <shape type="obj"><string name="filename" value="meshes/uvquad.obj"/>
        <transform name="to_world"><scale value="0.9"/><translate x="1.1"/></transform>
        <ref id="tilted"/>
    </shape>
    <emitter type="point"><point name="position" x="0.5" y="1" z="3"/><rgb name="intensity" value="10"/></emitter>
</scene>
"""

# Bitmap wrap modes (repeat, mirror, clamp) under a to_uv scale and offset, nearest and bilinear.
WRAP = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="2"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
{planes}
    <emitter type="constant"/>
</scene>
"""

WRAP_PLANE = """    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="{x}" y="{y}"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="{mode}"/><string name="filter_type" value="{filter}"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>"""


def wrap_xml() -> str:
    planes = [
        WRAP_PLANE.format(x=(i - 1) * 1.2, y=0.6 - 1.2 * j, mode=mode, filter=filt)
        for j, filt in enumerate(("nearest", "bilinear"))
        for i, mode in enumerate(("repeat", "mirror", "clamp"))
    ]
    return WRAP.format(planes="\n".join(planes))


def write_tilts_png(path: Path) -> None:
    """A 4×4 tangent-space normal map: four quadrants tilted 30° toward +u, −u, +v and −v (8-bit, raw)."""
    import OpenImageIO as oiio

    s, c = np.sin(np.radians(30)), np.cos(np.radians(30))
    normals = np.zeros((4, 4, 3))
    normals[:2, :2], normals[:2, 2:], normals[2:, :2], normals[2:, 2:] = [s, 0, c], [-s, 0, c], [0, s, c], [0, -s, c]
    img = np.round((normals * 0.5 + 0.5) * 255).astype(np.uint8)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(4, 4, 3, oiio.UINT8))
    out.write_image(img)
    out.close()


def write_sky_exr(path: Path) -> None:
    """A 16×8 latitude-longitude sky: brighter toward the top, with a warm patch on one side."""
    import OpenImageIO as oiio

    y, x = np.mgrid[0:8, 0:16]
    img = np.zeros((8, 16, 3), np.float32)
    img[...] = (0.2 + 0.8 * (1 - y / 7.0))[..., None] * np.array([0.6, 0.8, 1.0], np.float32)
    img[1:4, 3:6] = [4.0, 3.0, 1.5]
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(16, 8, 3, oiio.FLOAT))
    out.write_image(img)
    out.close()


def write_scenes() -> None:
    (FOLDER / "meshes").mkdir(parents=True, exist_ok=True)
    (FOLDER / "meshes" / "tetra.obj").write_text(TETRA_OBJ)
    (FOLDER / "meshes" / "quad.ply").write_text(QUAD_PLY)
    (FOLDER / "meshes" / "colorquad.ply").write_text(COLORQUAD_PLY)
    (FOLDER / "meshes" / "uvquad.obj").write_text(UVQUAD_OBJ)
    (FOLDER / "meshes" / "uvquad.ply").write_text(UVQUAD_PLY)
    (FOLDER / "textures").mkdir(exist_ok=True)
    write_corners_png(FOLDER / "textures" / "corners.png")
    write_tilts_png(FOLDER / "textures" / "tilts.png")
    write_flat_png(FOLDER / "textures" / "flat.png")
    write_sky_exr(FOLDER / "textures" / "sky.exr")
    (FOLDER / "rough.xml").write_text(ROUGH)
    (FOLDER / "ortho_envmap.xml").write_text(ORTHO_ENVMAP)
    (FOLDER / "wrap.xml").write_text(wrap_xml())
    (FOLDER / "normalmap.xml").write_text(NORMALMAP)
    (FOLDER / "approximated.xml").write_text(APPROXIMATED)
    (FOLDER / "plastic.xml").write_text(PLASTIC)
    (FOLDER / "rough_plastic.xml").write_text(ROUGH_PLASTIC)
    (FOLDER / "rough_plastic_beckmann.xml").write_text(ROUGH_PLASTIC_BECKMANN)
    (FOLDER / "disks.xml").write_text(DISKS)
    (FOLDER / "checkers.xml").write_text(CHECKERS)
    (FOLDER / "rough_glass.xml").write_text(ROUGH_GLASS)
    (FOLDER / "beckmann.xml").write_text(BECKMANN)
    (FOLDER / "textured.xml").write_text(TEXTURED)
    (FOLDER / "metals.xml").write_text(METALS)
    (FOLDER / "glass.xml").write_text(GLASS)
    (FOLDER / "cornell_box.xml").write_text(cornell_xml())


def render(path: Path, spp: int) -> tuple[np.ndarray, float]:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    scene = mi.load_file(str(path))
    t0 = time.perf_counter()
    image = mi.render(scene, spp=spp, seed=0)
    return np.array(image, dtype=np.float32)[..., :3], time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--only", default=None, help="scene names, comma separated (e.g. metals,rough)")
    args = ap.parse_args()
    write_scenes()
    import OpenImageIO as oiio

    for path in sorted(FOLDER.glob("*.xml")):
        if args.only and path.stem not in args.only.split(","):
            continue
        img, seconds = render(path, args.spp)
        out_path = str(path.with_suffix(".exr"))
        spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT)
        spec.attribute("compression", "zip")
        spec.attribute("clfarm:reference", f"mitsuba 3 scalar_rgb {path.name} spp={args.spp}")
        out = oiio.ImageOutput.create(out_path)
        out.open(out_path, spec)
        out.write_image(img)
        out.close()
        print(f"{out_path}: {args.spp} spp in {seconds:.1f} s, channel means {img.mean(axis=(0, 1)).round(5).tolist()}")


if __name__ == "__main__":
    main()
