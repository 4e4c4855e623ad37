"""Benchmark of the controller evaluation: measures, robustness scan, exact-delay counts.

Run: ``.venv/bin/python benchmarks/bench_evaluation.py`` (``--help`` for sizes).

Three figures, each with a baseline measured in the same run (medians; ratios are what to
compare on a noisy machine):

1. one full ``evaluate`` (Padé-3 measures and the exact-delay block), against the same norms
   and margins computed with python-control (``norm`` x 7, ``stability_margins``; no time
   integrals, so the baseline does less work);
2. the robustness scan of one plant (19 levels x 1000 perturbed plants, Padé and exact), against
   a per-plant loop of ``numpy.roots`` on the Padé loop polynomial (Padé criterion only);
3. the exact-delay stability count of a 1e5-sample design (12 designs) against the Padé count.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import control
import numpy as np
from _timing import median_time

from pidpole_core import PRESETS, DesignConfig, evaluate, test_bench
from pidpole_core.analysis.loop import loop_polynomial
from pidpole_core.analysis.robustness import (
    DEFAULT_LEVELS,
    max_allowable_perturbation,
    perturbed_plants,
)
from pidpole_core.plants.plant import SOPTD
from pidpole_core.tuning.baselines import simc
from pidpole_core.tuning.pipeline import sample_shard
from pidpole_core.tuning.sampling import n_blocks


def _python_control_measures(plant, gains):
    num, den = control.pade(plant.L, 3)
    G = control.tf([plant.K], [1, 2 * plant.zeta / plant.T, 1 / plant.T**2]) * control.tf(num, den)
    C = control.tf([gains[2], gains[0], gains[1]], [1, 0])
    s = control.tf("s")
    S = control.feedback(1, C * G)
    T = control.feedback(C * G, 1)
    Sd = control.feedback(G, C)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        e = control.minreal(S / s, verbose=False)
        d = control.minreal(Sd / s, verbose=False)
        for sys_ in (e, d, T):
            control.norm(sys_, 2)
            control.norm(sys_, "inf", tol=1e-6)
        control.norm(S, "inf", tol=1e-6)
        control.stability_margins(C * G, returnall=True)


def _roots_scan(plant, gains, n_plants, seed):
    for i, d in enumerate(DEFAULT_LEVELS):
        L, T, z = perturbed_plants(plant, d, n_plants, seed, i)
        for a, b, c in zip(L, T, z, strict=True):
            lp = loop_polynomial(SOPTD(plant.K, a, b, c), 3)
            np.roots(lp.coefficients(*gains)[::-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--plants", type=int, default=1000)
    p.add_argument("--samples", type=int, default=100_000)
    p.add_argument("--roots-plants", type=int, default=100, help="per level, for the baseline")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    bench = test_bench()

    ev_times, pc_times = [], []
    for g in bench.values():
        gains = simc(g)
        evaluate(g, gains)  # warm up
        ev_times.append(median_time(lambda g=g, gains=gains: evaluate(g, gains), args.repeats))
        pc_times.append(median_time(lambda g=g, gains=gains: _python_control_measures(g, gains), 1))
    t_eval, t_pc = statistics.median(ev_times), statistics.median(pc_times)

    g = bench["G5"]
    gains = simc(g)
    t_scan = median_time(
        lambda: max_allowable_perturbation(g, gains, n_plants=args.plants), args.repeats
    )
    t_roots = median_time(lambda: _roots_scan(g, gains, args.roots_plants, 0), 1) * (
        args.plants / args.roots_plants
    )

    ratios = []
    blocks = n_blocks(args.samples)
    for name in ("G1", "G5", "G9"):
        cfg_p = DesignConfig(bench[name], args.samples, 1, PRESETS["published"])
        cfg_e = DesignConfig(bench[name], args.samples, 1, PRESETS["published"], stability="exact")
        tp = median_time(lambda c=cfg_p, b=blocks: sample_shard(c, 0, b), args.repeats)
        te = median_time(lambda c=cfg_e, b=blocks: sample_shard(c, 0, b), args.repeats)
        ratios.append((name, tp, te))
    report = {
        "evaluate_ms_median": 1e3 * t_eval,
        "python_control_ms_median": 1e3 * t_pc,
        "evaluate_speedup_vs_python_control": t_pc / t_eval,
        "robustness_scan_s": t_scan,
        "roots_loop_scan_s_scaled": t_roots,
        "robustness_speedup": t_roots / t_scan,
        "exact_over_pade_count": {n: te / tp for n, tp, te in ratios},
        "pade_count_s": {n: tp for n, tp, _ in ratios},
        "exact_count_s": {n: te for n, _, te in ratios},
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"evaluate (Padé-3 measures + exact block), median over G1..G9 of medians of "
        f"{args.repeats}:"
    )
    print(
        f"  pidpole {report['evaluate_ms_median']:7.1f} ms   python-control (norms and margins "
        f"only) {report['python_control_ms_median']:7.1f} ms   ratio "
        f"{report['evaluate_speedup_vs_python_control']:.1f}x"
    )
    print(f"robustness scan of G5 (19 levels x {args.plants} plants, Padé and exact):")
    print(
        f"  pidpole {t_scan:7.3f} s   numpy.roots per plant (scaled) {t_roots:7.2f} s   ratio "
        f"{report['robustness_speedup']:.0f}x"
    )
    print(f"stability count of a {args.samples:.0e}-sample design (12 designs):")
    for name, tp, te in ratios:
        print(f"  {name}: Padé {tp:6.3f} s   exact {te:6.3f} s   exact/Padé {te / tp:4.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
