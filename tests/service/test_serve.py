"""``pidpole serve``: its processes (``--workers N`` on one port), their start and stop, and a
key's admissions across processes.

A key's limits hold across processes by the database's lock; on SQLite the processes also
wait for each other on a lock file (``flock``) rather than in SQLite's busy-wait sleeps.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import selectors
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

from pidpole.services import submission
from pidpole.services.migrate import upgrade

from .helpers import PIDPOLE, free_port, service_env

ROOT = Path(__file__).resolve().parents[2]
BODY = {"plant": {"name": "G5"}, "samples": 100_000, "seed": 1}
STARTED = "Application startup complete."


class Serving:
    """A real ``pidpole serve`` in a session of its own (every process it starts is killed
    at the end, whatever happened), its stderr read as it comes."""

    def __init__(self, env: dict, *args: str) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([*PIDPOLE, "serve", "--port", str(self.port), *args],
                                     env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True,
                                     start_new_session=True)  # fmt: skip
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def until(self, done, what: str, timeout: float = 90) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, f"{what}; stderr: {''.join(self.lines)[-2000:]}"
            time.sleep(0.1)

    def started(self, processes: int = 1) -> Serving:
        self.until(lambda: sum(STARTED in line for line in self.lines) >= processes,
                   f"{processes} processes did not start")  # fmt: skip
        return self

    def descendants(self) -> list[int]:
        out, todo = [], [self.proc.pid]
        while todo:
            found = subprocess.run(["pgrep", "-P", str(todo.pop())], capture_output=True,
                                   text=True).stdout  # fmt: skip
            out += [int(p) for p in found.split()]
            todo += [int(p) for p in found.split()]
        return out

    def close(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)  # the session: orphans too
        self.proc.wait(30)


def _alive(pids: list[int]) -> list[int]:
    alive = []
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(p)
    return alive


def _serve(env: dict, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*PIDPOLE, "serve", *args], env=env, cwd=ROOT, capture_output=True,
                          text=True, timeout=120)  # fmt: skip


def test_more_than_one_process_needs_a_broker(sqlite_url):
    # in-process jobs: each process would resume, at its start, the others' jobs too
    done = _serve(service_env(sqlite_url), "--workers", "2")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "pidpole: error: --workers above 1 needs PIDPOLE_BROKER_URL (in-process jobs run in one "
        "process)"
    ]


def test_workers_must_be_positive(sqlite_url, redis_server):
    done = _serve(service_env(sqlite_url, redis_server), "--workers", "0")
    assert done.returncode == 2
    assert done.stderr.strip() == "pidpole: error: --workers must be >= 1"


def test_two_servers_admit_a_keys_jobs_exactly(database_url, redis_server, queue_prefix):
    # 30 submissions at once, 15 to each of two servers of one database, a limit of 8 active
    # jobs: exactly 8 admitted (no worker runs, so none finishes meanwhile), the others 429
    upgrade(database_url)
    env = service_env(database_url, redis_server, queue_prefix=queue_prefix,
                      max_active_jobs_per_key=8)  # fmt: skip
    servers = [Serving(env), Serving(env)]
    try:
        for s in servers:
            s.started()
        codes: Counter[int] = Counter()
        lock, go = threading.Lock(), threading.Barrier(30, timeout=60)

        def submit(base: str) -> None:
            with httpx.Client(base_url=base, timeout=60) as client:
                go.wait()
                code = client.post("/v1/jobs", json=BODY).status_code
            with lock:
                codes[code] += 1

        threads = [threading.Thread(target=submit, args=(servers[i % 2].base,))
                   for i in range(30)]  # fmt: skip
        for t in threads:
            t.start()
        for t in threads:
            t.join(90)
        assert codes == Counter({202: 8, 429: 22})
        listed = httpx.get(f"{servers[1].base}/v1/jobs", params={"limit": 100}, timeout=30)
        assert listed.json()["total"] == 8
    finally:
        for s in servers:
            s.close()


def test_two_workers_serve_and_stop_clean(sqlite_url, redis_server, queue_prefix):
    upgrade(sqlite_url)
    env = service_env(sqlite_url, redis_server, queue_prefix=queue_prefix)
    server = Serving(env, "--workers", "2")
    try:
        server.started(2)
        processes = server.descendants()
        answers = [httpx.post(f"{server.base}/v1/jobs", json=BODY, timeout=60).status_code
                   for _ in range(4)]  # fmt: skip
        assert answers == [202] * 4
        server.proc.send_signal(signal.SIGTERM)  # docker stop, systemd
        assert server.proc.wait(60) == 0
        server.until(lambda: not _alive(processes), "processes were left running", 15)
    finally:
        server.close()


def test_workers_stop_when_their_supervisor_is_killed(sqlite_url, redis_server, queue_prefix):
    # uvicorn's processes do not watch the supervisor: killed, it left them serving the port
    upgrade(sqlite_url)
    env = service_env(sqlite_url, redis_server, queue_prefix=queue_prefix)
    server = Serving(env, "--workers", "2")
    try:
        server.started(2)
        processes = server.descendants()
        assert len(processes) >= 2
        server.proc.kill()
        server.proc.wait(10)
        server.until(lambda: not _alive(processes), "processes outlived the supervisor", 20)
    finally:
        server.close()


_BREAK = """
import pidpole.api.main as main

def create_app(*args, **kwargs):
    raise RuntimeError("a broken start-up")

main.create_app = create_app
"""


def test_a_process_that_cannot_start_stops_the_server(sqlite_url, redis_server, queue_prefix,
                                                      tmp_path):  # fmt: skip
    # the app cannot be built in the server's processes (sitecustomize breaks it): the server
    # stops with uvicorn's start-up failure, 3, as one process does, not 0, and does not start
    # them again for ever
    (tmp_path / "sitecustomize.py").write_text(_BREAK)
    env = service_env(sqlite_url, redis_server, queue_prefix=queue_prefix)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    done = _serve(env, "--workers", "2", "--port", str(free_port()))
    assert done.returncode == 3, done.stderr[-2000:]
    assert "a broken start-up" in done.stderr


_HOLD = """
import sys
from pidpole.services import submission
with submission._admission(sys.argv[1], None):
    print("held", flush=True)
    sys.stdin.read()
"""


def _holding(url: str) -> subprocess.Popen[str]:
    """Another process in the admission of the keyless submissions of ``url``."""
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, url], cwd=ROOT, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)  # fmt: skip
    assert holder.stdout is not None
    with selectors.DefaultSelector() as ready:  # epoll: select() takes no fd above 1023
        ready.register(holder.stdout, selectors.EVENT_READ)
        assert ready.select(60), "the holder did not start"
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_sqlite_admissions_wait_for_another_process(sqlite_url):
    # another process in a key's admission: this one's waits until it is done, then goes on
    holder = _holding(sqlite_url)
    try:
        entered = threading.Event()

        def admit() -> None:
            with submission._admission(sqlite_url, None):
                entered.set()

        waiting = threading.Thread(target=admit)
        waiting.start()
        assert not entered.wait(1.0)  # held by the other process
        assert holder.stdin is not None
        holder.stdin.close()  # the other process leaves its admission and exits
        assert entered.wait(10)
        waiting.join(10)
        with submission._admission(sqlite_url, "another key"):  # its own lock file: free
            pass
    finally:
        holder.kill()
        holder.wait(10)


def test_an_admission_goes_on_without_a_lock_it_cannot_get(sqlite_url, monkeypatch):
    # a holder that never lets go (stopped, say) delays the others by LOCK_WAIT, then SQLite's
    # own wait decides; a file system without locks costs nothing
    monkeypatch.setattr(submission, "LOCK_WAIT", 0.5)
    holder = _holding(sqlite_url)
    try:
        t0 = time.monotonic()
        with submission._admission(sqlite_url, None):
            waited = time.monotonic() - t0
        assert 0.5 <= waited < 5
    finally:
        holder.kill()
        holder.wait(10)

    def no_locks(fd, operation):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(submission.fcntl, "flock", no_locks)
    t0 = time.monotonic()
    with submission._admission(sqlite_url, None):
        assert time.monotonic() - t0 < 0.5


def test_a_lock_file_beside_sqlite_files_only(tmp_path):
    assert submission._lock_file("postgresql://u@127.0.0.1/db", "") is None
    assert submission._lock_file("sqlite://", "") is None
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    for _ in range(2):  # one per admission, made again when removed
        fd = submission._lock_file(url, "k")
        assert fd is not None
        os.close(fd)
        name = f"jobs.db-admission-{hashlib.sha256(b'k').hexdigest()[:16]}"
        assert [p.name for p in tmp_path.iterdir()] == [name]
        (tmp_path / name).unlink()


def test_sigterm_leaves_no_process_behind(sqlite_url):
    # a fit started the fit process (and multiprocessing's resource tracker); on SIGTERM
    # (docker stop, systemd) uvicorn ends by raising the signal again, without exit handlers:
    # the app's shutdown itself must stop them (they were left running, parented to init)
    server = Serving(service_env(sqlite_url))
    try:
        server.started()
        log = (ROOT / "docs" / "examples" / "steptest.csv").read_bytes()
        answer = httpx.post(f"{server.base}/v1/identify", content=log, timeout=60,
                            params={"time": "time_s", "input": "CV", "output": "PV"},
                            headers={"content-type": "text/csv"})  # fmt: skip
        assert answer.status_code == 200, answer.text
        started = server.descendants()
        assert started  # the fit process at least
        server.proc.send_signal(signal.SIGTERM)
        server.proc.wait(30)
        server.until(lambda: not _alive(started), "processes were left running", 10)
    finally:
        server.close()
