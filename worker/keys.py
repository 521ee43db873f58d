"""What every part of the Redis store shares: the key prefix and the JSON its values are in
(the keys themselves are listed in worker.store)."""

from __future__ import annotations

import json
from typing import Any

P = "crd:"


def dumps(v: Any) -> str:
    """A stored value's JSON (NaN and infinities refused: JSON has none)."""
    return json.dumps(v, allow_nan=False)
