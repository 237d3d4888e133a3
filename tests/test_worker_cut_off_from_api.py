"""A worker cut off from the API while Redis answers (a partition, a wrong route): its rendered tiles went
nowhere (or it never got their scene), and it kept renewing their leases for ever, so the job never finished. Now
an API call of a task it holds retries for ``api_patience_seconds``, then the tiles go back to the queue for a
worker that reaches the API, and the cut-off worker claims nothing more until the API answers again.

The cut is a small TCP forwarder in front of the API that the test closes: the worker's connections are
dropped and new ones are closed on accept (what a worker sees of an API it cannot reach)."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from urllib.parse import urlsplit

from farm_fixtures import assert_same_image, farm_factory, render_in_process, slow_spp, tiny_scene  # noqa: F401


class Forwarder:
    """127.0.0.1:<port> forwarded to ``upstream`` (host, port) until `cut`."""

    def __init__(self, upstream: tuple[str, int]):
        self.upstream, self.is_cut, self.conns = upstream, threading.Event(), []
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            if self.is_cut.is_set():
                client.close()
                continue
            try:
                up = socket.create_connection(self.upstream)
            except OSError:
                client.close()
                continue
            self.conns += [client, up]
            for a, b in ((client, up), (up, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(a: socket.socket, b: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := a.recv(65536):
                b.sendall(data)
        for s in (a, b):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        self.is_cut.set()
        for s in self.conns:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self.cut()
        self.server.close()


def test_a_worker_cut_off_from_the_api_gives_its_tiles_back_and_the_job_finishes(farm_factory, tmp_path):  # noqa: F811
    farm = farm_factory(workers=0, lease=1.0, api_patience_seconds=3.0)
    url = urlsplit(farm.url)
    forwarder = Forwarder((url.hostname, url.port))
    try:
        cut_off = farm.add_worker(CLFARM_URL=f"http://127.0.0.1:{forwarder.port}", CLFARM_WORKER_ID="cut-off")
        farm.wait_workers(1)
        scene = tiny_scene(width=32, height=32, tile=16, spp=slow_spp(1.0), seed=17)
        jid = farm.client.submit(scene)["id"]
        deadline = time.monotonic() + 90
        while not any(t["state"] == "rendering" and t["worker"] == "cut-off" for t in farm.client.job(jid)["tiles"]):
            assert time.monotonic() < deadline, farm.log_tail("worker0")
            time.sleep(0.05)
        forwarder.cut()  # mid-render: the result it is making cannot be handed in
        held = {t["index"] for t in farm.client.job(jid)["tiles"] if t["state"] == "rendering" and t["worker"] == "cut-off"}
        log = farm.logs / "worker0.log"
        deadline = time.monotonic() + 90
        while "given back for another worker" not in log.read_text():
            assert time.monotonic() < deadline, farm.log_tail("worker0")
            time.sleep(0.1)
        farm.add_worker(CLFARM_WORKER_ID="reaches-the-api")
        job = farm.wait_job(jid, timeout=120)
        assert job["state"] == "done", job
        tiles = farm.client.job(jid)["tiles"]
        # the tile in the cut-off worker's hands at the cut went back (a tile it handed in before the cut, on a
        # slow machine, stays its own)
        assert [t for t in tiles if t["index"] in held and t["worker"] != "reaches-the-api"] == [], (held, tiles)
        assert cut_off.poll() is None, farm.log_tail("worker0")  # still alive, waiting for the API
        out = tmp_path / "out.exr"
        farm.client.fetch_image(jid, out)
        assert_same_image(out, render_in_process(scene))
    finally:
        forwarder.close()
