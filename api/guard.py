"""ASGI middleware in front of every route: the bearer token of any request that may carry a
body (whatever its path) is checked before a byte of the body is read, the body is capped
as it arrives (413, also without a Content-Length) before anything parses it, and every
response carries the security headers (a Content-Security-Policy under which the web page
and the API docs work, nosniff, no framing, no referrer)."""

from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api.deps import owner_for
from worker.settings import Settings

UPLOAD_PATH = "/v1/workspaces"
FORM_OVERHEAD = 64 * 1024  # multipart boundaries, part headers and the form's other fields
# paths whose requests with a body need no token, matched exactly: none takes a body (the
# public routes, /v1/builtins, /healthz and the page, are GET only). Anything else that may
# carry a body is refused with 401 before it is read: an unauthenticated client cannot make
# the API buffer megabytes on /healthz or a path that only starts like a public one
PUBLIC: frozenset[str] = frozenset()
BODYLESS = ("GET", "HEAD", "OPTIONS")

# The page loads its own scripts, styles and images only; it calls this origin only.
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; font-src 'self'; base-uri 'none'; form-action 'self'; "
    "frame-ancestors 'none'"
)
# Swagger UI and ReDoc start from an inline script and style elements, and ReDoc runs a
# worker from a blob: URL; their assets are served from this origin (/static/docs).
DOCS_CSP = (
    "default-src 'none'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; font-src 'self' data:; "
    "worker-src 'self' blob:; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
DOCS_PATHS = ("/docs", "/redoc")
HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
]


def _json(
    status: int, detail: str, extra: list[tuple[bytes, bytes]] | None = None
) -> list[Message]:
    # as FastAPI renders an HTTPException
    body = json.dumps({"detail": detail}, separators=(",", ":")).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        *(extra or []),
    ]
    return [
        {"type": "http.response.start", "status": status, "headers": headers},
        {"type": "http.response.body", "body": body},
    ]


class RequestGuard:
    """Auth before the body, then the body read whole up to its cap and handed on."""

    def __init__(self, app: ASGIApp, settings: Settings):
        self.app = app
        self.settings = settings

    def cap(self, scope: Scope) -> tuple[int, str]:
        """(bytes allowed, what a client is told over them) for this request's body."""
        if scope["path"].rstrip("/") == UPLOAD_PATH:
            limit = self.settings.max_upload_bytes
            return limit + FORM_OVERHEAD, f"upload exceeds the limit of {limit} bytes"
        limit = self.settings.max_body_bytes
        return limit, f"request body exceeds the limit of {limit} bytes"

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in BODYLESS:
            await self.app(scope, receive, send)
            return
        path: str = scope["path"]
        headers = {k.lower(): v for k, v in scope["headers"]}
        if path not in PUBLIC:
            given = headers.get(b"authorization", b"").decode("latin-1")
            if owner_for(self.settings, given) is None:
                for m in _json(
                    401, "missing or invalid API token", [(b"www-authenticate", b"Bearer")]
                ):
                    await send(m)
                return
        cap, why = self.cap(scope)
        too_large = _json(413, why)
        declared = headers.get(b"content-length", b"")
        if declared.isdigit() and int(declared) > cap:
            for m in too_large:
                await send(m)
            return
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            size += len(message.get("body", b""))
            if size > cap:
                for m in too_large:
                    await send(m)
                return
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()  # a disconnect, for whoever waits for one

        await self.app(scope, replay, send)


class SecurityHeaders:
    """The security headers on every response (a route's own win)."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        csp = DOCS_CSP if scope["path"] in DOCS_PATHS else CSP
        extra = [(b"content-security-policy", csp.encode()), *HEADERS]

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                have = {k.lower() for k, _ in message.get("headers", [])}
                message = {
                    **message,
                    "headers": [
                        *message.get("headers", []),
                        *((k, v) for k, v in extra if k not in have),
                    ],
                }
            await send(message)

        await self.app(scope, receive, with_headers)


def install(app: Any, settings: Settings) -> None:
    """The guard inside, the headers outside (its 401 and 413 get them too)."""
    app.add_middleware(RequestGuard, settings=settings)
    app.add_middleware(SecurityHeaders)
