"""``pidpole certify``: a PID controller proven over a box of plants, with the exact delay."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from ..choices import BOX_SCALES, PRESET_NAMES
from ._args import UsageError, add_plant_arguments, count, plant_from_args, say_scale_note
from ._output import fmt, print_json

#: the region's flags, by parameter
RANGES = {"K": "--K-range", "L": "--L-range", "T": "--T-range", "zeta": "--zeta-range"}


def add_commands(sub: Any) -> None:
    c = sub.add_parser(
        "certify",
        help="a PID controller certified over a box of plants (true delay)",
        description="Design a PID controller for every plant of a region (a box of K, L, T, "
        "zeta, or an identified model's 95 %% intervals) and prove it: closed-loop stable with "
        "the exact delay and |S(jw)| below a bound for every plant and frequency "
        "(docs/method.md §21). Candidates come from dominant pole placement of the nominal "
        "plant, ranked by their worst case over the region and refined.",
    )
    add_plant_arguments(c)
    r = c.add_argument_group("region (a missing range is the nominal value)")
    for name, flag in RANGES.items():
        r.add_argument(flag, dest=f"{name}_range", nargs=2, type=float, metavar=("LO", "HI"),
                       help=f"the range of {name}")  # fmt: skip
    r.add_argument(
        "--region",
        choices=("ci95",),
        help="ci95: the box enclosing the 95 %% intervals of the --model's parameters",
    )
    t = c.add_argument_group("targets")
    t.add_argument("--max-ms", type=float, metavar="MS", help="bound on |S| to certify (> 1)")
    t.add_argument(
        "--max-mks",
        type=float,
        metavar="X",
        help="bound on |C S| (noise to the actuator); needs --filter-n or --filter-tf",
    )
    f = t.add_mutually_exclusive_group()
    f.add_argument("--filter-n", type=float, metavar="N", help="derivative filter Tf = Td / N")
    f.add_argument("--filter-tf", type=float, metavar="TF", help="derivative filter Tf")
    t.add_argument(
        "--objective",
        choices=("robust", "target"),
        help="robust: the least worst-case Ms at the method's integral gain (default without "
        "--max-ms); target: the least nominal load IAE within --max-ms (default with it)",
    )
    t.add_argument("--min-ki", type=float, metavar="KI", help="robust: keep Ki at least this")
    t.add_argument("--gap", type=float, default=0.01, help="relative gap of the bound (0.01)")
    d = c.add_argument_group("the nominal design (the candidates)")
    d.add_argument("--samples", type=count, default=20_000, help="Monte Carlo samples (20000)")
    d.add_argument("--seed", type=count, default=0, help="random seed (0)")
    d.add_argument("--preset", choices=PRESET_NAMES, default="published", help="(published)")
    d.add_argument("--box-scale", choices=BOX_SCALES, default="plant", help="(plant)")
    c.add_argument("--json", action="store_true", help="print the result as one JSON document")
    c.set_defaults(func=cmd_certify)


def _region(args: argparse.Namespace, plant: Any) -> Any:
    from ..certify import Region

    given = {n: getattr(args, f"{n}_range") for n in RANGES}
    if args.region == "ci95":
        if args.model is None:
            raise UsageError("--region ci95 needs --model (an identify document)")
        if any(v is not None for v in given.values()):
            raise UsageError("give --region ci95 or --K-range/--L-range/..., not both")
        with open(args.model, encoding="utf-8") as fh:
            doc = json.load(fh)
        try:
            return Region.from_intervals(doc["structure"], doc["ci95"])
        except KeyError as exc:
            raise UsageError(f"--model {args.model}: no 95 % intervals ({exc})") from None
        except ValueError as exc:
            raise UsageError.of(exc, f"--model {args.model}: ") from None
    if all(v is None for v in given.values()):
        raise UsageError(
            "give the region: --K-range/--L-range/--T-range/--zeta-range, or --region ci95"
        )
    try:
        return Region.of(plant, **given)
    except ValueError as exc:
        raise UsageError.of(exc) from None


def cmd_certify(args: argparse.Namespace) -> int:
    from ..certify import certify

    plant = plant_from_args(args)
    region = _region(args, plant)
    if not region.contains(plant):
        raise UsageError("the region must contain the nominal plant (its K, L, T, zeta)")
    for flag, v in (("--max-ms", args.max_ms), ("--max-mks", args.max_mks), ("--gap", args.gap)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UsageError(f"{flag} must be a finite number > 0")
    if args.max_mks is not None and args.filter_n is None and args.filter_tf is None:
        raise UsageError("--max-mks needs a derivative filter: --filter-n N or --filter-tf TF")
    say_scale_note(plant, args.box_scale)
    print("pidpole: certifying over the region (candidates, refinement, proof)", file=sys.stderr)
    try:
        result = certify(
            plant,
            region,
            max_ms=args.max_ms,
            max_mks=args.max_mks,
            filter_n=args.filter_n,
            filter_tf=args.filter_tf,
            objective=args.objective,
            min_ki=args.min_ki,
            samples=args.samples,
            seed=args.seed,
            preset=args.preset,
            box_scale=args.box_scale,
            gap=args.gap,
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None
    doc = result.to_dict()
    if args.json:
        print_json(doc)
    else:
        print(format_certification(doc))
    return 0


def format_certification(doc: dict[str, Any]) -> str:
    g, st, n = doc["gains"], doc["standard"] or {}, doc["nominal"]
    region = "  ".join(f"{k} [{fmt(lo)}, {fmt(hi)}]" for k, (lo, hi) in doc["region"].items())
    bound = doc["ms_upper_bound"]
    verdict = "CERTIFIED" if doc["certified"] else "NOT CERTIFIED"
    lines = [
        f"{verdict}: every plant of the region is stable with the true delay"
        + (f" and Ms <= {fmt(bound)}" if bound is not None else "")
        if doc["stable_region"]
        else f"{verdict}: stability over the region is not proven",
        f"region  {region}",
        f"gains   Kp {fmt(g['Kp'])}  Ki {fmt(g['Ki'])}  Kd {fmt(g['Kd'])}   "
        f"(Kc {fmt(st.get('Kc'))}, Ti {fmt(st.get('Ti'))}, Td {fmt(st.get('Td'))})"
        + (f"   filter Tf {fmt(doc['filter']['Tf'])}" if doc["filter"] else ""),
        f"bound   Ms in [{fmt(doc['ms_worst_found'])}, {fmt(bound)}] over the region (worst found "
        f"at K {fmt(doc['worst_plant']['K'])}, L {fmt(doc['worst_plant']['L'])}, T "
        f"{fmt(doc['worst_plant']['T'])}, zeta {fmt(doc['worst_plant']['zeta'])}; gap "
        f"{100 * doc['method']['gap']:.2g} %, {doc['method']['boxes']} boxes)",
    ]
    if doc["max_ms"] is not None:
        lines.append(
            f"target  Ms <= {fmt(doc['max_ms'])}: {'met' if doc['certified'] else 'NOT met'}"
        )
    if doc["mks_upper_bound"] is not None:
        lines.append(
            f"        |C S| <= {fmt(doc['mks_upper_bound'])} (target {fmt(doc['max_mks'])})"
        )
    if "largest_certified_shrink" in doc:
        lines.append(
            f"        the region shrunk about the nominal plant to "
            f"{100 * doc['largest_certified_shrink']:.0f} % admits a certificate for this "
            "controller"
        )
    lines += [
        f"nominal Ms {fmt(n['Ms'])}  Pm {fmt(n['Pm'])} deg  Gm {fmt(n['Gm'])}  "
        f"load IAE {fmt(n['IAE_ld'])}",
        "",
        "beside the classical rules over the same region (proven worst-case Ms, nominal load IAE)",
    ]
    rows = [("certified", doc["ms_upper_bound"], n["IAE_ld"])]
    for name, c in doc["classical"].items():
        if c.get("gains") is not None:
            rows.append((name, c["ms_upper_bound"], c["nominal_IAE_ld"]))
    for name, ms, iae in rows:
        bound = f"Ms <= {fmt(ms):>10}" if ms is not None else f"{'no proven bound':>16}"
        lines.append(f"  {name:<10} {bound}   load IAE {fmt(iae):>10}")
    lines.append(f"time    {doc['timing']['total_s']:.2f} s ({doc['candidates']['n']} candidates)")
    return "\n".join(lines)
