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

from .baselines import baseline_gains
from .gains import FORMULAS, POLE_TYPES
from .measures import MEASURE_KEYS, evaluate
from .pipeline import DEFAULT_KP_FROM, STABILITY_MODES, DesignResult, design
from .plant import SOPTD, test_bench
from .robustness import ISO_MEASURES, iso_performance, max_allowable_perturbation
from .sampling import PRESETS, DesignSpace
from .serialize import jsonable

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


def _add_sampling_arguments(g, samples_help: str, preset: str, preset_help: str) -> None:
    """--samples, --seed, --preset and --pole-types, shared by design and study."""
    g.add_argument("--samples", type=int, default=100_000, help=samples_help)
    g.add_argument("--seed", type=int, default=0, help="random seed (0)")
    g.add_argument("--preset", choices=sorted(PRESETS), default=preset, help=preset_help)
    g.add_argument(
        "--pole-types",
        type=_csv,
        default=list(POLE_TYPES),
        help="comma-separated subset of complex,real,mixed",
    )


def _add_design_arguments(d: argparse.ArgumentParser) -> None:
    g = d.add_argument_group("design")
    _add_sampling_arguments(
        g,
        "Monte Carlo samples (100000)",
        "stated",
        "design box: stated (m,zc,wc in [1,10]x[1,5]x[1,10]) or published "
        "(lower bounds 0); default stated",
    )
    for name, dest in (("m", "m"), ("zeta-cl", "zeta_cl"), ("omega-cl", "omega_cl")):
        g.add_argument(
            f"--{name}",
            dest=dest,
            nargs=2,
            type=float,
            metavar=("LO", "HI"),
            help=f"override the preset's {dest} range",
        )
    g.add_argument(
        "--kp-from",
        type=_csv,
        default=list(DEFAULT_KP_FROM),
        help="comma-separated Kp expressions among s1..s(r+1),lsq (s1,s2,s3,s4)",
    )
    g.add_argument(
        "--formulas",
        choices=FORMULAS,
        default="derived",
        help="derived (default) or the paper's printed closed forms",
    )
    g.add_argument("--pade-order", type=int, default=3, help="design Padé order r (3)")
    g.add_argument(
        "--stability",
        choices=STABILITY_MODES,
        default="pade",
        help="count stable samples with the Padé loop (default) or the exact delay",
    )
    g.add_argument(
        "--stability-pade-order",
        type=int,
        default=None,
        help="Padé order of the stability test (default: the design order)",
    )
    g.add_argument(
        "--shards",
        type=int,
        default=1,
        help="split sampling into N parts run in turn (the result does not change)",
    )
    g.add_argument("--random-state", type=int, default=0, help="seed of the clustering (0)")


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")


def _add_gains_argument(p: argparse.ArgumentParser, required: bool) -> None:
    p.add_argument(
        "--gains",
        nargs=3,
        type=float,
        metavar=("KP", "KI", "KD"),
        required=required,
        help="parallel PID gains Kp Ki Kd",
    )


def _gains_from_args(args: argparse.Namespace) -> tuple[float, float, float]:
    if args.gains is None:
        raise UsageError("--gains KP KI KD is required here")
    if not all(math.isfinite(g) for g in args.gains):
        raise UsageError("--gains must be finite numbers")
    return tuple(args.gains)


def _progress_bar(args: argparse.Namespace, desc: str, unit: str):
    if getattr(args, "no_progress", False):
        return None
    from tqdm import tqdm

    return tqdm(total=None, unit=unit, file=sys.stderr, disable=None, leave=False, desc=desc)


def _print_json(doc) -> None:
    print(json.dumps(jsonable(doc), allow_nan=False))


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
    _add_design_arguments(d)
    _add_output_arguments(d)
    d.set_defaults(func=_cmd_design)

    m = sub.add_parser(
        "metrics",
        help="performance measures of given PID gains",
        description="Every measure of one controller (Padé loop and exact delay).",
    )
    _add_plant_arguments(m)
    _add_gains_argument(m, required=True)
    m.add_argument("--pade-order", type=int, default=3, help="Padé order of the measures (3)")
    _add_output_arguments(m)
    m.set_defaults(func=_cmd_metrics)

    r = sub.add_parser(
        "robustness",
        help="maximum allowable plant perturbation of given gains",
        description="Perturb L, T and zeta together by +-d (5 %% steps), "
        "N seeded plants per level; optionally iso-performance grids.",
    )
    _add_plant_arguments(r)
    _add_gains_argument(r, required=True)
    r.add_argument("--plants", type=int, default=1000, help="perturbed plants per level (1000)")
    r.add_argument("--seed", type=int, default=0, help="seed of the perturbations (0)")
    r.add_argument("--pade-order", type=int, default=3, help="Padé order of the test (3)")
    r.add_argument("--iso", action="store_true", help="also compute iso-performance grids")
    r.add_argument("--d", type=float, default=0.5, help="iso grid half-width as a fraction (0.5)")
    r.add_argument("--grid", type=int, default=11, help="iso grid points per axis (11)")
    _add_output_arguments(r)
    r.set_defaults(func=_cmd_robustness)

    c = sub.add_parser(
        "compare",
        help="robust design beside SIMC, AMIGO and IMC",
        description="Design the robust controllers, tune the classical rules, "
        "evaluate all with the same measures and perturbation scan.",
    )
    _add_plant_arguments(c)
    _add_design_arguments(c)
    _add_output_arguments(c)
    c.set_defaults(func=_cmd_compare)

    pl = sub.add_parser(
        "plot",
        help="figures: responses, pole-zero, region, contours",
        description="Write a figure (PNG or SVG by the file extension).",
    )
    pl.add_argument("kind", choices=("responses", "pole-zero", "region", "contours"))
    _add_plant_arguments(pl)
    _add_gains_argument(pl, required=False)
    _add_design_arguments(pl)
    pl.add_argument("--pole-type", default="real", help="pole type for region (real)")
    pl.add_argument("--baselines", action="store_true", help="responses: add SIMC, AMIGO and IMC")
    pl.add_argument(
        "--model", default="exact", help="responses: 'exact' delay or a Padé order (exact)"
    )
    pl.add_argument("--measure", default="Ms", help="contours: the measure to draw (Ms)")
    pl.add_argument("--d", type=float, default=0.5, help="contours: half-width (0.5)")
    pl.add_argument("--grid", type=int, default=11, help="contours: points per axis (11)")
    pl.add_argument("--out", required=True, help="output file, .png or .svg")
    pl.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    pl.set_defaults(func=_cmd_plot)

    sv = sub.add_parser(
        "serve",
        help="run the HTTP service (embedded jobs without a broker)",
        description="Serve the REST API. Configuration from PIDPOLE_* variables; "
        "with PIDPOLE_BROKER_URL unset jobs run in this process.",
    )
    sv.add_argument("--host", default="127.0.0.1", help="bind address (127.0.0.1)")
    sv.add_argument("--port", type=int, default=8000, help="port (8000)")
    sv.set_defaults(func=_cmd_serve)

    wk = sub.add_parser("worker", help="run a Celery worker (needs PIDPOLE_BROKER_URL)")
    wk.add_argument("--concurrency", type=int, default=2, help="worker processes (2)")
    wk.add_argument(
        "--queues",
        default="sampling,reduce",
        help="comma-separated queues among sampling,reduce (both)",
    )
    wk.add_argument("--loglevel", default="INFO")
    wk.set_defaults(func=_cmd_worker)

    st = sub.add_parser(
        "study",
        help="robust designs across plants: tuning rules, hypothesis tests, cost",
        description="Design every plant (all pole types), then the study-level analysis: "
        "robustness, tuning rules, MANOVA / Kruskal-Wallis / KS tests, correlation of the "
        "measures and the cost study (method.md sections 12-15).",
    )
    st.add_argument(
        "--plants",
        type=_csv,
        default=None,
        help="comma-separated test-bench plants (default all nine, G1..G9)",
    )
    _add_sampling_arguments(
        st,
        "samples per plant (100000)",
        "published",
        "design box (published: the box the paper's numbers follow; default)",
    )
    st.add_argument(
        "--robustness-plants",
        type=int,
        default=1000,
        help="perturbed plants per level in the robustness scan (1000)",
    )
    st.add_argument("--no-cost", action="store_true", help="skip the cost study")
    st.add_argument("--report", metavar="DIR", help="write DIR/index.html (and DIR/study.json)")
    _add_output_arguments(st)
    st.set_defaults(func=_cmd_study)

    ru = sub.add_parser(
        "rule",
        help="PID gains for a new plant from the tuning rules",
        description="Gains from the tuning rules of a study: those of --study FILE (a "
        "'pidpole study --json' document), or fitted now on the test bench.",
    )
    ru.add_argument("--pole-type", default="real", choices=POLE_TYPES, help="(real)")
    _add_plant_arguments(ru)
    ru.add_argument("--study", metavar="FILE", help="study JSON document with tuning_rules")
    ru.add_argument("--samples", type=int, default=100_000, help="samples per bench plant")
    ru.add_argument("--seed", type=int, default=0, help="random seed (0)")
    _add_output_arguments(ru)
    ru.set_defaults(func=_cmd_rule)

    mg = sub.add_parser("migrate", help="create or upgrade the database schema")
    mg.set_defaults(func=_cmd_migrate)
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


def _space_from_args(args: argparse.Namespace) -> DesignSpace:
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    if args.shards < 1:
        raise UsageError(f"--shards must be >= 1, got {args.shards}")
    base = PRESETS[args.preset]
    try:
        return DesignSpace(
            m=_range("m")(args.m) if args.m else base.m,
            zeta_cl=_range("zeta-cl")(args.zeta_cl) if args.zeta_cl else base.zeta_cl,
            omega_cl=_range("omega-cl")(args.omega_cl) if args.omega_cl else base.omega_cl,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _run_design(args: argparse.Namespace, plant: SOPTD) -> DesignResult:
    space = _space_from_args(args)
    bar = _progress_bar(args, "sampling", "block")

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    try:
        return design(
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
            stability=args.stability,
            progress=progress,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()


def _cmd_design(args: argparse.Namespace) -> int:
    result = _run_design(args, _plant_from_args(args))
    if args.json:
        _print_json(result.to_dict())
    else:
        print(_format_table(result))
    return 0


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _cmd_metrics(args: argparse.Namespace) -> int:
    plant, gains = _plant_from_args(args), _gains_from_args(args)
    try:
        ev = evaluate(plant, gains, pade_order=args.pade_order)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    doc = ev.to_dict()
    if args.json:
        _print_json(doc)
        return 0
    print(f"plant   {plant}")
    print(f"gains   Kp {gains[0]:.6g}  Ki {gains[1]:.6g}  Kd {gains[2]:.6g}")
    print(
        f"Padé-{ev.pade_order} loop stable: {_fmt(ev.stable)};  exact-delay loop stable: "
        f"{_fmt(ev.exact['stable'])}"
    )
    print(f"  {'measure':<8} {'Padé-' + str(ev.pade_order):>12} {'exact':>12}")
    for key in MEASURE_KEYS:
        exact = ev.exact.get(key, "")
        print(f"  {key:<8} {_fmt(ev[key]):>12} {_fmt(exact) if exact != '' else '':>12}")
    return 0


def _robustness_doc(plant: SOPTD, gains, args) -> dict:
    try:
        return max_allowable_perturbation(
            plant, gains, n_plants=args.plants, seed=args.seed, pade_order=args.pade_order
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _cmd_robustness(args: argparse.Namespace) -> int:
    plant, gains = _plant_from_args(args), _gains_from_args(args)
    if args.plants < 1:
        raise UsageError("--plants must be >= 1")
    doc = _robustness_doc(plant, gains, args)
    if args.iso:
        if not 0 < args.d < 1 or args.grid < 2:
            raise UsageError("--d must lie in (0, 1) and --grid be >= 2")
        doc["iso"] = iso_performance(plant, gains, d=args.d, n=args.grid)
    if args.json:
        _print_json(doc)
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
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    plant = _plant_from_args(args)
    result = _run_design(args, plant)
    controllers = {}
    for pt in result.config.pole_types:
        r = result.robust[pt]
        if r is not None:
            controllers[f"robust-{pt}"] = (r["Kp"], r["Ki"], r["Kd"])
    controllers.update(baseline_gains(plant))
    rows = {}
    for name, gains in controllers.items():
        ev = evaluate(plant, gains, pade_order=3)
        robust = max_allowable_perturbation(plant, gains, n_plants=1000, seed=args.seed)
        rows[name] = {
            "gains": dict(zip(("Kp", "Ki", "Kd"), gains, strict=True)),
            "measures": {"stable": ev.stable, **ev.measures, "exact": ev.exact},
            "max_allowable_perturbation": {
                "pade": robust["pade"]["max_allowable"],
                "exact": robust["exact"]["max_allowable"],
            },
        }
    doc = {"plant": plant.to_dict(), "design": result.to_dict(), "controllers": rows}
    if args.json:
        _print_json(doc)
        return 0
    keys = ("Ms", "Mt", "Gm", "Pm", "IAE_sp", "IAE_ld", "Jinfu", "u_kick")
    print(f"plant   {plant}")
    print(
        f"  {'controller':<16}{'Kp':>9}{'Ki':>9}{'Kd':>9}"
        + "".join(f"{k:>9}" for k in keys)
        + f"{'dmax':>7}"
    )
    for name, row in rows.items():
        g, m = row["gains"], row["measures"]
        print(
            f"  {name:<16}{g['Kp']:>9.4g}{g['Ki']:>9.4g}{g['Kd']:>9.4g}"
            + "".join(f"{m[k]:>9.4g}" for k in keys)
            + f"{100 * row['max_allowable_perturbation']['pade']:>6.0f}%"
        )
    print("  (Padé-3 measures; dmax: maximum allowable perturbation of L, T, zeta)")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from .figures import FORMATS, plot_contours, plot_pole_zero, plot_region, plot_responses, save

    if not args.out.lower().endswith(FORMATS):
        raise UsageError(f"--out must end in {' or '.join(FORMATS)}")
    plant = _plant_from_args(args)
    if args.kind == "region":
        result = _run_design(args, plant)
        if args.pole_type not in result.config.pole_types:
            raise UsageError(f"--pole-type must be one of {', '.join(result.config.pole_types)}")
        pts = result.stable_points(args.pole_type)
        if len(pts) == 0:
            raise UsageError(f"no stabilising sample for pole type {args.pole_type}")
        title = (
            f"{plant.name or 'plant'}: {args.pole_type} poles, "
            f"{result.selected[args.pole_type]}, {len(pts)} stable of {args.samples}"
        )
        fig = plot_region(pts, result.robust[args.pole_type], title)
    else:
        gains = _gains_from_args(args)
        if args.kind == "responses":
            controllers = {"PID": gains}
            if args.baselines:
                controllers.update(baseline_gains(plant))
            model = None if args.model == "exact" else _int_or_usage("--model", args.model)
            fig = plot_responses(plant, controllers, pade_order=model)
        elif args.kind == "pole-zero":
            fig = plot_pole_zero(plant, gains)
        else:
            if args.measure not in ISO_MEASURES:
                raise UsageError(f"--measure must be one of {', '.join(ISO_MEASURES)}")
            if not 0 < args.d < 1 or args.grid < 2:
                raise UsageError("--d must lie in (0, 1) and --grid be >= 2")
            fig = plot_contours(iso_performance(plant, gains, d=args.d, n=args.grid), args.measure)
    try:
        path = save(fig, args.out)
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(path)
    return 0


def _step_bar(args: argparse.Namespace, total: int, desc: str):
    bar = _progress_bar(args, desc, "step")
    if bar is not None:
        bar.total = total

    def step(message: str) -> None:
        if bar is not None:
            bar.set_postfix_str(message)
            bar.update(1)

    return bar, step


def _cmd_study(args: argparse.Namespace) -> int:
    from .study import study

    bench = test_bench()
    plants = args.plants or list(bench)
    unknown = [p for p in plants if p not in bench]
    if unknown:
        raise UsageError(f"unknown plants {', '.join(unknown)}; choose among {', '.join(bench)}")
    if args.report:
        _check_writable_dir(args.report)
    bar, step = _step_bar(args, len(plants) + 5 + (1 if args.report else 0), "study")
    try:
        result = study(
            plants,
            args.samples,
            args.seed,
            preset=args.preset,
            pole_types=args.pole_types,
            robustness_plants=args.robustness_plants,
            cost=not args.no_cost,
            progress=step,
        )
        if args.report:
            from .report import write_report

            step("report")
            path = write_report(result, args.report)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    doc = result.document
    if args.json:
        _print_json(doc)
    else:
        print(_format_study(doc))
    if args.report:
        print(f"pidpole: report written to {path}", file=sys.stderr)
    return 0


def _check_writable_dir(path: str) -> None:
    import os
    from pathlib import Path

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--report {path}: exists and is not a directory")
    parent = p if p.exists() else p.parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise UsageError(f"--report {path}: not writable")


def _format_study(doc: dict) -> str:
    lines = [
        f"{'plant':6} {'poles':8} {'Kp':>9} {'Ki':>9} {'Kd':>9} {'Ms':>7} {'dmax':>5}",
    ]
    for name, d in doc["designs"].items():
        for pt in d["pole_types"]:
            r = d["robust"].get(pt)
            if not r:
                lines.append(f"{name:6} {pt:8} (no stabilising sample)")
                continue
            rob = (d["robustness"].get(pt) or {}).get("pade") or {}
            lines.append(
                f"{name:6} {pt:8} {_fmt(r['Kp']):>9} {_fmt(r['Ki']):>9} {_fmt(r['Kd']):>9} "
                f"{_fmt(r['measures'].get('Ms')):>7} {_fmt(rob.get('max_allowable')):>5}"
            )
    lines.append("")
    for pt, rules in doc["tuning_rules"].items():
        for gain, r in rules.items():
            if "error" in r:
                lines.append(f"rule {pt:8} K*{gain}: {r['error']}")
                continue
            terms = " ".join(
                f"{c:+.4g}*{t}" for t, c in zip(r["terms"], r["coefficients"], strict=True)
            )
            lines.append(f"rule {pt:8} K*{gain} = {terms}  (adj R2 {r['adj_r2']:.3f})")
    tests = doc["tests"]
    if "error" not in tests:
        lines.append("")
        pil = tests["manova"]["pillai"]
        rep = tests["manova_repeated"]["group"]["pillai"]
        lines.append(
            f"MANOVA ({tests['groups']} groups, {tests['n']} points): Pillai {pil['value']:.4f} "
            f"F({pil['df1']:.0f}, {pil['df2']:.0f}) = {pil['F']:.4g}, p = {pil['p']:.3g}"
        )
        lines.append(
            f"repeated-measures group effect: Pillai {rep['value']:.4f} "
            f"F({rep['df1']:.0f}, {rep['df2']:.0f}) = {rep['F']:.4g}, p = {rep['p']:.3g}"
        )
    flagged = doc["correlation"]["flagged"]
    if flagged:
        pairs = ", ".join(f"{f['a']}~{f['b']} ({f['r']:+.3f})" for f in flagged)
        lines.append(f"correlated measures (|R| > {doc['correlation']['threshold']}): {pairs}")
    return "\n".join(lines)


def _cmd_rule(args: argparse.Namespace) -> int:
    from .study import rules_from_document

    plant = _plant_from_args(args)
    if args.study:
        try:
            with open(args.study, encoding="utf-8") as fh:
                doc = json.load(fh)
            rules = rules_from_document(doc)
            bench = dict(doc["plants"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UsageError(f"--study {args.study}: not a study document ({exc})") from None
        source = args.study
    else:
        from .rules import fit_tuning_rules

        bar, step = _step_bar(args, 9, "bench designs")
        try:
            pairs, bench = [], {}
            for name, p in test_bench().items():
                step(name)
                res = design(
                    p, args.samples, args.seed, preset="published", pole_types=[args.pole_type]
                )
                bench[name] = p.to_dict()
                if res.robust[args.pole_type] is not None:
                    pairs.append((p, res.robust[args.pole_type]))
            rules = {args.pole_type: fit_tuning_rules(pairs)}
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        finally:
            if bar is not None:
                bar.close()
        source = f"test bench, {args.samples} samples, seed {args.seed}, preset published"
    by_gain = rules.get(args.pole_type, {})
    missing = [g for g in ("Kp", "Ki", "Kd") if g not in by_gain]
    if missing:
        raise UsageError(
            f"the study has no tuning rule for {', '.join(missing)} of pole type {args.pole_type}"
        )
    gains = {g: by_gain[g](plant) for g in ("Kp", "Ki", "Kd")}
    x = [b["L"] / b["T"] for b in bench.values()]
    z = [b["zeta"] for b in bench.values()]
    inside = min(x) <= plant.L / plant.T <= max(x) and min(z) <= plant.zeta <= max(z)
    ev = evaluate(plant, (gains["Kp"], gains["Ki"], gains["Kd"]))
    doc = {
        "pole_type": args.pole_type,
        "plant": plant.to_dict(),
        "gains": gains,
        "extrapolated": not inside,
        "stable": ev.stable,
        "measures": ev.measures,
        "rules": {g: r.to_dict() for g, r in by_gain.items()},
        "source": source,
    }
    if not inside:
        print(
            f"pidpole: warning: L/T = {plant.L / plant.T:.3g}, zeta = {plant.zeta:.3g} lie "
            f"outside the plants the rule was fitted on (L/T {min(x):.3g}..{max(x):.3g}, "
            f"zeta {min(z):.3g}..{max(z):.3g})",
            file=sys.stderr,
        )
    if args.json:
        _print_json(doc)
    else:
        print(
            f"{args.pole_type} rule: Kp = {_fmt(gains['Kp'])}  Ki = {_fmt(gains['Ki'])}  "
            f"Kd = {_fmt(gains['Kd'])}  ({'stable' if ev.stable else 'UNSTABLE'} loop, "
            f"Ms = {_fmt(ev['Ms'])})"
        )
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    # the service layers load only for these commands: the numerics CLI stays light
    import uvicorn

    from api.main import create_app
    from services.settings import get_settings

    settings = get_settings()
    mode = "embedded (in-process jobs)" if settings.embedded else "Celery workers"
    print(
        f"pidpole: serving on http://{args.host}:{args.port} with {mode}, "
        f"database {settings.database_url}",
        file=sys.stderr,
    )
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info")
    return 0


def _cmd_worker(args: argparse.Namespace) -> int:
    from services.settings import get_settings

    settings = get_settings()
    if settings.embedded:
        raise UsageError("a worker needs PIDPOLE_BROKER_URL (e.g. redis://127.0.0.1:6379/0)")
    if args.concurrency < 1:
        raise UsageError("--concurrency must be >= 1")
    names = {"sampling": settings.sampling_queue, "reduce": settings.reduce_queue}
    queues = _csv(args.queues)
    if not queues or any(q not in names for q in queues):
        raise UsageError("--queues must name sampling and/or reduce")
    from workers.celery_app import app

    app.worker_main(
        [
            "worker",
            f"--concurrency={args.concurrency}",
            "--pool=prefork",
            f"--queues={','.join(names[q] for q in queues)}",
            f"--loglevel={args.loglevel}",
            "--without-gossip",
            "--without-mingle",
        ]
    )
    return 0


def _cmd_migrate(_args: argparse.Namespace) -> int:
    from services.migrate import upgrade
    from services.settings import get_settings

    url = get_settings().database_url
    upgrade(url)
    print(f"pidpole: database at {url} is up to date", file=sys.stderr)
    return 0


def _int_or_usage(name: str, value: str) -> int:
    try:
        out = int(value)
    except ValueError:
        raise UsageError(f"{name} must be 'exact' or a Padé order") from None
    if out < 1:
        raise UsageError(f"{name} must be 'exact' or a Padé order >= 1")
    return out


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
