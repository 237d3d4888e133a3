"""Writes the import examples beside this script: quad_and_light.gltf and spheres.xml.

python examples/import/make_examples.py
clfarm render examples/import/quad_and_light.gltf -o gltf.exr --in-process
clfarm render examples/import/spheres.xml -o xml.exr --in-process -D spp=16
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent


def gltf() -> dict:
    pos = np.array([[-2, 0, -2], [2, 0, -2], [2, 0, 2], [-2, 0, 2], [-0.5, 0, 0], [0.5, 0, 0], [0, 1, 0]], dtype="<f4")
    idx = np.array([0, 2, 1, 0, 3, 2, 4, 5, 6], dtype="<u2")
    blob = pos.tobytes() + idx.tobytes()
    return {
        "asset": {"version": "2.0", "generator": "examples/import/make_examples.py"},
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": pos.nbytes},
            {"buffer": 0, "byteOffset": pos.nbytes, "byteLength": idx.nbytes},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 7, "type": "VEC3", "min": [-2, 0, -2], "max": [2, 1, 2]},
            {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": 1, "byteOffset": 12, "componentType": 5123, "count": 3, "type": "SCALAR"},
        ],
        "materials": [
            {
                "name": "floor",
                "doubleSided": True,
                "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1], "metallicFactor": 0, "roughnessFactor": 1},
            },
            {
                "name": "red",
                "doubleSided": True,
                "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.1, 0.1, 1], "metallicFactor": 0, "roughnessFactor": 0.4},
            },
        ],
        "meshes": [
            {
                "primitives": [
                    {"attributes": {"POSITION": 0}, "indices": 1, "material": 0},
                    {"attributes": {"POSITION": 0}, "indices": 2, "material": 1},
                ]
            }
        ],
        "cameras": [{"type": "perspective", "name": "main", "perspective": {"yfov": 0.8, "aspectRatio": 1.5, "znear": 0.05}}],
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 2000}]}},
        "nodes": [
            {"mesh": 0},
            {"camera": 0, "translation": [0, 1.5, 4], "rotation": [-0.17, 0, 0, 0.985]},
            {"translation": [1, 3, 2], "extensions": {"KHR_lights_punctual": {"light": 0}}},
        ],
        "scenes": [{"nodes": [0, 1, 2]}],
        "scene": 0,
    }


XML = """<scene version="3.0.0">
    <default name="spp" value="32"/>
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 2, 6" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="160"/><integer name="height" value="120"/></film>
    </sensor>
    <bsdf type="twosided" id="floor"><bsdf type="diffuse"><rgb name="reflectance" value="0.6"/></bsdf></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="4"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-1" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="dielectric"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="6"/></emitter>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
</scene>
"""

if __name__ == "__main__":
    (HERE / "quad_and_light.gltf").write_text(json.dumps(gltf(), indent=1) + "\n")
    (HERE / "spheres.xml").write_text(XML)
    print(f"wrote {HERE / 'quad_and_light.gltf'} and {HERE / 'spheres.xml'}")
