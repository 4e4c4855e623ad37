"""Helpers of the service tests (and the service benchmarks): the ``pidpole`` command, real
worker processes, a live server, polling. The fixtures are in ``conftest.py`` beside this."""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import closing
from pathlib import Path

PIDPOLE = [sys.executable, "-m", "pidpole_core.cli"]


def free_port() -> int:
    with closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def service_env(database_url: str, broker_url: str = "", **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIDPOLE_")}
    env.update({"PIDPOLE_DATABASE_URL": database_url, "PIDPOLE_BROKER_URL": broker_url})
    env.update({f"PIDPOLE_{k.upper()}": str(v) for k, v in extra.items()})
    return env


#: every worker started by this process: killed at exit if a test forgot to stop one
_STARTED: list[Worker] = []


@atexit.register
def _kill_forgotten_workers() -> None:
    for worker in _STARTED:
        worker.kill()


class Worker:
    """A real ``pidpole worker`` process (its own process group, so SIGKILL takes all)."""

    def __init__(self, env: dict, concurrency: int = 2):
        self.env, self.concurrency = env, concurrency
        self.log = Path(tempfile.mkstemp(prefix="pidpole-worker-", suffix=".log")[1])
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Worker:
        self.proc = subprocess.Popen(
            [*PIDPOLE, "worker", "--concurrency", str(self.concurrency), "--loglevel", "INFO"],
            env=self.env,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        _STARTED.append(self)
        deadline = time.time() + 60
        while time.time() < deadline:
            if "ready." in self.log.read_text(errors="replace"):
                return self
            if self.proc.poll() is not None:
                raise RuntimeError(f"worker exited: {self.log.read_text()[-2000:]}")
            time.sleep(0.2)
        raise RuntimeError(f"worker did not start: {self.log.read_text()[-2000:]}")

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()


def serve_live(app, timeout: float = 20.0):
    """Run ``app`` under uvicorn on a free loopback port in a thread, until /healthz answers.

    Returns ``(server, thread, base_url)``; stop with ``server.should_exit = True`` and
    ``thread.join()``.
    """
    import threading

    import httpx
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            httpx.get(f"{base}/healthz", timeout=1)
            break
        except httpx.HTTPError:
            time.sleep(0.05)
    return server, thread, base


FINISHED_STATUSES = ("succeeded", "failed", "cancelled")


def wait_finished(client, path: str, headers=None, timeout: float = 180, interval: float = 0.1):
    """Poll ``GET path`` (a job or a study) until its status is final; return the document."""
    deadline = time.time() + timeout
    doc = None
    while time.time() < deadline:
        doc = client.get(path, headers=headers).json()
        if doc["status"] in FINISHED_STATUSES:
            return doc
        time.sleep(interval)
    raise AssertionError(f"{path} did not finish: {doc}")


class RedisProcess:
    """A private ``redis-server`` on a free loopback port, without persistence (as the probe
    of issue 13 ran it): :meth:`kill` loses every queue, :meth:`start` brings it back empty."""

    def __init__(self, db: int = 0) -> None:
        import shutil

        self.binary = shutil.which("redis-server")
        self.port, self.db = free_port(), db
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/{self.db}"

    def start(self) -> RedisProcess:
        import redis

        assert self.binary is not None
        self.proc = subprocess.Popen(
            [
                self.binary,
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            stdout=subprocess.DEVNULL,
        )
        deadline = time.time() + 20
        while time.time() < deadline:
            try:
                redis.Redis.from_url(self.url, socket_connect_timeout=0.5).ping()
                return self
            except redis.RedisError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


def private_redis() -> RedisProcess:
    """A started :class:`RedisProcess` (a skip, or a failure under ``CI=true``, without
    ``redis-server``)."""
    from tests.helpers import require

    redis_proc = RedisProcess()
    require(redis_proc.binary is not None, "redis-server is not installed")
    return redis_proc.start()


def proxied_database(url: str) -> tuple[TcpProxy, str]:
    """A :class:`TcpProxy` to the PostgreSQL server of ``url``, accepting, and the URL that
    reaches the same database through it."""
    from sqlalchemy.engine import make_url

    real = make_url(url)
    proxy = TcpProxy(real.host or "127.0.0.1", real.port or 5432).restore()
    through = real.set(host="127.0.0.1", port=proxy.port).render_as_string(hide_password=False)
    return proxy, through


class TcpProxy:
    """A loopback TCP proxy to ``target`` that can refuse connections for a while: an outage
    of the server behind it, as its clients see it (:meth:`cut` drops every connection and
    refuses new ones; :meth:`restore` accepts again on the same port)."""

    def __init__(self, host: str, port: int) -> None:
        import threading

        self.target = (host, port)
        self.port = free_port()
        self._lock = threading.Lock()
        self._conns: list[socket.socket] = []
        self._server: socket.socket | None = None
        self._thread: threading.Thread | None = None

    def restore(self) -> TcpProxy:
        import threading

        server = socket.socket()
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", self.port))
        server.listen(64)
        self._server = server
        self._thread = threading.Thread(target=self._accept, args=(server,), daemon=True)
        self._thread.start()
        return self

    def _accept(self, server: socket.socket) -> None:
        import threading

        while True:
            try:
                client, _ = server.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(self.target, timeout=5)
            except OSError:
                client.close()
                continue
            upstream.settimeout(None)
            with self._lock:
                self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        if self._server is not None:
            with contextlib.suppress(OSError):  # wakes the thread blocked in accept()
                self._server.shutdown(socket.SHUT_RDWR)
            self._server.close()
            self._server = None
            if self._thread is not None:
                self._thread.join(5)
        with self._lock:
            conns, self._conns = self._conns, []
        for s in conns:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()


class BlackHole:
    """A loopback server that accepts connections and never answers: a frozen Redis or
    PostgreSQL as their clients see it (the process stopped, the socket still open)."""

    def __init__(self) -> None:
        import threading

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(256)
        self.port = self.sock.getsockname()[1]
        self._held: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self._held.append(conn)  # kept open, never read, never answered

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()
        for conn in self._held:
            conn.close()
