"""The web dashboard in a real browser: Debian's chromium, headless, driven by Playwright,
against a live farm with tokens (real redis-server, uvicorn, a worker, kernels).

A job submitted over REST fills in on its page (tiles turn done, the preview changes)
through the event stream; a second job is cancelled from the jobs table; the workers
table shows the worker; the page fits a phone. Set CLFARM_SCREENSHOTS=/some/dir to keep
screenshots.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import shutil
import time
from pathlib import Path

import httpx
import pytest
from farm_fixtures import start_farm, tiny_scene

from service.jobs import FrameState

CHROMIUM = "/usr/bin/chromium"
CLIENT, WORKER = "dash-client-token", "dash-worker-token"

if not os.path.exists(CHROMIUM):
    if shutil.which("apt-get") is None:
        pytest.skip(
            f"dashboard tests need Debian's chromium at {CHROMIUM}; this system has no apt-get to install it", allow_module_level=True
        )
    pytest.fail(f"dashboard tests need chromium: apt-get install -y chromium (no {CHROMIUM})", pytrace=False)

playwright_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright (the test extra)")


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    """No worker at first: a job's page is open before anything renders (see ensure_worker)."""
    with start_farm(tmp_path_factory.mktemp("dash"), workers=0, lease=2.0, token=CLIENT, worker_token=WORKER) as f:
        yield f


def ensure_worker(farm) -> str:
    if not farm.workers:
        farm.add_worker()
    return farm.wait_workers(1)[0]["id"]


@pytest.fixture(scope="module")
def rest(farm):
    with httpx.Client(base_url=farm.url, headers={"Authorization": f"Bearer {CLIENT}"}, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-dev-shm-usage"],
        )
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    out = os.environ.get("CLFARM_SCREENSHOTS")
    path = Path(out) if out else tmp_path_factory.mktemp("screens")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def page(browser, farm):
    """One signed-in tab for the module (the token is asked for once per session)."""
    context = browser.new_context(viewport={"width": 1366, "height": 860}, device_scale_factor=1)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(farm.url + "/")
    dialog = pg.locator("#login")
    dialog.wait_for(state="visible", timeout=10_000)
    pg.fill("#login-token", WORKER)  # the worker token is not a client token
    pg.click("#login-submit")
    pg.locator("#login-error").wait_for(state="visible")
    assert "client token" in pg.inner_text("#login-error")
    pg.fill("#login-token", CLIENT)
    pg.click("#login-submit")
    dialog.wait_for(state="hidden")
    cookie = [c for c in context.cookies() if c["name"] == "clfarm_session"]
    assert cookie and cookie[0]["httpOnly"] and cookie[0]["sameSite"] == "Strict"
    assert CLIENT not in cookie[0]["value"], "the cookie must not carry the token"
    yield pg
    assert not errors, f"JavaScript errors on the page: {errors}"
    context.close()


def wait_js(page, expr: str, timeout: float = 10.0):
    """Poll a JS expression until it is truthy (page.wait_for_function evals strings, which the page's CSP forbids)."""
    deadline = time.monotonic() + timeout
    while True:
        value = page.evaluate(f"() => ({expr})")
        if value:
            return value
        assert time.monotonic() < deadline, f"still false after {timeout} s: {expr}"
        time.sleep(0.05)


def submit(rest, scene, **params) -> str:
    r = rest.post("/v1/jobs", json=scene, params=params)
    assert r.status_code == 201, r.text
    return r.json()["id"]


RGB_SUM = """() => {
  const img = document.querySelector('#preview');
  if (!img || !img.complete || !img.naturalWidth) return null;
  const c = document.createElement('canvas');
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d');
  g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let s = 0;
  for (let i = 0; i < d.length; i += 4) s += d[i] + d[i + 1] + d[i + 2];
  return s;
}"""


def test_a_job_fills_in_live_on_its_page(page, farm, rest, shots):
    # The page is open, and shows the job all queued, before a worker exists to render it.
    live = tiny_scene(width=48, height=48, tile=16, spp=4096, seed=3, name="live sphere")
    live["shapes"][1]["material"] = {"type": "diffuse", "reflectance": {"type": "checkerboard"}}
    jid = submit(rest, live)
    page.goto(f"{farm.url}/#/jobs/{jid}")
    page.wait_for_selector("#tilemap .tile", timeout=10_000)
    assert page.locator("#tilemap .tile").count() == 9
    wait_js(page, "Number(document.querySelector('#preview').dataset.version || 0) >= 1")
    first_sum = page.evaluate(RGB_SUM)
    assert page.locator("#tilemap .tile.queued").count() == 9
    assert page.inner_text("[data-stat='done'] .v") == "0 / 9"
    worker_id = ensure_worker(farm)

    # A tile being rendered shows its worker's name.
    rendering = page.locator("#tilemap .tile.rendering").first
    rendering.wait_for(timeout=60_000)
    assert rendering.inner_text().strip() == worker_id
    page.screenshot(path=str(shots / "job-rendering.png"), full_page=True)

    # Every tile turns done from the event stream (nothing reloads the page) ...
    marker = page.evaluate("window.__marker = Math.random()")
    wait_js(page, "document.querySelectorAll('#tilemap .tile.done').length === 9", timeout=60)
    page.wait_for_selector(".page-head .badge[data-state='done']", timeout=30_000)
    assert page.evaluate("window.__marker") == marker, "the page reloaded"
    # ... and the preview changed as they did.
    wait_js(page, f"({RGB_SUM})() !== {first_sum if first_sum is not None else 'null'}")
    final_sum = page.evaluate(RGB_SUM)
    assert final_sum > (first_sum or 0), (first_sum, final_sum)
    assert int(page.evaluate("document.querySelector('#preview').dataset.version")) >= 2
    assert page.inner_text("[data-stat='done'] .v") == "9 / 9"
    assert page.locator("#tiles-table tbody tr[data-state='done']").count() == 9
    assert "48 × 48" in page.inner_text(".kv") and "1 (1 checkerboard)" in page.inner_text(".kv")

    # The EXR link works with the session cookie alone (no header: a plain GET).
    href = page.get_attribute("#exr-link", "href")
    assert "token" not in href.lower()
    assert "disabled" not in (page.get_attribute("#exr-link", "class") or "")
    exr = page.context.request.get(farm.url + href)
    assert exr.status == 200 and exr.body()[:4] == b"\x76\x2f\x31\x01", "not an OpenEXR file"
    page.locator("#tilemap .tile").nth(4).click()
    assert "Tile 4" in page.inner_text(".tile-detail")
    page.screenshot(path=str(shots / "job-done.png"), full_page=True)


def test_cancel_a_job_from_the_jobs_table(page, farm, rest, shots):
    ensure_worker(farm)
    jid = submit(rest, tiny_scene(width=64, height=64, spp=65536, name="long render"))  # far more work than the test takes
    page.goto(f"{farm.url}/#/")
    row = page.locator(f"#jobs-table tr[data-job='{jid}']")
    row.wait_for(timeout=10_000)
    assert row.locator(".badge").get_attribute("data-state") in ("queued", "running")
    page.screenshot(path=str(shots / "jobs.png"), full_page=True)
    row.locator("button[data-action='cancel']").click()
    page.wait_for_selector(f"#jobs-table tr[data-job='{jid}'] .badge[data-state='cancelled']", timeout=10_000)
    assert rest.get(f"/v1/jobs/{jid}").json()["state"] == "cancelled"
    assert row.locator("button[data-action='retry']").is_visible()
    assert not row.locator("button[data-action='cancel']").is_visible()
    # The state filter shows only cancelled jobs.
    page.click(".chip[data-filter='cancelled']")
    wait_js(page, "location.hash === '#/?state=cancelled'")
    wait_js(
        page,
        f"document.querySelector(\"#jobs-table tr[data-job='{jid}']\") && "
        "[...document.querySelectorAll('#jobs-table tbody tr')].every(r => r.dataset.state === 'cancelled')",
    )


def test_delete_a_job_from_its_page_after_a_confirm(page, farm, rest, shots):
    jid = submit(rest, tiny_scene(name="to delete"))
    assert rest.post(f"/v1/jobs/{jid}/cancel").status_code == 200
    page.goto(f"{farm.url}/#/jobs/{jid}")
    button = page.locator("button[data-action='delete']")
    button.wait_for(state="visible", timeout=10_000)
    asked: list[str] = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    button.click()
    wait_js(page, "true")
    assert asked and "Delete job to delete (cancelled)?" in asked[0]
    assert rest.get(f"/v1/jobs/{jid}").status_code == 200, "dismissed: nothing is deleted"
    page.once("dialog", lambda d: d.accept())
    button.click()
    wait_js(page, "location.hash === '#/'")
    assert rest.get(f"/v1/jobs/{jid}").status_code == 404


def test_workers_table(page, farm, shots):
    ensure_worker(farm)
    page.goto(f"{farm.url}/#/workers")
    row = page.locator("#workers-table tbody tr").first
    row.wait_for(timeout=10_000)
    w = farm.client.workers()[0]
    assert row.get_attribute("data-worker") == w["id"]
    text = " ".join(row.inner_text().split())
    assert w["host"] in text and " ".join(w["device"].split(" on ")[0].split()) in text, text
    # The row shows the worker's own count of rendered tiles (the 9 of the first test when the module runs in
    # order; whatever the API says when this test runs alone), refreshed as the page polls.
    deadline = time.monotonic() + 10
    while int(row.locator("td[data-label='Tiles rendered']").inner_text()) != farm.client.workers()[0]["tiles_done"]:
        assert time.monotonic() < deadline, row.inner_text()
        time.sleep(0.2)
    assert row.get_attribute("data-state") in ("idle", "rendering")
    assert "ago" in row.locator("td[data-label='Last heartbeat']").inner_text()
    page.screenshot(path=str(shots / "workers.png"), full_page=True)


def test_the_dashboard_fits_a_phone(browser, farm, rest, shots):
    context = browser.new_context(viewport={"width": 390, "height": 844}, device_scale_factor=2, is_mobile=True, has_touch=True)
    try:
        pg = context.new_page()
        pg.goto(farm.url + "/")
        pg.fill("#login-token", CLIENT)
        pg.click("#login-submit")
        pg.wait_for_selector("#jobs-table tbody tr", timeout=10_000)
        overflow = "document.scrollingElement.scrollWidth - window.innerWidth"
        assert pg.evaluate(overflow) <= 0, "the jobs page scrolls sideways on a phone"
        pg.screenshot(path=str(shots / "phone-jobs.png"), full_page=True)
        jid = rest.get("/v1/jobs", params={"status": "done", "limit": 1}).json()["jobs"][0]["id"]
        pg.goto(f"{farm.url}/#/jobs/{jid}")
        pg.wait_for_selector("#tilemap .tile.done", timeout=10_000)
        assert pg.evaluate(overflow) <= 0, "the job page scrolls sideways on a phone"
        pg.screenshot(path=str(shots / "phone-job.png"), full_page=True)
    finally:
        context.close()


def test_tile_states_have_distinct_colours_and_each_its_own_rule():
    # Queued and cancelled were two near-identical greys (#64748b, #6b7280); failed, cancelled
    # and queued must never look alike, in the tile map, its legend (which uses these
    # colours) and the state badges.
    static = Path(__file__).resolve().parent.parent / "service" / "api" / "static"
    css = (static / "app.css").read_text()
    hexes = {m[1]: m[2] for m in re.finditer(r"--s-([a-z]+):\s*#([0-9a-fA-F]{6})\b", css)}
    rgb = {k: tuple(int(v[i : i + 2], 16) for i in (0, 2, 4)) for k, v in hexes.items()}
    tile_states = ["waiting", "queued", "rendering", "done", "failed", "cancelled"]
    for a, b in itertools.combinations(tile_states, 2):
        assert math.dist(rgb[a], rgb[b]) >= 60, f"tile states {a} and {b} look alike: #{hexes[a]} vs #{hexes[b]}"
        assert hexes[a].lower() != hexes[b].lower()
    for s in tile_states:
        assert re.search(rf"\.tile\.{s}\s*\{{[^}}]*var\(--s-{s}\)", css), f"no .tile.{s} rule in its own colour"
        assert re.search(rf"\.badge\.s-{s}|\.tile\.{s}", css)
    js = (static / "app.js").read_text()
    listed = re.search(r"const TILE_STATES = \[([^\]]*)\]", js)[1]
    assert all(f"'{s}'" in listed for s in tile_states), "the legend lists every tile state"
    # the frame strip's badges: every frame state its own colour (a photon sequence's `photons` had none)
    for s in (f.value for f in FrameState):
        assert re.search(rf"\.badge\.s-{s}\s*\{{[^}}]*var\(--s-{s}\)", css), f"no .badge.s-{s} rule in its own colour"
    frame_colours = [rgb[f.value] for f in FrameState]
    assert all(math.dist(a, b) >= 40 for a, b in itertools.combinations(frame_colours, 2)), "two frame states look alike"


def test_a_sequences_frame_strip_opens_a_frames_tile_map_and_plays(page, farm, rest, shots):
    scene = tiny_scene(width=16, height=16, tile=8, spp=2, seed=9, name="strip")
    scene["animation"] = {
        "start": 1,
        "end": 3,
        "tracks": [{"target": "camera.eye", "keys": [{"frame": 1, "value": [0, 1, 4]}, {"frame": 3, "value": [1.5, 1.2, 3.5]}]}],
    }
    ensure_worker(farm)
    jid = submit(rest, scene)
    page.goto(f"{farm.url}/#/jobs/{jid}")
    page.wait_for_selector("#frame-strip .frame-thumb", timeout=20_000)
    # Every frame gets its thumbnail once it is done; the tile map is one frame's 4 tiles.
    wait_js(page, "document.querySelectorAll('#frame-strip .frame-thumb[data-thumb]').length === 3", timeout=60)
    assert page.locator("#frame-strip .frame-thumb[data-state='done']").count() == 3
    assert page.locator("#tilemap .tile").count() == 4
    assert page.inner_text("[data-stat='frames'] .v") == "3 / 3"
    assert "4 of 8 px per frame" in page.inner_text(".kv") and "3: 1–3" in page.inner_text(".kv")
    page.locator("#frame-strip .frame-thumb[data-frame='2']").click()
    wait_js(page, "document.querySelector(\"#frame-strip .frame-thumb[data-frame='2']\").classList.contains('sel')")
    wait_js(page, "document.querySelectorAll('#tilemap .tile.done').length === 4")
    assert page.get_attribute("#exr-link", "href") == f"/v1/jobs/{jid}/frames/2/image.exr"
    exr = page.context.request.get(farm.url + f"/v1/jobs/{jid}/frames/2/image.exr")
    assert exr.status == 200 and exr.body()[:4] == b"\x76\x2f\x31\x01"
    page.locator("#tilemap .tile").nth(3).click()
    assert "Frame 2 · tile 3" in page.inner_text(".tile-detail")
    # Play steps the preview through the finished frames.
    page.click("#frame-play")
    seen = set()
    deadline = time.monotonic() + 10
    while len(seen) < 3 and time.monotonic() < deadline:
        sel = page.evaluate("document.querySelector('#frame-strip .frame-thumb.sel')?.dataset.frame")
        seen.add(sel)
        time.sleep(0.01)
    assert seen >= {"1", "2", "3"}, seen
    page.click("#frame-play")
    assert page.get_attribute("#frame-play", "data-playing") is None
    page.screenshot(path=str(shots / "job-frames.png"), full_page=True)
