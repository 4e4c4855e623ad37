"""Figures (matplotlib, object API, no display needed): PNG or SVG by the file extension."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .plant import SOPTD

__all__ = ["plot_contours", "plot_pole_zero", "plot_region", "plot_responses", "save"]

FORMATS = (".png", ".svg")


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def save(fig, path) -> Path:
    """Write ``fig`` to ``path`` (``.png`` or ``.svg``)."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"figure file must end in {' or '.join(FORMATS)}, got {path.name!r}")
    fig.savefig(path, dpi=150)
    return path


def plot_responses(
    plant: SOPTD, controllers: Mapping[str, tuple], *, pade_order=None, t_end: float | None = None
):
    """Set-point and load-disturbance responses (y and u) of several controllers."""
    from .responses import default_horizon, responses

    fig = _figure(10, 6.5)
    axes = fig.subplots(2, 2, sharex=True)
    first = next(iter(controllers.values()))
    horizon = t_end or default_horizon(plant, first)
    model = "exact delay" if pade_order is None else f"Padé {pade_order}"
    for name, gains in controllers.items():
        r = responses(plant, gains, pade_order=pade_order, t_end=horizon)
        axes[0, 0].plot(r.t, r.setpoint_y, label=name)
        axes[1, 0].plot(r.t, r.setpoint_u, label=name)
        axes[0, 1].plot(r.t, r.disturbance_y, label=name)
        axes[1, 1].plot(r.t, r.disturbance_u, label=name)
    titles = [
        ["set-point step: y", "load disturbance: y"],
        ["set-point step: u", "load disturbance: u"],
    ]
    for i in range(2):
        for j in range(2):
            axes[i, j].set_title(titles[i][j])
            axes[i, j].grid(alpha=0.3)
        axes[1, i].set_xlabel("t")
    axes[0, 0].legend()
    fig.suptitle(f"{plant} ({model}; u without the derivative kick)")
    return fig


def plot_pole_zero(plant: SOPTD, gains, orders=range(1, 11)):
    """Closed-loop poles (x) and zeros of T (o) for each Padé order."""
    from matplotlib import colormaps

    from .responses import pole_zero_map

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
    ax.set_title("closed-loop poles (x) and zeros (o) by Padé order")
    ax.legend(ncol=2, fontsize="small")
    return fig


def plot_region(points: np.ndarray, robust: Mapping | None, title: str = ""):
    """Stable set of a design in (Kp, Ki, Kd): 3-D and the three 2-D projections, centroid
    (and any further modes) marked."""
    fig = _figure(11, 8.5)
    pts = np.asarray(points)
    gains = pts[:, 3:6] if pts.shape[1] >= 6 else pts
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    shown = gains if len(gains) <= 20000 else gains[:: len(gains) // 20000 + 1]
    ax3.scatter(*shown.T, s=1, alpha=0.3)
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


def plot_contours(iso: Mapping, measure: str = "Ms"):
    """Iso-performance contours of one measure over each pair of perturbed parameters."""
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
            fig.colorbar(cs, ax=ax)
        unstable = ~np.asarray(pair["grids"]["stable"], dtype=bool)
        if unstable.any():
            X, Y = np.meshgrid(x, y)
            ax.scatter(X[unstable], Y[unstable], marker="x", color="red", s=12, label="unstable")
            ax.legend(fontsize="small")
        ax.plot([x[len(x) // 2]], [y[len(y) // 2]], "w*", ms=12)
        ax.set_xlabel(pair["x"])
        ax.set_ylabel(pair["y"])
        ax.set_title(f"{measure} over ({key})")
    fig.suptitle(f"iso-performance, perturbation +-{100 * iso['d']:.0f} %")
    return fig
