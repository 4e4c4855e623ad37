"""``pidpole design``, ``compare`` and ``plot``."""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..tuning.pipeline import DesignResult

from ..choices import ANTI_WINDUP
from ..implement.forms import implementable
from ..plants.plant import SOPTD
from ._args import (
    UsageError,
    add_design_arguments,
    add_gains_argument,
    add_output_arguments,
    add_plant_arguments,
    count,
    design_options,
    gains_from_args,
    int_or_exact,
    plant_from_args,
)
from ._output import advance, fmt, print_json, progress_bar, step_bar


def add_commands(sub: Any) -> None:
    d = sub.add_parser(
        "design",
        help="Monte Carlo robust PID design for one plant",
        description="Sample the design box, keep the stabilising gains, report the robust "
        "centroid per pole type.",
    )
    add_plant_arguments(d)
    add_design_arguments(d)
    add_output_arguments(d)
    d.set_defaults(func=cmd_design)

    c = sub.add_parser(
        "compare",
        help="robust design beside SIMC, AMIGO and IMC",
        description="Design the robust controllers, tune the classical rules, "
        "evaluate all with the same measures and perturbation scan.",
    )
    add_plant_arguments(c)
    add_design_arguments(c)
    _add_simc_tauc(c)
    add_output_arguments(c)
    c.set_defaults(func=cmd_compare)

    pl = sub.add_parser(
        "plot",
        help="figures: responses, pole-zero, region, contours",
        description="Write a figure (PNG or SVG by the file extension).",
    )
    pl.add_argument("kind", choices=("responses", "pole-zero", "region", "contours"))
    add_plant_arguments(pl)
    add_gains_argument(pl, required=False)
    add_design_arguments(pl)
    pl.add_argument("--pole-type", default="real", help="pole type for region (real)")
    pl.add_argument(
        "--baselines", action="store_true", help="responses: add SIMC, SIMC-PI, AMIGO and IMC"
    )
    _add_simc_tauc(pl)
    pl.add_argument(
        "--response-model",
        default="exact",
        help="responses: 'exact' delay or a Padé order (exact)",
    )
    pl.add_argument(
        "--setpoint-weights",
        nargs=2,
        type=float,
        metavar=("B", "C"),
        default=(1.0, 1.0),
        help="responses: weights of the set-point in P and D, 2-DOF (1 1)",
    )
    pl.add_argument(
        "--u-limits",
        nargs=2,
        type=float,
        metavar=("LO", "HI"),
        help="responses: actuator limits (lo <= 0 <= hi), exact delay",
    )
    pl.add_argument(
        "--anti-windup",
        choices=ANTI_WINDUP,
        default="back-calculation",
        help="responses with --u-limits: back-calculation (default), conditional or none",
    )
    pl.add_argument(
        "--tracking-time",
        type=float,
        metavar="TT",
        help="back-calculation tracking time (default sqrt(Ti Td))",
    )
    pl.add_argument("--measure", default="Ms", help="contours: the measure to draw (Ms)")
    pl.add_argument("--d", type=float, default=0.5, help="contours: half-width (0.5)")
    pl.add_argument("--grid", type=count, default=11, help="contours: points per axis (11)")
    pl.add_argument("--out", required=True, help="output file, .png or .svg")
    pl.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    pl.set_defaults(func=cmd_plot)


def _say_compiling(order: int, check_order: int) -> None:
    from ..tuning.pipeline.compiled import cache_dir

    print(
        f"pidpole: compiling the sampling kernel once (Padé orders {order}/{check_order}, "
        f"10-20 s; cached in {cache_dir()})",
        file=sys.stderr,
    )


def run_design(args: argparse.Namespace, plant: SOPTD) -> DesignResult:
    """The design the arguments ask for, with a progress bar over the sampled blocks."""
    from ..tuning.pipeline import compiled, design

    if _say_compiling not in compiled._ON_COMPILE:
        compiled.on_compile(_say_compiling)

    options = design_options(args, plant)
    # with targets each stable sample's Ms (and Pm) is computed as its block is sampled
    targets = getattr(args, "max_ms", None) is not None or getattr(args, "min_pm", None) is not None
    bars = [progress_bar(args, "sampling + target filter" if targets else "sampling", "block")]
    steps = 2 + 2 * len(args.pole_types)

    def stage(name: str) -> None:  # the sampling is over: a bar of the reduction's steps
        if len(bars) == 1:
            if bars[0] is not None:
                bars[0].close()
            bars.append(step_bar(args, steps, "reduction")[0])
        if bars[-1] is not None:
            bars[-1].set_postfix_str(name)
            bars[-1].update(1)

    try:
        return design(
            plant, args.samples, args.seed, progress=advance(bars[0]), stage=stage, **options
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None
    finally:
        if bars[-1] is not None:
            bars[-1].close()


def format_design(result: DesignResult, notes: list[str] | None = None) -> str:
    """The text of ``pidpole design``; ``notes`` in place of the result's own."""
    doc = result.to_dict()
    if notes is not None:
        doc["notes"] = notes
    cfg = result.config
    lines = [
        f"plant   {cfg.plant}",
        f"box     m {list(cfg.space.m)}  zeta_cl {list(cfg.space.zeta_cl)}  "
        f"omega_cl {list(cfg.space.omega_cl)}"
        + (
            f" x 1/tau_s (plant scale, tau_s = {cfg.time_scale:.4g} s: omega_cl "
            f"[{cfg.box.omega_cl[0]:.4g}, {cfg.box.omega_cl[1]:.4g}] rad/s)"
            if cfg.box_scale == "plant"
            else ""
        ),
        f"samples {cfg.samples}  seed {cfg.seed}  Padé order {cfg.pade_order}  "
        f"formulas {cfg.formulas}",
        *(
            [f"targets {_targets(cfg.max_ms, cfg.min_pm)} with the true delay (kept samples)"]
            if cfg.targets
            else []
        ),
        "",
        "kept samples per Kp expression (stable and meeting the targets)"
        if cfg.targets
        else "stable samples per Kp expression",
        "  pole type " + "".join(f"{kf:>10}" for kf in cfg.kp_from),
    ]
    for pt in cfg.pole_types:
        lines.append(f"  {pt:<9} " + "".join(f"{doc['counts'][pt][kf]:>10}" for kf in cfg.kp_from))
    lines += [
        "  (s1..s4: Kp from the matched coefficient of s^1..s^4, docs/method.md §6)",
        "",
        "robust controllers (the centroid of the selected expression's "
        + (
            "kept samples, or the kept point nearest it where the centroid misses the targets"
            if cfg.targets
            else "stable samples"
        )
        + "; measures with the true delay)",
        *_table(
            [*ROBUST_COLUMNS[:-2], "kept" if cfg.targets else "stable", "modes", "from"],
            [_robust_row(pt, doc) for pt in cfg.pole_types],
        ),
    ]
    for pt in cfg.pole_types:
        r = doc["robust"][pt]
        if r is None:
            kept = "no sample meets the targets" if cfg.targets else "no stabilising sample"
            lines.append(f"  {pt}: {kept}")
        if r is not None and r.get("robust_source") == "nearest_kept_point":
            lines.append(
                f"  {pt}: the centroid misses the targets; this is the kept point nearest to it "
                "(from: nearest)"
            )
        if r is not None and not implementable(r.get("standard")):
            lines.append(f"  {pt}: negative Kc, Ti or Td: not a standard-form PID a plant can run")
    lines += ["", *format_recommendation(doc)]
    if any(doc["robust"][pt] is None for pt in cfg.pole_types):
        lines += ["", no_stable_hint(doc, bool(cfg.targets))]
    t = doc["timing"]
    lines += [
        "",
        f"time    {t['wall_s']:.3f} s  (CPU: sampling {t['sampling_cpu_s']:.3f} s, "
        f"reduction {t['reduction_cpu_s']:.3f} s)",
    ]
    return "\n".join(lines)


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    """Left-aligned first column, the rest right-aligned, two spaces between every column."""
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    out = []
    for r in [head, *rows]:
        cells = [r[0].ljust(widths[0])]
        cells += [c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)]
        out.append("  " + "  ".join(cells).rstrip())
    return out


def _num(v: Any, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


#: the columns of the robust controllers' table of ``pidpole design``
ROBUST_COLUMNS = ["pole type", "expr", "Kp", "Ki", "Kd", "Kc", "Ti", "Td", "Ms", "Pm", "Gm",
                  "exact", "kept", "modes"]  # fmt: skip


def _robust_row(pt: str, doc: dict[str, Any]) -> list[str]:
    r = doc["robust"][pt]
    if r is None:
        return [pt, *["-"] * 14]
    st, ex = r.get("standard") or {}, r["measures"]["exact"]
    return [
        pt,
        doc["selected"][pt],
        *(_num(r[k], 5) for k in ("Kp", "Ki", "Kd")),
        *(_num(st.get(k)) for k in ("Kc", "Ti", "Td")),
        _num(ex.get("Ms"), 3),
        _num(ex.get("Pm"), 3),
        _num(ex.get("Gm"), 3),
        "stable" if ex.get("stable") else "UNSTABLE",
        str(r["n_stable"]),
        str(len(r["modes"])),
        "nearest" if r.get("robust_source") == "nearest_kept_point" else "centroid",
    ]


def format_recommendation(doc: dict[str, Any]) -> list[str]:
    """The recommendation of a design or comparison document, and its notes."""
    rec = doc.get("recommended") or {}
    lines = []
    if rec.get("controller") is not None:
        g, st = rec["gains"], rec.get("standard") or {}
        lines += [
            f"recommended  {rec['controller']}: Kp {_num(g['Kp'], 5)}, Ki {_num(g['Ki'], 5)}, "
            f"Kd {_num(g['Kd'], 5)} (Kc {_num(st.get('Kc'))}, Ti {_num(st.get('Ti'))}, "
            f"Td {_num(st.get('Td'))}); Ms {_num(rec['Ms'], 3)}, Pm {_num(rec['Pm'], 3)} deg, "
            f"load IAE {_num(rec['IAE_ld'])}",
            f"             {rec['reason']}",
        ]
    elif rec:
        lines.append(f"recommended  none: {rec['reason']}")
    lines += [f"note         {n}" for n in doc.get("notes", [])]
    return lines


def no_stable_hint(doc: dict[str, Any], targets: bool) -> str:
    """What to try when a pole type kept no sample."""
    box = doc["design_space"]
    tries = []
    if targets:
        tries.append("looser --max-ms/--min-pm")
    if any(lo > 0 for lo, _ in box.values()):  # the stated box: the paper's counts need 0s
        tries.append("--preset published (lower bounds 0: the box the paper's counts follow)")
    tries += [
        f"more --samples (now {doc['samples']})",
        "wider --m/--zeta-cl/--omega-cl ranges (a slower closed loop: smaller --omega-cl)",
    ]
    return "hint    no sample was kept for some pole type; try " + "; ".join(tries)


def _add_simc_tauc(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--simc-tauc",
        type=float,
        metavar="TAU_C",
        help="SIMC's closed-loop time constant tau_c (default theta, the plant's delay: "
        "Skogestad's tight setting; larger is smoother)",
    )


def _simc_tau_c(args: argparse.Namespace) -> float | None:
    tc: float | None = args.simc_tauc
    if tc is not None and not (math.isfinite(tc) and tc > 0):
        raise UsageError(f"--simc-tauc must be a finite number > 0, got {tc}")
    return tc


def _targets(max_ms: float | None, min_pm: float | None) -> str:
    parts = ([f"Ms <= {max_ms:g}"] if max_ms is not None else []) + (
        [f"Pm >= {min_pm:g} deg"] if min_pm is not None else []
    )
    return ", ".join(parts)


def _with_notes(
    doc: dict[str, Any], args: argparse.Namespace, extra: list[str] | None = None
) -> dict[str, Any]:
    """The document with what the delay floor changed in the plant first in ``notes`` and
    ``extra`` last."""
    notes = [*getattr(args, "plant_notes", []), *doc.get("notes", []), *(extra or [])]
    return doc | {"notes": notes} if notes else doc


def interval_note(args: argparse.Namespace, plant: SOPTD, doc: dict[str, Any]) -> str | None:
    """For a design of an identified model (``--model``), what the recommended controller
    does over the model's 95 % intervals (the box :class:`~pidpole_core.certify.Region`
    encloses them in, its delay floored as the design's was): a note when at one of the
    plants probed (its corners and centre, true delay) it is unstable or exceeds the
    recommendation's Ms target. A check of a few plants, not a proof: ``certify`` proves."""
    import json
    from dataclasses import replace

    from ..certify import Region, sampled_worst
    from ..exceptions import OptionError

    rec = doc.get("recommended") or {}
    path = getattr(args, "model", None)
    if not path or rec.get("gains") is None:
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            model = json.load(fh)
        region = Region.from_intervals(model["structure"], model["ci95"])
    except (OSError, ValueError, KeyError, TypeError, OptionError):
        return None  # no intervals (a reduced model, say) or unbounded ones
    floor = max(region.L[0], plant.L if getattr(args, "plant_notes", []) else 0.0)
    region = replace(region, L=(floor, max(floor, region.L[1])))
    g = rec["gains"]
    worst = float(sampled_worst(region, np.array([g["Kp"], g["Ki"], g["Kd"]]))[0])
    target = (rec.get("target") or {}).get("Ms")
    name, hint = rec.get("controller"), f"pidpole certify --model {path} --region ci95"
    where = (f"within the model's 95 % intervals (L {region.L[0]:.4g} to {region.L[1]:.4g} s, "
             f"K {region.K[0]:.4g} to {region.K[1]:.4g}, T {region.T[0]:.4g} to "
             f"{region.T[1]:.4g} s)")  # fmt: skip
    if not math.isfinite(worst):
        return (f"the recommended {name} is UNSTABLE for some plant {where}: a controller for "
                f"what the data allow is certified by `{hint}`")  # fmt: skip
    if target is not None and worst > target:
        return (f"the recommended {name} reaches Ms {worst:.3g} > {target:g} {where}: a "
                f"controller within the target there is certified by `{hint}`")  # fmt: skip
    return None


def cmd_design(args: argparse.Namespace) -> int:
    plant = plant_from_args(args)
    result = run_design(args, plant)
    doc = result.to_dict()
    checked = interval_note(args, plant, doc)
    extra = [checked] if checked else []
    if args.json:
        print_json(_with_notes(doc, args, extra))
    else:  # the delay floor's note is on stderr already
        print(format_design(result, [*doc.get("notes", []), *extra]))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from ..studies.comparison import compare

    plant = plant_from_args(args)
    simc_tau_c = _simc_tau_c(args)
    result = run_design(args, plant)
    try:
        doc = compare(plant, result, seed=args.seed, simc_tau_c=simc_tau_c)
    except ValueError as exc:
        raise UsageError.of(exc) from None
    checked = interval_note(args, plant, doc)
    extra = [checked] if checked else []
    if args.json:
        print_json(_with_notes(doc, args, extra))
        return 0
    print(format_comparison(plant, doc | {"notes": [*doc.get("notes", []), *extra]}))
    return 0


def format_comparison(plant: SOPTD, doc: dict[str, Any]) -> str:
    """The text of ``pidpole compare``: one row per controller, the series forms of SIMC, the
    recommendation and the notes."""
    head = ["controller", "Kp", "Ki", "Kd", "Kc", "Ti", "Td", "Ms", "Pm", "Gm", "exact",
            "IAE_sp", "IAE_ld", "Jinfu", "dmax", "from"]  # fmt: skip
    robust = doc["design"]["robust"]
    rows = []
    for name, row in doc["controllers"].items():
        r = robust.get(name.removeprefix("robust-")) if name.startswith("robust-") else None
        source = (r or {}).get("robust_source", "centroid") if r is not None else "rule"
        g, m, st = row["gains"], row["measures"], row.get("standard") or {}
        ex = m["exact"]
        rows.append(
            [
                name,
                *(_num(g[k], 5) for k in ("Kp", "Ki", "Kd")),
                *(_num(st.get(k)) for k in ("Kc", "Ti", "Td")),
                *(_num(ex.get(k), 3) for k in ("Ms", "Pm", "Gm")),
                "stable" if ex.get("stable") else "UNSTABLE",
                *(_num(m.get(k)) for k in ("IAE_sp", "IAE_ld", "Jinfu")),
                f"{100 * row['max_allowable_perturbation']['pade']:.0f}%",
                "nearest" if source == "nearest_kept_point" else source,
            ]
        )
    lines = [f"plant   {plant}", *_table(head, rows)]
    lines.append(
        "  (Ms, Pm, Gm with the true delay; IAE and Jinfu on the Padé-3 loop; dmax: maximum "
        "allowable perturbation of L, T, zeta; from: the robust design's centroid, the kept "
        "point nearest it, or a classical rule)"
    )
    for name, row in doc["controllers"].items():
        if not implementable(row.get("standard"), pi=row["gains"]["Kd"] == 0):
            lines.append(f"  {name}: negative Kc, Ti or Td: not a standard-form PID")
        sr = row.get("series")
        if name == "SIMC" and sr is not None:
            lines.append(
                f"  SIMC in Skogestad's series form: Kc {fmt(sr['Kc'])}, tauI {fmt(sr['Ti'])}, "
                f"tauD {fmt(sr['Td'])}"
            )
    lines += ["", *format_recommendation(doc)]
    return "\n".join(lines)


def cmd_plot(args: argparse.Namespace) -> int:
    from ..analysis.batch import ISO_MEASURES
    from ..analysis.robustness import iso_performance
    from ..figures import FORMATS, plot_contours, plot_pole_zero, plot_region, plot_responses, save
    from ..tuning.baselines import baseline_gains

    if not args.out.lower().endswith(FORMATS):
        raise UsageError(f"--out must end in {' or '.join(FORMATS)}")
    plant = plant_from_args(args)
    if args.kind == "region":
        result = run_design(args, plant)
        if args.pole_type not in result.config.pole_types:
            raise UsageError(f"--pole-type must be one of {', '.join(result.config.pole_types)}")
        pts = result.stable_points(args.pole_type)
        if len(pts) == 0:
            raise UsageError(f"no stabilising sample for pole type {args.pole_type}")
        cfg = result.config
        targets = _targets(cfg.max_ms, cfg.min_pm)
        kept = f"kept samples ({targets})" if cfg.targets else "stable samples"
        title = (
            f"{plant.name or plant}: {args.pole_type} poles, "
            f"Kp from {result.selected[args.pole_type]}, {len(pts)} "
            f"{'kept' if cfg.targets else 'stable'} of {args.samples}"
        )
        fig = plot_region(pts, result.robust[args.pole_type], title, samples_label=kept)
    else:
        gains = gains_from_args(args)
        if args.kind == "responses":
            label = f"PID (Kp {gains[0]:.4g}, Ki {gains[1]:.4g}, Kd {gains[2]:.4g})"
            controllers = {label: gains}
            if args.baselines:
                controllers.update(baseline_gains(plant, simc_tau_c=_simc_tau_c(args)))
            model = int_or_exact("--response-model", args.response_model)
            try:
                fig = plot_responses(
                    plant,
                    controllers,
                    pade_order=model,
                    setpoint_weights=tuple(args.setpoint_weights),
                    u_limits=None if args.u_limits is None else tuple(args.u_limits),
                    anti_windup=args.anti_windup,
                    tracking_time=args.tracking_time,
                )
            except ValueError as exc:
                raise UsageError.of(exc) from None
        elif args.kind == "pole-zero":
            fig = plot_pole_zero(plant, gains)
        else:
            if args.measure not in ISO_MEASURES:
                raise UsageError(f"--measure must be one of {', '.join(ISO_MEASURES)}")
            if not 0 < args.d < 1 or args.grid < 2:
                raise UsageError("--d must lie in (0, 1) and --grid be >= 2")
            iso = iso_performance(plant, gains, d=args.d, n=args.grid)
            fig = plot_contours(iso, args.measure, plant=plant, gains=gains)
    try:
        path = save(fig, args.out)
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(path)
    return 0
