"""`configure_logging`: the level and the JSON format every farm process uses (in this process, restored after)."""

from __future__ import annotations

import io
import json
import logging
import warnings

import pydantic
import pytest

from service.logging_setup import QUIET_LOGGERS, configure_logging
from service.settings import Settings


@pytest.fixture
def fresh_logging():
    """The root logger's handlers and the levels touched, put back after the test (pytest's capture lives there)."""
    root = logging.getLogger()
    names = ("clfarm", *QUIET_LOGGERS)
    saved = (list(root.handlers), root.level, {n: logging.getLogger(n).level for n in names})
    yield
    logging.captureWarnings(False)
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in saved[0]:
        root.addHandler(h)
    root.setLevel(saved[1])
    for n, level in saved[2].items():
        logging.getLogger(n).setLevel(level)


def lines(buf: io.StringIO) -> list[dict]:
    return [json.loads(line) for line in buf.getvalue().splitlines()]


def test_json_records_parse_and_carry_their_fields(fresh_logging):
    buf = io.StringIO()
    configure_logging(Settings(log_format="json", log_level="debug"), buf)
    logging.getLogger("clfarm.test").debug("tile %d done", 3, extra={"job": "ab12", "seconds": 0.5})
    try:
        raise ValueError("boom")
    except ValueError:
        logging.getLogger("clfarm.test").exception("it failed")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.warn("a library's warning", UserWarning, stacklevel=1)
    first, second, third = lines(buf)
    assert first["message"] == "tile 3 done" and first["level"] == "DEBUG" and first["logger"] == "clfarm.test"
    assert (first["job"], first["seconds"]) == ("ab12", 0.5) and first["ts"].endswith("Z")
    assert "ValueError: boom" in second["exc"]
    assert third["logger"] == "py.warnings" and "a library's warning" in third["message"]


def test_http_clients_stay_quiet_at_any_level_and_the_level_holds(fresh_logging):
    buf = io.StringIO()
    configure_logging(Settings(log_format="json", log_level="DEBUG"), buf)
    logging.getLogger("httpx").info("HTTP Request: PUT http://farm/v1/jobs/x/tiles/0.exr")
    logging.getLogger("urllib3.connectionpool").debug("Starting new HTTP connection")
    logging.getLogger("httpx").warning("a real problem")
    assert [r["message"] for r in lines(buf)] == ["a real problem"]
    buf = io.StringIO()
    configure_logging(Settings(log_level="WARNING"), buf)  # text, and once more: no doubled lines
    logging.getLogger("clfarm.worker").info("not shown")
    logging.getLogger("clfarm.worker").warning("shown")
    assert buf.getvalue().count("\n") == 1 and " WARNING clfarm.worker: shown" in buf.getvalue()


@pytest.mark.parametrize("field, value", [("log_level", "verbose"), ("log_format", "xml")])
def test_a_bad_log_setting_is_refused_naming_it(field, value):
    with pytest.raises(pydantic.ValidationError) as e:
        Settings(**{field: value})
    assert e.value.errors()[0]["loc"] == (field,)
