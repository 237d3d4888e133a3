"""SIGHUP to a worker (its terminal closed, a `kill -HUP` meant as a reload): it died of the signal at once, the tile
in hand stayed its until the lease lapsed and the takeover was charged as an attempt (a few hangups failed a tile).
Now a SIGHUP is a stop as SIGTERM is (the tile goes back, not charged), and the worker exits with 129 (128 + SIGHUP):
not asked to stop by its operator, so a supervisor (`clfarm up`, systemd's Restart=on-failure) starts it again.
Real redis-server, API and worker processes; `clfarm up`'s own supervisor."""

from __future__ import annotations

import signal

from farm_fixtures import assert_same_image, farm_factory, render_in_process, slow_spp, tiny_scene  # noqa: F401


def test_a_worker_hung_up_gives_its_tile_back_exits_129_and_is_started_again(farm_factory, tmp_path):
    farm = farm_factory(workers=1, lease=2.0)
    farm.wait_workers(1)
    restarts: list[tuple[int, int]] = []
    farm.start_supervisor(on_restart=lambda i, code: restarts.append((i, code)))
    scene = tiny_scene(width=32, height=32, spp=slow_spp(2.0), seed=6)
    jid = farm.client.submit(scene)["id"]
    farm.wait_rendering(jid)
    first = farm.workers[0]
    first.send_signal(signal.SIGHUP)
    assert first.wait(timeout=60) == 129, farm.log_tail("worker0")
    job = farm.wait_job(jid, timeout=120)
    assert job["state"] == "done", (job, farm.log_tail("worker0"))
    assert restarts and restarts[0] == (0, 129), restarts
    tiles = farm.client.job(jid, tiles=True)["tiles"]
    assert len(tiles) == 4 and all(t["attempts"] == 1 for t in tiles), (tiles, farm.client.job(jid)["log"])
    assert "released" in (farm.logs / "worker0.log").read_text()
    out = tmp_path / "hup.exr"
    farm.client.fetch_image(jid, out)
    assert_same_image(out, render_in_process(scene))
