"""The cost of motion blur: the same scene rendered with the shutter closed and open.

``python -m bench.motion_blur [--triangles 100000] [--spheres 400] [--spp 16] [--size 128] [--rounds 2] [--travel 0.2]
[--steps 2,4,8,16] [--cases still,blur,pan,mstill,mesh,turn,ellipsoids,disks]``

The scene: a static mesh of about ``--triangles`` triangles (a finely cut
terrain-like sheet, the background) and ``--spheres`` spheres that move across
the frame (a transform track over frames 1-3, evaluated at frame 2). Rendered by
the path integrator in process (worker.render.render_frame), interleaved rounds:

* ``still``: the shutter closed (open == close): every sphere sharp at frame 2;
* ``blur``: the shutter open over [-0.5, 0.5]: the spheres are moving-sphere
  lanes of the BVH's sphere tree, bounded by the union of their boxes at the
  shutter's ends, intersected at each sample's time; the static mesh is untouched;
* ``pan``: the shutter open, the spheres held still, the camera panning and
  dollying (eye and target tracks): each sample's primary ray comes from the
  camera rebuilt at its time (kernels/camera/camera_motion.cl); the BVH is the
  still's.
* ``turn`` and ``turn@2``: the spheres held still, the camera turning its gaze 60° over the
  shutter (its target on a circle around the eye, catmull_rom keys): its default keys (13:
  worker/motion_blur.py camera_steps) and two (``camera.shutter.steps`` 2, the chord);
  the ratio ``turn/turn@2`` is what the camera's K keys cost.
* ``estill`` and ``eblur`` (case ``ellipsoids``): the spheres stretched into ellipsoids (scale 1.6, 0.5, 0.5 in
  their transform) moving as in ``blur``, with the shutter closed and open: each is a mapped moving-sphere
  lane (its map A at the segment's ends, inverted at the ray's time); ``eblur/blur`` is what the map costs
  over a round moving sphere, ``eblur/estill`` what the blur costs over still ellipsoids.
* ``dstill`` and ``dblur`` (case ``disks``): the spheres replaced by disks of the same centres and radii (each
  tilted at random), moving as in ``blur``, with the shutter closed and open: each moving disk is a MOVING_DISK
  record lane (its centre and axes at the segment's ends, its plane and duals formed at the ray's time);
  ``dblur/dstill`` is what the blur costs over still disks.

* ``mstill`` and ``mesh``: the spheres held still and the ≥100k-triangle sheet moving
  (a transform track: it slides by ``--travel`` (0.2, about 5.6 of its cells) and
  turns by 10 × travel degrees over the shutter),
  with the shutter closed (the sheet sharp at frame 2) and open: every triangle of
  the sheet is a moving-triangle lane of the BVH's sphere tree, over the union of
  its boxes at the shutter's ends, intersected at each sample's time
  (kernels/geometry/moving_triangle_intersector.cl). With ``--steps`` the ``mesh`` case is rendered once per
  K of the list (``camera.shutter.steps``: rows ``mesh@K``): each triangle is K - 1 segment lanes, each over
  its segment's own box and time interval.

Printed per round: seconds of the render (after the scene is prepared, the BVH built),
Msamples/s, CPU seconds of this process, and the blur/still, pan/still and mesh/mstill
ratios (and each mesh@K against mstill and mesh@2); then the preparation seconds (scene compile,
BVH build, uploads) of the sheet still and moving, per round.
"""

from __future__ import annotations

import argparse
import resource

import numpy as np

from service.scene import validate_scene
from service.scene.timeline import scene_at
from worker.render import render_frame


def sheet(n_triangles: int) -> dict:
    k = max(2, int(np.sqrt(n_triangles / 2)))
    x = np.linspace(-4, 4, k + 1)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = 0.1 * np.sin(3 * X) * np.cos(2 * Y)
    v = np.stack([X, Y, Z - 1.5], -1).reshape(-1, 3)
    i = np.arange(k)[:, None] * (k + 1) + np.arange(k)[None]
    tris = np.concatenate([np.stack([i, i + k + 1, i + 1], -1).reshape(-1, 3), np.stack([i + 1, i + k + 1, i + k + 2], -1).reshape(-1, 3)])
    return {"type": "mesh", "vertices": v.tolist(), "indices": tris.tolist()}


def scene(
    n_triangles: int,
    n_spheres: int,
    spp: int,
    size: int,
    shutter: tuple[float, float],
    pan: bool = False,
    mesh: bool = False,
    travel: float = 0.2,
    steps: int | None = None,
    turn: float = 0.0,
    ellipsoids: bool = False,
    disks: bool = False,
) -> dict:
    """The benchmark's scene: the spheres move (pan and mesh False), or they hold still and the camera pans
    (pan True) or the sheet moves (mesh True: it slides by ``travel`` and turns by 10 ``travel`` degrees over the
    shutter)."""
    rng = np.random.default_rng(3)
    shapes = [sheet(n_triangles)]
    tracks: list[dict] = []
    for j in range(n_spheres):
        c = rng.uniform([-3, -3, -1], [3, 3, 0.5]).tolist()
        shapes.append({"type": "sphere", "center": c, "radius": float(rng.uniform(0.05, 0.2))})
        if disks:  # the same centre and radius, tilted (the tilt about the disk's centre: its centre stays)
            tilt = rng.uniform(-60, 60, 2)
            shapes[-1] = {"type": "disk", "center": [0, 0, 0], "radius": shapes[-1]["radius"]}
            shapes[-1]["transform"] = [{"rotate_x": float(tilt[0])}, {"rotate_y": float(tilt[1])}, {"translate": c}]
        v = rng.normal(size=3) * 0.6
        tracks.append(
            {
                "target": f"shapes[{j + 1}].transform",
                "keys": [{"frame": 1, "value": {"translate": (-v).tolist()}}, {"frame": 3, "value": {"translate": v.tolist()}}],
            }
        )
        if disks:  # the track replaces the transform: the tilt then the motion
            for key in tracks[-1]["keys"]:
                key["value"] = {"translate": (np.asarray(key["value"]["translate"]) + c).tolist(), "rotate": _tilt(tilt)}
        if ellipsoids:  # the same motion, stretched (the scale about the sphere's centre: its centre stays)
            for key in tracks[-1]["keys"]:
                t = np.asarray(key["value"]["translate"]) + np.asarray(c) - np.asarray(c) * [1.6, 0.5, 0.5]
                key["value"] = {"translate": t.tolist(), "scale": [1.6, 0.5, 0.5]}
    if pan:
        tracks = [
            {"target": "camera.eye", "keys": [{"frame": 1, "value": [-0.6, 0, 8]}, {"frame": 3, "value": [0.6, 0.3, 7.6]}]},
            {"target": "camera.target", "keys": [{"frame": 1, "value": [-0.8, 0, 0]}, {"frame": 3, "value": [0.8, 0, 0]}]},
        ]
    if turn:
        keys = []
        for f in np.arange(1.0, 3.0001, 0.125):
            a = np.radians(turn * (f - 2.0))
            keys.append({"frame": float(f), "value": [float(8 * np.sin(a)), 0.0, float(8 - 8 * np.cos(a))]})
        tracks = [{"target": "camera.target", "interpolation": "catmull_rom", "keys": keys}]
    if mesh:  # keys at frames 1 and 3: the shutter [1.5, 2.5] sees half of their difference
        s, c = np.sin(np.radians(5.0 * travel)), np.cos(np.radians(5.0 * travel))
        tracks = [
            {
                "target": "shapes[0].transform",
                "keys": [
                    {"frame": 1, "value": {"translate": [-travel, 0, 0], "rotate": [0, 0, -s, c]}},
                    {"frame": 3, "value": {"translate": [travel, 0, 0], "rotate": [0, 0, s, c]}},
                ],
            }
        ]
    shutter_doc: dict = {"open": shutter[0], "close": shutter[1]}
    if steps is not None:
        shutter_doc["steps"] = steps
    return {
        "camera": {"eye": [0, 0, 8], "target": [0, 0, 0], "fov": 50, "shutter": shutter_doc},
        "film": {"width": size, "height": size, "tile_size": 32},
        "integrator": {"type": "path", "spp": spp, "max_depth": 3, "seed": 1},
        "shapes": shapes,
        "lights": [{"type": "environment", "radiance": 0.5}, {"type": "point", "position": [2, 3, 6], "intensity": 40}],
        "animation": {"start": 1, "end": 3, "tracks": tracks},
    }


def _tilt(degrees: np.ndarray) -> list[float]:
    """The quaternion (x, y, z, w) of rotate_x(degrees[0]) then rotate_y(degrees[1])."""
    hx, hy = np.radians(degrees[0]) / 2, np.radians(degrees[1]) / 2
    qx = np.array([np.sin(hx), 0, 0, np.cos(hx)])
    qy = np.array([0, np.sin(hy), 0, np.cos(hy)])
    # qy * qx (apply qx first)
    x1, y1, z1, w1 = qy
    x2, y2, z2, w2 = qx
    return [
        float(w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2),
        float(w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2),
        float(w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2),
        float(w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2),
    ]


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triangles", type=int, default=100_000)
    ap.add_argument("--spheres", type=int, default=400)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--travel", type=float, default=0.2, help="how far the sheet slides over the shutter (mesh cases)")
    ap.add_argument("--steps", default="", help="comma-separated K for the moving sheet (camera.shutter.steps), e.g. 2,4,8,16")
    also = "also: turn, ellipsoids, disks"
    ap.add_argument("--cases", default="still,blur,pan,mstill,mesh", help=f"which cases to render (comma-separated; {also})")
    a = ap.parse_args()
    wanted = set(a.cases.split(","))
    cases: list[tuple[str, tuple[float, float], bool, bool, int | None, float, str]] = [
        (name, sh, pan, mesh, None, 0.0, "")
        for name, sh, pan, mesh in (
            ("still", (0.0, 0.0), False, False),
            ("blur", (-0.5, 0.5), False, False),
            ("pan", (-0.5, 0.5), True, False),
            ("mstill", (0.0, 0.0), False, True),
            ("mesh", (-0.5, 0.5), False, True),
        )
        if name in wanted and not (name == "mesh" and a.steps)
    ]
    if a.steps and "mesh" in wanted:
        cases += [(f"mesh@{k}", (-0.5, 0.5), False, True, int(k), 0.0, "") for k in a.steps.split(",")]
    if "turn" in wanted:
        cases += [("turn", (-0.5, 0.5), False, False, None, 60.0, ""), ("turn@2", (-0.5, 0.5), False, False, 2, 60.0, "")]
    if "ellipsoids" in wanted:
        cases += [("estill", (0.0, 0.0), False, False, None, 0.0, "e"), ("eblur", (-0.5, 0.5), False, False, None, 0.0, "e")]
    if "disks" in wanted:
        cases += [("dstill", (0.0, 0.0), False, False, None, 0.0, "d"), ("dblur", (-0.5, 0.5), False, False, None, 0.0, "d")]
    stills = {}
    for name, sh, pan, mesh, k, turn, kind in cases:
        d = scene(a.triangles, a.spheres, a.spp, a.size, sh, pan, mesh, a.travel, k, turn, kind == "e", kind == "d")
        stills[name] = scene_at(validate_scene(d), 2)
    samples = a.size * a.size * a.spp
    print(f"{a.triangles} static triangles (about), {a.spheres} spheres, {a.size}x{a.size} at {a.spp} spp")
    print(
        f"{'round':>5} {'render':>8} {'render s':>8} {'Msamples/s':>11} {'CPU s':>7} {'prepare s':>9}"
        "  (render s: after the BVH and uploads)"
    )
    for r in range(a.rounds):
        seconds = {}
        for name, still in stills.items():
            c0 = cpu()
            timings: dict = {}
            _, total = render_frame(still, timings=timings)
            render_s = total - timings["prepare_seconds"]
            seconds[name] = render_s
            print(
                f"{r + 1:>5} {name:>8} {render_s:8.2f} {samples / render_s / 1e6:11.3f} {cpu() - c0:7.2f} {timings['prepare_seconds']:9.2f}"
            )
        pairs = (
            ("blur", "still"),
            ("pan", "still"),
            ("mesh", "mstill"),
            ("turn", "turn@2"),
            ("turn", "still"),
            ("eblur", "blur"),
            ("eblur", "estill"),
            ("dblur", "dstill"),
            ("dblur", "blur"),
        )
        ratios = [(f"{x}/{y}", x, y) for x, y in pairs]
        ratios += [(f"{n}/mstill", n, "mstill") for n in seconds if n.startswith("mesh@")]
        ratios += [(f"{n}/mesh@2", n, "mesh@2") for n in seconds if n.startswith("mesh@") and n != "mesh@2"]
        print(
            f"{r + 1:>5} " + "  ".join(f"{label}: {seconds[x] / seconds[y]:.3f}" for label, x, y in ratios if x in seconds and y in seconds)
        )


if __name__ == "__main__":
    main()
