"""Bounds on a request before any of it is parsed: its body size (413) and, with API keys
configured, its key (401) — a large body from a caller without a key is never read.

(FastAPI's own ``max_body_size`` is one limit per application or a constant per route; the
limit here depends on the route *and* the settings, e.g. ``/v1/identify`` takes step-test data
up to ``PIDPOLE_MAX_IDENTIFY_BYTES``, and it answers before the body is read.)"""

from __future__ import annotations

import hmac
import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from pidpole.services.settings import Settings

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


def valid_key(settings: Settings, authorization: str | None) -> str | None:
    """The key of an ``Authorization: Bearer <key>`` header when it is one of the service's
    keys (compared in constant time), else ``None``."""
    if not authorization:
        return None
    scheme, _, credentials = authorization.partition(" ")
    if scheme.lower() != "bearer" or not credentials:
        return None
    credentials = credentials.strip()
    found = None
    for key in settings.keys:
        if hmac.compare_digest(key.encode(), credentials.encode()):
            found = key
    return found


async def _answer(send: Send, status: int, detail: str, headers: dict[str, str]) -> None:
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in headers.items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


class RequestLimits:
    """ASGI middleware: 413 for a body over the route's limit (by ``Content-Length``, or while
    a chunked body streams in, buffering at most the limit), 401 for a ``/v1`` request without
    a valid key when the service has keys. Everything else passes untouched."""

    def __init__(self, app: ASGIApp, settings: Settings):
        self.app, self.settings = app, settings

    def limit_for(self, path: str) -> int:
        if path.rstrip("/") == "/v1/identify":  # step-test data: many rows
            return self.settings.max_identify_bytes
        return self.settings.max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        path = scope.get("path", "")
        if (
            self.settings.keys
            and path.startswith("/v1/")
            and scope.get("method") != "OPTIONS"
            and valid_key(self.settings, headers.get("authorization")) is None
        ):
            await _answer(send, 401, "a valid API key is required", {"WWW-Authenticate": "Bearer"})
            return
        limit = self.limit_for(path)
        too_large = f"the body is larger than this service takes ({limit} bytes)"
        declared = headers.get("content-length")
        if declared is not None:
            try:
                size = int(declared)
            except ValueError:
                size = -1
            if size > limit:
                await _answer(send, 413, too_large, {"Connection": "close"})
                return
            await self.app(scope, receive, send)
            return
        if "chunked" not in headers.get("transfer-encoding", "").lower():
            await self.app(scope, receive, send)
            return
        # no length declared: read the body here, at most the limit, then replay it
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                await _answer(send, 413, too_large, {"Connection": "close"})
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        replay = [{"type": "http.request", "body": b"".join(chunks), "more_body": False}]

        async def replayed() -> Message:
            return replay.pop() if replay else await receive()

        await self.app(scope, replayed, send)


#: every response: no MIME sniffing, never framed by another site
SECURITY_HEADERS = {"x-content-type-options": "nosniff", "x-frame-options": "DENY",
                    "referrer-policy": "no-referrer"}  # fmt: skip
#: HTML pages (the docs, the study report) load scripts, styles and images from here only
HTML_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
)


class HttpDetails:
    """ASGI middleware: ``HEAD`` answered for every ``GET`` route (the GET's headers, no
    body), and the security headers on every response (a Content-Security-Policy on HTML that
    sets none of its own)."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        head = scope.get("method") == "HEAD"
        if head:
            scope = dict(scope, method="GET")

        async def sending(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                names = {k.lower() for k, _ in headers}
                extra = {k: v for k, v in SECURITY_HEADERS.items() if k.encode() not in names}
                html = any(k.lower() == b"content-type" and v.startswith(b"text/html")
                           for k, v in headers)  # fmt: skip
                if html and b"content-security-policy" not in names:
                    extra["content-security-policy"] = HTML_POLICY
                headers += [(k.encode(), v.encode()) for k, v in extra.items()]
                message = dict(message, headers=headers)
            elif head and message["type"] == "http.response.body":
                message = dict(message, body=b"")
            await send(message)

        await self.app(scope, receive, sending)
