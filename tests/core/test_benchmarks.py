"""The benchmark stays runnable: a tiny run must finish and report the same agreement."""

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_sampling.py"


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


def test_evaluation_benchmark_runs_at_small_size():
    bench = BENCH.parent / "bench_evaluation.py"
    out = subprocess.run(
        [
            sys.executable,
            str(bench),
            "--repeats",
            "1",
            "--plants",
            "50",
            "--samples",
            "5000",
            "--roots-plants",
            "5",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["evaluate_ms_median"] > 0 and set(report["exact_over_pade_count"]) == {
        "G1",
        "G5",
        "G9",
    }


def test_study_benchmark_runs_at_small_size():
    bench = BENCH.parent / "bench_study.py"
    out = subprocess.run(
        [sys.executable, str(bench), "--plants", "G2,G5", "--samples", "2000", "--no-service",
         "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    assert report["plants"] == 2 and report["report_s"] > 0
    assert 0 < report["designs_s"] < report["in_process_s"]


def test_design_benchmark_runs_at_small_size():
    bench = BENCH.parent / "bench_design.py"
    out = subprocess.run(
        [sys.executable, str(bench), "--samples", "20000", "--repeats", "1", "--grid", "3",
         "--command-repeats", "1", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["modality_equals_sklearn"] is True
    assert report["design_s"] > 0 and report["iso_s"] > 0
    assert set(report["commands_s"]) >= {"pidpole --help", "robustness --iso", "compare"}
