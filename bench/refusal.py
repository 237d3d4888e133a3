"""How long a refusal takes: oversized and hostile scenes against a small valid scene.

    python -m bench.refusal                 # in process: service.scene.validate_scene
    python -m bench.refusal --url URL       # POST /v1/jobs of a running API (CLFARM_TOKEN for its token)

Each scene is validated ``--repeat`` times; the median wall time is printed,
with its ratio to the small valid scene's. A refusal that is counted on the
JSON (too many spheres, too deep) should cost about what parsing the JSON
costs, not what building 100,001 models costs. Figures only, no assertions.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time


def small_scene() -> dict:
    return {
        "name": "small",
        "camera": {"eye": [0, 1, 4], "target": [0, 0.6, 0], "fov": 40},
        "film": {"width": 32, "height": 32, "tile_size": 16},
        "integrator": {"type": "path", "spp": 8},
        "shapes": [{"type": "sphere", "center": [0, 0.6, 0], "radius": 0.6}, {"type": "rectangle", "transform": [{"scale": 4}]}],
        "lights": [{"type": "environment", "radiance": [0.1, 0.1, 0.15]}],
    }


def scenes() -> dict[str, str]:
    many = small_scene()
    many["shapes"] = [{"type": "sphere", "center": [i % 100, i // 100 % 100, 0], "radius": 0.4} for i in range(100_001)]
    vertices = small_scene()
    n = 2_100_000  # past max_inline_vertices (2,000,000 by default)
    vertices["shapes"].append({"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]] * (n // 3), "indices": [[0, 1, 2]]})
    deep = '{"name": ' + "[" * 1000 + "]" * 1000 + "}"
    return {
        "small valid scene": json.dumps(small_scene()),
        "100,001 spheres (max_shapes)": json.dumps(many),
        "2,100,000 inline vertices (max_inline_vertices)": json.dumps(vertices),
        "nested 1,000 deep (max_json_depth)": deep,
    }


def time_in_process(text: str, repeat: int) -> float:
    from service.scene import SceneError, validate_scene

    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            validate_scene(text)
        except SceneError:
            pass
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_http(text: str, repeat: int, url: str) -> float:
    import httpx

    token = os.environ.get("CLFARM_TOKEN")
    headers = {"content-type": "application/json", **({"authorization": f"Bearer {token}"} if token else {})}
    times = []
    with httpx.Client(base_url=url, timeout=600) as client:
        for _ in range(repeat):
            t0 = time.perf_counter()
            r = client.post("/v1/jobs", content=text.encode(), headers=headers)
            times.append(time.perf_counter() - t0)
            if r.status_code == 201:
                client.delete(f"/v1/jobs/{r.json()['id']}", headers=headers)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--url", default=None, help="a running API; default: in process")
    args = ap.parse_args(argv)
    where = f"POST {args.url}/v1/jobs" if args.url else "validate_scene, in process"
    print(f"refusal latency ({where}), median of {args.repeat}")
    base = None
    for name, text in scenes().items():
        seconds = time_http(text, args.repeat, args.url) if args.url else time_in_process(text, args.repeat)
        base = base or seconds
        print(f"  {name:<48} {len(text) / 1e6:7.2f} MB  {seconds * 1e3:9.2f} ms  {seconds / base:8.1f}x the small scene")


if __name__ == "__main__":
    main()
