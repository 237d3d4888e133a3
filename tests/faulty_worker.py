"""A real worker process whose renderer fails on purpose (tests only).

``python -m faulty_worker`` runs `worker.loop` unchanged, with
`SceneRenderer.render_tile` replaced by one that raises for the tiles named
in ``FAULTY_TILES`` (comma-separated indices, or ``all``).
"""

from __future__ import annotations

import logging
import os

import worker.render as render

_real = render.SceneRenderer.render_tile
_which = os.environ.get("FAULTY_TILES", "all")


def _faulty(self, tile, should_stop=None, on_pass=None):
    if _which == "all" or str(tile.index) in _which.split(","):
        logging.getLogger("clfarm.worker").warning("about to fail tile %d on purpose", tile.index)
        raise RuntimeError(f"injected fault in tile {tile.index}")
    return _real(self, tile, should_stop, on_pass)


render.SceneRenderer.render_tile = _faulty

if __name__ == "__main__":
    from worker.loop import run

    run()
