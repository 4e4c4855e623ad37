"""Self-contained HTML report of a study: tables and figures (PNG embedded as data URIs).

One file, no external resources: it can be mailed, archived or served as it is.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..plants.plant import SOPTD
from ..tuning.pipeline import POINT_COLUMNS
from .rules import scaled_label
from .stats import MANOVA_STATS, VARIABLES

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .runner import StudyResult

__all__ = ["render_report", "write_report"]

_CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#f0f0f0} td.l,th.l{text-align:left}
img{max-width:100%;display:block;margin:.5em 0 1.5em;border:1px solid #eee}
h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:2em}
.note{color:#555;font-size:13px}
"""


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float):
        if not math.isfinite(v):
            return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]], left: int = 1) -> str:
    def cell(tag: str, i: int, v: Any) -> str:
        cls = ' class="l"' if i < left else ""
        return f"<{tag}{cls}>{v if tag == 'th' else _num(v)}</{tag}>"

    head = "".join(cell("th", i, html.escape(str(h))) for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _img(fig: Figure, alt: str) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _designs_table(doc: Mapping[str, Any]) -> str:
    rows = []
    for name, d in doc["designs"].items():
        for pt in d["pole_types"]:
            r = d["robust"].get(pt)
            sel = d["selected"].get(pt)
            rob = (d.get("robustness") or {}).get(pt) or {}
            meas = (r or {}).get("measures") or {}
            rows.append(
                [
                    name,
                    pt,
                    sel,
                    d["counts"][pt][sel] if sel else 0,
                    d["volume_fraction"][pt][sel] if sel else 0.0,
                    r and r["Kp"],
                    r and r["Ki"],
                    r and r["Kd"],
                    r and r["modality"]["k"],
                    meas.get("stable"),
                    meas.get("Ms"),
                    meas.get("Gm"),
                    meas.get("Pm"),
                    (rob.get("pade") or {}).get("max_allowable"),
                    (rob.get("exact") or {}).get("max_allowable"),
                ]
            )
    header = [
        "plant",
        "pole type",
        "Kp from",
        "stable",
        "volume fraction",
        "Kp",
        "Ki",
        "Kd",
        "modes",
        "stable loop",
        "Ms",
        "Gm",
        "Pm (deg)",
        "dmax Padé",
        "dmax exact",
    ]
    return _table(header, rows, left=3)


def _rules_section(doc: Mapping[str, Any]) -> str:
    parts = []
    for pt, by_gain in doc["tuning_rules"].items():
        rows = []
        for gain, r in by_gain.items():
            label = scaled_label(gain, r.get("scaling", "K"))
            if "error" in r:
                rows.append([label, f"no rule: {r['error']}", None, None, None, None])
                continue
            terms = ", ".join(
                f"{t} = {_num(c)} ± {_num(e, 2)}"
                for t, c, e in zip(r["terms"], r["coefficients"], r["stderr"], strict=True)
            )
            rows.append([label, terms, r["rmse"], r["r2"], r["adj_r2"], r["n"]])
        parts.append(f"<h3>{html.escape(pt)} poles</h3>")
        parts.append(
            _table(
                ["gain", "coefficients ± standard error", "RMSE", "R²", "adj. R²", "plants"],
                rows,
                left=2,
            )
        )
    return "".join(parts)


def _tests_section(tests: Mapping[str, Any]) -> str:
    if "error" in tests:
        return f"<p>Not computed: {html.escape(tests['error'])}</p>"
    out = [
        f"<p class='note'>{tests['groups']} groups, {tests['n']} stable points, variables "
        f"{', '.join(tests['variables'])}.</p>"
    ]
    header = ["test", "statistic", "value", "F", "df1", "df2", "p"]
    rows = [
        ["one-way MANOVA", s, *(tests["manova"][s][k] for k in ("value", "F", "df1", "df2", "p"))]
        for s in MANOVA_STATS
    ]
    for hyp in ("intercept", "group"):
        rows += [
            [
                f"repeated measures: {hyp}",
                s,
                *(tests["manova_repeated"][hyp][s][k] for k in ("value", "F", "df1", "df2", "p")),
            ]
            for s in MANOVA_STATS
        ]
    out.append(_table(header, rows, left=2))
    rows = [
        [
            v,
            tests["kruskal"][v]["chi2"],
            tests["kruskal"][v]["p"],
            tests["kruskal"][v]["p_bonferroni"],
            tests["ks"][v]["statistic"],
            tests["ks"][v]["p"],
        ]
        for v in tests["variables"]
    ]
    out.append(
        _table(["variable", "Kruskal–Wallis χ²", "p", "p (Bonferroni)", "KS D", "KS p"], rows)
    )
    return "".join(out)


def render_report(
    result: StudyResult,
    *,
    figures: bool = True,
    contour_grid: int = 5,
    progress: Callable[[str], None] | None = None,
) -> str:
    """HTML of a :class:`~pidpole_core.studies.runner.StudyResult` (figures need its designs)."""
    from ..figures import LAYOUT

    token = LAYOUT.set(None)  # fixed margins: constrained layout is ~40 % of the drawing
    try:
        return _render(result, figures=figures, contour_grid=contour_grid, progress=progress)
    finally:
        LAYOUT.reset(token)


def _render(
    result: StudyResult,
    *,
    figures: bool,
    contour_grid: int,
    progress: Callable[[str], None] | None,
) -> str:
    from ..analysis.robustness import iso_peaks
    from ..figures import (
        plot_boxplots,
        plot_contours,
        plot_correlation,
        plot_cost,
        plot_distances,
        plot_pole_zero,
        plot_regions,
        plot_responses,
    )

    say = progress or (lambda _m: None)
    doc = result.document
    cfg = doc["config"]
    body = [
        "<h1>pidpole study</h1>",
        f"<p>{len(doc['designs'])} plants × {len(cfg['pole_types'])} pole types; "
        f"{cfg['samples']} samples per plant, seed {cfg['seed']}, preset "
        f"{html.escape(cfg['preset'])}, Padé order {cfg['pade_order']}.</p>",
        "<h2>Robust designs</h2>",
        "<p class='note'>dmax: maximum allowable simultaneous perturbation of L, T and zeta "
        f"({cfg['robustness_plants']} plants per 5 % level). Measures on the Padé loop.</p>",
        _designs_table(doc),
        "<h2>Tuning rules</h2>",
        "<p class='note'>K·gain as a polynomial in x = L/T and z = zeta; the term set with the "
        "largest adjusted R² is kept.</p>",
        _rules_section(doc),
        "<h2>Hypothesis tests</h2>",
        _tests_section(doc["tests"]),
        "<h2>Correlation of the measures</h2>",
    ]
    corr = doc["correlation"]
    flagged = [[f["a"], f["b"], f["r"]] for f in corr["flagged"]]
    body.append(
        f"<p class='note'>Across {corr['n']} robust controllers; pairs with |R| > "
        f"{corr['threshold']}:</p>"
    )
    body.append(_table(["measure", "measure", "R"], flagged, left=2))
    if figures and corr.get("matrix"):
        say("figure: correlation")
        body.append(_img(plot_correlation(corr["matrix"], corr["measures"]), "correlation matrix"))
    if doc.get("cost"):
        cost = doc["cost"]
        body.append("<h2>Cost</h2>")
        body.append(
            _table(
                ["samples", "sampling s"], [[c["samples"], c["seconds"]] for c in cost["sampling"]]
            )
        )
        body.append(
            _table(["points", "k-means s"], [[c["points"], c["seconds"]] for c in cost["kmeans"]])
        )
        if figures:
            say("figure: cost")
            body.append(_img(plot_cost(cost), "cost study"))
    designs = getattr(result, "designs", None) or {}
    if figures and designs:
        groups = {}
        for name, res in designs.items():
            for pt in res.config.pole_types:
                if res.selected.get(pt) is not None:
                    groups[f"{name}/{pt}"] = res.stable_points(pt)
        if groups:
            say("figure: box plots")
            body.append("<h2>Stable points per group</h2>")
            body.append(
                _img(
                    plot_boxplots(groups, VARIABLES, [POINT_COLUMNS.index(v) for v in VARIABLES]),
                    "box plots of the six variables per group",
                )
            )
        plants = {
            name: SOPTD(**{k: p[k] for k in ("K", "L", "T", "zeta")}, name=name)
            for name, p in doc["plants"].items()
        }
        for name, res in designs.items():
            say(f"figures: {name}")
            d = doc["designs"][name]
            plant = plants[name]
            body.append(f"<h2>{html.escape(str(plant))}</h2>")
            pts = {
                pt: res.stable_points(pt)
                for pt in res.config.pole_types
                if res.selected.get(pt) is not None
            }
            robust = {pt: d["robust"][pt] for pt in pts}
            if not pts:
                body.append("<p>No stabilising sample.</p>")
                continue
            body.append(
                _img(
                    plot_regions(pts, robust, f"{name}: stable regions"),
                    f"{name} stability regions",
                )
            )
            body.append(
                _img(
                    plot_distances(pts, robust, f"{name}: distance to the centroid"),
                    f"{name} distance histograms",
                )
            )
            gains = {pt: (r["Kp"], r["Ki"], r["Kd"]) for pt, r in robust.items()}
            # 25 steps per dead time: ample for a figure (the scheme is second-order accurate)
            fig = plot_responses(plant, gains, steps_per_delay=25)
            body.append(_img(fig, f"{name} responses"))
            main = "real" if "real" in gains else next(iter(gains))
            body.append(_img(plot_pole_zero(plant, gains[main]), f"{name} pole-zero map"))
            iso = iso_peaks(plant, gains[main], d=0.5, n=contour_grid, measures=("Ms",))
            fig = plot_contours(iso, "Ms")
            fig.suptitle(f"{name}, {main} poles: Ms under perturbation ±50 %")
            body.append(_img(fig, f"{name} iso-performance contours"))
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<title>pidpole study</title>"
        f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>"
    )


def write_report(result: StudyResult, directory: str | Path, **kwargs: Any) -> Path:
    """Write ``index.html`` (the report) and ``study.json`` into ``directory``."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    (out / "index.html").write_text(render_report(result, **kwargs), encoding="utf-8")
    (out / "study.json").write_text(json.dumps(result.document, allow_nan=False), "utf-8")
    return out / "index.html"
