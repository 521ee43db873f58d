"""The service fixture: see service_harness."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from service_harness import make_service
from support import running

from api.local import Service


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator[Service]:
    yield from running(make_service(tmp_path_factory.mktemp("service")))
