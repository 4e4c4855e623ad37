"""``pidpole serve --workers N``: several server processes on one port, admitting exactly.

A key's limits hold across processes by the database's lock; on SQLite the processes also
wait for each other on a lock file (``flock``) rather than in SQLite's busy-wait sleeps.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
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


def _serve(env: dict, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*PIDPOLE, "serve", *args], env=env, cwd=ROOT, capture_output=True,
                          text=True, timeout=60)  # fmt: skip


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


def _children(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in found.split()]


def _serving(pid: int) -> list[int]:
    """The server processes uvicorn started (its spawned children, not its resource tracker)."""
    out = []
    for child in _children(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmdline and b"resource_tracker" not in cmdline:
            out.append(child)
    return out


def test_two_processes_admit_a_keys_jobs_exactly(database_url, redis_server, queue_prefix):
    # 30 submissions at once over two processes, a limit of 8 active jobs: exactly 8 admitted
    # (no worker runs, so none finishes meanwhile), the others 429
    upgrade(database_url)
    env = service_env(database_url, redis_server, queue_prefix=queue_prefix,
                      max_active_jobs_per_key=8)  # fmt: skip
    port = free_port()
    server = subprocess.Popen([*PIDPOLE, "serve", "--port", str(port), "--workers", "2"],
                              env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE)  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while len(_serving(server.pid)) < 2 or not _answers(base):
            assert server.poll() is None, server.stderr.read().decode() if server.stderr else ""
            assert time.monotonic() < deadline, "the two processes did not start"
            time.sleep(0.2)
        time.sleep(1.0)  # both processes' start-ups done, not only the first's
        codes: Counter[int] = Counter()
        lock, go = threading.Lock(), threading.Barrier(30)

        def submit() -> None:
            with httpx.Client(base_url=base, timeout=60) as client:
                go.wait()
                code = client.post("/v1/jobs", json=BODY).status_code
            with lock:
                codes[code] += 1

        threads = [threading.Thread(target=submit) for _ in range(30)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(90)
        assert codes == Counter({202: 8, 429: 22})
        listed = httpx.get(f"{base}/v1/jobs", params={"limit": 100}, timeout=30).json()
        assert listed["total"] == 8
        assert len(_serving(server.pid)) == 2
    finally:
        server.terminate()
        server.wait(30)


def _answers(base: str) -> bool:
    try:
        return httpx.get(f"{base}/healthz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


_HOLD = """
import sys
from pidpole.services import submission
with submission._admission(sys.argv[1], None):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_sqlite_admissions_wait_for_another_process(sqlite_url):
    # another process in a key's admission: this one's waits until it is done, then goes on
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, sqlite_url], cwd=ROOT, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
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


def test_no_lock_file_beside_other_databases(tmp_path):
    assert submission._lock_file("postgresql://u@127.0.0.1/db", "") is None
    assert submission._lock_file("sqlite://", "") is None
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    fd = submission._lock_file(url, "k")
    assert fd is not None and submission._lock_file(url, "k") == fd  # opened once
    assert [p.name for p in tmp_path.iterdir()] == [
        f"jobs.db-admission-{hashlib.sha256(b'k').hexdigest()[:16]}"
    ]


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        for child in _children(todo.pop()):
            out.append(child)
            todo.append(child)
    return out


def test_sigterm_leaves_no_process_behind(sqlite_url):
    # a fit started the fit process (and multiprocessing's resource tracker); on SIGTERM
    # (docker stop, systemd) uvicorn ends by raising the signal again, without exit handlers:
    # the app's shutdown itself must stop them (they were left running, parented to init)
    port = free_port()
    server = subprocess.Popen([*PIDPOLE, "serve", "--port", str(port)], env=service_env(sqlite_url),
                              cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    started: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while not _answers(base):
            assert server.poll() is None and time.monotonic() < deadline, "did not start"
            time.sleep(0.2)
        log = (ROOT / "docs" / "examples" / "steptest.csv").read_bytes()
        answer = httpx.post(f"{base}/v1/identify", content=log, timeout=60,
                            params={"time": "time_s", "input": "CV", "output": "PV"},
                            headers={"content-type": "text/csv"})  # fmt: skip
        assert answer.status_code == 200, answer.text
        started += _descendants(server.pid)
        assert started  # the fit process at least
        server.send_signal(signal.SIGTERM)
        server.wait(30)
        deadline = time.monotonic() + 10
        while (alive := [p for p in started if Path(f"/proc/{p}").exists()]) and (
            time.monotonic() < deadline
        ):
            time.sleep(0.1)
        assert alive == []
    finally:
        if server.poll() is None:
            server.kill()
        for p in started:  # whatever the test found, never left running
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGKILL)
