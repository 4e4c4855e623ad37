"""Bounds on a request before any of it is parsed, in this order: its ``Host`` (400 unless
``PIDPOLE_ALLOWED_HOSTS`` names it, so that a page on another site cannot reach a keyless
local service by DNS rebinding), with API keys configured its key (401: a large body from a
caller without a key is never read), its body's content type (415 for anything but JSON, and
CSV where a route takes it: forms and ``text/plain`` are what browsers send cross-site without
a preflight), its size (413) and, for a CSV log, its rows (413), and its pace (408 when it
pauses longer than ``PIDPOLE_BODY_TIMEOUT``, or takes longer than ``PIDPOLE_BODY_DEADLINE`` in
all).

The body is read here, whole, before the application sees the request: a route's computation
slot is taken only once the body has arrived, so a slow upload holds a connection, never a
slot. A CSV body (a log, a fleet's long log) is written to a temporary file as it arrives,
not held in memory: the route finds its path as ``request.state.body_file``
(:data:`BODY_FILE`) and hands that to the process that parses it; the file is removed when
the answer has been sent. (FastAPI's own ``max_body_size`` is one limit per application or a
constant per route; the limit here depends on the route *and* the settings, e.g.
``/v1/identify`` takes step-test data up to ``PIDPOLE_MAX_IDENTIFY_BYTES``, ``/v1/fleets``
every loop's up to ``PIDPOLE_MAX_FLEET_BYTES``.)"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import os
import tempfile
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from pidpole.services.settings import Settings, host_name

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

    def limit_for(self, path: str, kind: str = "") -> int:
        if path.rstrip("/") == IDENTIFY:  # step-test data: many rows
            return self.settings.max_identify_bytes
        if path.rstrip("/") == FLEETS:
            # every loop's data; as JSON (whose rows cannot be counted as it streams, and
            # whose numbers cost ~100 bytes each once parsed) no more than identify takes
            if kind == "text/csv":
                return self.settings.max_fleet_bytes
            return min(self.settings.max_fleet_bytes, self.settings.max_identify_bytes)
        return self.settings.max_body_bytes

    def rows_for(self, path: str) -> int:
        if path.rstrip("/") == FLEETS:
            return self.settings.max_fleet_rows
        return self.settings.max_identify_rows

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        path = scope.get("path", "")
        hosts = self.settings.hosts
        if hosts is not None and host_name(headers.get("host", "")) not in hosts:
            await _answer(send, 400, "the Host header names no host this service answers "
                          "(PIDPOLE_ALLOWED_HOSTS)", {})  # fmt: skip
            return
        if (
            self.settings.keys
            and path.startswith("/v1/")
            and scope.get("method") != "OPTIONS"
            and valid_key(self.settings, headers.get("authorization")) is None
        ):
            await _answer(send, 401, "a valid API key is required", {"WWW-Authenticate": "Bearer"})
            return
        declared = headers.get("content-length")
        chunked = "chunked" in headers.get("transfer-encoding", "").lower()
        if not chunked and (declared is None or declared.strip().lstrip("0") == ""):
            await self.app(scope, receive, send)  # no body
            return
        kind = headers.get("content-type", "").split(";")[0].strip().lower()
        takes = BODY_TYPES.get(path.rstrip("/"), JSON_TYPES)
        if path.startswith("/v1/") and not (kind in takes or kind.endswith("+json")):
            await _answer(send, 415, f"send the body as {' or '.join(takes)}, not "
                          f"{kind or 'without a content type'}", {})  # fmt: skip
            return
        limit = self.limit_for(path, kind)
        too_large = f"the body is larger than this service takes ({limit} bytes)"
        if declared is not None:
            try:
                size = int(declared)
            except ValueError:
                size = -1
            if size > limit:
                await _answer(send, 413, too_large, {"Connection": "close"})
                return
        rows = self.rows_for(path) if kind == "text/csv" else None
        spool = None
        if kind == "text/csv" and path.rstrip("/") in BODY_TYPES:
            try:
                spool = tempfile.NamedTemporaryFile(prefix="pidpole-body-", suffix=".csv",
                                                    delete=False)  # fmt: skip
            except OSError:
                await _no_room(send)
                return
        try:
            await self._read(scope, receive, send, path, limit, rows, spool)
        finally:
            if spool is not None:
                try:
                    spool.close()  # flushes what is buffered: on a full disk, fails again
                except OSError:
                    pass
                finally:
                    with contextlib.suppress(OSError):
                        os.unlink(spool.name)

    async def _read(
        self,
        scope: Scope,
        receive: Receive,
        send: Send,
        path: str,
        limit: int,
        rows: int | None,
        spool: Any,
    ) -> None:
        """The body within its limits, then the application with it replayed (or, with
        ``spool``, written there and its path in the request's state)."""
        too_large = f"the body is larger than this service takes ({limit} bytes)"
        chunks, size, lines, last = [], 0, 0, b""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.settings.body_deadline
        while True:
            left = deadline - loop.time()
            try:
                message = await asyncio.wait_for(
                    receive(), max(0.0, min(self.settings.body_timeout, left))
                )
            except asyncio.TimeoutError:
                slow = (
                    f"the body took longer than {self.settings.body_deadline:g} s to arrive"
                    if left <= self.settings.body_timeout
                    else f"the body stopped arriving for {self.settings.body_timeout:g} s"
                )
                await _answer(send, 408, slow, {"Connection": "close"})
                return
            if message["type"] != "http.request":
                return  # the client went away
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                await _answer(send, 413, too_large, {"Connection": "close"})
                return
            if rows is not None and chunk:
                # rows however the lines end: LF, CRLF or CR alone (a CR ending one chunk and
                # an LF starting the next are one line end)
                lines += line_ends(chunk) - (last == b"\r" and chunk[:1] == b"\n")
                last = chunk[-1:]
                if lines > rows + 1:  # a header row besides the data
                    await _answer(send, 413, f"at most {rows} rows", {"Connection": "close"})
                    return
            if spool is None:
                chunks.append(chunk)
            else:
                try:  # to the page cache: microseconds a chunk, on the event loop
                    spool.write(chunk)
                except OSError:
                    await _no_room(send)
                    return
            if not message.get("more_body", False):
                break
        if spool is not None:
            try:
                spool.flush()
            except OSError:
                await _no_room(send)
                return
            scope.setdefault("state", {})[BODY_FILE] = spool.name
        replay = [{"type": "http.request", "body": b"".join(chunks), "more_body": False}]

        async def replayed() -> Message:
            return replay.pop() if replay else await receive()

        await self.app(scope, replayed, send)


#: the request state's name of a spooled CSV body's file (a route reads it from there)
BODY_FILE = "body_file"
NO_ROOM = "no room on this server for the body; try again later"


async def _no_room(send: Send) -> None:
    # the rest of the body is never read: the connection closes, as the 413's does
    await _answer(send, 503, NO_ROOM, {"Retry-After": "30", "Connection": "close"})


async def body_source(request: Any) -> bytes | str:
    """A CSV body as a route hands it on: the path of the file it was written to as it
    arrived, or (no such file: a request without a body) its bytes."""
    spooled = request.scope.get("state", {}).get(BODY_FILE)
    return spooled if isinstance(spooled, str) else await request.body()


#: the content types of request bodies: JSON, and a log as CSV where a route reads one
JSON_TYPES = ("application/json",)
IDENTIFY = "/v1/identify"
FLEETS = "/v1/fleets"
BODY_TYPES = {IDENTIFY: ("application/json", "text/csv"), FLEETS: ("application/json", "text/csv")}


def line_ends(chunk: bytes) -> int:
    """Line ends in ``chunk``: LF, CRLF (one) and CR alone.

    >>> line_ends(b"a\\nb\\r\\nc\\rd\\r")
    4
    """
    return chunk.count(b"\n") + chunk.count(b"\r") - chunk.count(b"\r\n")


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
