"""A job's states, defined once: the store and its scripts, the API schema and the clients
use these names (the web page reads them from GET /v1/meta)."""

from __future__ import annotations

from typing import Literal, get_args

JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]
STATES: tuple[str, ...] = get_args(JobState)
FINAL: tuple[str, ...] = ("succeeded", "failed", "cancelled")
"""A job in one of these states never changes again."""
