"""The event streams each owner holds open in this API process, capped per owner, and the
response that gives a stream's slot back however the stream ends."""

from __future__ import annotations

from collections import Counter

from starlette.responses import StreamingResponse
from starlette.types import Receive, Scope, Send


class StreamSlots:
    """Open streams per owner, at most `limit` each (0: no limit). Used from the event loop
    only (the stream route is async), so it needs no lock."""

    def __init__(self, limit: int):
        self.limit = limit
        self.open: Counter[str] = Counter()

    def take(self, owner: str) -> bool:
        if self.limit and self.open[owner] >= self.limit:
            return False
        self.open[owner] += 1
        return True

    def give_back(self, owner: str) -> None:
        self.open[owner] -= 1
        if self.open[owner] <= 0:
            del self.open[owner]


class SlotStreamingResponse(StreamingResponse):
    """A StreamingResponse that gives its owner's slot back when it ends: the stream ran
    out, the client went away (Starlette cancels the stream), or it failed."""

    def __init__(self, *args: object, slots: StreamSlots, owner: str, **kwargs: object):
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.slots, self.owner = slots, owner

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.slots.give_back(self.owner)
