"""Range requests on a download, over real HTTP to a live API (no workers: an asset is the file):
valid byte ranges are 206 (or 416 when none starts inside the file), and a Range the server cannot
honour is ignored, the whole file answered 200 (RFC 9110 section 14.2), never a plain-text 400."""

from __future__ import annotations

import hashlib
import os

import httpx
import pytest
from farm_fixtures import api_farm  # noqa: F401

DATA = os.urandom(1000)


@pytest.fixture(scope="module")
def asset(api_farm) -> str:
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        assert c.post("/v1/assets", content=DATA).status_code in (200, 201)
    return f"{api_farm.url}/v1/assets/{hashlib.sha256(DATA).hexdigest()}"


RANGES = [("bytes=0-0", 0, 0), ("bytes=-10", 990, 999), ("bytes=990-", 990, 999), ("bytes=5-20000", 5, 999)]


@pytest.mark.parametrize("value, first, last", RANGES)
def test_a_valid_range_is_206_with_those_bytes(asset, value, first, last):
    r = httpx.get(asset, headers={"Range": value})
    assert r.status_code == 206, r.text
    assert r.headers["content-range"] == f"bytes {first}-{last}/1000"
    assert r.content == DATA[first : last + 1]


def test_a_range_past_the_end_is_416(asset):
    """Its body is the farm's problem details (it was an empty text/plain), for GET and HEAD alike."""
    r = httpx.get(asset, headers={"Range": "bytes=5000-"})
    assert r.status_code == 416 and r.headers["content-range"] == "bytes */1000"
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == 416 and body["title"] == "Range Not Satisfiable" and "1000 bytes" in body["detail"]
    assert body["instance"] == asset.removeprefix(asset.split("/v1/")[0]) and body["errors"][0].startswith("header.range: ")
    assert r.headers["content-length"] == str(len(r.content))
    h = httpx.head(asset, headers={"Range": "bytes=5000-"})
    assert h.status_code == 416 and h.headers["content-type"] == "application/problem+json" and h.content == b""


@pytest.mark.parametrize(
    "value",
    ["bytes=5-2", "bytes=abc", "items=0-1", "bytes=", "bytes=0-1,x", ",".join(["bytes=0-0"] + ["1-1"] * 100), "bytes=1-" + "9" * 5000],
)
def test_a_range_the_server_cannot_honour_is_ignored(asset, value):
    """These were 400 text/plain ('Range header: start must be less than end', 'Only support bytes range')."""
    for method in ("GET", "HEAD"):
        r = httpx.request(method, asset, headers={"Range": value})
        assert r.status_code == 200, (method, r.status_code, r.text)
        assert r.headers["content-length"] == "1000"
        assert method == "HEAD" or r.content == DATA
