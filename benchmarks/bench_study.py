"""Benchmark of a study (docs/method.md §12–15): in one process, with figures, on Celery.

Run: ``.venv/bin/python benchmarks/bench_study.py`` (the service part needs Redis on
127.0.0.1:6379 and uses a private database number and queue names; SQLite in a temporary
directory; ``--no-service`` skips it).

1. the default study (nine bench plants x 1e5 samples, all measures, rules, tests, cost; no
   figures) in this process: wall time, split into designs and analysis;
2. the report (every figure) of that study: its time as a fraction of the study's;
3. the same study through the service with a Celery worker of concurrency 1 and of
   concurrency 2 (report off): wall time from submission to success, and the speedup.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.service.helpers

from pidpole_core.studies.report import render_report
from pidpole_core.studies.runner import study


def _service_walls(plants, samples: int, redis_url: str) -> dict[int, float]:
    import httpx
    import redis

    from pidpole.api.main import create_app
    from pidpole.services.settings import Settings
    from tests.service.helpers import Worker, serve_live, service_env

    tmp = Path(tempfile.mkdtemp(prefix="pidpole-bench-study-"))
    prefix = f"pidpole-bench-{uuid.uuid4().hex[:8]}-"
    database_url = f"sqlite:///{tmp / 'bench.db'}"
    settings = Settings(
        database_url=database_url,
        broker_url=redis_url,
        queue_prefix=prefix,
        max_active_jobs_per_key=10**6,
    )
    server, thread, base = serve_live(create_app(settings, migrate=True))
    body = {"plants": [{"name": p} for p in plants], "samples": samples, "report": False}

    def run(doc: dict) -> float:
        t0 = time.perf_counter()
        sid = httpx.post(f"{base}/v1/studies", json=doc, timeout=60).json()["id"]
        while True:
            st = httpx.get(f"{base}/v1/studies/{sid}", timeout=60).json()
            if st["status"] in ("succeeded", "failed", "cancelled"):
                break
            time.sleep(0.25)
        assert st["status"] == "succeeded", st
        return time.perf_counter() - t0

    walls = {}
    try:
        for conc in (1, 2):
            env = service_env(database_url, redis_url, queue_prefix=prefix)
            worker = Worker(env, concurrency=conc).start()
            try:
                # warm worker processes (imports done), as long-lived workers are
                run({**body, "samples": 2000, "cost": False, "robustness_plants": 10})
                walls[conc] = run(body)
            finally:
                worker.stop()
    finally:
        server.should_exit = True
        thread.join(10)
        r = redis.Redis.from_url(redis_url)
        for key in r.scan_iter(f"*{prefix}*"):
            r.delete(key)
    return walls


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plants", default="G1,G2,G3,G4,G5,G6,G7,G8,G9")
    p.add_argument("--samples", type=int, default=100_000)
    p.add_argument("--redis", default="redis://127.0.0.1:6379/14")
    p.add_argument("--no-service", action="store_true", help="skip the Celery part")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    plants = [x.strip() for x in args.plants.split(",") if x.strip()]

    study(plants[:1], 2000, 0, robustness_plants=10, cost=False)  # warm: imports, caches
    # progress(message) is called as each step starts: a step lasts until the next call
    steps: dict[str, float] = {}
    current: dict[str, Any] = {"name": None, "since": time.perf_counter()}

    def mark(message: str | None) -> None:
        now = time.perf_counter()
        if current["name"] is not None:
            steps[current["name"]] = now - current["since"]
        current.update(name=message, since=now)

    t0 = time.perf_counter()
    result = study(plants, args.samples, 0, progress=mark)
    mark(None)
    in_process = time.perf_counter() - t0
    designs_s = sum(v for k, v in steps.items() if k.startswith("design "))
    t0 = time.perf_counter()
    html = render_report(result)
    figures = time.perf_counter() - t0
    report = {
        "plants": len(plants),
        "samples": args.samples,
        "in_process_s": in_process,
        "designs_s": designs_s,
        "analysis_s": in_process - designs_s,
        "report_s": figures,
        "report_over_study": figures / in_process,
        "report_bytes": len(html),
    }
    if not args.no_service:
        walls = _service_walls(plants, args.samples, args.redis)
        report |= {
            "celery_1_s": walls[1],
            "celery_2_s": walls[2],
            "speedup_2_over_1": walls[1] / walls[2],
            "celery_2_over_in_process": in_process / walls[2],
        }
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"study of {len(plants)} plants x {args.samples:.0e} samples in one process: "
        f"{in_process:.1f} s (designs {designs_s:.1f} s, analysis {report['analysis_s']:.1f} s)"
    )
    print(
        f"report with every figure: {figures:.1f} s = {report['report_over_study']:.2f}x the "
        f"study ({len(html) / 1e6:.1f} MB)"
    )
    if not args.no_service:
        print(
            f"Celery worker concurrency 1: {report['celery_1_s']:.1f} s, concurrency 2: "
            f"{report['celery_2_s']:.1f} s -> speedup {report['speedup_2_over_1']:.2f}x "
            f"({report['celery_2_over_in_process']:.2f}x the in-process study)"
        )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
