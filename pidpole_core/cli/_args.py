"""Argument declarations and their parsing, shared by the commands."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NoReturn

from ..choices import (
    BOX_SCALES,
    DEFAULT_KP_FROM,
    FORMULAS,
    POLE_TYPES,
    PRESET_NAMES,
    STABILITY_MODES,
)
from ..exceptions import OptionError
from ..plants.plant import SOPTD, test_bench
from ..tuning.pipeline.config import METHOD_OPTIONS, DesignConfig
from ..tuning.sampling import PRESETS, DesignSpace


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit status 2.

    ``option`` names the library's parameter the message is about (the message is then what
    is wrong with it), ``context`` what the line says before it; :meth:`render` names the flag
    that sets the option.
    """

    def __init__(self, message: str, option: str | None = None, context: str = "") -> None:
        super().__init__(message)
        self.option = option
        self.context = context

    @classmethod
    def of(cls, exc: ValueError, context: str = "") -> UsageError:
        """The library's error as the command line reports it."""
        if isinstance(exc, OptionError):
            return cls(exc.problem, exc.option, context)
        return cls(f"{context}{exc}")

    def render(self, flags: Mapping[str, str]) -> str:
        """The one line, with the flag of :attr:`option` (from ``flags``, destination -> flag)."""
        if self.option is None:
            return str(self)
        flag = _FLAGS.get(self.option) or flags.get(self.option) or self.option
        return f"{self.context}{flag} {self}"


class Parser(argparse.ArgumentParser):
    """argparse prints usage and the message on an error; we want one line and status 2, and
    a mistyped command or flag answered with the nearest one ("did you mean")."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message + self._suggestion(message))

    def _suggestion(self, message: str) -> str:
        import difflib
        import re

        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:
            options = re.findall(r"'([^']*)'", choice.group(2)) or [
                o.strip() for o in choice.group(2).split(",")
            ]
            near = difflib.get_close_matches(choice.group(1), options, n=1, cutoff=0.6)
            return f"; did you mean {near[0]!r}?" if near else ""
        unknown = re.search(r"unrecognized arguments: (\S+)", message)
        if unknown and unknown.group(1).startswith("--"):
            flags = sorted(set(flags_of(self).values()))
            near = difflib.get_close_matches(unknown.group(1).split("=")[0], flags, n=1)
            return f"; did you mean {near[0]}?" if near else ""
        return ""


def csv_list(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant (a test-bench name, a model file, or K, L, T and zeta)")
    g.add_argument("--plant", metavar="NAME", help="test-bench plant G1..G9")
    g.add_argument(
        "--model",
        metavar="MODEL.json",
        help="a model file: the document of 'pidpole identify --json' (or of reduce)",
    )
    g.add_argument("--K", type=float, help="gain factor K (G(0) = K T^2)")
    g.add_argument("--L", type=float, help="dead time L > 0")
    g.add_argument("--T", type=float, help="lag T > 0")
    g.add_argument("--zeta-ol", type=float, dest="zeta_ol", help="open-loop damping > 0")
    g.add_argument(
        "--min-delay",
        type=float,
        metavar="L",
        help="design for at least this delay (default for --model: half the data's sample "
        "interval when the model's delay is shorter)",
    )


def plant_from_args(args: argparse.Namespace) -> SOPTD:
    """The plant the command designs for or evaluates; what the delay floor changed is said
    on stderr and kept in ``args.plant_notes`` (for the JSON documents' ``notes``)."""
    from ..plants.delay_floor import floor_delay

    plant, sample_interval = _given_plant(args)
    min_delay = getattr(args, "min_delay", None)
    model = getattr(args, "model", None)
    try:
        plant, notes = floor_delay(plant, sample_interval, min_delay)
    except OptionError as exc:
        # the plant has no delay and nothing floors it: say where the zero came from
        if exc.option == "min_delay" and min_delay is None:
            if model:
                raise UsageError(
                    f"--model {model}: the model has no delay (L = 0) and no sample_interval; "
                    "dominant pole placement needs a dead time: give --min-delay L"
                ) from None
            raise UsageError(
                "--L must be > 0 (dominant pole placement needs a dead time), got 0.0; or "
                "give --min-delay L to design for a delay"
            ) from None
        context = f"--model {model}: " if model and exc.option == "sample_interval" else ""
        raise UsageError.of(exc, context) from None
    for note in notes:
        print(f"pidpole: note: {note}".replace("(min_delay", "(--min-delay"), file=sys.stderr)
    args.plant_notes = notes
    return plant


def _given_plant(args: argparse.Namespace) -> tuple[SOPTD, float | None]:
    """The plant as given (a model document's with the first-order model of the original
    plant it carries), with the sample interval of its data."""
    explicit = {"K": args.K, "L": args.L, "T": args.T, "zeta": args.zeta_ol}
    given = [k for k, v in explicit.items() if v is not None]
    model = getattr(args, "model", None)
    if model is not None:
        if given or args.plant is not None:
            raise UsageError("give one of --plant, --model or --K/--L/--T/--zeta-ol")
        return _plant_from_model(model)
    if args.plant is not None:
        if given:
            raise UsageError("give either --plant or --K/--L/--T/--zeta-ol, not both")
        bench = test_bench()
        name = {k.lower(): k for k in bench}.get(args.plant.strip().lower())  # g5 is G5
        if name is None:
            raise UsageError(f"unknown plant {args.plant!r}; choose one of {', '.join(bench)}")
        return bench[name], None
    if len(given) != 4:
        missing = ", ".join(
            f"--{k if k != 'zeta' else 'zeta-ol'}" for k in explicit if k not in given
        )
        raise UsageError(
            f"a plant needs --plant NAME or all of --K --L --T --zeta-ol (missing {missing})"
        )
    if args.L is not None and args.L < 0:
        raise UsageError(
            f"--L must be > 0 (dominant pole placement needs a dead time), got {args.L}"
        )
    try:
        return SOPTD(**explicit), None
    except ValueError as exc:
        raise UsageError.of(exc, "invalid plant: ") from None


def count(text: str) -> int:
    """A whole number as users write it: ``100000``, ``100_000`` or ``1e5`` (argparse type).

    >>> count("1e6"), count("2_000")
    (1000000, 2000)
    """
    try:
        return int(text.replace("_", ""))
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not value.is_integer() or abs(value) > 2**53:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}")
    return int(value)


#: the library's parameters whose flag is not the parameter with dashes (``pade_order`` is
#: set by ``--pade-order``: :func:`flags_of` reads those off the parser)
_FLAGS = {
    "zeta": "--zeta-ol",
    "n_plants": "--plants",
    # the filter, the sample time and the method as convert() and evaluate() spell them
    "N": "--filter-n",
    "Tf": "--filter-tf",
    "Ts": "--ts",
    "method": "--discretization",
}


def flags_of(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Each destination of ``parser`` and of its subcommands, and the long flag that sets it."""
    out: dict[str, str] = {}
    stack = [parser]
    while stack:
        p = stack.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                stack.extend(action.choices.values())
            longs = [o for o in action.option_strings if o.startswith("--")]
            if longs:
                out.setdefault(action.dest, longs[0])
    return out


def _plant_from_model(path: str) -> tuple[SOPTD, float | None]:
    """The plant of a model document (``{"plant": {"K", "L", "T", "zeta"}, ...}``) with the
    first-order model it carries, and the sample interval of the data it was fitted to."""
    from ..plants.delay_floor import model_plant

    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
        interval = doc.get("sample_interval")
        return model_plant(doc), None if interval is None else float(interval)
    except OSError as exc:
        raise UsageError(f"--model {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UsageError(f"--model {path}: not a model document (not JSON text)") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UsageError(f"--model {path}: not a model document ({exc})") from None


def _range(name: str) -> Callable[[Sequence[float]], tuple[float, float]]:
    def check(values: Sequence[float]) -> tuple[float, float]:
        lo, hi = values
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise UsageError(f"--{name} bounds must be finite")
        return lo, hi

    return check


def add_sampling_arguments(
    g: argparse._ActionsContainer, samples_help: str, preset: str, preset_help: str
) -> None:
    """--samples, --seed, --preset and --pole-types, shared by design and study."""
    g.add_argument("--samples", type=count, default=100_000, help=samples_help)
    g.add_argument("--seed", type=count, default=0, help="random seed (0)")
    g.add_argument("--preset", choices=PRESET_NAMES, default=preset, help=preset_help)
    g.add_argument(
        "--pole-types",
        type=csv_list,
        default=list(POLE_TYPES),
        help="comma-separated subset of complex,real,mixed",
    )


def add_method_arguments(g: argparse._ActionsContainer) -> None:
    """--kp-from, --formulas and --pade-order, shared by design and study."""
    g.add_argument(
        "--kp-from",
        type=csv_list,
        default=list(DEFAULT_KP_FROM),
        help="comma-separated Kp expressions among s1..s(r+1),lsq (s1,s2,s3,s4)",
    )
    g.add_argument(
        "--formulas",
        choices=FORMULAS,
        default="derived",
        help="derived (default) or the paper's printed closed forms",
    )
    g.add_argument("--pade-order", type=count, default=3, help="design Padé order r (3)")


def add_design_arguments(d: argparse.ArgumentParser) -> None:
    g = d.add_argument_group("design")
    add_sampling_arguments(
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
    add_method_arguments(g)
    g.add_argument(
        "--box-scale",
        choices=BOX_SCALES,
        default=None,
        help="omega_cl in rad/s (absolute) or in units of 1/tau_s, the plant's time scale "
        "(plant); default plant for --model, absolute otherwise",
    )
    g.add_argument(
        "--stability",
        choices=STABILITY_MODES,
        default="pade",
        help="count stable samples with the Padé loop (default) or the exact delay",
    )
    g.add_argument(
        "--stability-pade-order",
        type=count,
        default=None,
        help="Padé order of the stability test (default: the design order)",
    )
    g.add_argument(
        "--shards",
        type=count,
        default=1,
        help="split sampling into N parts run in turn (the result does not change)",
    )
    g.add_argument(
        "--threads",
        type=count,
        default=1,
        help="sample N blocks side by side on N cores (1; the result does not change)",
    )
    g.add_argument("--random-state", type=count, default=0, help="seed of the clustering (0)")
    g.add_argument(
        "--max-ms",
        type=float,
        metavar="MS",
        help="keep only samples whose Ms with the true delay is at most MS (> 1)",
    )
    g.add_argument(
        "--min-pm",
        type=float,
        metavar="DEG",
        help="keep only samples whose phase margin with the true delay is at least DEG",
    )


def space_from_args(args: argparse.Namespace) -> DesignSpace:
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    if args.shards < 1:
        raise UsageError(f"--shards must be >= 1, got {args.shards}")
    if args.threads < 1:
        raise UsageError(f"--threads must be >= 1, got {args.threads}")
    base = PRESETS[args.preset]
    try:
        return DesignSpace(
            m=_range("m")(args.m) if args.m else base.m,
            zeta_cl=_range("zeta-cl")(args.zeta_cl) if args.zeta_cl else base.zeta_cl,
            omega_cl=_range("omega-cl")(args.omega_cl) if args.omega_cl else base.omega_cl,
        )
    except ValueError as exc:
        raise UsageError.of(exc) from None


def say_scale_note(plant: SOPTD, box_scale: str) -> None:
    """On stderr, before the work: the design's note on an absolute box far from the plant's
    time scale (:attr:`DesignConfig.scale_note`; the document's notes repeat it after)."""
    if plant.L > 0:
        note = DesignConfig(plant, 1, 0, box_scale=box_scale).scale_note
        if note is not None:
            print(f"pidpole: note: {note}", file=sys.stderr)


def design_options(args: argparse.Namespace, plant: SOPTD | None = None) -> dict[str, Any]:
    """The keyword arguments of :func:`pidpole_core.design` the design arguments give: the
    box, the method's options (:data:`~pidpole_core.tuning.pipeline.config.METHOD_OPTIONS`, one
    flag each) and how to run it. ``--box-scale`` defaults to ``plant`` for an identified model
    (``--model``) and to ``absolute`` (the paper's convention) otherwise; an absolute box on a
    plant whose time scale is far from 1 s is said on stderr."""
    options = {name: getattr(args, name) for name in METHOD_OPTIONS}
    if options["box_scale"] is None:
        options["box_scale"] = "plant" if getattr(args, "model", None) else "absolute"
    if plant is not None:
        say_scale_note(plant, options["box_scale"])
    return {
        "space": space_from_args(args),
        **options,
        "shards": args.shards,
        "threads": args.threads,
    }


def add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")


def add_gains_argument(p: argparse.ArgumentParser, required: bool) -> None:
    p.add_argument(
        "--gains",
        nargs=3,
        type=float,
        metavar=("KP", "KI", "KD"),
        required=required,
        help="parallel PID gains Kp Ki Kd",
    )


def gains_from_args(args: argparse.Namespace) -> tuple[float, float, float]:
    if args.gains is None:
        raise UsageError("--gains KP KI KD is required here")
    if not all(math.isfinite(g) for g in args.gains):
        raise UsageError("--gains must be finite numbers")
    kp, ki, kd = args.gains
    return float(kp), float(ki), float(kd)


def int_or_exact(name: str, value: str) -> int | None:
    """``None`` for ``"exact"``, else a Padé order >= 1."""
    if value == "exact":
        return None
    try:
        out = int(value)
    except ValueError:
        raise UsageError(f"{name} must be 'exact' or a Padé order") from None
    if out < 1:
        raise UsageError(f"{name} must be 'exact' or a Padé order >= 1")
    return out
