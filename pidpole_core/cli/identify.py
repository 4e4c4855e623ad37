"""``pidpole identify`` (a model from logged data) and ``reduce`` (the half rule)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..plants.identification import Identification

from ..choices import STRUCTURES
from ..plants.halfrule import half_rule
from ._args import UsageError, add_output_arguments
from ._output import fmt, print_json


def add_commands(sub: Any) -> None:
    i = sub.add_parser(
        "identify",
        help="fit an SOPTD model (true delay) to logged input/output data",
        description="Fit K, L, T and zeta to a CSV log of time, input and output by nonlinear "
        "least squares on the model's response to the recorded input (docs/method.md §16). "
        "The first row names the columns.",
    )
    i.add_argument("data", metavar="DATA.csv", help="CSV file with a header row")
    i.add_argument("--time", default="t", metavar="COL", help="time column (t)")
    i.add_argument("--input", default="u", metavar="COL", help="input column (u)")
    i.add_argument("--output", default="y", metavar="COL", help="output column (y)")
    i.add_argument(
        "--structure",
        choices=STRUCTURES,
        default="auto",
        help="two real lags, an underdamped pair, or the better of both (auto)",
    )
    i.add_argument("--plot", metavar="FILE", help="draw data, fit and residuals (.png or .svg)")
    add_output_arguments(i)
    i.set_defaults(func=cmd_identify)

    r = sub.add_parser(
        "reduce",
        help="an SOPTD model of a higher-order plant (Skogestad's half rule)",
        description="Reduce num(s)/den(s) e^{-delay s} (descending coefficients) to an SOPTD "
        "model by the half rule (docs/method.md §17).",
    )
    r.add_argument("--num", nargs="+", type=float, required=True, help="numerator coefficients")
    r.add_argument("--den", nargs="+", type=float, required=True, help="denominator coefficients")
    r.add_argument("--delay", type=float, default=0.0, help="the plant's dead time (0)")
    add_output_arguments(r)
    r.set_defaults(func=cmd_reduce)


def _pm(value: float, se: float) -> str:
    return f"{fmt(value)} ± {se:.3g}"


def format_identification(res: Identification, source: str) -> str:
    g, se, fit = res.plant, res.stderr, res.fit
    lines = [
        f"data    {source}: {res.n} samples",
        f"model   {g}  ({res.structure})",
        f"        K {_pm(g.K, se['K'])}   L {_pm(g.L, se['L'])}   "
        f"T {_pm(g.T, se['T'])}   zeta {_pm(g.zeta, se['zeta'])}",
        f"        DC gain K T^2 {_pm(g.dc_gain, se['dc_gain'])}   "
        + "   ".join(f"{k} {fmt(v)}" for k, v in res.lags.items()),
        "        (± one standard error; 95 % intervals in --json)",
        f"offsets u0 {fmt(res.offsets['u0'])}   y0 {fmt(res.offsets['y0'])}",
        f"fit     NRMSE {fit['nrmse']:.2f} %   R² {fit['r2']:.5f}   "
        f"residual std {fit['residual_std']:.4g}",
    ]
    lines += [f"warning {w}" for w in res.warnings]
    return "\n".join(lines)


def cmd_identify(args: argparse.Namespace) -> int:
    from ..plants.identification import identify, read_csv

    try:
        t, u, y = read_csv(args.data, time=args.time, input=args.input, output=args.output)
    except OSError as exc:
        raise UsageError(f"{args.data}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise UsageError.of(exc, f"{args.data}: ") from None
    if args.plot:
        from ..figures import FORMATS

        if not args.plot.lower().endswith(FORMATS):
            raise UsageError(f"--plot must end in {' or '.join(FORMATS)}")
    try:
        res = identify(t, u, y, structure=args.structure)
    except ValueError as exc:
        raise UsageError.of(exc, f"{args.data}: ") from None
    if args.plot:
        from ..figures import plot_identification, save

        try:
            save(plot_identification(res, title=args.data), args.plot)
        except OSError as exc:
            raise UsageError(f"cannot write {args.plot}: {exc.strerror or exc}") from None
        print(f"pidpole: figure written to {args.plot}", file=sys.stderr)
    if args.json:
        print_json(res.to_dict())
    else:
        print(format_identification(res, args.data))
    return 0


def cmd_reduce(args: argparse.Namespace) -> int:
    if not all(math.isfinite(v) for v in (*args.num, *args.den)):
        raise UsageError("--num and --den must be finite numbers")
    try:
        res = half_rule((args.num, args.den), args.delay)
    except ValueError as exc:
        raise UsageError.of(exc) from None
    if args.json:
        print_json(res.to_dict())
        return 0
    g = res.plant
    print(f"model   {g}")
    print(f"        K {fmt(g.K)}   L {fmt(g.L)}   T {fmt(g.T)}   zeta {fmt(g.zeta)}")
    if res.lags:
        print(f"        lags {fmt(res.lags[0])}, {fmt(res.lags[1])}   delay {fmt(res.delay)}")
    for step in res.steps:
        print(f"step    {step}")
    return 0
