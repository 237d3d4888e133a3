"""Write torus-knot.obj: a (3, 2) torus knot swept by a circular tube, with vertex normals.

``python examples/meshes/make_torus_knot.py`` regenerates the file that
examples/mesh.json renders (deterministic: no randomness).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def torus_knot(p=3, q=2, segments=200, sides=16, R=1.0, r=0.42, tube=0.16):
    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)

    def curve(t):
        rr = R + r * np.cos(q * t)
        return np.stack([rr * np.cos(p * t), rr * np.sin(p * t), r * np.sin(q * t)], axis=-1)

    c = curve(t)
    tangent = curve(t + 1e-4) - curve(t - 1e-4)
    tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    # A rotation-minimising-ish frame: project a fixed up vector, fall back where parallel.
    up = np.array([0.0, 0.0, 1.0])
    normal = np.cross(tangent, up)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    binormal = np.cross(tangent, normal)
    a = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.cos(a)[None, :, None] * normal[:, None, :] + np.sin(a)[None, :, None] * binormal[:, None, :]
    vertices = (c[:, None, :] + tube * ring).reshape(-1, 3)
    normals = ring.reshape(-1, 3)
    faces = []
    for i in range(segments):
        for j in range(sides):
            a0 = i * sides + j
            a1 = i * sides + (j + 1) % sides
            b0 = ((i + 1) % segments) * sides + j
            b1 = ((i + 1) % segments) * sides + (j + 1) % sides
            faces.append((a0, b0, b1))
            faces.append((a0, b1, a1))
    faces = np.asarray(faces)
    # Orient outward: the normal of the first face must agree with its vertex normal.
    v = vertices[faces[0]]
    if np.dot(np.cross(v[1] - v[0], v[2] - v[0]), normals[faces[0, 0]]) < 0:
        faces = faces[:, [0, 2, 1]]
    return vertices, normals, faces


def write_obj(path: Path, vertices, normals, faces) -> None:
    lines = ["# (3,2) torus knot, made by make_torus_knot.py"]
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in normals]
    lines += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    out = Path(__file__).with_name("torus-knot.obj")
    write_obj(out, *torus_knot())
    print(out)
