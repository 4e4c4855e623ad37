"""The benchmark stays runnable: a tiny run must finish and report the same agreement."""

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_sampling.py"


def test_sampling_benchmark_runs_at_small_size():
    out = subprocess.run(
        [
            sys.executable,
            str(BENCH),
            "--samples",
            "20000",
            "--repeats",
            "1",
            "--eig-subset",
            "2000",
            "--roots-subset",
            "50",
            "--memory-samples",
            "70000",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["routh_equals_eig_on_subset"] is True
    assert report["designs"] == 12
    assert report["pipeline_s"] > 0 and report["memory_peak_rss_mb"] > 0
