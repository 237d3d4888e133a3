import time, pytest
from farm_fixtures import tiny_scene
from test_farm_faults_more import proxied, script_sha  # noqa

@pytest.mark.parametrize("name,after,times", [("enqueue", False, 3), ("enqueue", True, 1), ("enqueue", True, 3), ("cleanup", False, 3)])
def test_cut(proxied, name, after, times):
    farm, proxy = proxied
    scene = tiny_scene(width=256, height=128, tile=4, spp=1, seed=3)
    c0 = proxy.cuts
    proxy.cut(script_sha(name), times=times, after=after)
    jid = farm.client.submit(scene)["id"]
    if name == "cleanup":
        time.sleep(0.5); farm.client.cancel(jid)
    t0 = time.monotonic()
    job = farm.wait_job(jid, timeout=120)
    proxy.cut(b"", 0)
    print("R", name, after, times, "cuts", proxy.cuts - c0, job["state"], round(time.monotonic() - t0, 1), job["counts"])
    if name == "cleanup":
        time.sleep(2); print("R after", farm.client.job(jid, tiles=False)["counts"])
