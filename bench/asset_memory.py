"""Peak resident memory of a worker preparing the largest texture, environment map and volume grid
the limits allow, against the device buffers they need (and of the API assembling the largest frame).

``python -m bench.asset_memory [--texture-side 8192] [--volume-side 512] [--only CASE] [--rounds 1]`` runs each
case in a fresh process (cases interleaved per round) and prints per case the RSS before the
preparation (imports, the OpenCL device), the peak RSS (the kernel's VmHWM: exact, not sampled),
the bytes of the asset's device buffers and the peak's increment over them:

* ``texture``: a scene whose one material is an 8192² sRGB PNG (max_texture_texels, 64 Mi
  texels, bilinear: its mip pyramid too), prepared as a worker does (`SceneRenderer`) and one
  16² tile rendered; device bytes: the atlas's texels and level rows;
* ``volume``: a volume-integrator scene over a 512³ float32 .npy grid (max_volume_voxels), the
  compositor made (its grid and occupancy uploaded) and one tile rendered; device bytes: the
  grid's and the occupancy's buffers;
* ``farm volume`` (``--farm-volume-side N``, default 400: a 512³ float32 grid is just over the
  API's max_upload_bytes): a worker of a local farm (private Redis, the API) renders a job over
  that grid uploaded as an asset (streamed into its asset cache, mapped from there); its peak
  (VmHWM) and its RSS before the job, read from /proc.

* ``envmap``: a path scene lit by an 11584 × 5792 half-float EXR environment map (max_texture_texels;
  ``--envmap-side`` its height), prepared and one tile rendered; device bytes: the ENVMAP buffer
  (radiance, pdf, CDFs);
* ``nrrd``: the volume case over a 512³ float32 gzip NRRD grid (``--nrrd-side``);
* ``frame``: the API's part of a 4096² frame (``--frame-side``; 8192² is max_pixels): every tile's
  sums accumulated, the frame divided out, its EXR (every AOV, spp, half colour) written and its PNG
  preview made; "device" bytes: the arrays that must exist (float64 sums, float32 image).

The figures are in docs/benchmarks.md ("Memory").
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MIB = 2**20
CASES = ("texture", "volume", "envmap", "nrrd", "frame", "mesh")


def _status_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def zero_png(width: int, height: int) -> bytes:
    """An 8-bit RGB PNG of zeros: a few hundred KB that decode to width × height texels."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    z = zlib.compressobj(9)
    row = b"\0" * (1 + 3 * width)
    idat = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    head = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def texture_scene(folder: Path, side: int) -> dict:
    (folder / "big.png").write_bytes(zero_png(side, side))
    return {
        "name": "big-texture",
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 16, "height": 16, "tile_size": 16},
        "integrator": {"type": "path", "spp": 1, "max_depth": 2},
        "materials": {"tex": {"type": "diffuse", "reflectance": {"type": "image", "file": "big.png"}}},
        "shapes": [{"type": "rectangle", "material": "tex"}],
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }


def volume_scene(folder: Path, side: int) -> dict:
    grid = np.lib.format.open_memmap(folder / "big.npy", mode="w+", dtype=np.float32, shape=(side, side, side))
    grid[side // 4 : 3 * side // 4] = 0.5  # a slab: some blocks occupied, some empty
    grid.flush()
    del grid
    return {
        "name": "big-volume",
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 16, "height": 16, "tile_size": 16},
        "integrator": {"type": "volume", "spp": 1},
        "volume": {
            "file": "big.npy",
            "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]},
            "transfer": {"points": [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]},
            "step": 0.05,
        },
    }


def envmap_scene(folder: Path, side: int) -> dict:
    """An equirectangular EXR envmap of (2 side) × side texels: a half-float gradient (every texel lit,
    the rows different), zip-compressed (a few MB on disk)."""
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(oiio.ImageSpec(2 * side, side, 3, oiio.HALF))
    oiio.ImageBufAlgo.fill(buf, (4.0, 2.0, 1.0), (0.1, 0.2, 0.4))
    buf.specmod().attribute("compression", "zip")
    assert buf.write(str(folder / "sky.exr")), buf.geterror()
    return {
        "name": "big-envmap",
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 16, "height": 16, "tile_size": 16},
        "integrator": {"type": "path", "spp": 1, "max_depth": 2},
        "materials": {"grey": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": "grey"}],
        "lights": [{"type": "environment", "file": "sky.exr"}],
    }


def nrrd_volume_scene(folder: Path, side: int) -> dict:
    """A volume scene over a side³ float32 gzip NRRD grid (a slab of 0.5 in zeros: a small file)."""
    import gzip

    header = f"NRRD0004\ntype: float\ndimension: 3\nsizes: {side} {side} {side}\nendian: little\nencoding: gzip\n\n"
    plane = np.zeros((side, side), np.float32).tobytes()
    half = np.full((side, side), 0.5, np.float32).tobytes()
    with open(folder / "big.nrrd", "wb") as f:
        f.write(header.encode())
        with gzip.GzipFile(fileobj=f, mode="wb", compresslevel=1) as z:
            for k in range(side):
                z.write(half if side // 4 <= k < 3 * side // 4 else plane)
    scene = volume_scene(folder, 2)
    scene["volume"] = {**scene["volume"], "file": "big.nrrd", "format": "nrrd"}
    return scene


def mesh_scene(folder: Path, triangles: int) -> dict:
    """A binary PLY height field of about ``triangles`` triangles (a grid of quads, two each), in view."""
    s = max(1, int((triangles / 2) ** 0.5))
    u = np.linspace(-1.0, 1.0, s + 1, dtype=np.float32)
    x, y = np.meshgrid(u, u)
    verts = np.stack([x, y, 0.05 * np.sin(7 * x) * np.cos(5 * y)], axis=-1).reshape(-1, 3).astype("<f4")
    del x, y
    i = np.arange(s, dtype=np.int32)
    a = (i[:, None] * (s + 1) + i[None, :]).reshape(-1)
    faces = np.empty(2 * s * s, np.dtype([("n", "u1"), ("v", "<i4", (3,))]))
    faces["n"] = 3
    faces["v"][0::2] = np.stack([a, a + 1, a + s + 2], axis=-1)
    faces["v"][1::2] = np.stack([a, a + s + 2, a + s + 1], axis=-1)
    del a
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with open(folder / "big.ply", "wb") as f:
        f.write(head.encode())
        f.write(verts.tobytes())
        f.write(faces.tobytes())
    return {
        "name": "big-mesh",
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 16, "height": 16, "tile_size": 16},
        "integrator": {"type": "path", "spp": 1, "max_depth": 2},
        "materials": {"grey": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}},
        "shapes": [{"type": "mesh", "file": "big.ply", "material": "grey"}],
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }


def frame_child(folder: Path, side: int) -> dict:
    """The API's part of a side × side frame (no filter margin: tiles of 256): every tile's sums added to
    the accumulator, the frame divided out, its EXR (every AOV, spp, half colour) written and its PNG
    preview made. "Device" bytes here: the arrays that must exist, the float64 sums (104 bytes a pixel)
    and the float32 image (49)."""
    from service.imaging.assemble import FilmAccumulator
    from service.imaging.exr import write_frame
    from service.imaging.preview import png_bytes
    from service.protocol.tile_result import TileResult
    from service.scene import validate_scene
    from service.scene.tiles import tile_grid

    data = texture_scene(folder, 4)
    data["film"] = {"width": side, "height": side, "tile_size": 256, "half": True, "filter": {"type": "box"}}
    data["integrator"] = {"type": "path", "spp": 64, "max_depth": 2, "noise_threshold": 0.05}
    scene = validate_scene(data)
    base = _status_kib("VmRSS") * 1024
    acc = FilmAccumulator(scene.film)
    for tile in tile_grid(scene.film):
        th, tw = tile.height, tile.width
        f32 = np.float32
        acc.add(
            TileResult(
                tile, tile, np.full((th, tw, 4), 2, f32), np.ones((th, tw), f32), np.full((th, tw, 7), 0.5, f32), np.full((th, tw), 4, f32)
            )
        )
    image = acc.image()
    write_frame(folder / "frame.exr", image, scene, 1.0, "bench")
    png = png_bytes(image)
    assert len(png) > 0
    return {"base": base, "peak": _status_kib("VmHWM") * 1024, "device_bytes": side * side * (104 + 49)}


def child(case: str, folder: Path, side: int) -> dict:
    """One case in this (fresh) process: its RSS figures."""
    if case == "frame":
        return frame_child(folder, side)
    from service.scene import validate_scene
    from service.scene.tiles import tile_grid
    from worker.assets import AssetSource
    from worker.device import default_device
    from worker.render import SceneRenderer

    make = {"texture": texture_scene, "volume": volume_scene, "envmap": envmap_scene, "nrrd": nrrd_volume_scene, "mesh": mesh_scene}[case]
    data = make(folder, side)
    scene = validate_scene(data)
    device = default_device()
    base = _status_kib("VmRSS") * 1024
    renderer = SceneRenderer(scene, AssetSource(base_dir=folder), device)
    renderer.render_tile(tile_grid(scene.film)[0])
    if case == "texture":
        textures = renderer.compiled.textures
        device_bytes = textures.texels.nbytes + textures.levels.nbytes
    elif case == "envmap":
        device_bytes = renderer.compiled.envmap.nbytes
    elif case == "mesh":
        device_bytes = renderer.device_bytes()
    else:
        integ = renderer.integrator
        device_bytes = int(integ.grid_buf.size) + int(integ.occ_buf.size)
    return {"base": base, "peak": _status_kib("VmHWM") * 1024, "device_bytes": device_bytes}


def farm_volume(side: int) -> dict:
    """The farm case: one fresh worker renders a volume job over a ``side``³ float32 grid asset."""
    import io
    import time

    from service.client import FarmClient
    from service.localfarm import LocalFarm
    from service.settings import Settings

    grid = np.zeros((side, side, side), np.float32)
    grid[side // 4 : 3 * side // 4] = 0.5
    buf = io.BytesIO()
    np.save(buf, grid)
    del grid
    data = buf.getvalue()
    del buf
    settings = Settings()
    with tempfile.TemporaryDirectory(prefix="clfarm-asset-memory-") as tmp:
        farm_dir = Path(tmp) / "farm"
        with LocalFarm(settings, workers=1, data_dir=farm_dir, redis_url="") as farm, FarmClient(farm.url, settings.token) as client:
            sha = client.upload_asset(data)
            del data
            worker = farm.workers[0]
            scene = volume_scene(Path(tmp), 2)  # (its file is replaced by the asset)
            scene["volume"] = {**scene["volume"], "file": None, "asset": sha, "format": "npy"}
            deadline = time.monotonic() + 120
            while not any(w["alive"] for w in client.workers()):
                assert time.monotonic() < deadline, "no worker registered"
                time.sleep(0.2)
            base = _proc_kib(worker.pid, "VmRSS") * 1024
            job_id = client.submit(scene, no_cache=True)["id"]
            while (job := client.job(job_id, tiles=False))["state"] not in ("done", "failed", "cancelled"):
                assert time.monotonic() < deadline + 600, "the job did not end"
                time.sleep(0.2)
            assert job["state"] == "done", job
            peak = _proc_kib(worker.pid, "VmHWM") * 1024
    n_blocks = -(-side // 4)
    return {"base": base, "peak": peak, "device_bytes": side**3 * 4 + n_blocks**3}


def _proc_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def run_case(case: str, side: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="clfarm-asset-memory-") as tmp:
        cmd = [sys.executable, "-m", "bench.asset_memory", "--child", case, "--folder", tmp, "--side", str(side)]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{case}: {proc.stderr.strip()[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="peak RSS of the largest texture and volume against their device buffers")
    ap.add_argument("--texture-side", type=int, default=8192)
    ap.add_argument("--volume-side", type=int, default=512)
    ap.add_argument("--envmap-side", type=int, default=5792, help="the envmap's height (width 2x: 64 Mi texels)")
    ap.add_argument("--nrrd-side", type=int, default=512)
    ap.add_argument("--mesh-triangles", type=int, default=20_000_000, help="the PLY mesh's triangles (max_triangles)")
    ap.add_argument("--frame-side", type=int, default=4096, help="the frame's width and height (max_pixels: 8192)")
    ap.add_argument("--farm-volume-side", type=int, default=400)
    ap.add_argument("--skip-farm", action="store_true")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--only", choices=CASES)
    ap.add_argument("--child", choices=CASES)
    ap.add_argument("--folder", type=Path)
    ap.add_argument("--side", type=int)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.folder, args.side)))
        return
    cases = [args.only] if args.only else list(CASES)
    runs: dict[str, list[dict]] = {c: [] for c in cases}
    if not args.skip_farm and not args.only:
        runs["farm volume"] = []
    for _ in range(args.rounds):
        for case in cases:
            sides = {
                "texture": args.texture_side,
                "volume": args.volume_side,
                "envmap": args.envmap_side,
                "nrrd": args.nrrd_side,
                "frame": args.frame_side,
                "mesh": args.mesh_triangles,
            }
            runs[case].append(run_case(case, sides[case]))
        if "farm volume" in runs:
            runs["farm volume"].append(farm_volume(args.farm_volume_side))
    print(f"{'case':<12} {'base MiB':>9} {'peak MiB':>9} {'device MiB':>11} {'(peak-base)/device':>19}")
    for case, got in runs.items():
        base = statistics.median(r["base"] for r in got) / MIB
        peak = statistics.median(r["peak"] for r in got) / MIB
        dev = got[0]["device_bytes"] / MIB
        print(f"{case:<12} {base:9.0f} {peak:9.0f} {dev:11.0f} {(peak - base) / dev:19.2f}x")


if __name__ == "__main__":
    main()
