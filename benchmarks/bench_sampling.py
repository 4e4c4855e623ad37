"""Benchmark of the sampling pipeline (gains + stability, 12 designs) against its baselines.

Run: ``.venv/bin/python benchmarks/bench_sampling.py`` (``--help`` for sizes).

All methods decide stability of the same closed-loop polynomials in the same run:

* pidpole's sampling stage with the compiled kernel (``sample_shard``: the draws, gains and an
  unrolled Routh test per sample, the per-block counts, sums, positions and packed masks the
  reducer needs), on one core, and with ``--threads`` blocks side by side;
* the compiled kernel alone (gains and Routh test only) on the same samples drawn beforehand:
  issue 30's target is the stage within 1.15x of it; and the stage as a user's
  ``pidpole design`` meets it, in a fresh process (its ``sampling_cpu_s``: numba's start in
  the process, ~0.3 s, is in it);
* pidpole's numpy path (block-seeded sampling, coefficient matching, vectorised Routh), the
  reference the compiled kernel equals bit for bit (checked here too); issue 14's target is
  the compiled kernel at <= 0.4x of it;
* batched eigenvalues of companion matrices (``numpy.linalg.eigvals``) on the same gains;
* a per-sample ``numpy.roots`` loop.

The baselines run on a subset and are scaled to the full size (they are linear in it). The
machine is noisy: medians over repeats are quoted, and ratios are the figures to compare.
A second part runs a 1e7-sample design in a child process and reports its peak resident memory;
a third times the compiled kernel's first use in fresh processes, without and with its disk
cache (what the first run after an installation pays, and what every later process pays).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
from collections.abc import Callable

# one core, as the target says; must be set before numpy loads its BLAS
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np
from _timing import interleaved_times, median_time

from pidpole_core import PRESETS, DesignConfig, gains, test_bench
from pidpole_core.analysis.loop import loop_polynomial
from pidpole_core.analysis.stability import eigen_stable, routh_hurwitz
from pidpole_core.tuning.pipeline import compiled, sample_shard
from pidpole_core.tuning.pipeline.compiled import SUB_BLOCK
from pidpole_core.tuning.pipeline.kernel import _monic
from pidpole_core.tuning.sampling import block_samples, n_blocks


def _subset_polynomials(config: DesignConfig, n: int) -> np.ndarray:
    m, zc, wc = block_samples(config.box, config.seed, 0, config.samples)[:, :n]
    lp = loop_polynomial(config.plant, config.pade_order)
    polys = []
    for pt, kf in config.designs:
        Kp, Ki, Kd = gains(config.plant, m, zc, wc, pole_type=pt, kp_from=kf)
        polys.append(lp.coefficients(Kp, Ki, Kd))
    return np.concatenate(polys)


def _roots_loop(polys: np.ndarray) -> np.ndarray:
    out = np.empty(len(polys), dtype=bool)
    for i, c in enumerate(polys):
        out[i] = np.all(np.isfinite(c)) and bool(np.all(np.roots(c[::-1]).real < 0))
    return out


#: the child's own peak (VmHWM, per address space): ru_maxrss would keep the larger peak of
#: this process, which the child is spawned from
_HWM = (
    "def hwm():\n"
    "    for line in open('/proc/self/status'):\n"
    "        if line.startswith('VmHWM:'):\n"
    "            return int(line.split()[1])\n"
)


def _peak_memory(samples: int, plant: str) -> dict:
    code = (
        "import json, time\n" + _HWM + "from pidpole_core import design, test_bench\n"
        "t = time.perf_counter()\n"
        f"r = design(test_bench()[{plant!r}], {samples}, 1, preset='published')\n"
        "t = time.perf_counter() - t\n"
        "print(json.dumps({'seconds': t, 'maxrss_kb': hwm(), 'stable': sum(r.counts.values())}))\n"
    )
    base = subprocess.run(
        [sys.executable, "-c", _HWM + "import pidpole_core, sklearn.cluster\nprint(hwm())"],
        capture_output=True,
        text=True,
        check=True,
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    doc = json.loads(out.stdout)
    doc["baseline_rss_kb"] = int(base.stdout)
    return doc


def _kernel_alone(config: DesignConfig, sub: int | None = None) -> Callable[[], None]:
    """The compiled gains and Routh test of every design on samples drawn beforehand, into
    output arrays allocated once (``compiled.block_stability``'s kernels without its fresh
    arrays, whose page faults depend on the allocator's state): on whole blocks, as
    ``block_stability`` calls them, or on ``sub``-sample pieces, as the stage does (their
    outputs stay in cache)."""
    loop = _monic(loop_polynomial(config.plant, config.pade_order))
    specs = [
        np.ascontiguousarray(block_samples(config.box, config.seed, b, config.samples))
        for b in range(n_blocks(config.samples))
    ]
    module = compiled._module(config.pade_order, config.pade_order)
    kernels = [getattr(module, f"stability_{pt}") for pt in config.pole_types]
    n, c = sub or specs[0].shape[1], len(config.kp_from)
    stable, Kp, Ki, Kd = np.empty((c, n), bool), np.empty((c, n)), np.empty(n), np.empty(n)
    scratch = compiled._scratch(loop, n)
    stacked, lead = compiled._stack(loop), float(loop.leading)
    codes, lsq = compiled._codes(config.kp_from), compiled._lsq_scale(loop)

    def run() -> None:
        for x in specs:
            size = x.shape[1]
            for kernel in kernels:
                for s0 in range(0, size, n):
                    kernel(x, s0, min(n, size - s0), stacked, stacked, lead, codes, lsq, stable,
                           Kp, Ki, Kd, scratch)  # fmt: skip

    return run


def _cli_sampling(samples: int, plant: str, repeats: int) -> float:
    """Median ``sampling_cpu_s`` of ``pidpole design`` in fresh processes (kernels cached)."""
    out = []
    for _ in range(repeats):
        doc = subprocess.run(
            [sys.executable, "-m", "pidpole_core.cli", "design", "--plant", plant, "--preset",
             "published", "--samples", str(samples), "--json", "--no-progress"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        out.append(json.loads(doc)["timing"]["sampling_cpu_s"])
    return float(np.median(out))


def _first_use(plant: str) -> dict:
    """Seconds of the first compiled 1-block shard in a fresh process: with an empty kernel
    cache (compilation), then again (loaded from the cache)."""
    import tempfile

    code = (
        "import time\n"
        "from pidpole_core import PRESETS, DesignConfig, test_bench\n"
        "from pidpole_core.tuning.pipeline import sample_shard\n"
        f"c = DesignConfig(test_bench()[{plant!r}], 65536, 1, PRESETS['published'])\n"
        "t = time.perf_counter(); sample_shard(c, 0, 1, kernel='numba')\n"
        "print(time.perf_counter() - t)\n"
    )
    env = dict(os.environ, PIDPOLE_KERNEL_CACHE=tempfile.mkdtemp(prefix="pidpole-kcache-"))
    runs = [
        float(
            subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            ).stdout
        )
        for _ in range(2)
    ]
    return {"compile_s": runs[0], "cached_s": runs[1]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=1_000_000)
    p.add_argument("--plant", default="G9")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=2, help="threads of the threaded run (2)")
    p.add_argument("--eig-subset", type=int, default=20_000, help="samples for the eig baseline")
    p.add_argument("--roots-subset", type=int, default=1_000, help="samples for numpy.roots")
    p.add_argument("--memory-samples", type=int, default=10_000_000)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)

    config = DesignConfig(test_bench()[args.plant], args.samples, 1, PRESETS["published"])
    designs = len(config.designs)
    blocks = n_blocks(config.samples)
    numpy_result = sample_shard(config, 0, blocks, kernel="numpy")
    compiled_result = sample_shard(config, 0, blocks, kernel="numba")  # compiles or loads
    identical = all(
        np.array_equal(numpy_result.block_counts[k], compiled_result.block_counts[k])
        and np.array_equal(numpy_result.block_sums[k], compiled_result.block_sums[k])
        and all(map(np.array_equal, numpy_result.masks[k], compiled_result.masks[k]))
        for k in config.designs
    )
    t_numpy = median_time(lambda: sample_shard(config, 0, blocks, kernel="numpy"), args.repeats)
    kernel_alone, kernel_pieces = _kernel_alone(config), _kernel_alone(config, SUB_BLOCK)
    kernel_alone()
    kernel_pieces()
    # the stage and the kernel alone in turn, and their ratio round by round (the ratio is
    # the target's figure: interleaved, it does not drift with the machine's load)
    rounds = interleaved_times(
        {"stage": lambda: sample_shard(config, 0, blocks, kernel="numba"), "kernel": kernel_alone,
         "pieces": kernel_pieces},
        max(args.repeats, 3) * 3,
    )  # fmt: skip
    t_pipe, t_kernel = float(np.median(rounds["stage"])), float(np.median(rounds["kernel"]))
    t_pieces = float(np.median(rounds["pieces"]))
    ratios = np.divide(rounds["stage"], rounds["kernel"])
    ratio, ratio_lo, ratio_hi = (float(v) for v in np.percentile(ratios, [50, 10, 90]))
    over_pieces = float(np.median(np.divide(rounds["stage"], rounds["pieces"])))
    t_cli = _cli_sampling(args.samples, args.plant, 3)
    t_threads = median_time(
        lambda: sample_shard(config, 0, blocks, kernel="numba", threads=args.threads),
        args.repeats,
    )
    first_use = _first_use(args.plant)

    eig_n = min(args.eig_subset, args.samples)
    polys = _subset_polynomials(config, eig_n)
    t_eig = median_time(lambda: eigen_stable(polys), max(1, args.repeats // 2)) * (
        args.samples / eig_n
    )
    agree = bool(np.array_equal(routh_hurwitz(polys), eigen_stable(polys)))

    roots_n = min(args.roots_subset, eig_n)
    sub = polys.reshape(designs, eig_n, -1)[:, :roots_n].reshape(-1, polys.shape[-1])
    t_roots = median_time(lambda: _roots_loop(sub), 1) * (args.samples / roots_n)

    mem = _peak_memory(args.memory_samples, args.plant)
    report = {
        "samples": args.samples,
        "designs": designs,
        "plant": args.plant,
        "pipeline_s": t_pipe,
        "kernel_alone_s": t_kernel,
        "stage_over_kernel": ratio,
        "stage_over_kernel_p10_p90": [ratio_lo, ratio_hi],
        "kernel_in_sub_blocks_s": t_pieces,
        "stage_over_kernel_in_sub_blocks": over_pieces,
        "cli_sampling_cpu_s": t_cli,
        "cli_over_stage": t_cli / t_pipe,
        "numpy_path_s": t_numpy,
        "compiled_over_numpy": t_pipe / t_numpy,
        "compiled_identical_to_numpy": identical,
        "threads": args.threads,
        "threads_s": t_threads,
        "threads_speedup": t_pipe / t_threads,
        "first_use_compile_s": first_use["compile_s"],
        "first_use_cached_s": first_use["cached_s"],
        "eig_batched_s_scaled": t_eig,
        "roots_loop_s_scaled": t_roots,
        "speedup_vs_eig": t_eig / t_pipe,
        "speedup_vs_roots": t_roots / t_pipe,
        "ns_per_polynomial": t_pipe / (args.samples * designs) * 1e9,
        "routh_equals_eig_on_subset": agree,
        "memory_design_samples": args.memory_samples,
        "memory_design_s": mem["seconds"],
        "memory_peak_rss_mb": mem["maxrss_kb"] / 1024,
        "memory_import_rss_mb": mem["baseline_rss_kb"] / 1024,
        "self_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"sampling pipeline, {args.samples:.0e} samples x {designs} designs, plant "
        f"{args.plant}, one core (median of {args.repeats})"
    )
    print(
        f"  pidpole sampling stage   {t_pipe:8.3f} s   "
        f"({report['ns_per_polynomial']:.1f} ns per polynomial)"
    )
    print(
        f"  compiled kernel alone    {t_kernel:8.3f} s   stage / kernel alone {ratio:.2f}x "
        f"(target <= 1.15x; median of {len(ratios)} interleaved rounds, p10-p90 "
        f"{ratio_lo:.2f}-{ratio_hi:.2f}x)"
    )
    print(
        f"  the kernel on {SUB_BLOCK}-sample pieces, as the stage runs it  {t_pieces:.3f} s   "
        f"stage / it {over_pieces:.2f}x"
    )
    print(
        f"  'pidpole design' in a fresh process: sampling_cpu_s {t_cli:.3f} s, "
        f"{report['cli_over_stage']:.2f}x the stage (median of 3; numba's start is in it)"
    )
    print(
        f"  pidpole numpy path       {t_numpy:8.3f} s   compiled / numpy "
        f"{report['compiled_over_numpy']:.2f}x (target <= 0.4x); identical results: {identical}"
    )
    print(
        f"  compiled, {args.threads} threads     {t_threads:8.3f} s   "
        f"{report['threads_speedup']:.2f}x the one-thread time"
    )
    print(
        f"  compiled kernel's first use in a fresh process: {first_use['compile_s']:.1f} s "
        f"compiling (once per installation), {first_use['cached_s']:.2f} s from its cache"
    )
    print(f"  batched eigvals (scaled) {t_eig:8.3f} s   ratio {report['speedup_vs_eig']:7.1f}x")
    print(f"  numpy.roots loop (scaled){t_roots:8.1f} s   ratio {report['speedup_vs_roots']:7.0f}x")
    print(f"  Routh == eig on the {eig_n * designs} subset polynomials: {agree}")
    print(
        f"design of {args.memory_samples:.0e} samples: {mem['seconds']:.1f} s, peak RSS "
        f"{report['memory_peak_rss_mb']:.0f} MB (of which {report['memory_import_rss_mb']:.0f}"
        " MB is the interpreter with numpy/scikit-learn loaded)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
