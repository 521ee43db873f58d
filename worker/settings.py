"""The service's one settings object, read from CRDESIGN_* environment variables."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from urllib.parse import urlsplit

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

PLACEHOLDER_PREFIX = "change-me"


class Settings(BaseSettings):
    """Shared by api/ and worker/. Tokens map bearer tokens to owners."""

    model_config = SettingsConfigDict(env_prefix="CRDESIGN_", extra="ignore")

    environment: str = Field("development", pattern="^(development|production)$")
    redis_url: str = "redis://127.0.0.1:6379/0"
    api_tokens: dict[str, str] = Field(
        default_factory=lambda: {"change-me-dev": "dev"},
        description="bearer token -> owner (JSON object)",
    )
    api_tokens_file: Path | None = Field(
        None,
        description="a JSON file of bearer token -> owner (a mounted secret), read at start; "
        "its tokens are added to api_tokens when that is set, else they are the tokens",
    )
    max_upload_bytes: int = Field(20 * 2**20, gt=0)
    # the uploads one owner may keep stored at once, and their bytes (each upload's file and
    # targets); one more is refused with 429 (0: no limit)
    max_uploads_per_owner: int = Field(50, ge=0)
    max_upload_bytes_per_owner: int = Field(128 * 2**20, ge=0)
    # every other request body (a job spec): refused with 413 as its bytes arrive, before
    # it is parsed
    max_body_bytes: int = Field(8 * 2**20, gt=0)
    # the API builds workspaces (uploads, and the targets of a job spec it validates) in
    # build_workers processes of its own, each limited to build_memory_mb MiB of address
    # space; a build is stopped after build_time_limit s. Requests wait for a builder on
    # the event loop, owners taking turns: an owner runs at most build_running_per_owner
    # builds at once and holds at most build_queue_per_owner running or waiting (one more:
    # 429), and at most build_queue builds wait in all (one more: 503)
    build_workers: int = Field(2, ge=1)
    build_time_limit: float = Field(20.0, gt=0)
    build_memory_mb: int = Field(3072, ge=256)
    build_running_per_owner: int = Field(1, ge=1)
    # as many as the owner may have jobs (a script submitting its 20 jobs at once is served)
    build_queue_per_owner: int = Field(20, ge=1)
    build_queue: int = Field(64, ge=0)
    # /metrics and /readyz show per-owner figures and worker names only to this bearer
    # token (none: never)
    metrics_token: str | None = Field(None, min_length=16)
    max_targets: int = Field(50_000, gt=0)
    max_population: int = Field(1_000, gt=1)
    max_generations: int = Field(500, gt=0)
    # an evaluation takes seconds; one message's soft time limit (then its hard limit, a few
    # seconds later) and the broker's visibility timeout are set well above it, in that order
    eval_time_limit: float = Field(300.0, gt=0)
    visibility_timeout: int = Field(3600, gt=0)
    task_retries: int = Field(5, ge=0)
    # recovery: a worker's heartbeat every heartbeat_interval s lives heartbeat_ttl s; the
    # watchdog (every watchdog_interval s) sends again the messages of a worker whose
    # heartbeat expired, and those running or queued longer than stall_factor times the
    # job's longest evaluation per design (at least stall_floor s, at most stall_seconds,
    # which also applies before a job has measured an evaluation); a message started
    # max_attempts times without finishing fails its job
    heartbeat_interval: float = Field(1.0, gt=0)
    heartbeat_ttl: float = Field(6.0, gt=0)
    watchdog_interval: float = Field(1.0, gt=0)
    stall_seconds: float = Field(600.0, gt=0)
    stall_floor: float = Field(30.0, ge=0)
    stall_factor: float = Field(10.0, gt=0)
    max_attempts: int = Field(3, ge=1)
    redis_patience: float = Field(30.0, ge=0, description="s a worker rides out a Redis outage")
    # s the API waits for one Redis command before it answers 503 (a hung or paused Redis)
    redis_timeout: float = Field(1.0, gt=0)
    # sharing: messages handed to the broker per worker process (owners and their jobs take
    # turns for them), and the queued + running jobs an owner may have (0: no limit)
    dispatch_slack: int = Field(2, ge=1)
    max_jobs_per_owner: int = Field(20, ge=0)
    # compute: a job's work is population x generations x targets (target evaluations); one
    # job may ask for at most max_job_work, and one owner's queued and running jobs together
    # for at most max_owner_work (0: no limit)
    max_job_work: int = Field(500_000_000, ge=0)
    max_owner_work: int = Field(1_000_000_000, ge=0)
    quota_retry_after: int = Field(30, gt=0)
    # finished jobs and unused uploads are deleted this long after they finished (0: kept)
    retention_days: float = Field(30.0, ge=0)
    sse_heartbeat: float = Field(15.0, gt=0)
    # event streams (GET /v1/jobs/{id}/events) one owner may hold open at once in one API
    # process; one more gets 429 with Retry-After: quota_retry_after (0: no limit)
    max_streams_per_owner: int = Field(20, ge=0)

    # log lines: "json" (one object a line, with request id, owner and job id) or "text";
    # none given: json in production, text in development
    log_format: str | None = Field(None, pattern="^(json|text)$")
    # the proxies (comma-separated addresses or networks, "*": any) whose X-Forwarded-For
    # and X-Forwarded-Proto the API believes, so that its access log shows the real client;
    # none: the headers are ignored and the peer is the client
    forwarded_allow_ips: str | None = None

    @model_validator(mode="after")
    def _no_placeholders_in_production(self) -> Settings:
        if self.api_tokens_file is not None:
            try:
                tokens = json.loads(self.api_tokens_file.read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"api_tokens_file {self.api_tokens_file}: {exc}") from exc
            if not isinstance(tokens, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in tokens.items()
            ):
                raise ValueError(
                    f"api_tokens_file {self.api_tokens_file}: not a JSON object of tokens to owners"
                )
            given = self.api_tokens if "api_tokens" in self.model_fields_set else {}
            self.api_tokens = {**given, **tokens}
        if self.environment == "production":
            bad = [t for t in self.api_tokens if t.startswith(PLACEHOLDER_PREFIX) or len(t) < 16]
            if bad or not self.api_tokens:
                raise ValueError(
                    "production needs real API tokens (16+ characters, not 'change-me...')"
                )
            password = urlsplit(self.redis_url).password or ""
            if password.startswith(PLACEHOLDER_PREFIX):
                raise ValueError(
                    "production needs a real Redis password in CRDESIGN_REDIS_URL, not the "
                    "examples' 'change-me...'"
                )
        if self.visibility_timeout <= self.hard_time_limit:
            raise ValueError("visibility_timeout must exceed eval_time_limit + 15 s")
        if self.heartbeat_ttl < 2 * self.heartbeat_interval:
            raise ValueError("heartbeat_ttl must be at least twice heartbeat_interval")
        return self

    @property
    def hard_time_limit(self) -> float:
        """A message is killed this long after it started (its soft limit raised first)."""
        return self.eval_time_limit + 15.0

    @property
    def json_logs(self) -> bool:
        if self.log_format is None:
            return self.environment == "production"
        return self.log_format == "json"

    @property
    def retention_seconds(self) -> float:
        return self.retention_days * 86400.0


@cache
def get_settings() -> Settings:
    return Settings()
