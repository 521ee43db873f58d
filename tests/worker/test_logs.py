"""The log formats: a JSON line with the request's context and the call's extra fields, the
text line with the same fields as key=value, and which one a deployment gets."""

from __future__ import annotations

import contextvars
import json
import logging

import pytest

from worker import logs
from worker.settings import Settings


def record(name: str = "crdesign.engine", msg: str = "job ended", args: tuple = (),
           **extra: object) -> logging.LogRecord:  # fmt: skip
    r = logging.LogRecord(name, logging.INFO, __file__, 1, msg, args, None)
    r.__dict__.update(extra)
    return r


def test_a_json_line_has_the_context_and_the_extra_fields():
    def run() -> dict:
        ctx = logs.begin(request_id="r-1", owner=None)
        logs.note(owner="alice", job_id="j" * 32)
        assert ctx == {"request_id": "r-1", "owner": "alice", "job_id": "j" * 32}
        return json.loads(logs.JsonFormatter().format(record(state="succeeded", seconds=6.5)))

    line = contextvars.copy_context().run(run)
    assert line.pop("time").endswith("+00:00")
    assert line == {"level": "INFO", "logger": "crdesign.engine", "message": "job ended",
                    "request_id": "r-1", "owner": "alice", "job_id": "j" * 32,
                    "state": "succeeded", "seconds": 6.5}  # fmt: skip
    # outside a request: no context fields, and note() does nothing
    logs.note(owner="bob")
    line = json.loads(logs.JsonFormatter().format(record()))
    assert set(line) == {"time", "level", "logger", "message"}


def test_uvicorns_access_line_is_split_into_fields():
    args = ("203.0.113.7:0", "GET", "/healthz", "1.1", 200)
    r = record("uvicorn.access", '%s - "%s %s HTTP/%s" %d', args, color_message="\x1b[1m")
    line = json.loads(logs.JsonFormatter().format(r))
    assert (line["client"], line["method"], line["path"], line["status"]) == (
        "203.0.113.7:0", "GET", "/healthz", 200,
    )  # fmt: skip
    assert line["message"] == '203.0.113.7:0 - "GET /healthz HTTP/1.1" 200'
    assert "color_message" not in line


def test_the_text_line_ends_with_the_fields():
    line = logs.TextFormatter().format(record(state="failed"))
    assert line.endswith(" INFO crdesign.engine: job ended state=failed")


@pytest.mark.parametrize(
    "environment, given, json_lines",
    [("production", None, True), ("development", None, False), ("production", "text", False),
     ("development", "json", True)],
)  # fmt: skip
def test_json_by_default_in_production(environment, given, json_lines):
    tokens = {"a-real-token-0123456789": "alice"}
    s = Settings(environment=environment, log_format=given, api_tokens=tokens)
    assert s.json_logs is json_lines
