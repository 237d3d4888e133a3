"""The local farm's log files stay within ``log_file_bytes`` (service/localfarm.py, `rotate_logs`): past it a file
is copied to ``NAME.log.1`` and emptied, while its process goes on writing to it.

A real farm (API, Redis, a worker) with its supervisor on and a small cap: an API whose access log passes the cap
many times over keeps at most about twice the cap, the newest lines in NAME.log, the ones before in NAME.log.1;
the farm renders right afterwards.
"""

from __future__ import annotations

import time

import pytest
from farm_fixtures import assert_same_image, farm_factory, render_in_process, tiny_scene  # noqa: F401

from service.client import FarmError

CAP = 16 * 1024


def test_the_farm_logs_are_rotated_past_their_cap_and_the_newest_lines_kept(farm_factory, tmp_path):
    farm = farm_factory(workers=1, log_file_bytes=CAP)
    farm.start_supervisor(interval=0.1)
    api_log, old_log = farm.logs / "api.log", farm.logs / "api.log.1"
    first = api_log.read_text().splitlines()[0]  # (the API's first line, from its start)
    for _ in range(1500):  # ~90 bytes of access log each: ~8 times the cap
        farm.client.jobs(limit=1)
    deadline = time.monotonic() + 60
    # the newest line (a 404 naming this path) is in one of the two files: the log's end, or the copy if a rotation
    # came right after it; asked again until it is seen (a line written between the copy and the truncation is lost)
    while True:
        with pytest.raises(FarmError):
            farm.client.job("newest0line", tiles=False)
        time.sleep(0.3)  # (three supervisor periods: the line flushed, a rotation it triggers done)
        both = api_log.read_text() + (old_log.read_text() if old_log.is_file() else "")
        if "newest0line" in both and api_log.stat().st_size <= CAP and old_log.is_file():
            break
        assert time.monotonic() < deadline, f"api.log {api_log.stat().st_size} bytes, api.log.1 {old_log.is_file()}"
    assert first not in both, "the oldest lines went"
    assert CAP // 2 < old_log.stat().st_size <= 4 * CAP, "NAME.log.1: one rotation's worth (a supervisor's period past the cap)"
    assert both.count("GET /v1/jobs 200") < 1500 // 2

    scene = tiny_scene(width=32, height=16, spp=4)
    job = farm.client.submit(scene)
    assert farm.wait_job(job["id"])["state"] == "done"
    farm.client.fetch_image(job["id"], tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))
    assert "POST /v1/jobs 201" in api_log.read_text(), "the API goes on writing to its log after the rotation"
