"""The log lines of the API and the workers: one JSON object a line, or plain text, as
CRDESIGN_LOG_FORMAT says (json by default in production, text in development).

A JSON line has ``time`` (UTC, ISO 8601), ``level``, ``logger`` and ``message``, the
request's context where there is one (``request_id``, ``owner``, ``job_id``), the fields a
call passed in ``extra`` (e.g. ``state``, ``evaluations``, ``seconds``), ``exception``
with its traceback, and for uvicorn's access log ``client``, ``method``, ``path``,
``status``. The context is one dict per request (or task), set at its start: whoever
learns the owner or the job later fills it in, threads of the request included."""

from __future__ import annotations

import contextvars
import json
import logging
import logging.config
from datetime import UTC, datetime
from typing import Any

CONTEXT: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar(
    "crdesign_log_context", default=None
)
CONTEXT_FIELDS = ("request_id", "owner", "job_id")
# what a LogRecord has of its own: anything else on it came from `extra`
# (and uvicorn's copy of its message with terminal colours)
_STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {
    "message",
    "asctime",
    "color_message",
}
_ACCESS = ("client", "method", "path", "http_version", "status")


def begin(**fields: Any) -> dict[str, Any]:
    """Start the context of a request or task with these fields; returns it (to add to)."""
    ctx = {k: v for k, v in fields.items() if v is not None}
    CONTEXT.set(ctx)
    return ctx


def note(**fields: Any) -> None:
    """Add fields (owner, job_id) to the current context, if there is one."""
    ctx = CONTEXT.get()
    if ctx is not None:
        ctx.update({k: v for k, v in fields.items() if v is not None})


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
        }
        if (
            record.name == "uvicorn.access"
            and isinstance(record.args, tuple)
            and len(record.args) == len(_ACCESS)
        ):
            out.update(zip(_ACCESS, record.args, strict=True))
        out["message"] = record.getMessage()
        out.update(CONTEXT.get() or {})
        out.update({k: v for k, v in vars(record).items() if k not in _STANDARD})
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


class TextFormatter(logging.Formatter):
    """The usual line, then the context and extra fields as key=value."""

    def __init__(self) -> None:
        super().__init__("%(asctime)s %(levelname)s %(name)s: %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        fields = {
            **(CONTEXT.get() or {}),
            **{k: v for k, v in vars(record).items() if k not in _STANDARD},
        }
        if fields:
            line += " " + " ".join(f"{k}={v}" for k, v in fields.items())
        return line


def config(json_lines: bool, level: str = "INFO") -> dict[str, Any]:
    """A logging.config.dictConfig: every logger (uvicorn's, Celery's, ours) to stderr in
    one format."""
    formatter = "json" if json_lines else "text"
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {
            "json": {"()": f"{__name__}.JsonFormatter"},
            "text": {"()": f"{__name__}.TextFormatter"},
        },
        "handlers": {
            "stderr": {
                "class": "logging.StreamHandler",
                "formatter": formatter,
                "stream": "ext://sys.stderr",
            },
        },
        "root": {"handlers": ["stderr"], "level": level.upper()},
        "loggers": {
            name: {"handlers": [], "propagate": True, "level": level.upper()}
            for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "celery")
        },
    }


def setup(json_lines: bool, level: str = "INFO") -> None:
    logging.config.dictConfig(config(json_lines, level))
    logging.captureWarnings(True)  # a library's warnings as lines of the same format
