"""The service benchmark stays runnable: a tiny run must finish and report its figures."""

import json
import subprocess
import sys
from pathlib import Path

from tests.helpers import require

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _require_redis(db: int, who: str) -> None:
    import redis

    try:
        redis.Redis.from_url(f"redis://127.0.0.1:6379/{db}", socket_connect_timeout=1).ping()
        up = True
    except Exception:
        up = False
    require(up, f"Redis not reachable at 127.0.0.1:6379 ({who} needs it)")


def test_service_benchmark_runs_at_small_size():
    _require_redis(14, "the service benchmark")
    bench = BENCH / "bench_service.py"
    out = subprocess.run(
        [
            sys.executable,
            str(bench),
            "--samples",
            "300000",
            "--shard-samples",
            "131072",
            "--burst",
            "10",
            "--concurrency",
            "5",
            "--repeats",
            "1",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    assert report["shards"] == 3 and report["submit_latency_median_ms"] > 0
    assert report["kernel_ceiling_2_over_1"] > 0 and 0 < report["reduction_share_of_work"] < 1


def test_submission_benchmark_runs_at_small_size():
    import redis

    _require_redis(13, "the submission benchmark")
    out = subprocess.run(
        [sys.executable, str(BENCH / "bench_submit.py"), "--requests", "10", "--clients", "2",
         "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    for part in ("one_client", "2_clients"):
        assert report[part]["post"]["median_ms"] > 0 and report[part]["ratio_median"] > 0
    # the benchmark leaves nothing behind in its Redis database
    left = redis.Redis(db=13)
    assert not list(left.scan_iter("bench-*")) and not list(
        left.scan_iter("_kombu.binding*.bench-*")
    )
