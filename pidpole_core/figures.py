"""Figures (matplotlib, object API, no display needed): PNG or SVG by the file extension."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from contextvars import ContextVar
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ._types import FloatArray
from .plants.plant import SOPTD

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .plants.identification import Identification

__all__ = [
    "plot_boxplots",
    "plot_contours",
    "plot_correlation",
    "plot_cost",
    "plot_distances",
    "plot_identification",
    "plot_pole_zero",
    "plot_region",
    "plot_regions",
    "plot_responses",
    "save",
]

FORMATS = (".png", ".svg")
_Layout = Literal["constrained", "compressed", "tight"]


#: Layout engine of new figures (per thread). The report sets None (fixed margins):
#: constrained layout is about 40 % of the drawing time of its multi-panel figures.
LAYOUT: ContextVar[_Layout | None] = ContextVar("pidpole_figure_layout", default="constrained")


def _figure(width: float, height: float) -> Figure:
    from matplotlib.figure import Figure

    layout = LAYOUT.get()
    fig = Figure(figsize=(width, height), layout=layout)
    if layout is None:
        fig.subplots_adjust(left=0.08, right=0.96, bottom=0.12, top=0.88, wspace=0.35, hspace=0.6)
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (``.png`` or ``.svg``)."""
    out = Path(path)
    if out.suffix.lower() not in FORMATS:
        raise ValueError(f"figure file must end in {' or '.join(FORMATS)}, got {out.name!r}")
    fig.savefig(out, dpi=150)
    return out


def plot_responses(
    plant: SOPTD,
    controllers: Mapping[str, tuple[float, float, float]],
    *,
    pade_order: int | None = None,
    t_end: float | None = None,
    steps_per_delay: int = 200,
    setpoint_weights: tuple[float, float] = (1.0, 1.0),
    u_limits: tuple[float, float] | None = None,
    anti_windup: str = "back-calculation",
    tracking_time: float | None = None,
) -> Figure:
    """Set-point and load-disturbance responses (y and u) of several controllers (the options
    of :func:`pidpole_core.analysis.timeresp.responses`)."""
    from .analysis.measures import evaluate
    from .analysis.timeresp import default_horizon, responses

    fig = _figure(10, 6.5)
    axes = fig.subplots(2, 2, sharex=True)
    # an unstable loop is said in its label; the horizon is the first stable one's
    stable = {}
    for name, gains in controllers.items():
        ev = evaluate(plant, tuple(gains), pade_order=pade_order or 3)
        stable[name] = bool(ev.stable if pade_order is not None else (ev.exact or {}).get("stable"))
    first = next((g for n, g in controllers.items() if stable[n]), next(iter(controllers.values())))
    horizon = t_end or default_horizon(plant, first)
    model = "exact delay" if pade_order is None else f"Padé {pade_order}"
    for name, gains in controllers.items():
        r = responses(
            plant,
            gains,
            pade_order=pade_order,
            t_end=horizon,
            steps_per_delay=steps_per_delay,
            setpoint_weights=setpoint_weights,
            u_limits=u_limits,
            anti_windup=anti_windup,
            tracking_time=tracking_time,
        )
        label = name if stable[name] else f"{name}: UNSTABLE"
        axes[0, 0].plot(r.t, r.setpoint_y, label=label)
        axes[1, 0].plot(r.t, r.setpoint_u, label=label)
        axes[0, 1].plot(r.t, r.disturbance_y, label=label)
        axes[1, 1].plot(r.t, r.disturbance_u, label=label)
    titles = [
        ["set-point step: y", "load disturbance: y"],
        ["set-point step: u", "load disturbance: u"],
    ]
    for i in range(2):
        for j in range(2):
            axes[i, j].set_title(titles[i][j])
            axes[i, j].grid(alpha=0.3)
        axes[1, i].set_xlabel("time t")
    axes[0, 0].set_ylabel("process output y")
    axes[1, 0].set_ylabel("controller output u")
    if u_limits is not None:
        for ax in (axes[1, 0], axes[1, 1]):
            for limit in u_limits:
                ax.axhline(limit, color="0.4", lw=0.8, ls="--")
    axes[0, 0].legend()
    notes = [model]
    if setpoint_weights != (1.0, 1.0):
        notes.append(f"set-point weights b={setpoint_weights[0]:g}, c={setpoint_weights[1]:g}")
    if u_limits is not None:
        notes.append(f"u in [{u_limits[0]:g}, {u_limits[1]:g}], anti-windup: {anti_windup}")
    else:
        notes.append("u without the derivative kick")
    # the plant on its own line: an identified model's polynomial is long
    fig.suptitle(f"{plant}\n{'; '.join(notes)}", fontsize="medium")
    return fig


def plot_pole_zero(
    plant: SOPTD, gains: Sequence[float], orders: Iterable[int] = range(1, 11)
) -> Figure:
    """Closed-loop poles (x) and zeros of T (o) for each Padé order."""
    from matplotlib import colormaps

    from .analysis.timeresp import pole_zero_map

    maps = pole_zero_map(plant, gains, orders)
    fig = _figure(7, 6)
    ax = fig.subplots()
    cmap = colormaps["viridis"]
    keys = sorted(maps)
    for i, r in enumerate(keys):
        color = cmap(i / max(len(keys) - 1, 1))
        p, z = maps[r]["poles"], maps[r]["zeros"]
        ax.scatter(p.real, p.imag, marker="x", color=color, label=f"r = {r}")
        ax.scatter(z.real, z.imag, marker="o", facecolors="none", edgecolors=color)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    Kp, Ki, Kd = gains
    ax.set_title(
        f"{plant}, Kp {Kp:.4g} Ki {Ki:.4g} Kd {Kd:.4g}:\n"
        "closed-loop poles (x) and zeros of T (o) by Padé order r",
        fontsize="medium",
    )
    ax.legend(ncol=2, fontsize="small")
    return fig


def plot_region(
    points: FloatArray,
    robust: Mapping[str, Any] | None,
    title: str = "",
    samples_label: str = "stable samples",
) -> Figure:
    """Stable set of a design in (Kp, Ki, Kd): 3-D and the three 2-D projections, centroid
    (and any further modes) marked. ``samples_label`` names the points (``"kept samples
    (Ms <= 1.6)"`` for a design to a target); a robust controller that is the kept point
    nearest the centroid (``robust_source``) is labelled so."""
    from matplotlib.lines import Line2D

    fig = _figure(11, 8.5)
    pts = np.asarray(points)
    gains = pts[:, 3:6] if pts.shape[1] >= 6 else pts
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    shown = gains if len(gains) <= 20000 else gains[:: len(gains) // 20000 + 1]
    ax3.scatter(*shown.T, s=1, alpha=0.3, label=samples_label)
    names = ("Kp", "Ki", "Kd")
    ax3.set_xlabel("Kp")
    ax3.set_ylabel("Ki")
    ax3.set_zlabel("Kd")
    centres = []
    if robust:
        centres = [(robust["Kp"], robust["Ki"], robust["Kd"], "centroid")]
        for k, mode in enumerate(robust.get("modes", [])[1:], start=2):
            centres.append((mode["Kp"], mode["Ki"], mode["Kd"], f"mode {k}"))
        for x, y, z, label in centres:
            ax3.scatter([x], [y], [z], color="red", s=60, marker="*", label=label)
    nearest = robust is not None and robust.get("robust_source") == "nearest_kept_point"
    handles = [  # the 2-D panels share the 3-D panel's legend
        Line2D([], [], ls="", marker=".", color="C0", label=samples_label),
        Line2D([], [], ls="", marker="*", color="red", ms=12,
               label="kept point nearest the centroid (robust PID)" if nearest
               else "centroid (robust PID)"),
    ]  # fmt: skip
    if len(centres) > 1:
        handles.append(Line2D([], [], ls="", marker="*", color="red", ms=8, label="further modes"))
    # in the 3-D panel's free upper-left corner, clear of the projections' axes
    ax3.legend(handles=handles, loc="upper left", fontsize="small", framealpha=0.9)
    for k, (a, b) in enumerate(((0, 1), (0, 2), (1, 2)), start=2):
        ax = fig.add_subplot(2, 2, k)
        ax.scatter(shown[:, a], shown[:, b], s=1, alpha=0.3)
        for c in centres:
            ax.scatter([c[a]], [c[b]], color="red", s=80, marker="*")
        ax.set_xlabel(names[a])
        ax.set_ylabel(names[b])
        ax.grid(alpha=0.3)
    fig.suptitle(title or f"stable set ({len(gains)} points)")
    return fig


def plot_contours(
    iso: Mapping[str, Any],
    measure: str = "Ms",
    plant: SOPTD | None = None,
    gains: Sequence[float] | None = None,
) -> Figure:
    """Iso-performance contours of one measure over each pair of perturbed parameters; the
    title names the nominal ``plant`` and the controller's ``gains`` when given."""
    pairs = iso["pairs"]
    fig = _figure(5 * len(pairs), 4.5)
    axes = np.atleast_1d(fig.subplots(1, len(pairs)))
    for ax, (key, pair) in zip(axes, pairs.items(), strict=True):
        grid = np.asarray(pair["grids"][measure], dtype=float)
        finite = np.where(np.isfinite(grid), grid, np.nan)
        x, y = pair[pair["x"]], pair[pair["y"]]
        if np.isfinite(finite).sum() >= 4:
            cs = ax.contourf(x, y, finite, levels=12)
            ax.contour(x, y, finite, levels=12, colors="k", linewidths=0.4)
            fig.colorbar(cs, ax=ax, label=f"{measure} ({_MEASURE_WORDS.get(measure, 'value')})")
        unstable = ~np.asarray(pair["grids"]["stable"], dtype=bool)
        if unstable.any():
            X, Y = np.meshgrid(x, y)
            ax.scatter(X[unstable], Y[unstable], marker="x", color="red", s=12, label="unstable")
        ax.plot([x[len(x) // 2]], [y[len(y) // 2]], "w*", ms=12, mec="k", label="nominal plant")
        ax.legend(fontsize="small", loc="upper right")
        ax.set_xlabel(pair["x"])
        ax.set_ylabel(pair["y"])
        ax.set_title(f"{measure} over ({key})")
    what = f"iso-performance, perturbation +-{100 * iso['d']:.0f} %"
    if gains is not None:
        kp, ki, kd = gains
        what = f"{what}; PID Kp {kp:.4g}, Ki {ki:.4g}, Kd {kd:.4g}"
    fig.suptitle(what if plant is None else f"{plant}\n{what}", fontsize="medium")
    return fig


#: what a measure is, for colour-bar labels
_MEASURE_WORDS = {
    "Ms": "peak sensitivity |S|", "Mt": "peak complementary sensitivity |T|",
    "Gm": "gain margin, ratio", "Pm": "phase margin, degrees", "wgc": "rad per time unit",
    **{f"J2{x}": "H2 norm" for x in "dune"}, **{f"Jinf{x}": "H-inf norm" for x in "dune"},
}  # fmt: skip

_PROJECTIONS = ((0, 1), (0, 2), (1, 2))
_GAIN_NAMES = ("Kp", "Ki", "Kd")


def _thin(points: FloatArray, limit: int = 5000) -> FloatArray:
    return points if len(points) <= limit else points[:: len(points) // limit + 1]


def plot_regions(
    points: Mapping[str, FloatArray], robust: Mapping[str, Mapping[str, Any]], title: str
) -> Figure:
    """Stable sets of several designs overlaid in the three 2-D gain projections, each robust
    centroid starred in its design's colour."""
    fig = _figure(13, 4.2)
    axes = fig.subplots(1, 3)
    for k, (key, pts) in enumerate(points.items()):
        if not len(pts):
            continue
        gains = np.asarray(pts)[:, 3:6]
        shown = _thin(gains, 3000)
        color = f"C{k}"
        centre = robust.get(key)
        for ax, (a, b) in zip(axes, _PROJECTIONS, strict=True):
            ax.scatter(shown[:, a], shown[:, b], s=2, alpha=0.35, color=color,
                       label=f"{key} ({len(gains)} stable)")  # fmt: skip
            if centre:
                g = (centre["Kp"], centre["Ki"], centre["Kd"])
                ax.scatter([g[a]], [g[b]], color=color, edgecolors="k", s=140, marker="*")
    for ax, (a, b) in zip(axes, _PROJECTIONS, strict=True):
        ax.set_xlabel(_GAIN_NAMES[a])
        ax.set_ylabel(_GAIN_NAMES[b])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small", markerscale=3)
    fig.suptitle(f"{title} (stars: robust centroids)")
    return fig


def plot_distances(
    points: Mapping[str, FloatArray], robust: Mapping[str, Mapping[str, Any]], title: str
) -> Figure:
    """Histograms of the Euclidean distance of each stable gain triple to its centroid."""
    fig = _figure(6.5, 4)
    ax = fig.subplots()
    for key, pts in points.items():
        centre = robust.get(key)
        if not len(pts) or not centre:
            continue
        g = np.array([centre["Kp"], centre["Ki"], centre["Kd"]])
        dist = np.sqrt(np.sum((np.asarray(pts)[:, 3:6] - g) ** 2, axis=1))
        ax.hist(dist, bins=40, histtype="step", density=True, label=f"{key} (n = {len(dist)})")
    ax.set_xlabel("distance to the centroid in (Kp, Ki, Kd)")
    ax.set_ylabel("density")
    if LAYOUT.get() is None:  # the report's fixed margins: room for the y label
        fig.subplots_adjust(left=0.14)
    ax.legend(fontsize="small")
    ax.set_title(title)
    return fig


def plot_boxplots(
    groups: Mapping[str, FloatArray], variables: Sequence[str], columns: Sequence[int]
) -> Figure:
    """Box plots of each variable per group (``groups`` label -> rows of points)."""
    labels = list(groups)
    ncols = 3
    nrows = -(-len(variables) // ncols)
    fig = _figure(15, 4.4 * nrows)
    axes = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, var, col in zip(axes, variables, columns, strict=False):
        ax.boxplot([np.asarray(groups[k])[:, col] for k in labels], showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=90, fontsize=9)
        ax.set_title(var)
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[len(variables) :]:
        ax.set_visible(False)
    if LAYOUT.get() is None:  # room for the rotated group names under every row
        fig.subplots_adjust(bottom=0.2 / nrows + 0.05, hspace=0.9)
    fig.suptitle("stable points per group (plant/pole type), outliers not drawn")
    return fig


def plot_correlation(
    matrix: Any, names: Sequence[str], title: str = "correlation of the measures"
) -> Figure:
    """Heat map of a correlation matrix with the coefficients written in."""
    R = np.array([[np.nan if v is None else v for v in row] for row in matrix], dtype=float)
    fig = _figure(11, 10)
    ax = fig.subplots()
    im = ax.imshow(R, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(len(names)), names, rotation=90)
    ax.set_yticks(range(len(names)), names)
    for i in range(len(names)):
        for j in range(len(names)):
            if np.isfinite(R[i, j]):
                ax.text(j, i, f"{R[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="white" if abs(R[i, j]) > 0.6 else "black")  # fmt: skip
    fig.colorbar(im, ax=ax)
    ax.set_title(title)
    return fig


def plot_cost(cost: Mapping[str, Any]) -> Figure:
    """§15: sampling time and volume fraction versus samples, k-means time versus points."""
    fig = _figure(15, 4.2)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    n = [c["samples"] for c in cost["sampling"]]
    ax1.loglog(n, [c["seconds"] for c in cost["sampling"]], "o-")
    ax1.set_xlabel("samples")
    ax1.set_ylabel("seconds")
    ax1.set_title(f"sampling ({cost['designs_per_sample']} designs, {cost['plant']})")
    sizes = cost["volume_fraction"]["samples"]
    for name, by_type in cost["volume_fraction"]["fraction"].items():
        for pt, frac in by_type.items():
            ax2.semilogx(sizes, frac, marker=".", lw=0.8, label=f"{name}/{pt}")
    ax2.set_xlabel("samples")
    ax2.set_ylabel("volume fraction")
    ax2.set_title("convergence of the volume fraction")
    if len(cost["volume_fraction"]["fraction"]) <= 3:
        ax2.legend(fontsize="small")
    if cost["kmeans"]:
        pts = [c["points"] for c in cost["kmeans"]]
        ax3.loglog(pts, [c["seconds"] for c in cost["kmeans"]], "o-")
    ax3.set_xlabel("points")
    ax3.set_ylabel("seconds")
    ax3.set_title("k-means (k = 1, 10 restarts)")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3, which="both")
    return fig


def plot_identification(
    result: Identification,
    title: str = "",
    columns: Mapping[str, str] | None = None,
    time_unit: str = "s",
) -> Figure:
    """Measured output against the identified model's, the input, and the residuals; the axes
    name the log's columns (``columns``: time, input, output) and its time unit."""
    from .plants.logs import SECONDS

    cols = {"time": "time", "input": "input u", "output": "output y", **(columns or {})}
    per = SECONDS[time_unit]
    fig = _figure(9, 7.5)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, height_ratios=[3, 1.2, 1.5])
    t = result.t / per
    ax1.plot(t, result.y, ".", ms=2, color="0.55", label=f"measured {cols['output']}")
    par = result.parameters
    timed = ", ".join(
        f"{k}={par[k] / per:.4g} {time_unit}" for k in ("L", "tau1", "tau2", "T") if k in par
    )
    extra = f", zeta={par['zeta']:.3g}" if "zeta" in par else ""
    ax1.plot(
        t,
        result.fitted,
        "-",
        lw=1.6,
        color="C0",
        label=f"model: dc gain={par['dc_gain']:.4g}, {timed}{extra}",
    )
    ax1.set_ylabel(cols["output"])
    ax1.legend(fontsize="small", loc="best")
    fig.suptitle(
        f"{title}: {result.structure} fit" if title else f"{result.structure} fit", fontsize=11
    )
    ax1.set_title(
        f"NRMSE {result.fit['nrmse']:.2f} %, R² {result.fit['r2']:.4f}", fontsize="medium"
    )
    # from the input before the record (a step at the first row shows as a jump there)
    u0 = result.offsets["u0"]
    ax2.step(np.r_[t[0], t], np.r_[u0, result.u], where="post", color="C1", label=cols["input"])
    ax2.set_ylabel(cols["input"])
    ax2.legend(fontsize="small", loc="best")
    residual = result.y - result.fitted
    ax3.plot(t, residual, ".", ms=2, color="C3", label="residual (measured - model)")
    ax3.axhline(0.0, color="0.3", lw=0.8)
    ax3.set_ylabel("residual")
    ax3.set_xlabel(f"{cols['time']} ({time_unit} from the first row)")
    ax3.legend(fontsize="small", loc="best")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    return fig
