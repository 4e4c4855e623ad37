"""``pidpole metrics`` and ``robustness``: one controller's measures and perturbation scan."""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..implement.forms import filter_time
from ._args import (
    UsageError,
    add_gains_argument,
    add_output_arguments,
    add_plant_arguments,
    count,
    gains_from_args,
    plant_from_args,
)
from ._output import advance, fmt, print_json, progress_bar


def add_commands(sub: Any) -> None:
    m = sub.add_parser(
        "metrics",
        help="performance measures of given PID gains",
        description="Every measure of one controller (Padé loop and exact delay).",
    )
    add_plant_arguments(m)
    add_gains_argument(m, required=True)
    m.add_argument("--pade-order", type=count, default=3, help="Padé order of the measures (3)")
    f = m.add_mutually_exclusive_group()
    f.add_argument("--filter-n", type=float, metavar="N", help="derivative filter Tf = Td / N")
    f.add_argument("--filter-tf", type=float, metavar="TF", help="derivative filter Tf")
    m.add_argument(
        "--setpoint-weights",
        nargs=2,
        type=float,
        metavar=("B", "C"),
        default=(1.0, 1.0),
        help="2-DOF weights of the set-point in P and D (1 1): the set-point measures",
    )
    add_output_arguments(m)
    m.set_defaults(func=cmd_metrics)

    r = sub.add_parser(
        "robustness",
        help="maximum allowable plant perturbation of given gains",
        description="Perturb L, T and zeta together by +-d (5 % steps), "
        "N seeded plants per level; optionally iso-performance grids.",
    )
    add_plant_arguments(r)
    add_gains_argument(r, required=True)
    r.add_argument("--plants", type=count, default=1000, help="perturbed plants per level (1000)")
    r.add_argument("--seed", type=count, default=0, help="seed of the perturbations (0)")
    r.add_argument("--pade-order", type=count, default=3, help="Padé order of the test (3)")
    r.add_argument("--iso", action="store_true", help="also compute iso-performance grids")
    r.add_argument("--d", type=float, default=0.5, help="iso grid half-width as a fraction (0.5)")
    r.add_argument("--grid", type=count, default=11, help="iso grid points per axis (11)")
    r.add_argument(
        "--measure",
        dest="measure_iso",
        default="Ms",
        help="the measure whose iso grids the text output shows (Ms; --json has all)",
    )
    add_output_arguments(r)
    r.set_defaults(func=cmd_robustness)


def cmd_metrics(args: argparse.Namespace) -> int:
    from ..analysis.measures import MEASURE_KEYS, evaluate

    plant, gains = plant_from_args(args), gains_from_args(args)
    try:
        Tf = filter_time(gains[0], gains[2], args.filter_n, args.filter_tf)
        ev = evaluate(
            plant,
            gains,
            pade_order=args.pade_order,
            Tf=Tf,
            setpoint_weights=tuple(args.setpoint_weights),
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None
    doc = ev.to_dict()
    if args.json:
        print_json(doc)
        return 0
    print(f"plant   {plant}")
    filt = f"  (derivative filter Tf {ev.Tf:.6g})" if ev.Tf else ""
    print(f"gains   Kp {gains[0]:.6g}  Ki {gains[1]:.6g}  Kd {gains[2]:.6g}{filt}")
    exact = ev.exact or {}
    print(
        f"Padé-{ev.pade_order} loop stable: {fmt(ev.stable)};  exact-delay loop stable: "
        f"{fmt(exact.get('stable'))}"
    )
    print(f"  {'measure':<8} {'Padé-' + str(ev.pade_order):>12} {'exact':>12}  unit")
    for key in MEASURE_KEYS:
        value = exact.get(key, "")
        unit = MEASURE_UNITS.get(key, "")
        print(f"  {key:<8} {fmt(ev[key]):>12} {fmt(value) if value != '' else '':>12}  {unit}")
    return 0


#: what each measure is, and its unit, for the text output (t: the plant's time unit;
#: y: its output's unit)
MEASURE_UNITS = {
    **{f"J2{x}": "H2 norm" for x in "dune"}, **{f"Jinf{x}": "H-inf norm" for x in "dune"},
    "Gm": "ratio", "Pm": "degrees", "wgc": "rad / t", "Ms": "peak |S|", "Mt": "peak |T|",
    "u_kick": "u per unit set-point step",
    **{f"IAE_{x}": "y t" for x in ("sp", "ld")}, **{f"ISE_{x}": "y^2 t" for x in ("sp", "ld")},
    **{f"ITAE_{x}": "y t^2" for x in ("sp", "ld")},
}  # fmt: skip


def cmd_robustness(args: argparse.Namespace) -> int:
    from ..analysis.batch import ISO_MEASURES
    from ..analysis.robustness import iso_performance, max_allowable_perturbation

    plant, gains = plant_from_args(args), gains_from_args(args)
    if args.plants < 1:
        raise UsageError("--plants must be >= 1")
    if args.iso:  # checked before any work
        if not 0 < args.d < 1 or args.grid < 2:
            raise UsageError("--d must lie in (0, 1) and --grid be >= 2")
        if args.measure_iso not in ISO_MEASURES:
            raise UsageError(f"--measure must be one of {', '.join(ISO_MEASURES)}")
    try:
        doc = max_allowable_perturbation(
            plant, gains, n_plants=args.plants, seed=args.seed, pade_order=args.pade_order
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None
    if args.iso:
        bar = progress_bar(args, "iso-performance grids", "point")
        try:
            doc["iso"] = iso_performance(plant, gains, d=args.d, n=args.grid, progress=advance(bar))
        finally:
            if bar is not None:
                bar.close()
    if args.json:
        print_json(doc)
        return 0
    print(f"plant   {plant}")
    print(f"gains   Kp {gains[0]:.6g}  Ki {gains[1]:.6g}  Kd {gains[2]:.6g}")
    print(f"maximum allowable perturbation of L, T, zeta ({args.plants} plants per level):")
    print(
        f"  Padé-{args.pade_order}: {100 * doc['pade']['max_allowable']:.0f} %   "
        f"exact delay: {100 * doc['exact']['max_allowable']:.0f} %"
    )
    print("  level   stable (Padé)   stable (exact)")
    for d, fp, fe in zip(
        doc["levels"], doc["pade"]["stable_fraction"], doc["exact"]["stable_fraction"], strict=True
    ):
        print(f"  {100 * d:4.0f} %   {100 * fp:10.1f} %   {100 * fe:10.1f} %")
    if args.iso:
        print(format_iso(doc["iso"], args.measure_iso))
    return 0


def format_iso(iso: dict[str, Any], measure: str) -> str:
    """The iso-performance grid of ``measure`` for each parameter pair, as text tables (rows:
    the second parameter, columns: the first; "-" where the loop is unstable)."""
    lines = [f"iso-performance grids of {measure} (rows: 2nd parameter; '-': unstable; "
             "--json has every measure):"]  # fmt: skip
    for pair in iso["pairs"].values():
        x, y = pair["x"], pair["y"]
        xs, ys = pair[x], pair[y]
        grid, stable = pair["grids"][measure], pair["grids"]["stable"]
        lines.append(f"  {y} \\ {x}  " + " ".join(f"{v:>7.3g}" for v in xs))
        for j, yv in enumerate(ys):
            cells = [
                f"{grid[j][i]:>7.3g}" if stable[j][i] and math.isfinite(grid[j][i]) else "      -"
                for i in range(len(xs))
            ]
            lines.append(f"  {yv:>{len(y) + len(x) + 4}.3g} " + " ".join(cells))
    return "\n".join(lines)
