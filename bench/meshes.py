"""Generated benchmark meshes (fixed seeds, no downloads).

`terrain_with_rocks(n)` is about ``n`` triangles: a fractal heightfield over
[-1, 1]^2 (about 60 % of the triangles) with a handful of displaced, closed
"rocks" (cube-spheres with noisy radii) standing on it and overlapping each
other. Rays leaving the ground hit the rocks from many sides, primary rays
across the terrain see several layers in depth, so the depth complexity is
that of a real scene rather than a single convex blob.
"""

from __future__ import annotations

import numpy as np


def _waves(rng: np.random.Generator, n: int, dim: int, base_freq: float, gain: float = 0.55):
    """Random sum-of-sines 'noise': frequencies double per octave, amplitudes fall by `gain`."""
    k = rng.normal(size=(n, dim))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    octave = np.repeat(np.arange(n // 4 + 1), 4)[:n]
    freq = base_freq * 2.0**octave * rng.uniform(0.8, 1.25, n)
    amp = gain**octave * rng.uniform(0.5, 1.0, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    return k * freq[:, None], amp / amp.sum(), phase


def _noise(p: np.ndarray, waves) -> np.ndarray:
    k, amp, phase = waves
    return np.sin(p @ k.T + phase) @ amp


def _grid_triangles(idx: np.ndarray) -> np.ndarray:
    """Two triangles per cell of a (rows, cols) vertex-index grid, counter-clockwise seen from the
    side that first axis x second axis points to."""
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    # (rows run along the grid's first axis: a -> d; columns along its second: a -> b; the normal
    # is first x second, +z for the terrain's (x, y) grid)
    return np.concatenate([np.stack([a, c, b], 1), np.stack([a, d, c], 1)])


def terrain(n_triangles: int, rng: np.random.Generator) -> np.ndarray:
    g = max(2, int(round(np.sqrt(n_triangles / 2.0))) + 1)
    x = np.linspace(-1.0, 1.0, g)
    X, Y = np.meshgrid(x, x, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel()], 1)
    h = 0.18 * _noise(P, _waves(rng, 28, 2, 1.5)) + 0.02 * _noise(P, _waves(rng, 16, 2, 40.0))
    V = np.stack([X.ravel(), Y.ravel(), h], 1)
    faces = _grid_triangles(np.arange(g * g).reshape(g, g))
    return V[faces]


def rock(n_triangles: int, center, radius: float, rng: np.random.Generator) -> np.ndarray:
    """A closed cube-sphere with a noisy radius (no degenerate triangles, no poles)."""
    V, F = rock_mesh(n_triangles, center, radius, rng)
    return V[F]


def rock_mesh(n_triangles: int, center, radius: float, rng: np.random.Generator, bumps: float = 0.25, freq: float = 2.0):
    """(vertices, faces) of `rock`: `bumps` is the relative noise amplitude, `freq` its base frequency."""
    s = max(1, int(round(np.sqrt(n_triangles / 12.0))))
    u = np.linspace(-1.0, 1.0, s + 1)
    U, W = np.meshgrid(u, u, indexing="ij")
    verts, faces, base = [], [], 0
    one = np.ones_like(U)
    for axis in range(3):
        for sign in (1.0, -1.0):
            cols = [None, None, None]
            cols[axis] = sign * one
            o1, o2 = (axis + 1) % 3, (axis + 2) % 3  # e_o1 x e_o2 = e_axis
            # keep the winding outward: swap the in-plane axes on the negative faces
            cols[o1], cols[o2] = (U, W) if sign > 0 else (W, U)
            P = np.stack([c.ravel() for c in cols], 1)
            verts.append(P)
            faces.append(_grid_triangles(np.arange((s + 1) ** 2).reshape(s + 1, s + 1)) + base)
            base += (s + 1) ** 2
    V = np.concatenate(verts)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    r = radius * (1.0 + bumps * _noise(V, _waves(rng, 24, 3, freq)))
    V = V * r[:, None] + np.asarray(center)[None, :]
    return V, np.concatenate(faces)


def terrain_with_rocks(n_triangles: int = 1_000_000, seed: int = 7, n_rocks: int = 7) -> np.ndarray:
    """(n, 3, 3) float32 triangles, about n_triangles of them, deterministic for a seed."""
    rng = np.random.default_rng(seed)
    parts = [terrain(int(n_triangles * 0.6), rng)]
    per_rock = int(n_triangles * 0.4 / n_rocks)
    for i in range(n_rocks):
        ang = 2 * np.pi * i / n_rocks + rng.uniform(-0.3, 0.3)
        dist = rng.uniform(0.15, 0.7)
        radius = rng.uniform(0.12, 0.3)
        center = (dist * np.cos(ang), dist * np.sin(ang), radius * 0.6)
        parts.append(rock(per_rock, center, radius, rng))
    return np.concatenate(parts).astype(np.float32)


# ---- bench scenes: meshes in the Cornell box --------------------------------------------


def displaced_sphere(n_triangles: int, seed: int = 11) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces): a cube-sphere of radius ~0.5 at the origin with bumps at several scales."""
    return rock_mesh(n_triangles, (0.0, 0.0, 0.0), 0.5, np.random.default_rng(seed), bumps=0.3, freq=3.0)


def statue(n_triangles: int, seed: int = 13) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces): a figure of overlapping displaced blobs on a pedestal, y up, about
    [-0.5, 0.5] x [-1, 0.7] x [-0.4, 0.4]: detail everywhere, as a scanned statue has."""
    rng = np.random.default_rng(seed)
    # (centre, radius, share of the triangles): pedestal, legs, body, arms, head
    parts = [
        ((0.0, -0.85, 0.0), 0.35, 0.18),
        ((-0.12, -0.45, 0.0), 0.16, 0.1),
        ((0.12, -0.45, 0.0), 0.16, 0.1),
        ((0.0, -0.05, 0.0), 0.27, 0.27),
        ((-0.3, 0.0, 0.05), 0.12, 0.09),
        ((0.3, 0.0, -0.05), 0.12, 0.09),
        ((0.0, 0.4, 0.0), 0.16, 0.17),
    ]
    verts, faces, base = [], [], 0
    for centre, radius, share in parts:
        V, F = rock_mesh(int(n_triangles * share), centre, radius, rng, bumps=0.18, freq=4.0)
        verts.append(V)
        faces.append(F + base)
        base += len(V)
    return np.concatenate(verts), np.concatenate(faces)


def terrain_mesh(n_triangles: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces): the heightfield of `terrain` with its rocks, as one indexed mesh (z up)."""
    tris = terrain_with_rocks(n_triangles, seed).astype(np.float64)
    return tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3)


def write_ply(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A binary little-endian PLY of float32 vertices and int32 triangles."""
    v = np.ascontiguousarray(vertices, "<f4")
    f = np.zeros(len(faces), [("n", "u1"), ("i", "<i4", (3,))])
    f["n"], f["i"] = 3, faces
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with open(path, "wb") as out:
        out.write(head.encode())
        out.write(v.tobytes())
        out.write(f.tobytes())


def write_obj(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A Wavefront OBJ of ``v`` and ``f`` lines (1-based), the float32 vertices to 9 digits."""
    v = np.asarray(vertices, np.float32).astype(np.float64)
    with open(path, "w") as out:
        out.write("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in v.tolist()))
        out.write("".join(f"f {a} {b} {c}\n" for a, b, c in (np.asarray(faces, np.int64) + 1).tolist()))


MESHES: dict[str, tuple] = {
    "sphere": (displaced_sphere, [{"scale": 0.75}, {"translate": [0.0, -0.25, 0.0]}]),
    "statue": (statue, [{"scale": 0.85}, {"translate": [0.0, -0.15, 0.0]}]),
    "terrain": (terrain_mesh, [{"rotate_x": -90}, {"scale": 0.95}, {"translate": [0.0, -0.9, 0.0]}]),
}
MATERIALS: dict[str, dict] = {
    "diffuse": {"type": "diffuse", "reflectance": [0.7, 0.7, 0.7]},
    "glossy": {"type": "conductor"},  # the default eta, k: gold-like, smooth
}


def cornell_with_mesh(mesh_file: str, transform: list, material: dict, spp: int = 16) -> dict:
    """examples/cornell-box.json without its boxes, with the mesh file (relative path) in it."""
    import json
    from pathlib import Path

    d = json.loads((Path(__file__).resolve().parents[1] / "examples" / "cornell-box.json").read_text())
    d["shapes"] = [s for s in d["shapes"] if s.get("type") != "box"]
    d["shapes"].append({"name": "mesh", "type": "mesh", "file": mesh_file, "material": material, "transform": transform})
    d["integrator"]["spp"] = spp
    return d


def write_bench_scenes(out_dir, sizes=(100_000, 1_300_000), kinds=tuple(MESHES), formats=("ply",)) -> list:
    """Write the bench scenes (one mesh file per mesh, size and format, a scene per material
    and format: ``statue-1300k-diffuse.json`` for PLY, ``statue-1300k-diffuse-obj.json``); their paths."""
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for kind in kinds:
        make, transform = MESHES[kind]
        for n in sizes:
            mesh = None
            for fmt in formats:
                file = out / f"{kind}-{n // 1000}k.{fmt}"
                if not file.exists():
                    mesh = mesh or make(n)
                    (write_ply if fmt == "ply" else write_obj)(file, *mesh)
                for mat_name, mat in MATERIALS.items():
                    path = out / f"{kind}-{n // 1000}k-{mat_name}{'' if fmt == 'ply' else '-' + fmt}.json"
                    path.write_text(json.dumps(cornell_with_mesh(file.name, transform, mat), indent=1))
                    written.append(path)
    return written


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description="write the path-tracing bench scenes (meshes in the Cornell box)")
    ap.add_argument("--out", default="/tmp/clfarm-bench-scenes")
    ap.add_argument("--sizes", default="100000,1300000", help="triangle counts, comma-separated")
    ap.add_argument("--kinds", default=",".join(MESHES))
    ap.add_argument("--formats", default="ply,obj", help="mesh file formats, comma-separated (ply, obj)")
    args = ap.parse_args()
    sizes, kinds, formats = (tuple(int(x) for x in args.sizes.split(",")), tuple(args.kinds.split(",")), tuple(args.formats.split(",")))
    for p in write_bench_scenes(args.out, sizes, kinds, formats):
        print(p)


if __name__ == "__main__":
    main()
