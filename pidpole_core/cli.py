"""Command line: ``pidpole design ...`` (and the service commands as they land).

Errors in the arguments exit with status 2 and one line on stderr; ``--json`` prints one
JSON document on stdout; long runs show a progress bar on stderr when it is a terminal.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

from .gains import FORMULAS, POLE_TYPES
from .pipeline import DEFAULT_KP_FROM, DesignResult, design
from .plant import SOPTD, test_bench
from .sampling import PRESETS, DesignSpace

__all__ = ["main"]


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse prints usage + message; we want one line
        raise UsageError(message)


def _add_plant_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant (a test-bench name, or K, L, T and zeta)")
    g.add_argument("--plant", metavar="NAME", help="test-bench plant G1..G9")
    g.add_argument("--K", type=float, help="gain factor K (G(0) = K T^2)")
    g.add_argument("--L", type=float, help="dead time L > 0")
    g.add_argument("--T", type=float, help="lag T > 0")
    g.add_argument("--zeta-ol", type=float, dest="zeta_ol", help="open-loop damping > 0")


def _plant_from_args(args: argparse.Namespace) -> SOPTD:
    explicit = {"K": args.K, "L": args.L, "T": args.T, "zeta": args.zeta_ol}
    given = [k for k, v in explicit.items() if v is not None]
    if args.plant is not None:
        if given:
            raise UsageError("give either --plant or --K/--L/--T/--zeta-ol, not both")
        bench = test_bench()
        if args.plant not in bench:
            raise UsageError(f"unknown plant {args.plant!r}; choose one of {', '.join(bench)}")
        return bench[args.plant]
    if len(given) != 4:
        missing = ", ".join(
            f"--{k if k != 'zeta' else 'zeta-ol'}" for k in explicit if k not in given
        )
        raise UsageError(
            f"a plant needs --plant NAME or all of --K --L --T --zeta-ol (missing {missing})"
        )
    try:
        return SOPTD(**explicit)
    except ValueError as exc:
        raise UsageError(f"invalid plant: {exc}") from None


def _csv(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def _range(name: str):
    def check(values: list[float]) -> tuple[float, float]:
        lo, hi = values
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise UsageError(f"--{name} bounds must be finite")
        return lo, hi

    return check


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pidpole",
        description="Robust PID tuning for SOPTD processes by dominant pole placement.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    d = sub.add_parser(
        "design",
        help="Monte Carlo robust PID design for one plant",
        description="Sample the design box, keep the stabilising gains, report the robust "
        "centroid per pole type.",
    )
    _add_plant_arguments(d)
    d.add_argument("--samples", type=int, default=100_000, help="Monte Carlo samples (100000)")
    d.add_argument("--seed", type=int, default=0, help="random seed (0)")
    d.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default="stated",
        help="design box: stated (m,zc,wc in [1,10]x[1,5]x[1,10]) or published "
        "(lower bounds 0); default stated",
    )
    for name, dest in (("m", "m"), ("zeta-cl", "zeta_cl"), ("omega-cl", "omega_cl")):
        d.add_argument(
            f"--{name}",
            dest=dest,
            nargs=2,
            type=float,
            metavar=("LO", "HI"),
            help=f"override the preset's {dest} range",
        )
    d.add_argument(
        "--pole-types",
        type=_csv,
        default=list(POLE_TYPES),
        help="comma-separated subset of complex,real,mixed",
    )
    d.add_argument(
        "--kp-from",
        type=_csv,
        default=list(DEFAULT_KP_FROM),
        help="comma-separated Kp expressions among s1..s(r+1),lsq (s1,s2,s3,s4)",
    )
    d.add_argument(
        "--formulas",
        choices=FORMULAS,
        default="derived",
        help="derived (default) or the paper's printed closed forms",
    )
    d.add_argument("--pade-order", type=int, default=3, help="design Padé order r (3)")
    d.add_argument(
        "--stability-pade-order",
        type=int,
        default=None,
        help="Padé order of the stability test (default: the design order)",
    )
    d.add_argument(
        "--shards",
        type=int,
        default=1,
        help="split sampling into N parts run in turn (the result does not change)",
    )
    d.add_argument("--random-state", type=int, default=0, help="seed of the clustering (0)")
    d.add_argument("--json", action="store_true", help="print the result as one JSON document")
    d.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    d.set_defaults(func=_cmd_design)
    return parser


def _format_table(result: DesignResult) -> str:
    doc = result.to_dict()
    cfg = result.config
    lines = [
        f"plant   {cfg.plant}",
        f"box     m {list(cfg.space.m)}  zeta_cl {list(cfg.space.zeta_cl)}  "
        f"omega_cl {list(cfg.space.omega_cl)}",
        f"samples {cfg.samples}  seed {cfg.seed}  Padé order {cfg.pade_order}  "
        f"formulas {cfg.formulas}",
        "",
        "stable samples per Kp expression",
        "  pole type " + "".join(f"{kf:>10}" for kf in cfg.kp_from),
    ]
    for pt in cfg.pole_types:
        lines.append(f"  {pt:<9} " + "".join(f"{doc['counts'][pt][kf]:>10}" for kf in cfg.kp_from))
    lines += [
        "",
        "robust gains (centroid of the selected expression's stable set)",
        f"  {'pole type':<9} {'expr':>5} {'Kp':>11} {'Ki':>11} {'Kd':>11} "
        f"{'n_stable':>9} {'med.dist':>10} {'modes':>5}",
    ]
    for pt in cfg.pole_types:
        r = doc["robust"][pt]
        if r is None:
            lines.append(f"  {pt:<9} {'-':>5}  no stabilising sample")
            continue
        lines.append(
            f"  {pt:<9} {doc['selected'][pt]:>5} {r['Kp']:>11.5g} {r['Ki']:>11.5g} "
            f"{r['Kd']:>11.5g} {r['n_stable']:>9} {r['median_distance']:>10.4g} "
            f"{len(r['modes']):>5}"
        )
    t = doc["timing"]
    lines += ["", f"time    sampling {t['sampling_s']:.3f}s  clustering {t['clustering_s']:.3f}s"]
    return "\n".join(lines)


def _cmd_design(args: argparse.Namespace) -> int:
    plant = _plant_from_args(args)
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    if args.shards < 1:
        raise UsageError(f"--shards must be >= 1, got {args.shards}")
    base = PRESETS[args.preset]
    try:
        space = DesignSpace(
            m=_range("m")(args.m) if args.m else base.m,
            zeta_cl=_range("zeta-cl")(args.zeta_cl) if args.zeta_cl else base.zeta_cl,
            omega_cl=_range("omega-cl")(args.omega_cl) if args.omega_cl else base.omega_cl,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None

    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=None, unit="block", file=sys.stderr, disable=None, leave=False, desc="sampling"
        )

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    try:
        result = design(
            plant,
            args.samples,
            args.seed,
            space=space,
            pole_types=args.pole_types,
            kp_from=args.kp_from,
            formulas=args.formulas,
            pade_order=args.pade_order,
            eval_pade_order=args.stability_pade_order,
            shards=args.shards,
            random_state=args.random_state,
            progress=progress,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=True))
    else:
        print(_format_table(result))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except UsageError as exc:
        print(f"pidpole: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pidpole: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
