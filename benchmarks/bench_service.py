"""Benchmark of the distributed service (real Redis, real Celery worker processes).

Run: ``.venv/bin/python benchmarks/bench_service.py`` (needs Redis on 127.0.0.1:6379 and uses
a private database number and queue names; SQLite in a temporary directory).

1. submit latency: a burst of concurrent ``POST /v1/jobs`` against a live server (uvicorn),
   median and p99, while no worker consumes (submission = insert + publish);
2. a large job (default 1e7 samples) with a worker of concurrency 1 and of concurrency 2:
   time from submission to success as the service records it, and the speedup; against the
   ceiling of this machine measured in the same run: the bare sampling kernel in one process
   vs two processes at once (2 vCPUs here are not two whole cores);
3. overhead: the service-recorded time with one (warm) worker process minus the in-process
   ``design`` of the same job, per job and per shard, against the cost of a 1e5-sample design.

Each measurement is repeated ``--repeats`` times, interleaved (in-process, concurrency 1,
concurrency 2, kernel), and the medians are reported: this machine is noisy.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.service.helpers

import httpx
import redis

from pidpole.api.main import create_app
from pidpole.services.settings import Settings
from pidpole_core import design, test_bench
from tests.service.helpers import Worker, serve_live, service_env


def _serve(settings: Settings):
    return serve_live(create_app(settings, migrate=True))


async def _burst(base: str, n: int, concurrency: int) -> list[tuple[float, str]]:
    sem = asyncio.Semaphore(concurrency)
    body = {"plant": {"name": "G5"}, "samples": 1000, "seed": 1}
    async with httpx.AsyncClient(base_url=base, timeout=60) as client:

        async def one():
            async with sem:
                t0 = time.perf_counter()
                r = await client.post("/v1/jobs", json=body)
                assert r.status_code == 202, r.text
                return time.perf_counter() - t0, r.json()["id"]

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


def _orchestration(base: str, job: dict) -> float:
    """Seconds of a job (one worker process) not spent computing: its recorded time minus
    the compute time its own steps measured (shards, plan, summaries, final step). Unlike
    the difference to an in-process run, it does not mix two runs of a noisy machine."""
    timing = httpx.get(f"{base}/v1/jobs/{job['id']}/result", timeout=60).json()["timing"]
    return _server_seconds(job) - (timing["sampling_cpu_s"] + timing["reduction_cpu_s"])


def _kernel_block(blocks: int) -> float:
    from pidpole_core.tuning.pipeline import DesignConfig, sample_shard
    from pidpole_core.tuning.sampling import PRESETS

    cfg = DesignConfig(test_bench()["G9"], blocks * 65536, 1, PRESETS["published"])
    if blocks == 1:  # the warm-up: load the compiled kernel as a worker process does
        from pidpole_core.tuning.pipeline.compiled import warm_up

        warm_up()
    t0 = time.perf_counter()
    sample_shard(cfg, 0, blocks)
    return time.perf_counter() - t0


def _kernel_ceiling(shard_samples: int) -> dict[int, float]:
    """Seconds for one process to sample 4 shards, and for 2 processes to sample 4 each at
    once (so 2 x the work): the best speedup two workers can reach here."""
    import multiprocessing as mp

    blocks = 4 * max(1, shard_samples // 65536)
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_kernel_block, [1, 1])  # warm both
        t0 = time.perf_counter()
        pool.map(_kernel_block, [blocks])
        one = time.perf_counter() - t0
        t0 = time.perf_counter()
        pool.map(_kernel_block, [blocks, blocks])
        two = time.perf_counter() - t0
    return {1: one, 2: two / 2}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--redis", default="redis://127.0.0.1:6379/14")
    p.add_argument("--burst", type=int, default=200)
    p.add_argument("--concurrency", type=int, default=20)
    p.add_argument("--samples", type=int, default=10_000_000)
    p.add_argument("--shard-samples", type=int, default=1_048_576)
    p.add_argument("--repeats", type=int, default=3)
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
        burst = asyncio.run(_burst(base, args.burst, args.concurrency))
        lat = [seconds for seconds, _ in burst]
        lat_sorted = sorted(lat)
        p99 = lat_sorted[min(len(lat) - 1, int(0.99 * len(lat)))]
        with httpx.Client(base_url=base, timeout=60) as client:
            for _, job_id in burst:  # cancelled, so the recovery sweep leaves them alone
                client.delete(f"/v1/jobs/{job_id}")
        for key in r.scan_iter(f"{prefix}*"):  # and their queued shards dropped
            r.delete(key)

        body = {"plant": {"name": "G9"}, "samples": args.samples, "seed": 1, "preset": "published"}
        design(test_bench()["G9"], 70_000, 1, preset="published")  # warm: imports, caches
        runs: dict[str, list[float]] = {
            key: []
            for key in (
                *("in_process", "celery_1", "celery_2", "kernel_1", "kernel_2"),
                *("small_in_process", "small_celery_1", "orchestration_1", "small_orchestration_1"),
            )
        }
        reduce_share = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            design(test_bench()["G9"], args.samples, 1, preset="published")
            runs["in_process"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            design(test_bench()["G9"], 100_000, 1, preset="published")
            runs["small_in_process"].append(time.perf_counter() - t0)
            for conc in (1, 2):
                worker = Worker(service_env(**settings), concurrency=conc).start()
                try:
                    # a warm worker, as in production: its children have finished importing
                    for _ in range(conc):
                        _run_job(base, {**body, "samples": 65536})
                    _, job = _run_job(base, body)
                    runs[f"celery_{conc}"].append(_server_seconds(job))
                    if conc == 1:  # the fixed cost of a job: a small one, one shard
                        runs["orchestration_1"].append(_orchestration(base, job))
                        _, small = _run_job(base, {**body, "samples": 100_000})
                        runs["small_celery_1"].append(_server_seconds(small))
                        runs["small_orchestration_1"].append(_orchestration(base, small))
                finally:
                    worker.stop()
            for procs, seconds in _kernel_ceiling(args.shard_samples).items():
                runs[f"kernel_{procs}"].append(seconds)
            timing = httpx.get(f"{base}/v1/jobs/{job['id']}/result", timeout=60).json()["timing"]
            cpu = timing["sampling_cpu_s"] + timing["reduction_cpu_s"]
            reduce_share.append(timing["reduction_cpu_s"] / cpu)
        n_shards = job["progress"]["total"]
    finally:
        server.should_exit = True
        thread.join(10)
        for key in r.scan_iter(f"*{prefix}*"):
            r.delete(key)

    med = {k: statistics.median(v) for k, v in runs.items()}
    cost_1e5 = med["small_in_process"]
    overhead = med["celery_1"] - med["in_process"]
    fixed = med["small_celery_1"] - med["small_in_process"]
    ceiling = med["kernel_1"] / med["kernel_2"]
    speedup = med["celery_1"] / med["celery_2"]
    report = {
        "submit_latency_median_ms": 1e3 * statistics.median(lat),
        "submit_latency_p99_ms": 1e3 * p99,
        "burst": args.burst,
        "concurrency": args.concurrency,
        "samples": args.samples,
        "shards": n_shards,
        "repeats": args.repeats,
        "in_process_s": med["in_process"],
        "celery_1_s": med["celery_1"],
        "celery_2_s": med["celery_2"],
        "speedup_2_over_1": speedup,
        "kernel_ceiling_2_over_1": ceiling,
        "efficiency_vs_ceiling": speedup / ceiling,
        "reduction_share_of_work": statistics.median(reduce_share),
        "runs": runs,
        "overhead_per_job_s": overhead,
        "overhead_per_shard_s": overhead / n_shards,
        "sampling_per_shard_s": med["in_process"]
        * (1 - statistics.median(reduce_share))
        / n_shards,
        "overhead_small_job_s": fixed,
        "orchestration_per_job_s": med["orchestration_1"],
        "orchestration_per_shard_s": med["orchestration_1"] / n_shards,
        "orchestration_small_job_s": med["small_orchestration_1"],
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
        f"{args.samples:.0e}-sample job ({n_shards} shards), medians of {args.repeats}, as the "
        f"service records them: in-process {med['in_process']:.2f} s, Celery concurrency 1 "
        f"{med['celery_1']:.2f} s, concurrency 2 {med['celery_2']:.2f} s, speedup "
        f"{speedup:.2f}x; the bare kernel in 2 processes vs 1 (this machine's ceiling): "
        f"{ceiling:.2f}x, so {100 * speedup / ceiling:.0f} % of it; the reduction is "
        f"{100 * report['reduction_share_of_work']:.0f} % of the job's work"
    )
    print(
        f"overhead vs in-process (service-recorded time): {overhead:.2f} s for that job, "
        f"{1e3 * overhead / n_shards:.0f} ms per shard against "
        f"{1e3 * report['sampling_per_shard_s']:.0f} ms of sampling per shard; a 1e5-sample job "
        f"(1 shard): {1e3 * fixed:.0f} ms over the in-process design, which costs "
        f"{1e3 * cost_1e5:.0f} ms"
    )
    print(
        f"orchestration (recorded time minus the compute the job's steps measured, one worker "
        f"process): {report['orchestration_per_job_s']:.2f} s for that job = "
        f"{1e3 * report['orchestration_per_shard_s']:.0f} ms per shard; "
        f"{1e3 * report['orchestration_small_job_s']:.0f} ms for the 1e5-sample job"
    )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
