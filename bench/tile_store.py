"""The API's store of a tile upload: `Storage.put_tile` (a first write creates the final name) against the
temporary file and rename it used before (`write_atomic`), interleaved, CPU seconds.

``python -m bench.tile_store [--tiles 768] [--bytes 61000] [--repeat 5] [--dir DIR]``: each repeat stores
``tiles`` fresh tiles of ``bytes`` (the 48-frame sequence's 768 tiles of 32 px are ~61 KB each) one way,
then the other, into new job folders under ``DIR`` (a temporary one on the disk of /tmp by default; use the
farm's storage disk for its figures), and prints the medians.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from service.atomicfile import write_atomic
from service.storage import Storage


def _rename_each(storage: Storage, job: str, tiles: int, data: bytes) -> None:
    for n in range(tiles):
        write_atomic(storage.tile_path(job, n), data, durable=False)


def _put_each(storage: Storage, job: str, tiles: int, data: bytes) -> None:
    for n in range(tiles):
        storage.put_tile(job, n, data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tiles", type=int, default=768)
    ap.add_argument("--bytes", type=int, default=61_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dir", type=Path, default=None)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="tile-store-", dir=args.dir))
    storage = Storage(root)
    data = os.urandom(args.bytes)
    ways = {"temporary file + rename": _rename_each, "Storage.put_tile (direct first write)": _put_each}
    seconds: dict[str, list[float]] = {name: [] for name in ways}
    try:
        for rep in range(args.repeat):
            for k, (name, store) in enumerate(ways.items()):
                job = f"bench{rep:03d}{k}"
                storage.make_job_dir(job)  # (a job's folder is made by its submit: no tile write makes it)
                start = time.process_time()
                store(storage, job, args.tiles, data)
                seconds[name].append(time.process_time() - start)
                shutil.rmtree(storage.job_dir(job))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    for name, runs in seconds.items():
        med = statistics.median(runs)
        each = " ".join(f"{r:.3f}" for r in runs)
        print(f"{name:40s} {med:.3f} CPU-s per {args.tiles} tiles ({1000 * med / args.tiles:.3f} ms a tile); runs {each}")


if __name__ == "__main__":
    main()
