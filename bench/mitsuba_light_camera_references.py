"""Render the light and camera reference images with Mitsuba 3 (an independent renderer).

``python -m bench.mitsuba_light_camera_references [--spp 2048] [--only NAME ...]``
writes, for each scene of `SCENES` (64×64: an HDR environment map, a spot light, a
directional light, a thin-lens camera, an orthographic camera), ``NAME.json`` (the
scene in clfarm's format) and ``NAME-mitsuba.exr`` (Mitsuba's render of the same
scene, variant scalar_rgb) into tests/data/lights/, and the test sky ``sky.exr``
(examples/hdri/make_sky.py at 64×32, float). tests/test_lights_mitsuba.py renders
each JSON in process and compares. `to_mitsuba` is the mapping, field by field: the
scene format was made to match Mitsuba's conventions (the envmap's orientation, the
spot's falloff, the directional light's irradiance, the thin lens, the orthographic
film of a to_world scale), so no number changes on the way.
``--speed NAME`` instead times the scene NAME (at its JSON's spp) with clfarm's path
tracer and Mitsuba's scalar_rgb and llvm_ad_rgb (where a libLLVM is found: the
candidates of bench/pathtrace.py), after a warm-up each, and prints Msamples per
second and per CPU-second (this process's, PoCL's and Dr.Jit's threads included);
``--speed examples/hdri.json`` times a scene file with clfarm alone (bench.materials
times it against Mitsuba too: bench/mitsuba_example_scenes.py maps it). ``--runs N``
(default 3) interleaves the renderers run by run and prints the medians. llvm_ad_rgb
needs Debian's libllvm19 (``apt install libllvm19``; DRJIT_LIBLLVM_PATH, set to the
first of bench.pathtrace.LLVM_CANDIDATES that exists unless already set); the LLVM 15
of the earlier runs aborted compiling these scenes ("Cannot select: fminimum").
Measured here (2 shared cores, load 12-19, PoCL CPU, Mitsuba 3.9.1 with LLVM 19, 3
interleaved runs, medians; ``--speed envmap``): envmap 2.51 Ms/CPU-s, scalar_rgb 0.76,
llvm_ad_rgb 1.90.
Needs the ``bench`` extra (``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "lights"
SIZE = 64

_GROUND = {
    "type": "rectangle",
    "material": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]},
    "transform": [{"scale": 4.0}, {"rotate_x": -90.0}],
}
_BALL = {"type": "sphere", "center": [0.0, 0.8, 0.0], "radius": 0.8, "material": {"type": "diffuse", "reflectance": [0.7, 0.45, 0.3]}}


def _scene(name, camera, lights, shapes=(_GROUND, _BALL), max_depth=4, spp=256):
    return {
        "name": name,
        "camera": camera,
        "film": {"width": SIZE, "height": SIZE, "tile_size": 32, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": max_depth, "rr_depth": 5, "seed": 0},
        "shapes": copy.deepcopy(list(shapes)),
        "lights": lights,
    }


_VIEW = {"eye": [0.0, 2.2, 5.0], "target": [0.0, 0.6, 0.0], "up": [0.0, 1.0, 0.0], "fov": 40.0}

SCENES = {
    "envmap": _scene(
        "envmap",
        _VIEW,
        [{"type": "environment", "file": "sky.exr", "scale": 0.5, "rotation": [{"rotate_y": 40.0}]}],
        spp=1024,  # the sun's light: more noise per sample than the others'
    ),
    "spot": _scene(
        "spot",
        _VIEW,
        [
            {
                "type": "spot",
                "position": [1.5, 3.5, 1.5],
                "target": [0.0, 0.0, 0.0],
                "intensity": [30.0, 28.0, 24.0],
                "cutoff_angle": 30.0,
                "beam_width": 18.0,
            }
        ],
    ),
    "directional": _scene(
        "directional",
        _VIEW,
        [{"type": "directional", "direction": [-0.5, -1.0, -0.3], "irradiance": [2.5, 2.4, 2.2]}],
    ),
    "thin_lens": _scene(
        "thin_lens",
        {
            "type": "thin_lens",
            "eye": [0.0, 1.2, 5.0],
            "target": [0.0, 0.5, 0.0],
            "fov": 45.0,
            "fov_axis": "x",
            "aperture_radius": 0.12,
            "focus_distance": 5.0,
        },
        [{"type": "directional", "direction": [-0.4, -1.0, -0.5], "irradiance": 2.0}, {"type": "environment", "radiance": 0.3}],
        shapes=(
            _GROUND,
            {"type": "sphere", "center": [-1.3, 0.5, 2.0], "radius": 0.5, "material": {"type": "diffuse", "reflectance": [0.8, 0.2, 0.2]}},
            {"type": "sphere", "center": [0.0, 0.5, 0.0], "radius": 0.5, "material": {"type": "diffuse", "reflectance": [0.2, 0.8, 0.2]}},
            {"type": "sphere", "center": [1.3, 0.5, -2.5], "radius": 0.5, "material": {"type": "diffuse", "reflectance": [0.2, 0.3, 0.8]}},
        ),
    ),
    "orthographic": _scene(
        "orthographic",
        {"type": "orthographic", "eye": [3.0, 4.0, 5.0], "target": [0.0, 0.5, 0.0], "scale": 2.2},
        [{"type": "directional", "direction": [-0.3, -1.0, -0.6], "irradiance": 2.0}, {"type": "environment", "radiance": 0.25}],
        shapes=(
            _GROUND,
            {"type": "box", "min": [-1.2, 0.0, -0.4], "max": [-0.2, 1.0, 0.6], "material": {"type": "diffuse", "reflectance": 0.6}},
            {"type": "sphere", "center": [0.8, 0.6, 0.0], "radius": 0.6, "material": {"type": "diffuse", "reflectance": [0.3, 0.5, 0.8]}},
        ),
    ),
}


def rgb(v) -> dict:
    v = [float(v)] * 3 if isinstance(v, (int, float)) else [float(c) for c in v]
    return {"type": "rgb", "value": v}


def environment_emitter(light, base: Path) -> dict:
    """Mitsuba's emitter of a clfarm environment light: an envmap (turned by its rotation) or a constant."""
    import mitsuba as mi

    if not light.has_image:
        return {"type": "constant", "radiance": rgb(light.radiance)}
    m4 = np.eye(4)
    m4[:3, :3] = light.rotation_matrix()
    return {"type": "envmap", "filename": str(base / light.file), "scale": light.scale, "to_world": mi.ScalarTransform4f(m4.tolist())}


def to_mitsuba(d: dict, base: Path) -> dict:
    """A Mitsuba 3 scene dict of a clfarm scene of SCENES' kind (diffuse spheres, rectangles and
    boxes; point, spot, directional and environment lights; any camera type)."""
    import mitsuba as mi

    from service.scene import validate_scene

    sc = validate_scene(d)
    cam = sc.camera
    T = mi.ScalarTransform4f
    look = T().look_at(origin=list(cam.eye), target=list(cam.target), up=list(cam.up))
    film = {"type": "hdrfilm", "width": sc.film.width, "height": sc.film.height, "rfilter": {"type": "box"}, "pixel_format": "rgb"}
    sensor = {"film": film, "sampler": {"type": "independent", "sample_count": sc.integrator.spp}}
    if cam.type == "orthographic":
        w, _ = cam.film_size(sc.film.width / sc.film.height)
        sensor.update(type="orthographic", to_world=look @ T().scale([0.5 * w, 0.5 * w, 1.0]))
    else:
        sensor.update(type="perspective" if cam.type == "perspective" else "thinlens", fov=cam.fov, fov_axis=cam.fov_axis, to_world=look)
        sensor["near_clip"] = 1e-3
        if cam.type == "thin_lens":
            sensor.update(aperture_radius=cam.aperture_radius, focus_distance=cam.focus_depth())
    out = {"type": "scene", "integrator": {"type": "path", "max_depth": sc.integrator.max_depth, "rr_depth": sc.integrator.rr_depth}}
    out["sensor"] = sensor
    for i, s in enumerate(sc.shapes):
        m = sc.material_of(i)
        bsdf = {"type": "diffuse", "reflectance": rgb(m.reflectance)}
        if s.type == "sphere":
            c, r = s.world_center_radius()
            out[f"shape{i}"] = {"type": "sphere", "center": [float(x) for x in c], "radius": float(r), "bsdf": bsdf}
        elif s.type == "rectangle":
            out[f"shape{i}"] = {"type": "rectangle", "to_world": T(s.matrix().tolist()), "bsdf": bsdf}
        elif s.type == "box":
            lo, hi = np.asarray(s.min, float), np.asarray(s.max, float)
            box = T().translate(((lo + hi) / 2).tolist()) @ T().scale(((hi - lo) / 2).tolist())
            out[f"shape{i}"] = {"type": "cube", "to_world": T(s.matrix().tolist()) @ box, "bsdf": bsdf}
        else:
            raise ValueError(f"shapes[{i}]: {s.type} is not mapped")
    for i, light in enumerate(sc.lights):
        if light.type == "point":
            out[f"light{i}"] = {"type": "point", "position": list(light.position), "intensity": rgb(light.intensity)}
        elif light.type == "spot":
            axis = light.axis()
            up = [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0]
            out[f"light{i}"] = {
                "type": "spot",
                "to_world": T().look_at(origin=list(light.position), target=(np.asarray(light.position) + axis).tolist(), up=up),
                "intensity": rgb(light.intensity),
                "cutoff_angle": light.cutoff_angle,
                "beam_width": light.beam(),
            }
        elif light.type == "directional":
            if light.angular_radius > 0.0:
                raise ValueError(f"lights[{i}]: Mitsuba's directional light has no angular radius")
            out[f"light{i}"] = {"type": "directional", "direction": light.axis().tolist(), "irradiance": rgb(light.irradiance)}
        else:
            out[f"light{i}"] = environment_emitter(light, base)
    return out


def write_test_sky() -> Path:
    spec = importlib.util.spec_from_file_location("make_sky", ROOT / "examples" / "hdri" / "make_sky.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    path = OUT / "sky.exr"
    mod.write_exr(path, mod.sky(64, 32), half=False)
    return path


def render(name: str, spp: int, variant: str = "scalar_rgb") -> tuple[np.ndarray, float]:
    import mitsuba as mi

    mi.set_variant(variant)
    d = copy.deepcopy(SCENES[name])
    scene = mi.load_dict(to_mitsuba(d, OUT))
    t0 = time.perf_counter()
    img = np.array(mi.render(scene, spp=spp, seed=0), dtype=np.float32)[..., :3]
    return img, time.perf_counter() - t0


def _cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def time_one(name: str, renderer: str) -> tuple[float, float]:
    """(wall, CPU) seconds of one render of scene NAME by `renderer` (clfarm, scalar_rgb or
    llvm_ad_rgb), after a warm-up render."""
    import os

    d = copy.deepcopy(SCENES[name]) if name in SCENES else json.loads(Path(name).read_text())
    base = OUT if name in SCENES else Path(name).resolve().parent
    spp = d["integrator"]["spp"]
    if renderer == "clfarm":
        from service.scene import validate_scene
        from worker.assets import AssetSource
        from worker.render import render_frame

        warm = copy.deepcopy(d)
        warm["integrator"]["spp"] = 1
        render_frame(validate_scene(warm), AssetSource(base))
        t0, c0 = time.perf_counter(), _cpu()
        render_frame(validate_scene(d), AssetSource(base))
        return time.perf_counter() - t0, _cpu() - c0
    from bench.pathtrace import LLVM_CANDIDATES

    if renderer.startswith("llvm"):
        lib = next((p for p in LLVM_CANDIDATES if os.path.exists(p)), None)
        if lib is None:
            raise SystemExit("no libLLVM found")
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", lib)
    import mitsuba as mi

    mi.set_variant(renderer)
    scene = mi.load_dict(to_mitsuba(d, OUT))
    # warm-up: for llvm at the same spp, so that the timed render reuses the kernels it compiled
    np.array(mi.render(scene, spp=spp if renderer.startswith("llvm") else 1))
    t0, c0 = time.perf_counter(), _cpu()
    np.array(mi.render(scene, spp=spp))
    return time.perf_counter() - t0, _cpu() - c0


def speed(name: str, runs: int = 3) -> None:
    """Each renderer in its own process (PoCL's LLVM and Dr.Jit's do not share one), the renderers
    interleaved run by run; the medians last."""
    import os
    import statistics
    import subprocess
    import sys

    d = SCENES[name] if name in SCENES else json.loads(Path(name).read_text())
    n = d["film"]["width"] * d["film"]["height"] * d["integrator"]["spp"]
    print(f"{name}: {n / 1e6:.2f} M samples ({d['integrator']['spp']} spp)")
    print(f"{'renderer':<22}{'wall s':>8}{'Ms/s':>8}{'Ms/CPU-s':>10}")
    rates: dict[str, list[float]] = {}
    for _ in range(runs):
        for renderer in ("clfarm", "scalar_rgb", "llvm_ad_rgb") if name in SCENES else ("clfarm",):
            proc = subprocess.run(
                [sys.executable, "-m", "bench.mitsuba_light_camera_references", "--time-one", name, renderer],
                cwd=ROOT,
                capture_output=True,
                text=True,
                env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
            )
            if proc.returncode != 0:
                print(f"{renderer:<22} failed: {(proc.stderr.strip().splitlines() or ['?'])[-1][:80]}")
                continue
            wall, cpu = json.loads(proc.stdout.strip().splitlines()[-1])
            rates.setdefault(renderer, []).append(n / cpu / 1e6)
            print(f"{renderer:<22}{wall:8.2f}{n / wall / 1e6:8.3f}{n / cpu / 1e6:10.3f}", flush=True)
    print("medians, Ms/CPU-s: " + ", ".join(f"{r} {statistics.median(v):.3f}" for r, v in rates.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--variant", default="scalar_rgb")
    ap.add_argument("--only", nargs="*", default=list(SCENES))
    ap.add_argument("--speed", metavar="NAME", help="time NAME (or a scene file, clfarm only) with both renderers instead")
    ap.add_argument("--runs", type=int, default=3, help="with --speed: interleaved runs of each renderer")
    ap.add_argument("--time-one", nargs=2, metavar=("NAME", "RENDERER"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.time_one:
        print(json.dumps(time_one(*args.time_one)))
        return
    if args.speed:
        speed(args.speed, args.runs)
        return
    import OpenImageIO as oiio

    OUT.mkdir(parents=True, exist_ok=True)
    write_test_sky()
    for name in args.only:
        (OUT / f"{name}.json").write_text(json.dumps(SCENES[name], indent=2) + "\n")
        img, seconds = render(name, args.spp, args.variant)
        path = OUT / f"{name}-mitsuba.exr"
        spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT)
        spec.attribute("compression", "zip")
        spec.attribute("clfarm:reference", f"mitsuba {args.variant} {name}.json spp={args.spp}")
        out = oiio.ImageOutput.create(str(path))
        out.open(str(path), spec)
        out.write_image(np.ascontiguousarray(img))
        out.close()
        print(f"{path.relative_to(ROOT)}: {args.spp} spp in {seconds:.1f} s, mean {img.mean(axis=(0, 1))}")


if __name__ == "__main__":
    main()
