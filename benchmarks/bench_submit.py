"""Benchmark: ``POST /v1/jobs`` against ``GET /healthz`` on a real server (issue 30, item 2).

Run: ``.venv/bin/python benchmarks/bench_submit.py`` (needs Redis on 127.0.0.1:6379; a private
database number and queue prefix; SQLite in a temporary directory).

A real ``pidpole serve`` process in Celery mode with no worker (a submission is the admission,
the insert of the job, its shards and their task rows, the commit and the publish) is measured
from this process: with one client, ``/healthz`` and ``POST /v1/jobs`` alternate, so the two
see the same machine; with ``--clients`` threads at once, each phase in turn. Printed: medians
and p99 of both and the ratios POST / healthz; the target is a median ratio <= 3.
``--workers 2`` serves both from two processes (``pidpole serve --workers``): with many
clients a submission, mostly Python, is bound by the one core a process runs it on.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import redis

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _timing import percentile, pidpole_server  # noqa: E402

BODY = {"plant": {"name": "G5"}, "samples": 200_000, "seed": 7, "preset": "published"}
DB = 13  # the private Redis database


def _timed(h: httpx.Client, method: str, path: str, **kw) -> float:
    t0 = time.perf_counter()
    r = h.request(method, path, **kw)
    dt = time.perf_counter() - t0
    if r.status_code not in (200, 202):
        raise SystemExit(f"{method} {path}: {r.status_code} {r.text[:200]}")
    return dt


def _warm(base: str) -> None:
    with httpx.Client(base_url=base, timeout=60) as h:
        for _ in range(5):
            _timed(h, "GET", "/healthz")
            _timed(h, "POST", "/v1/jobs", json=BODY)


def _stats(values: list[float]) -> dict[str, float]:
    return {"median_ms": 1e3 * statistics.median(values), "p99_ms": 1e3 * percentile(values, 0.99)}


def _measure(args: argparse.Namespace, broker: str, prefix: str, report: dict[str, object]) -> None:
    with pidpole_server("pidpole-submit-", broker, args.workers, queue_prefix=prefix,
                        max_active_jobs_per_key=10**6,
                        max_active_samples_per_key=10**15) as base:  # fmt: skip
        # warm: connections, statement caches, the producer's, in every server process (a
        # connection is one process's: one client would warm one of them)
        warm = [threading.Thread(target=_warm, args=(base,)) for _ in range(args.clients)]
        for t in warm:
            t.start()
        for t in warm:
            t.join()
        with httpx.Client(base_url=base, timeout=30) as h:
            health, post = [], []
            for _ in range(args.requests):
                health.append(_timed(h, "GET", "/healthz"))
                post.append(_timed(h, "POST", "/v1/jobs", json=BODY))
        one: dict[str, Any] = {"healthz": _stats(health), "post": _stats(post)}
        one["ratio_median"] = one["post"]["median_ms"] / one["healthz"]["median_ms"]
        one["ratio_p99"] = one["post"]["p99_ms"] / one["healthz"]["p99_ms"]
        report["one_client"] = one

        def burst(method: str, path: str, **kw) -> list[float]:
            out: list[float] = []
            lock = threading.Lock()
            per = max(1, args.requests // args.clients)

            def client() -> None:
                with httpx.Client(base_url=base, timeout=60) as h:
                    mine = [_timed(h, method, path, **kw) for _ in range(per)]
                with lock:
                    out.extend(mine)

            threads = [threading.Thread(target=client) for _ in range(args.clients)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            return out

        many: dict[str, Any] = {"healthz": _stats(burst("GET", "/healthz")),
                "post": _stats(burst("POST", "/v1/jobs", json=BODY))}  # fmt: skip
        many["ratio_median"] = many["post"]["median_ms"] / many["healthz"]["median_ms"]
        many["ratio_p99"] = many["post"]["p99_ms"] / many["healthz"]["p99_ms"]
        report[f"{args.clients}_clients"] = many


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=400, help="of each kind, one client (400)")
    ap.add_argument("--clients", type=int, default=20, help="concurrent clients (20)")
    ap.add_argument("--workers", type=int, default=1, help="server processes (1)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)

    prefix = f"bench-{uuid.uuid4().hex[:8]}-"
    broker = f"redis://127.0.0.1:6379/{DB}"
    report: dict[str, object] = {}
    try:
        _measure(args, broker, prefix, report)
    finally:  # the queues and their bindings, whatever happened
        r = redis.Redis(db=DB)
        for pattern in (f"{prefix}*", f"_kombu.binding*.{prefix}*"):
            for key in r.scan_iter(pattern):
                r.delete(key)
        r.close()
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for name, part in report.items():
            assert isinstance(part, dict)
            print(
                f"{name:>11}: healthz {part['healthz']['median_ms']:.2f} ms (p99 "
                f"{part['healthz']['p99_ms']:.2f}), POST /v1/jobs {part['post']['median_ms']:.2f} "
                f"ms (p99 {part['post']['p99_ms']:.2f}): ratio {part['ratio_median']:.2f} median, "
                f"{part['ratio_p99']:.2f} p99"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
