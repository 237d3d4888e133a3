"""What one read of a big job costs through the real API: ``python -m bench.job_reads [TILES]``.

A farm without workers (tests/farm_fixtures.py: real redis-server, uvicorn) gets a sequence of
TILES tasks (default ~100k: 25 frames of 4096 tiles of 8 px), enqueued to the end; then each read is
timed, median of 5, with its reply size: the job without tiles, the default tile page, one frame, the
frames listing, and every tile by pages (what one GET returned before pages).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from farm_fixtures import start_farm, tiny_scene  # noqa: E402

from service.protocol.queue import connect  # noqa: E402


def _timed(get, reps: int = 5) -> tuple[float, int]:
    times, size = [], 0
    for _ in range(reps):
        t = time.perf_counter()
        size = get()
        times.append(time.perf_counter() - t)
    return statistics.median(times), size


def main(tiles: int) -> None:
    frames = max(1, tiles // 4096)
    with tempfile.TemporaryDirectory() as d, start_farm(Path(d), workers=0) as farm:
        scene = tiny_scene(512, 512, tile=8, spp=1)
        scene["animation"] = {"start": 1, "end": frames}
        jid = farm.client.submit(scene, require_tags="no-such-worker")["id"]
        r = connect(farm.redis_url)
        while r.hexists(f"clfarm:job:{jid}", "enqueued"):
            time.sleep(0.2)
        http = farm.client.http

        def size(path: str, **params) -> int:
            resp = http.get(path, params=params)
            resp.raise_for_status()
            return len(resp.content)

        def every_tile() -> int:
            total, start = 0, 0
            while start is not None:
                resp = http.get(f"/v1/jobs/{jid}", params={"tiles_from": start})
                total += len(resp.content)
                start = resp.json()["tiles_next"]
            return total

        print(f"job of {frames} frames x 4096 tiles = {frames * 4096} tasks")
        for name, get in [
            ("GET job ?tiles=false", lambda: size(f"/v1/jobs/{jid}", tiles="false")),
            ("GET job (default page, 10000 tiles)", lambda: size(f"/v1/jobs/{jid}")),
            ("GET frames/{n} (one frame's 4096 tiles)", lambda: size(f"/v1/jobs/{jid}/frames/{frames // 2}")),
            ("GET frames (first page)", lambda: size(f"/v1/jobs/{jid}/frames")),
            ("every tile, by pages", every_tile),
        ]:
            sec, n = _timed(get, 3 if name.startswith("every") else 5)
            print(f"{name:45s} {sec * 1000:9.1f} ms {n / 1024:10.1f} KiB")
        r.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
