"""The service settings: tokens from a file, the limits that must nest."""

import json

import pytest
from pydantic import ValidationError

from worker.settings import Settings


def test_tokens_come_from_a_file_as_a_mounted_secret_gives_them(tmp_path, monkeypatch):
    monkeypatch.delenv("CRDESIGN_API_TOKENS", raising=False)
    path = tmp_path / "tokens.json"
    path.write_text(json.dumps({"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}))
    s = Settings(api_tokens_file=path)
    assert s.api_tokens == {"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}
    both = Settings(api_tokens_file=path, api_tokens={"tok-carol-0123456789": "carol"})
    assert sorted(both.api_tokens.values()) == ["alice", "bob", "carol"]


@pytest.mark.parametrize(
    "content, message",
    [("[1, 2]", "not a JSON object of tokens to owners"), ("{", "Expecting property name")],
)
def test_a_bad_token_file_is_refused_with_its_name(tmp_path, content, message):
    path = tmp_path / "tokens.json"
    path.write_text(content)
    with pytest.raises(ValidationError, match=f"api_tokens_file {path}: {message}"):
        Settings(api_tokens_file=path)


def test_production_refuses_placeholder_tokens_from_a_file_too(tmp_path):
    path = tmp_path / "tokens.json"
    path.write_text(json.dumps({"change-me-0123456789": "alice"}))
    with pytest.raises(ValidationError, match="production needs real API tokens"):
        Settings(environment="production", api_tokens_file=path)


def test_the_heartbeat_outlives_two_intervals_and_the_broker_the_hard_limit():
    with pytest.raises(ValidationError, match="at least twice heartbeat_interval"):
        Settings(heartbeat_interval=5, heartbeat_ttl=6)
    with pytest.raises(ValidationError, match=r"exceed eval_time_limit \+ 15 s"):
        Settings(eval_time_limit=300, visibility_timeout=310)


def test_production_refuses_the_examples_redis_password():
    tokens = {"tok-alice-0123456789": "alice"}
    url = "redis://:change-me-redis-password@redis:6379/0"  # deploy/k8s/examples/secret.yaml's
    with pytest.raises(ValidationError, match="production needs a real Redis password"):
        Settings(environment="production", api_tokens=tokens, redis_url=url)
    assert Settings(environment="development", api_tokens=tokens, redis_url=url).redis_url == url
    real = "redis://:9f2c41d0a7e3b6@redis:6379/0"
    assert Settings(environment="production", api_tokens=tokens, redis_url=real).redis_url == real
