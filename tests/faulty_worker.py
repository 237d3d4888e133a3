"""A real worker process whose renderer fails on purpose (tests only).

``python -m faulty_worker`` runs `worker.loop` unchanged, with
`SceneRenderer.render_tile` and `SceneRenderer.trace_photons` replaced by
ones that misbehave as the environment says:

* ``FAULTY_TILES``: tiles that raise (comma-separated indices, or ``all``; the default);
* ``FAULTY_HANG_TILES``: tiles whose render hangs, as a kernel that never returns
  (sleeps without looking at should_stop);
* ``FAULTY_BLOCK_TILES``: tiles whose render reports one sample pass done and then
  waits until it is told to stop (SIGTERM, cancel, a lost lease), as a render too
  long to finish before that would: it stops as a real one does at its next pass;
* ``FAULTY_TILE_SLEEP``: seconds every tile sleeps before its real render (a floor
  on how long a tile takes, whatever the machine's speed);
* ``FAULTY_TILE_GATE``: a path every tile waits for (until it exists, or the render is told to
  stop) before its real render: a test opens the gate once what it waits for has happened;
* ``FAULTY_UPLOAD_SLEEP``: seconds every tile upload (or batch of tiles) waits after the API answered,
  before the worker hears it (the window in which a renew meets a finished task);
* ``FAULTY_PHOTONS``: photon tasks (pass * photon_tasks + chunk: a still's numbers) that raise;
* ``FAULTY_PHOTON_SLEEP``: seconds every photon task sleeps before tracing.
"""

from __future__ import annotations

import logging
import os
import time

import worker.api_client as api_client
import worker.render as render

_real = render.SceneRenderer.render_tile
_real_trace = render.SceneRenderer.trace_photons
_which = os.environ.get("FAULTY_TILES", "all")
_hang = os.environ.get("FAULTY_HANG_TILES", "")
_photons = os.environ.get("FAULTY_PHOTONS", "")
_photon_sleep = float(os.environ.get("FAULTY_PHOTON_SLEEP", "0"))
_block = os.environ.get("FAULTY_BLOCK_TILES", "")
_tile_sleep = float(os.environ.get("FAULTY_TILE_SLEEP", "0"))
_gate = os.environ.get("FAULTY_TILE_GATE", "")
_upload_sleep = float(os.environ.get("FAULTY_UPLOAD_SLEEP", "0"))
_real_upload = api_client.ApiClient.upload_tile
_real_upload_batch = api_client.ApiClient.upload_tiles
log = logging.getLogger("clfarm.worker")


def _named(which: str, index: int) -> bool:
    return which == "all" or str(index) in which.split(",")


def _faulty(self, tile, should_stop=None, on_pass=None, samples=None):
    if _named(_hang, tile.index):
        log.warning("tile %d: hanging on purpose", tile.index)
        time.sleep(3600)
    if _named(_block, tile.index):
        log.warning("tile %d: one pass done, then waiting to be stopped, on purpose", tile.index)
        if on_pass is not None:
            on_pass(1, 2)
        while not (should_stop and should_stop()):
            time.sleep(0.01)
        raise render.RenderCancelled(f"tile {tile.index} stopped after 1 of 2 passes")
    if _named(_which, tile.index):
        log.warning("about to fail tile %d on purpose", tile.index)
        raise RuntimeError(f"injected fault in tile {tile.index}")
    if _tile_sleep:
        time.sleep(_tile_sleep)
    while _gate and not os.path.exists(_gate) and not (should_stop and should_stop()):
        time.sleep(0.01)
    return _real(self, tile, should_stop, on_pass, samples)


def _slow_upload(self, *args, **kwargs):
    outcome = _real_upload(self, *args, **kwargs)
    time.sleep(_upload_sleep)
    return outcome


def _slow_upload_batch(self, *args, **kwargs):
    outcome = _real_upload_batch(self, *args, **kwargs)
    time.sleep(_upload_sleep)
    return outcome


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
if _upload_sleep:
    api_client.ApiClient.upload_tile = _slow_upload
    api_client.ApiClient.upload_tiles = _slow_upload_batch

if __name__ == "__main__":
    from worker.loop import run

    run()
