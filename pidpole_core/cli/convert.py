"""``pidpole convert``: the controller in standard and series form, filtered, discrete."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..choices import DISCRETIZATIONS, TIME_UNITS
from ..implement.forms import convert
from ._args import UsageError, add_gains_argument, gains_from_args
from ._output import fmt, print_json


def add_commands(sub: Any) -> None:
    c = sub.add_parser(
        "convert",
        help="PID gains in standard/series form, with a derivative filter, in discrete time",
        description="Convert parallel gains (Kp, Ki per second, Kd in seconds) to the standard "
        "(ISA) and series forms, add a derivative filter Kd s/(Tf s + 1), and give the discrete "
        "coefficients and difference equations for a sample time (docs/method.md §18).",
    )
    add_gains_argument(c, required=True)
    f = c.add_mutually_exclusive_group()
    f.add_argument("--filter-n", type=float, metavar="N", help="derivative filter Tf = Td / N")
    f.add_argument("--filter-tf", type=float, metavar="TF", help="derivative filter Tf (s)")
    c.add_argument("--ts", type=float, metavar="TS", help="sample time (s): discrete coefficients")
    c.add_argument(
        "--discretization",
        choices=DISCRETIZATIONS,
        default="tustin",
        help="s -> z by tustin (default), backward or forward Euler",
    )
    c.add_argument("--units", choices=TIME_UNITS, default="s", help="report Ti, Td, Tf in s/min")
    c.add_argument(
        "--proportional-band", action="store_true", help="also give PB = 100/Kc (percent)"
    )
    c.add_argument("--json", action="store_true", help="print the result as one JSON document")
    c.set_defaults(func=cmd_convert)


def cmd_convert(args: argparse.Namespace) -> int:
    Kp, Ki, Kd = gains_from_args(args)
    try:
        doc = convert(
            Kp,
            Ki,
            Kd,
            N=args.filter_n,
            Tf=args.filter_tf,
            Ts=args.ts,
            method=args.discretization,
            units=args.units,
            proportional_band=args.proportional_band,
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None
    for warning in doc["warnings"]:
        text = warning.replace("filter_n or filter_tf", "--filter-n or --filter-tf")
        print(f"pidpole: warning: {text}", file=sys.stderr)
    if args.json:
        print_json(doc)
        return 0
    unit = args.units
    p, s = doc["parallel"], doc["standard"]
    print(f"parallel  Kp {fmt(p['Kp'])}   Ki {fmt(p['Ki'])}   Kd {fmt(p['Kd'])}")
    pb = f"   PB {fmt(s['PB'])} %" if "PB" in s else ""
    print(f"standard  Kc {fmt(s['Kc'])}   Ti {fmt(s['Ti'])} {unit}   Td {fmt(s['Td'])} {unit}{pb}")
    if doc["series"] is not None:
        r = doc["series"]
        print(f"series    Kc {fmt(r['Kc'])}   Ti {fmt(r['Ti'])} {unit}   Td {fmt(r['Td'])} {unit}")
    else:
        print(f"series    none: {doc['series_note']}")
    if doc["Tf"]:
        print(f"filter    Tf {fmt(doc['Tf'])} {unit}: Kp + Ki/s + Kd s/(Tf s + 1)")
    d = doc["discrete"]
    if d is not None:
        print(f"discrete  Ts {fmt(d['Ts'])} {unit}, {d['method']}: C(z) = (b0 + b1 z^-1 + b2 z^-2)"
              " / (1 + a1 z^-1 + a2 z^-2)")  # fmt: skip
        print("          b " + "  ".join(f"{v:.10g}" for v in d["b"]))
        print("          a " + "  ".join(f"{v:.10g}" for v in d["a"]))
        print(f"          {d['position']}")
        if d["velocity"]:
            print(f"          {d['velocity']}")
    return 0
