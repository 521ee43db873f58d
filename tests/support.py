"""Test support: the local Redis server of api.local."""

from api.local import RedisServer, free_port

__all__ = ["RedisServer", "free_port"]
