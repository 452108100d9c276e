"""Logging of the service: plain text lines or one JSON object per line.

``framegraph serve --log-level LEVEL --log-format text|json`` (or ``FRAMEGRAPH_LOG_LEVEL``,
``FRAMEGRAPH_LOG_FORMAT``) calls :func:`configure_logging` before the server starts; the
service's loggers (``framegraph.*``) and uvicorn's go to standard error in that format.
"""

from __future__ import annotations

import json
import logging
import sys
from typing import Literal

__all__ = ["configure_logging", "JsonFormatter", "LOG_FORMATS", "LOG_LEVELS"]

LOG_FORMATS = ("text", "json")
LOG_LEVELS = ("critical", "error", "warning", "info", "debug")

# the fields ObserveMiddleware passes with ``extra=``; anything else of a record stays out
_EXTRA = ("method", "path", "route", "status", "duration_ms", "request_id", "frames")


class JsonFormatter(logging.Formatter):
    """One JSON object per record: time, level, logger, message and the request fields.

    Examples
    --------
    >>> rec = logging.LogRecord("framegraph.access", logging.INFO, __file__, 1, "GET %s",
    ...                         ("/health",), None)
    >>> json.loads(JsonFormatter().format(rec))["message"]
    'GET /health'
    """

    def format(self, record: logging.LogRecord) -> str:
        out = {"time": self.formatTime(record, "%Y-%m-%dT%H:%M:%S") + f".{int(record.msecs):03d}",
               "level": record.levelname.lower(), "logger": record.name,
               "message": record.getMessage()}
        for key in _EXTRA:
            value = record.__dict__.get(key)
            if value is not None:
                out[key] = value
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def configure_logging(level: str = "info", fmt: Literal["text", "json"] | str = "text") -> None:
    """Send the ``framegraph`` and ``uvicorn`` loggers to stderr at ``level`` in ``fmt``."""
    if fmt not in LOG_FORMATS:
        raise ValueError(f"log format must be one of {LOG_FORMATS}; got {fmt!r}")
    if level.lower() not in LOG_LEVELS:
        raise ValueError(f"log level must be one of {LOG_LEVELS}; got {level!r}")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if fmt == "json" else logging.Formatter(
        "%(asctime)s %(levelname)s %(name)s: %(message)s"))
    numeric = getattr(logging, level.upper())
    for name in ("framegraph", "uvicorn", "uvicorn.error"):
        logger = logging.getLogger(name)
        logger.handlers[:] = [handler]
        logger.setLevel(numeric)
        logger.propagate = False
    logging.getLogger("uvicorn.access").disabled = True  # our access line replaces it
