"""Clock trouble: a worker and a CLI whose clocks are an hour off, and an odd ``TZ``. Leases, heartbeats and
a worker's age run on the Redis clock, so the skewed worker renders its tiles without a takeover; the CLI's
``workers`` table read a live worker as seen an hour ago (it took its own clock minus the Redis-clock
heartbeat) and now shows the farm's own age of it (``seen_ago``).

Real redis-server, uvicorn, a worker process and the ``clfarm`` CLI; the skew is a ``sitecustomize`` on the
processes' path that moves Python's wall clock (``time.time``, ``time.time_ns``) an hour ahead.
"""

from __future__ import annotations

import os
import subprocess
import sys

from farm_fixtures import REPO, farm_factory, tiny_scene  # noqa: F401

SKEW = """import time
_time, _time_ns = time.time, time.time_ns
time.time = lambda: _time() + 3600.0
time.time_ns = lambda: _time_ns() + 3600 * 10**9
"""


def test_a_worker_and_a_cli_an_hour_ahead_with_an_odd_tz(farm_factory, tmp_path):  # noqa: F811
    skewed = tmp_path / "skew"
    skewed.mkdir()
    (skewed / "sitecustomize.py").write_text(SKEW)
    env = {"PYTHONPATH": os.pathsep.join([str(skewed), str(REPO)]), "TZ": "XYZ-13:37"}
    farm = farm_factory(workers=0, lease=2.0)
    worker = farm.add_worker(**env)
    scene = tiny_scene(width=32, height=32, spp=8, seed=4)
    job = farm.wait_job(farm.client.submit(scene)["id"], timeout=60)
    assert job["state"] == "done", job
    assert all(t["attempts"] == 1 for t in job["tiles"]), job["tiles"]
    assert worker.poll() is None
    row = next(w for w in farm.client.workers() if w["alive"])
    assert 0 <= row["seen_ago"] < 60, row
    cli = subprocess.run(
        [sys.executable, "-m", "service.cli", "workers"],
        env={**os.environ, **env, "CLFARM_URL": farm.url, "COLUMNS": "200"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert cli.returncode == 0, cli.stderr
    line = next(ln for ln in cli.stdout.splitlines() if ln.startswith(row["id"][:10]))
    seen = line.split()[-1]
    assert seen.endswith("s") and int(seen[:-1]) < 60, line
