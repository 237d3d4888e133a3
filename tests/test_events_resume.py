"""Resuming a job's event stream with Last-Event-ID, over real HTTP (no workers).

An id Redis cannot read (a part past 2^64 - 1) is a 422 naming the header,
answered before the stream starts: it used to be a 200 whose stream was cut
by Redis's "Invalid stream ID". A well-formed id past the job's last event
starts the stream afresh with a snapshot; an id inside the stream resumes
right after it.
"""

from __future__ import annotations

import httpx
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401
from httpx_sse import connect_sse


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=30) as c:
        yield c


@pytest.fixture
def job_id(http):
    r = http.post("/v1/jobs", json=tiny_scene())
    assert r.status_code == 201, r.text
    return r.json()["id"]


def first_events(http, job_id: str, last_event_id: str | None, n: int):
    """The first n events (type, data, id) of the stream, then hang up."""
    headers = {"Last-Event-ID": last_event_id} if last_event_id is not None else {}
    out = []
    with connect_sse(http, "GET", f"/v1/jobs/{job_id}/events", headers=headers) as source:
        assert source.response.status_code == 200
        for message in source.iter_sse():
            out.append((message.event, message.json(), message.id))
            if len(out) == n:
                break
    return out


@pytest.mark.parametrize(
    "bad",
    ["99999999999999999999-0", "1-18446744073709551616", "18446744073709551616-18446744073709551616", "1-2-3", "abc", "-1-0", "1"],
)
def test_an_id_that_is_not_a_stream_id_is_422_naming_the_header(http, job_id, bad):
    r = http.get(f"/v1/jobs/{job_id}/events", headers={"Last-Event-ID": bad})
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert all(e.startswith("header.last-event-id: ") for e in r.json()["errors"]), r.json()


@pytest.mark.parametrize("past", ["9999999999999-0", "18446744073709551615-18446744073709551615"])
def test_an_id_past_the_last_event_starts_afresh_with_a_snapshot(http, job_id, past):
    http.post(f"/v1/jobs/{job_id}/cancel")  # an ended job: its stream ends too, whatever it sends first
    ((kind, data, eid),) = first_events(http, job_id, past, 1)
    assert kind == "snapshot" and data["id"] == job_id and data["state"] == "cancelled"
    assert eid and eid != past


def test_an_id_inside_the_stream_resumes_right_after_it(http, job_id):
    history = first_events(http, job_id, "0-0", 1)  # the whole history from its start
    assert history[0][0] != "snapshot" and history[0][2]
    http.post(f"/v1/jobs/{job_id}/cancel")
    ((kind, data, _),) = first_events(http, job_id, history[0][2], 1)
    assert (kind, data["state"]) == ("state", "cancelled")


def test_the_client_resumes_past_the_end_with_a_snapshot(api_farm, job_id):
    api_farm.client.cancel(job_id)
    events = list(api_farm.client.events(job_id, after="9999999999999-0"))
    assert [k for k, _ in events] == ["snapshot"] and events[0][1]["state"] == "cancelled"
