"""The prepared-BVH store holds its cap (``prepared_cache_bytes``, service/prepared_store.py) with several processes
writing into one folder at once, and from an API's start when the cap was lowered since the last store."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from farm_fixtures import start_farm

from service.prepared_store import KEY, PreparedStore

ENTRY = 100_000

WRITER = """
import sys, time
from pathlib import Path
from service.prepared_store import PreparedStore
folder, go, cap, me = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
store = PreparedStore(folder, cap)
while not go.exists():
    time.sleep(0.001)
for i in range(25):
    store.put_bytes(f"{me:02x}{i:02x}".ljust(64, "0"), bytes(100_000))
"""


def entries(folder: Path) -> dict[str, int]:
    return {p.name: p.stat().st_size for p in folder.iterdir() if KEY.match(p.name)}


def test_processes_storing_at_once_leave_the_store_within_its_cap(tmp_path):
    folder, go = tmp_path / "prepared", tmp_path / "go"
    cap = 12 * ENTRY + ENTRY // 2
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(folder), str(go), str(cap), str(me)], env=env) for me in range(4)]
    time.sleep(1.0)  # (all four waiting for the file, however slow their imports)
    go.write_bytes(b"")
    assert [p.wait(timeout=120) for p in procs] == [0] * 4
    left = entries(folder)
    assert sum(left.values()) <= cap, f"{len(left)} entries of {ENTRY} bytes over the cap of {cap}"
    # (two evicting at once may each remove one: a few less than the cap holds, never more)
    assert len(left) >= 12 - 4, left
    assert not [p for p in folder.iterdir() if p.name.startswith(".upload")], "no temporary file is left"


def test_an_api_start_fits_the_store_to_a_lowered_cap_keeping_the_most_recently_used(tmp_path):
    data = tmp_path / "data"
    store = PreparedStore(data / "prepared", 10 * ENTRY)
    now = time.time()
    for i in range(10):
        key = f"{i:02x}".ljust(64, "a")
        store.put_bytes(key, bytes(ENTRY))
        os.utime(store.path(key), (now - 1000 + i, now - 1000 + i))  # entry 9 used last
    store.get("03".ljust(64, "a"))  # used now: the most recent of all
    with start_farm(data, workers=0, prepared_cache_bytes=4 * ENTRY) as farm:
        assert sorted(entries(data / "prepared")) == sorted(f"{i:02x}".ljust(64, "a") for i in (3, 7, 8, 9))
        assert "removed 6 least recently used prepared BVHs to fit prepared_cache_bytes=400000" in farm.log_tail("api", 100)
