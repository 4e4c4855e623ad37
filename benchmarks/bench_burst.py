"""Benchmark: goodput of ``POST /v1/evaluate`` under a burst, and status reads meanwhile.

Run: ``.venv/bin/python benchmarks/bench_burst.py`` (``--help`` for sizes).

A real ``pidpole serve`` process (embedded mode, a throwaway SQLite file, the default two
computation slots and 2 s wait) is measured from this process. Phase 1: ``--few`` connections
(2) keep evaluates in flight for ``--seconds``; phase 2: ``--many`` (100) do. Goodput is the
evaluates answered 200 per 10 s; during phase 2 ``GET /v1/jobs/{id}`` and ``/healthz`` are
polled one at a time. Then a 199 000-row CSV log (4 MB, just under the row limit) to
``/v1/identify`` while ``/healthz`` is polled. Last (``--fleet-loops``, 1000), a synthetic
fleet's long CSV (``pidpole_core.fleet.synthetic``, 300 samples a loop: ~18 MB) to
``/v1/fleets`` while ``/healthz`` is polled: once on a server in Celery mode with no worker
(the upload, the parse in the fit pool, the submission of its pieces), then on the embedded
server for ``--seconds`` of the fleet's tuning in the API's own process. Printed: goodput of
both phases and their ratio (issue 26's target: phase 2 at least 50 % of phase 1), the reads'
median and p99 (target: p99 under 100 ms), the 503 count, and /healthz during the large
bodies and the fleet's run (target: within 100 ms).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _timing import percentile, pidpole_server  # noqa: E402

EVALUATE = {"plant": {"name": "G8"}, "gains": {"Kp": 0.3, "Ki": 0.05, "Kd": 0.5}}


def _burst(base: str, clients: int, seconds: float, poll: list[str]) -> dict[str, Any]:
    stop, codes, lock = threading.Event(), Counter[int](), threading.Lock()

    def load() -> None:
        with httpx.Client(base_url=base, timeout=60) as h:
            while not stop.is_set():
                try:
                    code = h.post("/v1/evaluate", json=EVALUATE).status_code
                except httpx.HTTPError:
                    code = 0
                with lock:
                    codes[code] += 1

    threads = [threading.Thread(target=load, daemon=True) for _ in range(clients)]
    for t in threads:
        t.start()
    time.sleep(1.0)  # let the load build up
    with lock:
        codes.clear()
    reads: dict[str, list[float]] = {p: [] for p in poll}
    t0 = time.perf_counter()
    with httpx.Client(base_url=base, timeout=30) as h:
        while time.perf_counter() - t0 < seconds:
            for path in poll:
                s = time.perf_counter()
                h.get(path).raise_for_status()
                reads[path].append(time.perf_counter() - s)
            if not poll:
                time.sleep(0.05)
    elapsed = time.perf_counter() - t0
    with lock:
        counted = dict(codes)
    stop.set()
    for t in threads:
        t.join(60)
    return {
        "goodput_per_10s": 10.0 * counted.get(200, 0) / elapsed,
        "answers": dict(sorted(counted.items())),
        "reads": {
            p: {
                "median_ms": 1e3 * statistics.median(v),
                "p99_ms": 1e3 * percentile(v, 0.99),
                "n": len(v),
            }
            for p, v in reads.items()
            if v
        },
    }


def _polled(base: str, work: Any, seconds: float | None = None) -> dict[str, Any]:
    """``/healthz`` every 10 ms while ``work()`` runs in a thread (then ``seconds`` more)."""
    health: list[float] = []
    done = threading.Event()
    answered: list[Any] = []

    def run() -> None:
        try:
            answered.append(work())
        finally:
            done.set()

    sender = threading.Thread(target=run, daemon=True)
    sender.start()
    t0 = time.perf_counter()
    with httpx.Client(base_url=base, timeout=30) as h:
        while not done.is_set() or (seconds and time.perf_counter() - t0 < seconds):
            s = time.perf_counter()
            h.get("/healthz").raise_for_status()
            health.append(time.perf_counter() - s)
            time.sleep(0.01)
    sender.join(600)
    return {
        "median_ms": 1e3 * statistics.median(health) if health else None,
        "p99_ms": 1e3 * percentile(health, 0.99) if health else None,
        "max_ms": 1e3 * max(health) if health else None,
        "n": len(health),
        "status": answered[0] if answered else None,
        "seconds": time.perf_counter() - t0,
    }


def _fleet(loops: int, seconds: float, extra: dict[str, Any]) -> dict[str, Any]:
    """/healthz while a fleet's CSV is posted (Celery mode, no worker), then while it runs
    (embedded mode, ``seconds`` of its tuning)."""
    import tempfile
    import uuid

    import redis

    from pidpole_core.fleet.synthetic import synthetic_fleet, write_long

    path = Path(tempfile.mkdtemp(prefix="pidpole-burst-fleet-")) / "fleet.csv"
    write_long(path, [d for d, _ in synthetic_fleet(loops, seed=7)], interleave=True)
    body = path.read_bytes()

    def post(base: str) -> Any:
        r = httpx.post(f"{base}/v1/fleets", params={"loop": "loop", "samples": 2000},
                       content=body, headers={"Content-Type": "text/csv"}, timeout=600)  # fmt: skip
        return r.status_code

    out: dict[str, Any] = {"loops": loops, "megabytes": len(body) / 1e6}
    prefix, db = f"bench-burst-{uuid.uuid4().hex[:8]}-", 11
    try:
        with pidpole_server("pidpole-bench-", f"redis://127.0.0.1:6379/{db}",
                            queue_prefix=prefix, **extra) as base:  # fmt: skip
            out["post_celery"] = _polled(base, lambda: post(base))
    finally:
        r = redis.Redis(db=db)
        for pattern in (f"{prefix}*", f"_kombu.binding*.{prefix}*"):
            for key in r.scan_iter(pattern):
                r.delete(key)
        r.close()
    with pidpole_server("pidpole-bench-", **extra) as base:
        out["post_and_run_embedded"] = _polled(base, lambda: post(base), seconds)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--few", type=int, default=2, help="connections of phase 1 (2)")
    ap.add_argument("--many", type=int, default=100, help="connections of phase 2 (100)")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each phase (10)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument(
        "--fit-processes", type=int, help="the server's PIDPOLE_FIT_PROCESSES (its default: 1)"
    )
    ap.add_argument("--large-only", action="store_true", help="only the large bodies' parts")
    ap.add_argument("--fleet-loops", type=int, default=1000, help="loops of the fleet (1000)")
    args = ap.parse_args(argv)

    extra = {} if args.fit_processes is None else {"fit_processes": args.fit_processes}
    empty: dict[str, Any] = {"goodput_per_10s": 0.0, "answers": {}, "reads": {}}
    with pidpole_server("pidpole-bench-", **extra) as base:
        httpx.post(f"{base}/v1/evaluate", json=EVALUATE, timeout=60).raise_for_status()
        job = httpx.post(
            f"{base}/v1/jobs", json={"plant": {"name": "G5"}, "samples": 2000}, timeout=60
        ).json()
        few = empty if args.large_only else _burst(base, args.few, args.seconds, [])
        many = empty if args.large_only else _burst(
            base, args.many, args.seconds, [f"/v1/jobs/{job['id']}", "/healthz"])  # fmt: skip
        # a large log just under the row limit: read, parsed and fitted off the event loop
        rows = "".join(
            f"{0.01 * k:.2f},{int(k >= 500)},{0.0 if k < 600 else 1 - 0.999 ** (k - 600):.6f}\n"
            for k in range(199_000)
        )
        big = ("t,u,y\n" + rows).encode()

        def post_big() -> Any:
            r = httpx.post(f"{base}/v1/identify", content=big,
                           headers={"Content-Type": "text/csv"}, timeout=120)  # fmt: skip
            return r.status_code

        large = _polled(base, post_big)
    fleet = _fleet(args.fleet_loops, args.seconds, extra) if args.fleet_loops else None

    report: dict[str, Any] = {
        "few": {"clients": args.few, **few},
        "many": {"clients": args.many, **many},
        "goodput_many_over_few": many["goodput_per_10s"] / max(few["goodput_per_10s"], 1e-9),
        "healthz_during_large_body": large,
        "fleet": fleet,
        "cpus": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"goodput, {args.few} connections:   {few['goodput_per_10s']:.0f} per 10 s "
          f"{few['answers']}")  # fmt: skip
    print(f"goodput, {args.many} connections: {many['goodput_per_10s']:.0f} per 10 s "
          f"{many['answers']} (503: every slot busy for 2 s, Retry-After)")  # fmt: skip
    print(f"ratio many / few: {report['goodput_many_over_few']:.2f} (target >= 0.5)")
    for path, r in many["reads"].items():
        print(f"{path} during the burst: median {r['median_ms']:.1f} ms, p99 {r['p99_ms']:.1f} ms "
              f"({r['n']} reads; target p99 < 100 ms)")  # fmt: skip
    hb = report["healthz_during_large_body"]
    print(
        f"/healthz while a 199 000-row log is identified: median {hb['median_ms']:.1f} ms, "
        f"p99 {hb['p99_ms']:.1f} ms, max {hb['max_ms']:.1f} ms ({hb['n']} reads)"
    )
    if fleet is not None:
        for name, what in (("post_celery", "posted (Celery mode, no worker)"),
                           ("post_and_run_embedded", "posted and run (embedded)")):  # fmt: skip
            f = fleet[name]
            print(
                f"/healthz while a {fleet['loops']}-loop fleet ({fleet['megabytes']:.1f} MB) is "
                f"{what}: median {f['median_ms']:.1f} ms, p99 {f['p99_ms']:.1f} ms, max "
                f"{f['max_ms']:.1f} ms ({f['n']} reads in {f['seconds']:.1f} s, {f['status']})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
