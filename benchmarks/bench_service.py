"""Benchmark of the distributed service (real Redis, real Celery worker processes).

Run: ``.venv/bin/python benchmarks/bench_service.py`` (needs Redis on 127.0.0.1:6379 and uses
a private database number and queue names; SQLite in a temporary directory).

1. submit latency: a burst of concurrent ``POST /v1/jobs`` against a live server (uvicorn),
   median and p99, while no worker consumes (submission = insert + publish);
2. a large job (default 1e7 samples) with a worker of concurrency 1 and of concurrency 2:
   wall time from submission to success, and the speedup;
3. overhead: the time the service records from submission to success with one (warm) worker
   process, minus the in-process ``design`` of the same job (measured in the same run), per
   job and per shard, against the cost of a 1e5-sample design.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import httpx
import redis
from service_fixtures import Worker, serve_live, service_env

from api.main import create_app
from pidpole_core import design, test_bench
from services.settings import Settings


def _serve(settings: Settings):
    return serve_live(create_app(settings, migrate=True))


async def _burst(base: str, n: int, concurrency: int) -> list[float]:
    sem = asyncio.Semaphore(concurrency)
    body = {"plant": {"name": "G5"}, "samples": 1000, "seed": 1}
    async with httpx.AsyncClient(base_url=base, timeout=60) as client:

        async def one():
            async with sem:
                t0 = time.perf_counter()
                r = await client.post("/v1/jobs", json=body)
                assert r.status_code == 202, r.text
                return time.perf_counter() - t0

        return await asyncio.gather(*(one() for _ in range(n)))


def _run_job(base: str, body: dict) -> tuple[float, dict]:
    t0 = time.perf_counter()
    jid = httpx.post(f"{base}/v1/jobs", json=body, timeout=60).json()["id"]
    while True:
        job = httpx.get(f"{base}/v1/jobs/{jid}", timeout=60).json()
        if job["status"] in ("succeeded", "failed"):
            break
        time.sleep(0.25)  # gentle polling: the server shares the 2 cores with the workers
    wall = time.perf_counter() - t0
    assert job["status"] == "succeeded", job
    return wall, job


def _server_seconds(job: dict) -> float:
    """Submission to success as the service recorded it (no polling granularity)."""
    from datetime import datetime

    created, finished = (datetime.fromisoformat(job[k]) for k in ("created_at", "finished_at"))
    return (finished - created).total_seconds()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--redis", default="redis://127.0.0.1:6379/14")
    p.add_argument("--burst", type=int, default=200)
    p.add_argument("--concurrency", type=int, default=20)
    p.add_argument("--samples", type=int, default=10_000_000)
    p.add_argument("--shard-samples", type=int, default=1_048_576)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="pidpole-bench-"))
    prefix = f"pidpole-bench-{uuid.uuid4().hex[:8]}-"
    settings = dict(
        database_url=f"sqlite:///{tmp / 'bench.db'}",
        broker_url=args.redis,
        queue_prefix=prefix,
        shard_samples=args.shard_samples,
        max_active_jobs_per_key=10**6,
    )
    server, thread, base = _serve(Settings(**settings))
    r = redis.Redis.from_url(args.redis)
    try:
        lat = asyncio.run(_burst(base, args.burst, args.concurrency))
        lat_sorted = sorted(lat)
        p99 = lat_sorted[min(len(lat) - 1, int(0.99 * len(lat)))]
        for key in r.scan_iter(f"{prefix}*"):  # drop the burst's queued shards
            r.delete(key)

        body = {"plant": {"name": "G9"}, "samples": args.samples, "seed": 1, "preset": "published"}
        design(test_bench()["G9"], 70_000, 1, preset="published")  # warm: imports, caches
        t0 = time.perf_counter()
        design(test_bench()["G9"], args.samples, 1, preset="published")
        in_process = time.perf_counter() - t0
        walls, recorded = {}, {}
        for conc in (1, 2):
            worker = Worker(service_env(**settings), concurrency=conc).start()
            try:
                # a warm worker, as in production: its children have finished importing
                for _ in range(conc):
                    _run_job(base, {**body, "samples": 65536})
                walls[conc], job = _run_job(base, body)
                recorded[conc] = _server_seconds(job)
            finally:
                worker.stop()
        n_shards = job["progress"]["total"]
    finally:
        server.should_exit = True
        thread.join(10)
        for key in r.scan_iter(f"*{prefix}*"):
            r.delete(key)

    t0 = time.perf_counter()
    design(test_bench()["G9"], 100_000, 1, preset="published")
    cost_1e5 = time.perf_counter() - t0
    overhead = recorded[1] - in_process
    report = {
        "submit_latency_median_ms": 1e3 * statistics.median(lat),
        "submit_latency_p99_ms": 1e3 * p99,
        "burst": args.burst,
        "concurrency": args.concurrency,
        "samples": args.samples,
        "shards": n_shards,
        "in_process_s": in_process,
        "celery_1_s": walls[1],
        "celery_2_s": walls[2],
        "speedup_2_over_1": walls[1] / walls[2],
        "server_side_1_s": recorded[1],
        "server_side_2_s": recorded[2],
        "server_side_speedup": recorded[1] / recorded[2],
        "overhead_per_job_s": overhead,
        "overhead_per_shard_s": overhead / n_shards,
        "cost_of_1e5_samples_s": cost_1e5,
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"submit latency, {args.burst} POSTs, {args.concurrency} concurrent: median "
        f"{report['submit_latency_median_ms']:.1f} ms, p99 {report['submit_latency_p99_ms']:.1f} ms"
    )
    print(
        f"{args.samples:.0e}-sample job ({n_shards} shards): in-process {in_process:.2f} s, "
        f"Celery concurrency 1 {walls[1]:.2f} s, concurrency 2 {walls[2]:.2f} s, "
        f"speedup {report['speedup_2_over_1']:.2f}x (client wall, polling every 0.25 s); as "
        f"recorded by the service {recorded[1]:.2f} s / {recorded[2]:.2f} s, "
        f"{report['server_side_speedup']:.2f}x"
    )
    print(
        f"overhead vs in-process (service-recorded time): {overhead:.2f} s per job, "
        f"{1e3 * overhead / n_shards:.0f} ms per shard; a 1e5-sample design costs {cost_1e5:.2f} s"
    )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
