"""Benchmark of a whole design and of the commands a user waits on (issue 14, parts 2 and 3).

Run: ``.venv/bin/python benchmarks/bench_design.py`` (``--help`` for sizes).

Every figure has its baseline measured in the same run (medians; ratios are what to compare
on a noisy machine):

1. a warm 1e5-sample design (the paper's setting) in a process that has the compiled kernels
   loaded, as a worker has, against the numpy path's sampling alone of the same design
   (target: at most 2x); the same design in a process that only has the numpy path; where the
   rest of the time goes (sampling, modality check, measures);
2. the modality check of one pole type (k-means k = 2..4 with 10 restarts and silhouettes on
   3000 points) against the scikit-learn calls it replaces, on the same points;
3. the iso-performance grids (3 pairs x 11 x 11, every measure), batched, against one
   ``evaluate`` per grid point;
4. the commands a user waits on, each in a fresh process (imports included).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from _timing import median_time

from pidpole_core import PRESETS, DesignConfig, design, evaluate, test_bench
from pidpole_core.analysis.robustness import PAIRS, iso_performance
from pidpole_core.plants.plant import SOPTD
from pidpole_core.tuning import sampling
from pidpole_core.tuning.centroid import centroid_from_summary, subsample_indices
from pidpole_core.tuning.pipeline import sample_shard
from pidpole_core.tuning.pipeline.compiled import warm_up
from pidpole_core.tuning.sampling import n_blocks

COMMANDS = {
    "pidpole --help": ["--help"],
    "design 1e5 samples": ["design", "--plant", "G5", "--samples", "1e5"],
    "robustness --iso": ["robustness", "--plant", "G5", "--gains", "0.5", "0.3", "0.2", "--iso"],
    "plot contours": ["plot", "contours", "--plant", "G5", "--gains", "0.5", "0.3", "0.2"],
    "compare": ["compare", "--plant", "G5"],
    "plot region": ["plot", "region", "--plant", "G5"],
}


def _sklearn_modality(sub: np.ndarray, random_state: int) -> list[float]:
    """The modality check as it was: scikit-learn's KMeans and silhouette_score."""
    from sklearn.cluster import KMeans
    from sklearn.metrics import silhouette_score
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        out = []
        for k in (2, 3, 4):
            labels = KMeans(n_clusters=k, n_init=10, random_state=random_state).fit(sub).labels_
            out.append(
                float(
                    silhouette_score(
                        sub, labels, sample_size=min(1000, len(sub)), random_state=random_state
                    )
                )
            )
    return out


def _per_point_iso(plant: SOPTD, gains, d: float, n: int) -> None:
    """The iso grids as they were computed: one evaluate per grid point."""
    nominal = {"L": plant.L, "T": plant.T, "zeta": plant.zeta}
    for a, b in PAIRS:
        for va in np.linspace(nominal[a] * (1 - d), nominal[a] * (1 + d), n):
            for vb in np.linspace(nominal[b] * (1 - d), nominal[b] * (1 + d), n):
                p = dict(nominal, **{a: va, b: vb})
                evaluate(SOPTD(plant.K, p["L"], p["T"], p["zeta"]), gains, exact=False)


def _design_parts(plant: SOPTD, samples: int, seed: int, repeats: int) -> dict[str, float]:
    """Median seconds of the design's sampling, modality checks and measures (wrapped)."""
    import pidpole_core.tuning.pipeline.reduction as reduction

    spent = {"centroid_from_summary": 0.0, "evaluate": 0.0}
    originals = {name: getattr(reduction, name) for name in spent}

    def timed(name):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return originals[name](*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t0

        return call

    for name in spent:
        setattr(reduction, name, timed(name))
    try:
        walls, samplings = [], []
        for _ in range(repeats):
            sampling._drawn.cache_clear()
            res = design(plant, samples, seed, preset="published")
            walls.append(res.timing["wall_s"])
            samplings.append(res.timing["sampling_cpu_s"])
    finally:
        for name, fn in originals.items():
            setattr(reduction, name, fn)
    return {
        "sampling_s": float(np.median(samplings)),
        "modality_s": spent["centroid_from_summary"] / repeats,
        "measures_s": spent["evaluate"] / repeats,
    }


def _numpy_only_design(plant: str, samples: int, repeats: int) -> float:
    """Median warm design in a fresh process that uses the numpy path only."""
    code = (
        "import time, statistics\n"
        "from pidpole_core import design, test_bench\n"
        "from pidpole_core.tuning import sampling\n"
        f"p = test_bench()[{plant!r}]\n"
        f"design(p, {samples}, 1, preset='published')\n"
        "ts = []\n"
        f"for _ in range({repeats}):\n"
        "    sampling._drawn.cache_clear()\n"
        "    t = time.perf_counter()\n"
        f"    design(p, {samples}, 1, preset='published')\n"
        "    ts.append(time.perf_counter() - t)\n"
        "print(statistics.median(ts))\n"
    )
    env = dict(os.environ, PIDPOLE_KERNEL="numpy")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout)


def _command_times(out_dir: str, repeats: int) -> dict[str, float]:
    exe = [sys.executable, "-m", "pidpole_core.cli"]
    times = {}
    for name, args in COMMANDS.items():
        argv = list(args)
        if args[0] == "plot":
            argv += ["--out", os.path.join(out_dir, f"{args[1]}.png")]
        if args[0] != "--help":
            argv.append("--no-progress")

        def run(argv=argv):
            subprocess.run(exe + argv, capture_output=True, check=True)

        times[name] = median_time(run, repeats)
    return times


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=100_000)
    p.add_argument("--plant", default="G9")
    p.add_argument("--repeats", type=int, default=9)
    p.add_argument("--grid", type=int, default=11, help="iso grid points per axis (11)")
    p.add_argument("--command-repeats", type=int, default=3)
    p.add_argument("--no-commands", action="store_true", help="skip part 4")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)

    plant = test_bench()[args.plant]
    config = DesignConfig(plant, args.samples, 1, PRESETS["published"])
    blocks = n_blocks(config.samples)
    warm_up()  # a warm worker's state: compiled kernels loaded
    sample_shard(config, 0, blocks, kernel="numba")
    for _ in range(3):
        result = design(plant, args.samples, 1, preset="published")
    # every repeat is a fresh design: no draws left over from the last one
    fresh = sampling._drawn.cache_clear
    t_numpy_sampling = median_time(
        lambda: (fresh(), sample_shard(config, 0, blocks, kernel="numpy")), args.repeats
    )
    t_design = median_time(
        lambda: (fresh(), design(plant, args.samples, 1, preset="published")), args.repeats
    )
    parts = _design_parts(plant, args.samples, 1, args.repeats)
    t_numpy_design = _numpy_only_design(args.plant, args.samples, args.repeats)

    # 2. one pole type's modality check, against scikit-learn on the same points
    pt, kf = next((pt, kf) for pt, kf in result.selected.items() if kf is not None)
    pts = result.points[pt, kf][:, 3:]
    centre, scale = pts.mean(axis=0), pts.std(axis=0)
    sub = pts[subsample_indices(len(pts), 1)]
    d2 = ((pts - centre) ** 2).sum(axis=1)

    def ours():
        return centroid_from_summary(len(pts), centre, d2, scale, sub, lambda: pts, random_state=1)

    t_ours = median_time(ours, args.repeats)
    z = (sub - centre) / scale
    t_sklearn = median_time(lambda: _sklearn_modality(z, 1), args.repeats)
    agree = bool(
        np.allclose(
            [ours()["modality"]["silhouette"][k] for k in ("2", "3", "4")],
            _sklearn_modality(z, 1),
            rtol=0,
            atol=1e-12,
        )
    )

    # 3. the iso grids, batched against one evaluate per point
    iso_plant, gains = test_bench()["G5"], (0.5, 0.3, 0.2)
    t_iso = median_time(lambda: iso_performance(iso_plant, gains, n=args.grid), 3)
    t_iso_points = median_time(lambda: _per_point_iso(iso_plant, gains, 0.5, args.grid), 1)

    commands = {}
    if not args.no_commands:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            commands = _command_times(tmp, args.command_repeats)

    report = {
        "samples": args.samples,
        "plant": args.plant,
        "design_s": t_design,
        "numpy_sampling_s": t_numpy_sampling,
        "design_over_numpy_sampling": t_design / t_numpy_sampling,
        "numpy_only_design_s": t_numpy_design,
        "numpy_only_design_over_numpy_sampling": t_numpy_design / t_numpy_sampling,
        **{f"design_{k}": v for k, v in parts.items()},
        "modality_s": t_ours,
        "modality_sklearn_s": t_sklearn,
        "modality_speedup": t_sklearn / t_ours,
        "modality_equals_sklearn": agree,
        "iso_grid": args.grid,
        "iso_s": t_iso,
        "iso_per_point_s": t_iso_points,
        "iso_speedup": t_iso_points / t_iso,
        "commands_s": commands,
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"design of {args.samples:.0e} samples, plant {args.plant}, one core, warm "
        f"(median of {args.repeats})"
    )
    print(
        f"  whole design, compiled kernels loaded {t_design * 1e3:7.1f} ms   "
        f"{report['design_over_numpy_sampling']:.2f}x the numpy path's sampling alone "
        f"({t_numpy_sampling * 1e3:.1f} ms; target <= 2x)"
    )
    print(
        f"  whole design, numpy path only         {t_numpy_design * 1e3:7.1f} ms   "
        f"{report['numpy_only_design_over_numpy_sampling']:.2f}x"
    )
    print(
        f"  of the warm design: sampling {parts['sampling_s'] * 1e3:.1f} ms, modality checks "
        f"{parts['modality_s'] * 1e3:.1f} ms, measures {parts['measures_s'] * 1e3:.1f} ms"
    )
    print(
        f"modality check of one pole type ({len(sub)} points): {t_ours * 1e3:.1f} ms; "
        f"scikit-learn's KMeans + silhouette_score {t_sklearn * 1e3:.1f} ms "
        f"({report['modality_speedup']:.1f}x); same silhouettes: {agree}"
    )
    cells = 3 * args.grid * args.grid
    print(
        f"iso grids ({cells} points, 13 measures): batched {t_iso:.2f} s; one evaluate per "
        f"point {t_iso_points:.2f} s ({report['iso_speedup']:.1f}x)"
    )
    if commands:
        print(f"commands, fresh process each (median of {args.command_repeats}):")
        for name, t in commands.items():
            print(f"  {name:<22} {t:6.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
