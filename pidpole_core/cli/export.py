"""``pidpole export``: the controller as C, IEC 61131-3 Structured Text or Python."""

from __future__ import annotations

import argparse
import csv
import json
import math
import shlex
import sys
from typing import Any

from ..choices import ANTI_WINDUP, DISCRETIZATIONS, EXPORT_NAME, POLE_TYPES, TIME_UNITS
from ..plants.plant import SOPTD
from ._args import UsageError, add_gains_argument, gains_from_args


def add_commands(sub: Any) -> None:
    x = sub.add_parser(
        "export",
        help="the controller as code a plant runs: C, Structured Text (IEC 61131-3), Python",
        description="Generate the sampled PID (derivative filter, set-point weights, actuator "
        "limits, anti-windup, bumpless tracking) as a C99 header, an IEC 61131-3 function "
        "block or a Python module, from one definition that --simulate runs as the reference "
        "(docs/method.md §18).",
    )
    add_gains_argument(x, required=False)
    x.add_argument(
        "--from-design",
        metavar="DOC.json",
        help="take the controller of a 'pidpole design --json' or 'compare --json' document "
        "(the one it recommends, or its --pole-type robust controller) or of a 'certify "
        "--json' document (the certified one)",
    )
    x.add_argument(
        "--pole-type",
        choices=(RECOMMENDED, *POLE_TYPES),
        default=RECOMMENDED,
        help="with --from-design: the controller the design recommends (default: the robust "
        "design or classical rule that meets its Ms target best), or its robust controller "
        "of this pole type",
    )
    x.add_argument("--plant", metavar="NAME", help="the plant, named in the code's header")
    x.add_argument(
        "--model", metavar="MODEL.json", help="the identified model, named in the code's header"
    )
    x.add_argument(
        "--name",
        default=EXPORT_NAME,
        help="the code's name: C struct and functions, the ST block (upper case), the Python "
        f"class (CamelCase); two controllers in one program need two ({EXPORT_NAME})",
    )
    x.add_argument("--units", choices=TIME_UNITS, default="s", help="Ti, Td in the header (s)")
    x.add_argument(
        "--proportional-band", action="store_true", help="also give PB = 100/Kc in the header"
    )
    f = x.add_mutually_exclusive_group()
    f.add_argument("--filter-n", type=float, metavar="N", help="derivative filter Tf = Td / N")
    f.add_argument("--filter-tf", type=float, metavar="TF", help="derivative filter Tf (s)")
    x.add_argument("--ts", type=float, required=True, metavar="TS", help="sample time (s)")
    x.add_argument("--discretization", choices=DISCRETIZATIONS, default="tustin", help="(tustin)")
    x.add_argument(
        "--setpoint-weights", nargs=2, type=float, metavar=("B", "C"), default=(1.0, 1.0),
        help="weights of the set point in P and D (1 1)",
    )  # fmt: skip
    x.add_argument("--u-limits", nargs=2, type=float, metavar=("LO", "HI"), help="actuator limits")
    x.add_argument("--anti-windup", choices=ANTI_WINDUP, default="back-calculation")
    x.add_argument("--tracking-time", type=float, metavar="TT", help="back-calculation Tt")
    x.add_argument("--format", choices=("c", "st", "python"), default="c", help="(c)")
    x.add_argument("-o", "--output", metavar="FILE", help="write here (stdout otherwise)")
    x.add_argument(
        "--simulate",
        metavar="FILE.csv",
        help="instead of code: u for each row of a CSV with columns setpoint, measurement",
    )
    x.set_defaults(func=cmd_export)


#: ``--pole-type``'s default: the controller the design document recommends
RECOMMENDED = "recommended"


def _plant_text(plant: dict[str, Any]) -> str:
    name = plant.get("name")
    params = ", ".join(f"{k} {plant[k]:.6g}" for k in ("K", "L", "T", "zeta") if k in plant)
    return f"{name} ({params})" if name and params else (name or params)


Gains = tuple[float, float, float]


def _gains(
    args: argparse.Namespace,
) -> tuple[Gains, str | None, float | None, list[str], dict[str, Any]]:
    """The gains, the plant's text for the header, a certified filter's Tf, what to warn of
    and the plant's parameters (empty when none is named)."""
    plant: str | None = None
    params: dict[str, Any] = {}
    if args.model is not None or args.plant is not None:
        from ..plants.delay_floor import model_plant
        from ..plants.plant import test_bench

        if args.model is not None and args.plant is not None:
            raise UsageError("give --plant or --model, not both")
        if args.plant is not None:
            bench = {k.lower(): v for k, v in test_bench().items()}
            if args.plant.strip().lower() not in bench:
                raise UsageError(f"unknown plant {args.plant!r}; choose one of G1..G9")
            params = bench[args.plant.strip().lower()].to_dict()
            plant = _plant_text(params)
        else:
            try:
                with open(args.model, encoding="utf-8") as fh:
                    params = model_plant(json.load(fh)).to_dict()
                    plant = _plant_text(params)
            except OSError as exc:
                raise UsageError(f"--model {args.model}: {exc.strerror or exc}") from None
            except (ValueError, KeyError, TypeError) as exc:
                raise UsageError(f"--model {args.model}: not a model document ({exc})") from None
    if args.from_design is not None:
        if args.gains is not None:
            raise UsageError("give --gains or --from-design, not both")
        gains, named, certified, designed = _from_document(args.from_design, args.pole_type)
        tf, notes = None, []
        if certified is not None:  # a certificate holds for its own controller, filter too
            ok, filt = certified
            if not ok:
                notes.append(
                    "this controller is NOT CERTIFIED: its certification did not meet the "
                    "target (see the document's ms_upper_bound)"
                )
            given = args.filter_n is not None or args.filter_tf is not None
            if filt is not None and given:
                raise UsageError(
                    f"--from-design: the certificate holds with its filter Tf = {filt:.6g}; "
                    "leave out --filter-n/--filter-tf (or certify with the filter wanted)"
                )
            if filt is None and given:
                notes.append(
                    "the certificate is of the controller without a derivative filter; the "
                    "filter given here is not covered by it (certify with --filter-n)"
                )
            tf = filt
        # the plant named (--plant, --model) and the one the controller was designed for,
        # when they differ (a model's delay floored for the design, say)
        text = f"{plant}; designed for {named}" if plant and named and plant != named else None
        return gains, text or plant or named, tf, notes, designed or params
    if args.gains is None:
        raise UsageError("give --gains KP KI KD or --from-design DOC.json")
    return gains_from_args(args), plant, None, [], params


def _from_document(
    path: str, pole_type: str
) -> tuple[Gains, str, tuple[bool, float | None] | None, dict[str, Any]]:
    """The controller of a design, comparison or certification document, its plant's text,
    for a certification ``(certified, the filter's Tf or None)``, and the plant."""
    certified: tuple[bool, float | None] | None = None
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
        if "certified" in doc and "gains" in doc:  # a certification: its controller
            g, plant = doc["gains"], doc.get("nominal_plant") or {}
            filt = doc.get("filter")
            certified = (bool(doc["certified"]), None if not filt else float(filt["Tf"]))
        else:
            design = doc.get("design", doc)  # a comparison holds its design
            plant = design.get("plant") or {}
            if pole_type == RECOMMENDED:
                rec = doc.get("recommended") or design.get("recommended") or {}
                if rec.get("gains") is None:
                    why = rec.get("reason", "the document has no recommendation")
                    raise UsageError(
                        f"--from-design: no controller is recommended ({why}); choose one "
                        "with --pole-type complex, real or mixed"
                    )
                g = rec["gains"]
                print(f"pidpole: exporting {rec.get('controller')}, the controller the design "
                      "recommends (--pole-type for a robust one)", file=sys.stderr)  # fmt: skip
            else:
                g = design["robust"][pole_type]
            if g is None:
                raise UsageError(f"--from-design: the design has no {pole_type} controller")
        gains = (float(g["Kp"]), float(g["Ki"]), float(g["Kd"]))
    except OSError as exc:
        raise UsageError(f"--from-design {path}: {exc.strerror or exc}") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UsageError(
            f"--from-design {path}: not a design, comparison or certification document ({exc})"
        ) from None
    return gains, _plant_text(plant), certified, plant


def sampling_note(params: dict[str, Any], gains: Gains, ts: float, tf: float) -> str | None:
    """What sampling every ``ts`` costs the loop on the plant ``params`` (``K, L, T, zeta``):
    the hold and the computation delay the controller's output by about ``ts/2``, a phase of
    ``wgc ts/2`` at the gain crossover; a note when that is more than a third of the phase
    margin (true delay, :func:`~pidpole_core.analysis.delay.exact_margins`)."""
    from ..analysis.delay import exact_margins

    try:
        K, L, T, zeta = (float(params[k]) for k in ("K", "L", "T", "zeta"))
        plant = SOPTD(K, L, T, zeta)
        m = exact_margins(plant, gains, Tf=tf)
    except (KeyError, TypeError, ValueError):
        return None
    wgc, pm = float(m["wgc"]), float(m["Pm"])
    if not (m["stable"] and math.isfinite(wgc) and math.isfinite(pm)) or pm <= 0:
        return None
    lost = math.degrees(wgc * ts / 2)
    if lost <= pm / 3:
        return None
    return (f"sampling every Ts = {ts:g} s costs about {lost:.0f} deg of phase at the loop's "
            f"crossover ({wgc:.3g} rad/s; the hold and the computation delay the output by "
            f"Ts/2) of its {pm:.0f} deg margin on the plant: sample faster (Ts <= "
            f"{0.2 / wgc:.3g} s costs 6 deg)")  # fmt: skip


def cmd_export(args: argparse.Namespace) -> int:
    from ..implement.export import DiscretePid, export_code

    gains, plant, certified_tf, notes, params = _gains(args)
    try:
        pid = DiscretePid.design(
            gains,
            Ts=args.ts,
            N=args.filter_n,
            Tf=args.filter_tf if certified_tf is None else certified_tf,
            method=args.discretization,
            setpoint_weights=args.setpoint_weights,
            u_limits=args.u_limits,
            anti_windup=args.anti_windup,
            tracking_time=args.tracking_time,
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None
    from ..implement.forms import convert

    # what convert says of this discrete controller (an unstable or ringing pole, a filter
    # faster than half the sample period) holds for the exported one
    checked = convert(*gains, Tf=pid.Tf, Ts=pid.Ts, method=pid.method)
    sampled = sampling_note(params, gains, pid.Ts, pid.Tf) if params else None
    notes = [*notes, sampled] if sampled else notes  # in the code's header too
    for warning in [*notes, *checked["warnings"], *pid.warnings]:
        text = warning.replace("filter_n or filter_tf", "--filter-n or --filter-tf")
        print(f"pidpole: warning: {text}", file=sys.stderr)
    if args.simulate is not None:
        text = "\n".join(f"{u!r}" for u in _simulate(pid, args.simulate)) + "\n"
    else:
        command = "pidpole " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        try:
            text = export_code(
                pid, args.format, plant=plant, command=command, name=args.name,
                units=args.units, proportional_band=args.proportional_band, notes=notes,
            )  # fmt: skip
        except ValueError as exc:
            raise UsageError.of(exc) from None
    if args.output:
        try:
            with open(args.output, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise UsageError(f"cannot write {args.output}: {exc.strerror or exc}") from None
        print(args.output)
    else:
        sys.stdout.write(text)
    return 0


def _simulate(pid: Any, path: str) -> list[float]:
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise UsageError(f"--simulate {path}: {exc.strerror or exc}") from None
    if not rows or not {"setpoint", "measurement"} <= set(rows[0]):
        raise UsageError(f"--simulate {path}: needs the columns setpoint, measurement")
    try:
        r = [float(row["setpoint"]) for row in rows]
        y = [float(row["measurement"]) for row in rows]
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--simulate {path}: not a number ({exc})") from None
    return [float(u) for u in pid.simulate(r, y)]
