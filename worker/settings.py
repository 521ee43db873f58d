"""The service's one settings object, read from CRDESIGN_* environment variables."""

from __future__ import annotations

from functools import cache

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
    max_upload_bytes: int = Field(20 * 2**20, gt=0)
    max_targets: int = Field(50_000, gt=0)
    max_population: int = Field(1_000, gt=1)
    max_generations: int = Field(500, gt=0)
    # an evaluation takes seconds; the time limit, the watchdog and the broker's visibility
    # timeout are set well above it and in that order
    eval_time_limit: float = Field(300.0, gt=0)
    stall_seconds: float = Field(600.0, gt=0)
    watchdog_interval: float = Field(10.0, gt=0)
    visibility_timeout: int = Field(3600, gt=0)
    task_retries: int = Field(5, ge=0)
    heartbeat_ttl: int = Field(30, gt=0)
    sse_heartbeat: float = Field(15.0, gt=0)

    @model_validator(mode="after")
    def _no_placeholders_in_production(self) -> Settings:
        if self.environment == "production":
            bad = [t for t in self.api_tokens if t.startswith(PLACEHOLDER_PREFIX) or len(t) < 16]
            if bad or not self.api_tokens:
                raise ValueError(
                    "production needs real API tokens (16+ characters, not 'change-me...')"
                )
        if self.visibility_timeout <= self.eval_time_limit:
            raise ValueError("visibility_timeout must exceed eval_time_limit")
        return self


@cache
def get_settings() -> Settings:
    return Settings()
