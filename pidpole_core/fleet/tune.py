"""A plant's loops tuned in one go: per loop the identified model, the robust controller of
its dominant-pole design (and its certificate when asked), SIMC beside it, or why the loop
cannot be tuned; then a summary that ranks the loops by what to act on first
(docs/method.md §22).

The work is batches of loops (:func:`fleet_steps`, pieces of :mod:`pidpole_core.pieces`): each
loop's document depends on its data and the options alone, so the fleet's document is the
same for any batch size, process count or worker count.
"""

from __future__ import annotations

import csv
import math
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, TextIO

import numpy as np

from ..analysis.measures import evaluate
from ..exceptions import DataError, OptionError
from ..implement.forms import standard_form
from ..pieces import Steps, run_steps
from ..plants.delay_floor import floor_delay, model_plant
from ..plants.identification import StepNotLogged, identify
from ..plants.plant import SOPTD
from ..tuning.recommendation import DEFAULT_MAX_MS, recommend
from .loops import LoopData

__all__ = [
    "CSV_COLUMNS",
    "DEFAULTS",
    "PIECES",
    "REASONS",
    "fleet",
    "fleet_document",
    "fleet_rows",
    "fleet_steps",
    "tune_batch",
    "tune_loop",
    "write_csv",
]

#: the options of a fleet and their defaults (the command line's flags by the same names)
DEFAULTS: dict[str, Any] = {
    "samples": 20_000,
    "seed": 0,
    "preset": "published",
    "box_scale": "plant",
    "max_ms": None,
    "structure": "auto",
    "max_nrmse": 30.0,
    "certify": False,
    "region_scale": 1.0,
}
#: why a loop is not tuned: code -> what it means
REASONS = {
    "unreadable": "its rows could not be read",
    "too_few_rows": "fewer than 10 samples",
    "no_input_change": "the input never changes: no step to identify from",
    "fit_failed": "no model could be fitted",
    "fit_too_poor": "the model fits the data too poorly (NRMSE above max_nrmse)",
    "no_controller": "no stable, implementable controller",
    "tuning_failed": "the computation failed on this loop's data",
}
#: loops per piece by default: tens, so a piece's overhead is a few per cent of its work
BATCH = 20


def _options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    out = dict(DEFAULTS)
    for k, v in (options or {}).items():
        if k not in DEFAULTS:
            raise OptionError(k, f"not an option of a fleet; the options: {', '.join(DEFAULTS)}")
        out[k] = v
    if not (isinstance(out["samples"], int) and out["samples"] >= 1):
        raise OptionError("samples", "must be an integer >= 1")
    if out["max_ms"] is not None and not out["max_ms"] > 1:
        raise OptionError("max_ms", "must be > 1")
    if not (out["max_nrmse"] > 0):
        raise OptionError("max_nrmse", "must be > 0")
    if not (0 < out["region_scale"] <= 10):
        raise OptionError("region_scale", "must be in (0, 10]")
    return out


def _blank(data: LoopData) -> dict[str, Any]:
    """A loop's document before anything is known of it."""
    return {
        "loop": data.loop,
        "n": int(data.t.size),
        "model": None,
        "controller": None,
        "recommended": None,
        "baselines": {},
        "current": None,
        "warnings": list(data.notes),
        "reason": None,
        "reason_code": None,
    }


def _untuned(doc: dict[str, Any], code: str, detail: str) -> dict[str, Any]:
    return doc | {"controller": None, "reason": f"{REASONS[code]}: {detail}", "reason_code": code}


def _flat(
    stable: bool, measures: Mapping[str, Any], exact: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The measures a fleet reports: the true delay's Ms, Pm, Gm, the Padé loop's IAEs."""
    ex = exact or {}
    return {
        "stable": bool(ex.get("stable")),
        "Ms": ex.get("Ms"),
        "Pm": ex.get("Pm"),
        "Gm": ex.get("Gm"),
        "IAE_ld": measures.get("IAE_ld") if stable else None,
        "IAE_sp": measures.get("IAE_sp") if stable else None,
    }


def _measures(plant: Any, gains: Sequence[float]) -> dict[str, Any]:
    ev = evaluate(plant, tuple(float(g) for g in gains))
    return _flat(ev.stable, ev.measures, ev.exact)


def _of(row: Mapping[str, Any]) -> dict[str, Any]:
    """The fleet's measures of a design's or a rule's row (their ``measures``)."""
    m = row["measures"]
    return _flat(bool(m.get("stable", True)), m, m.get("exact"))


def tune_loop(
    data: LoopData,
    options: Mapping[str, Any] | None = None,
    current: Sequence[float] | None = None,
) -> dict[str, Any]:
    """One loop's document: ``{"loop", "n", "model", "controller", "recommended",
    "baselines", "current", "warnings", "reason", "reason_code"}``; ``controller`` is
    ``None`` exactly when ``reason`` says why."""
    from ..tuning.pipeline import design

    opts = _options(options)
    doc = _blank(data)
    if data.error is not None:
        return _untuned(doc, "unreadable", data.error)
    if data.t.size < 10:
        return _untuned(doc, "too_few_rows", f"{data.t.size} sample(s)")
    try:
        ident = identify(
            data.t, data.u, data.y, structure=opts["structure"], initial_input=data.initial_input
        )
    except StepNotLogged as exc:
        return _untuned(doc, "no_input_change", str(exc))
    except DataError as exc:
        code = "no_input_change" if "constant" in str(exc) else "fit_failed"
        return _untuned(doc, code, str(exc))
    except ValueError as exc:
        return _untuned(doc, "fit_failed", str(exc))
    model = ident.to_dict()
    model.pop("covariance", None)
    model.pop("candidates", None)
    doc["model"] = model
    doc["warnings"] += list(ident.warnings)
    nrmse = float(ident.fit["nrmse"])
    if not nrmse <= opts["max_nrmse"]:
        return _untuned(doc, "fit_too_poor", f"NRMSE {nrmse:.1f} % > {opts['max_nrmse']:g} %")
    plant, floor_notes = floor_delay(model_plant(model), ident.sample_interval, None)
    doc["warnings"] += floor_notes
    # a reverse-acting loop (negative gain) is designed on its mirror: K C is what the loop
    # sees, so the mirror's gains negated give the same closed loop, and the design's box and
    # the rules' formulas stay in the positive range they are stated for
    sign = -1.0 if plant.K < 0 else 1.0
    mirror = _mirrored(plant, sign)
    res = design(
        mirror,
        opts["samples"],
        opts["seed"],
        preset=opts["preset"],
        box_scale=opts["box_scale"],
        max_ms=opts["max_ms"],
    )
    # the rules are on the first-order model the plant carries (an FOPTD fit's own)
    rules = res.classical
    robust = recommend(res.robust, {}, max_ms=opts["max_ms"])
    overall = recommend(res.robust, rules, max_ms=opts["max_ms"])
    chosen = robust
    if robust.get("controller") is None or not robust["meets_target"]:
        # no robust design is implementable and within the Ms target (the method's limit on
        # delay- and lag-dominant plants): the controller §20 recommends among the robust
        # designs and the rules, said so
        chosen = overall
        if chosen.get("controller") is None:
            return _untuned(doc, "no_controller", chosen["reason"])
        if chosen["controller"] != robust.get("controller"):
            why = (
                f"no robust design is implementable ({robust['reason']})"
                if robust.get("controller") is None
                else f"no robust design meets Ms <= {robust['target']['Ms']:g} (the best, "
                f"{robust['controller']}, has Ms {robust['Ms']:.3g})"
            )
            doc["warnings"].append(f"{why}: the controller is {chosen['controller']}, §20's choice")
    g = chosen["gains"]
    gains = (sign * float(g["Kp"]), sign * float(g["Ki"]), sign * float(g["Kd"]))
    name = chosen["controller"]
    # the mirrored loop is the loop itself (K C unchanged, bit for bit): its measures hold
    row = res.robust[name.removeprefix("robust-")] if chosen["source"] == "robust" else rules[name]
    assert row is not None  # recommend chose it
    doc["controller"] = {
        "source": name,
        "action": "reverse" if sign < 0 else "direct",
        "gains": dict(zip(("Kp", "Ki", "Kd"), gains, strict=True)),
        "standard": standard_form(*gains),
        "measures": _of(row),
        "meets_target": chosen["meets_target"],
    }
    doc["recommended"] = {"controller": overall.get("controller"), "reason": overall["reason"]}
    for name in ("SIMC", "SIMC-PI"):
        rule = rules.get(name) or {}
        if rule.get("gains") is None:
            doc["baselines"][name] = {"gains": None, "reason": rule.get("reason")}
            continue
        rg = tuple(sign * float(rule["gains"][k]) for k in ("Kp", "Ki", "Kd"))
        doc["baselines"][name] = {
            "gains": dict(zip(("Kp", "Ki", "Kd"), rg, strict=True)),
            "measures": _of(rule),
        }
    if current is not None:
        doc["current"] = {
            "gains": dict(zip(("Kp", "Ki", "Kd"), (float(v) for v in current), strict=True)),
            "measures": _measures(plant, current),
        }
    if opts["certify"]:
        doc["controller"]["certificate"] = _certificate(ident, plant, opts)
    return doc


def _mirrored(plant: SOPTD, sign: float) -> SOPTD:
    """The plant with its gain (and its first-order model's) times ``sign``."""
    f = plant.foptd
    foptd = None if f is None else (sign * f[0], f[1], f[2])
    return SOPTD(sign * plant.K, plant.L, plant.T, plant.zeta, foptd=foptd)


def _certificate(ident: Any, plant: SOPTD, opts: Mapping[str, Any]) -> dict[str, Any]:
    """A controller certified over the model's 95 % intervals (scaled about their centre by
    ``region_scale``; a reverse-acting loop on its mirror, as its design), or why there is
    none. The certificate is of its own controller, which ``gains`` gives."""
    from dataclasses import replace

    from ..certify import Region, certify

    try:
        region = Region.from_intervals(ident.structure, ident.to_dict()["ci95"])
        if opts["region_scale"] != 1.0:
            region = region.shrunk(opts["region_scale"], region.centre())
        if not region.contains(plant):
            return {"certified": False, "reason": "the floored delay is outside the intervals"}
        sign = -1.0 if plant.K < 0 else 1.0
        lo, hi = sorted((sign * region.K[0], sign * region.K[1]))
        mirror = replace(region, K=(lo, hi))
        c = certify(
            _mirrored(plant, sign),
            mirror,
            max_ms=opts["max_ms"],
            samples=opts["samples"],
            seed=opts["seed"],
            preset=opts["preset"],
            box_scale=opts["box_scale"],
        ).to_dict()
    except (OptionError, ValueError) as exc:
        return {"certified": False, "reason": str(exc)}
    out = {k: c[k] for k in ("certified", "ms_upper_bound", "ms_worst_found")}
    out["gains"] = {k: sign * v for k, v in c["gains"].items()}
    out["region"] = region.to_dict()
    return out


def tune_batch(
    loops: list[dict[str, Any]],
    options: dict[str, Any],
    current: dict[str, list[float]] | None = None,
) -> list[dict[str, Any]]:
    """A piece: the documents of a batch of loops (:meth:`LoopData.to_dict` each)."""
    out = []
    for d in loops:
        data = LoopData.from_dict(d)
        try:
            out.append(tune_loop(data, options, (current or {}).get(data.loop)))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            # data no check foresaw (extreme scales, a current controller the measures cannot
            # take): this loop says why, the others go on
            why = f"{type(exc).__name__}: {exc}"[:300]
            out.append(_untuned(_blank(data), "tuning_failed", why))
    return out


#: the function of :func:`fleet_steps`'s pieces, by name
PIECES = {"tune": tune_batch}


def _f(v: Any) -> float:
    return math.inf if v is None else float(v)


def fleet_document(
    loops: list[dict[str, Any]], options: Mapping[str, Any], current: bool = False
) -> dict[str, Any]:
    """The fleet's document from its loops' (in the file's order): ``{"loops", "summary",
    "options"}``. The summary counts the loops tuned and not tuned (by reason), and ranks the
    loops by what to act on first: a current controller unstable on the model, or beyond
    ``max_ms`` (2 by default); the largest expected improvement in load IAE over it; the
    loops whose model is poorly identified (warnings); the loops that cannot be tuned."""
    opts = _options(options)
    target = DEFAULT_MAX_MS if opts["max_ms"] is None else float(opts["max_ms"])
    tuned = [d for d in loops if d["controller"] is not None]
    reasons = Counter(d["reason_code"] for d in loops if d["controller"] is None)
    ranking: list[tuple[int, float, str, str]] = []
    for d in loops:
        c, cur = d["controller"], d["current"]
        if c is None:
            ranking.append((4, 0.0, d["loop"], f"not tuned: {d['reason']}"))
            continue
        new = c["measures"]
        if cur is not None:
            m = cur["measures"]
            if not m["stable"]:
                why = "the current controller is unstable on the identified model"
                ranking.append((0, 0.0, d["loop"], why))
                continue
            ms, ms_new = _f(m["Ms"]), _f(new["Ms"])
            if ms > target:
                why = f"the current controller's Ms {ms:.3g} exceeds {target:g} (new {ms_new:.3g})"
                ranking.append((1, -ms, d["loop"], why))
                continue
            old_iae, new_iae = _f(m["IAE_ld"]), _f(new["IAE_ld"])
            gain = old_iae / new_iae if new_iae > 0 else 0.0
            if gain >= 1.1:
                why = f"load IAE {old_iae:.4g} -> {new_iae:.4g} ({gain:.2g}x better)"
                ranking.append((2, -gain, d["loop"], why))
                continue
        if any(w.startswith("fit poor") or "poorly determined" in w for w in d["warnings"]):
            ranking.append((3, 0.0, d["loop"], "the model is poorly identified: test again"))
    ranking.sort(key=lambda r: (r[0], r[1]))
    return {
        "loops": loops,
        "summary": {
            "loops": len(loops),
            "tuned": len(tuned),
            "not_tuned": dict(sorted(reasons.items())),
            "with_current": sum(1 for d in loops if d["current"] is not None),
            "ranking": [{"loop": loop, "why": why} for _, _, loop, why in ranking],
            "target": {"Ms": target},
        },
        "options": opts,
    }


def fleet_steps(
    loops: Iterable[LoopData],
    options: Mapping[str, Any] | None = None,
    *,
    current: Mapping[str, Sequence[float]] | None = None,
    batch: int = BATCH,
) -> Steps:
    """:func:`fleet` as batches of pieces: one piece per ``batch`` loops, then the summary."""
    opts = _options(options)
    if batch < 1:
        raise OptionError("batch", "must be >= 1")
    data = [d.to_dict() for d in loops]
    if not data:
        raise ValueError("the fleet has no loop")
    names = [d["loop"] for d in data]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise DataError("loop", f"loop ids given twice: {', '.join(repeated[:5])}")
    cur = {str(k): list(v) for k, v in (current or {}).items() if k in set(names)}
    parts = yield [
        ("tune", {"loops": data[i : i + batch], "options": opts, "current": cur or None})
        for i in range(0, len(data), batch)
    ]
    docs = [doc for part in parts for doc in part]
    return fleet_document(docs, opts)


def fleet(
    loops: Iterable[LoopData],
    options: Mapping[str, Any] | None = None,
    *,
    current: Mapping[str, Sequence[float]] | None = None,
    batch: int = BATCH,
) -> dict[str, Any]:
    """Tune every loop (module docstring); the fleet's document with its ``timing``.

    Examples
    --------
    >>> from pidpole_core import SOPTD
    >>> from pidpole_core.plants.identification import simulate
    >>> t = np.arange(0.0, 60.0, 0.5)
    >>> u = np.where(t >= 5.0, 1.0, 0.0)
    >>> ok = LoopData("FIC-101", t, u, simulate(SOPTD.from_lags(2.0, 6.0, 2.0, L=1.5), t, u))
    >>> flat = LoopData("TIC-7", t, np.zeros_like(t), np.zeros_like(t))
    >>> doc = fleet([ok, flat], {"samples": 5000})
    >>> doc["summary"]["tuned"], doc["summary"]["not_tuned"]
    (1, {'no_input_change': 1})
    >>> round(doc["loops"][0]["model"]["dc_gain"], 3)
    2.0
    """
    t0 = time.perf_counter()
    doc = run_steps(fleet_steps(loops, options, current=current, batch=batch), PIECES)
    doc["timing"] = {"total_s": time.perf_counter() - t0}
    return dict(doc)


#: the columns of a fleet's CSV (:func:`fleet_rows`), one row per loop
CSV_COLUMNS = (
    "loop", "tuned", "reason_code", "reason", "rank", "why", "n", "structure", "dc_gain", "L",
    "T", "zeta", "nrmse", "controller", "recommended", "action", "Kp", "Ki", "Kd", "Kc", "Ti",
    "Td", "Ms", "Pm", "IAE_ld", "SIMC_Kp", "SIMC_Ki", "SIMC_Kd", "SIMC_Ms", "SIMC_IAE_ld",
    "current_Ms", "current_IAE_ld", "certified", "warnings",
)  # fmt: skip


def fleet_rows(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per loop of a fleet's document (:data:`CSV_COLUMNS`), in the file's order;
    ``rank`` is the loop's place in the summary's ranking (empty when it is not ranked)."""
    rank = {r["loop"]: (k + 1, r["why"]) for k, r in enumerate(doc["summary"]["ranking"])}
    rows = []
    for d in doc["loops"]:
        m, c = d["model"] or {}, d["controller"] or {}
        g, st, me = c.get("gains") or {}, c.get("standard") or {}, c.get("measures") or {}
        simc = d["baselines"].get("SIMC") or {}
        sg, sm = simc.get("gains") or {}, simc.get("measures") or {}
        cur = (d["current"] or {}).get("measures") or {}
        plant = m.get("plant") or {}
        place, why = rank.get(d["loop"], (None, None))
        rows.append({
            "loop": d["loop"], "tuned": d["controller"] is not None,
            "reason_code": d["reason_code"], "reason": d["reason"], "rank": place, "why": why,
            "n": d["n"], "structure": m.get("structure"), "dc_gain": m.get("dc_gain"),
            "L": plant.get("L"), "T": plant.get("T"), "zeta": plant.get("zeta"),
            "nrmse": (m.get("fit") or {}).get("nrmse"), "controller": c.get("source"),
            "recommended": (d.get("recommended") or {}).get("controller"),
            "action": c.get("action"), "Kp": g.get("Kp"), "Ki": g.get("Ki"), "Kd": g.get("Kd"),
            "Kc": st.get("Kc"), "Ti": st.get("Ti"), "Td": st.get("Td"), "Ms": me.get("Ms"),
            "Pm": me.get("Pm"), "IAE_ld": me.get("IAE_ld"), "SIMC_Kp": sg.get("Kp"),
            "SIMC_Ki": sg.get("Ki"), "SIMC_Kd": sg.get("Kd"), "SIMC_Ms": sm.get("Ms"),
            "SIMC_IAE_ld": sm.get("IAE_ld"), "current_Ms": cur.get("Ms"),
            "current_IAE_ld": cur.get("IAE_ld"),
            "certified": (c.get("certificate") or {}).get("certified"),
            "warnings": " | ".join(d["warnings"]),
        })  # fmt: skip
    return rows


def write_csv(doc: Mapping[str, Any], out: TextIO) -> None:
    """The fleet's rows (:func:`fleet_rows`) as CSV text."""
    w = csv.DictWriter(out, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in fleet_rows(doc):
        w.writerow({k: "" if v is None else v for k, v in row.items()})
