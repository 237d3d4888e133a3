"""A real worker process whose renderer fails on purpose (tests only).

``python -m faulty_worker`` runs `worker.loop` unchanged, with
`SceneRenderer.render_tile` and `SceneRenderer.trace_photons` replaced by
ones that misbehave as the environment says:

* ``FAULTY_TILES``: tiles that raise (comma-separated indices, or ``all``; the default);
* ``FAULTY_HANG_TILES``: tiles whose render hangs, as a kernel that never returns
  (sleeps without looking at should_stop);
* ``FAULTY_PHOTONS``: photon tasks (pass * photon_tasks + chunk) that raise;
* ``FAULTY_PHOTON_SLEEP``: seconds every photon task sleeps before tracing.
"""

from __future__ import annotations

import logging
import os
import time

import worker.render as render

_real = render.SceneRenderer.render_tile
_real_trace = render.SceneRenderer.trace_photons
_which = os.environ.get("FAULTY_TILES", "all")
_hang = os.environ.get("FAULTY_HANG_TILES", "")
_photons = os.environ.get("FAULTY_PHOTONS", "")
_photon_sleep = float(os.environ.get("FAULTY_PHOTON_SLEEP", "0"))
log = logging.getLogger("clfarm.worker")


def _named(which: str, index: int) -> bool:
    return which == "all" or str(index) in which.split(",")


def _faulty(self, tile, should_stop=None, on_pass=None):
    if _named(_hang, tile.index):
        log.warning("tile %d: hanging on purpose", tile.index)
        time.sleep(3600)
    if _named(_which, tile.index):
        log.warning("about to fail tile %d on purpose", tile.index)
        raise RuntimeError(f"injected fault in tile {tile.index}")
    return _real(self, tile, should_stop, on_pass)


def _faulty_trace(self, pass_index, chunk):
    task = pass_index * self.scene.integrator.photon_tasks + chunk
    if _photon_sleep:
        log.warning("photon task %d: sleeping %.1f s on purpose", task, _photon_sleep)
        time.sleep(_photon_sleep)
    if _named(_photons, task):
        log.warning("about to fail photon task %d on purpose", task)
        raise RuntimeError(f"injected fault in photon task {task}")
    return _real_trace(self, pass_index, chunk)


render.SceneRenderer.render_tile = _faulty
render.SceneRenderer.trace_photons = _faulty_trace

if __name__ == "__main__":
    from worker.loop import run

    run()
