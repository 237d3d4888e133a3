"""How every farm process logs: one call, `configure_logging(settings)`, at its start.

The API (`clfarm serve`), the worker (`clfarm worker`) and the local farm's
launcher (`clfarm up`, `clfarm render` without a farm) all call it, so they
share two settings:

* ``CLFARM_LOG_LEVEL`` (``log_level``): DEBUG, INFO (default), WARNING, ERROR
  or CRITICAL, for the ``clfarm`` loggers and the root logger.
* ``CLFARM_LOG_FORMAT`` (``log_format``): ``text`` (default), one readable line
  per record, or ``json``, one JSON object per line with ``ts`` (ISO 8601,
  UTC), ``level``, ``logger``, ``message``, ``process`` and, where the record
  has them, ``exc`` (the traceback) and the structured fields of the API's
  access log (``method``, ``path``, ``route``, ``status``, ``duration_ms``,
  ``user``, ``client``; see `service.api.access_log`).

The HTTP client libraries (httpx, httpcore, urllib3) log at WARNING and up
only: a worker uploads a tile and renews its lease every second, and their
per-request INFO lines would bury the farm's own. uvicorn's own access log is
off (the API writes its own, with the user and the route; ``access_log``).
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime

TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

QUIET_LOGGERS = ("httpx", "httpcore", "urllib3", "uvicorn.access")
"""Loggers held at WARNING whatever the level: per-request noise of HTTP clients (and uvicorn's access log)."""

# Fields of a LogRecord that every record has: anything else was passed with ``extra=`` and is data.
_STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {"message", "asctime", "taskName"}


class JsonFormatter(logging.Formatter):
    """One JSON object per record: ts, level, logger, message, process, the ``extra`` fields, exc."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, object] = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
            "process": record.process,
        }
        for name, value in vars(record).items():
            if name not in _STANDARD and not name.startswith("_"):
                out[name] = value if isinstance(value, (str, int, float, bool, type(None))) else str(value)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        elif record.exc_text:
            out["exc"] = record.exc_text
        return json.dumps(out, ensure_ascii=False)


def formatter(log_format: str) -> logging.Formatter:
    """The formatter of ``log_format`` (``text`` or ``json``)."""
    return JsonFormatter() if log_format == "json" else logging.Formatter(TEXT_FORMAT)


def configure_logging(settings, stream=None) -> None:
    """Set up the root logger of this process from ``settings.log_level`` and ``settings.log_format``.

    Replaces whatever handlers the root logger had (a process configures its logs once,
    at start), so calling it twice does not print every line twice."""
    level = logging.getLevelNamesMapping()[settings.log_level.upper()]
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(formatter(settings.log_format))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level)
    logging.getLogger("clfarm").setLevel(level)
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(max(level, logging.WARNING))
    logging.captureWarnings(True)  # Python warnings (a library's deprecations) become records, in the same format
