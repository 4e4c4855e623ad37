"""Identification of an SOPTD model from logged data ``(t, u, y)`` (docs/method.md §16).

The model is the plant with its true delay, driven by the recorded input held constant between
samples (zero-order hold), around the initial steady state:

    y(t) = y0 + G(s) [u(t) - u0],   G(s) = Kdc / ((T1 s + 1)(T2 s + 1)) e^{-L s}
                                     or    Kdc / (T^2 s^2 + 2 zeta T s + 1) e^{-L s}

``u0`` is the first input sample (the input before the record is taken to be ``u0``), ``y0``
the output offset, fitted with the other parameters. The response of a piecewise-constant input
is a sum of delayed steps; with two modes ``p`` it is computed exactly at every sample time from
running sums of ``exp(-p tau)`` over the input changes (segment by segment, so nothing
overflows), vectorised, for any time stamps.

Fitting is nonlinear least squares (``scipy.optimize.least_squares``) on the nonlinear
parameters, the gain and the offset solved linearly inside (variable projection); both
structures (two real lags, and an underdamped pair) are fitted and the better kept. Starting
values come from a coarse search over the delay and the time constants, and, for a single step
of the input, from a three-point method on the smoothed response (the times it takes to reach
20, 50 and 80 % of the change, matched to the exact normalised step response of the model
family). Standard errors are those of least squares, from the Jacobian of the residuals with
respect to ``(K, L, T, zeta, y0)`` at the optimum, ``s^2 (J'J)^-1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from .._text import short
from ..choices import STRUCTURES
from ..exceptions import DataError, OptionError
from .plant import SOPTD

__all__ = ["Identification", "identify", "parse_csv", "read_csv", "simulate", "step_response"]

#: parameters whose standard errors are reported
PARAMETERS = ("K", "L", "T", "zeta")
#: relative standard error above which a parameter is reported as poorly determined
POORLY_DETERMINED = 0.5
#: NRMSE (percent) above which the fit is reported as poor
POOR_FIT = 20.0
#: the exponent a segment of the running sums may reach (exp(300) is far from overflow)
_SEGMENT_EXPONENT = 300.0
#: points the coarse search evaluates at most (a subset of the samples)
_COARSE_POINTS = 1500


# -- simulation ---------------------------------------------------------------------------


def _mode_sums(p: complex, tau: np.ndarray, delta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``S(t) = sum_{tau_k <= t} delta_k exp(p (t - tau_k))`` at sorted times ``t`` for sorted
    event times ``tau`` (``Re p < 0``), exactly, without overflow: within a segment no exponent
    exceeds :data:`_SEGMENT_EXPONENT`; the sum is carried from segment to segment."""
    dtype = complex if isinstance(p, complex) else float
    out = np.zeros(t.shape, dtype)
    if tau.size == 0 or t.size == 0:
        return out
    rate = max(abs(p.real), 1e-300)
    width = _SEGMENT_EXPONENT / rate
    start = tau[0]
    n_seg = max(1, math.ceil((max(t[-1], tau[-1]) - start) / width) + 1)
    edges = start + width * np.arange(n_seg + 1)
    ev = np.searchsorted(tau, edges, side="left")
    tv = np.searchsorted(t, edges, side="left")
    carry: Any = 0.0
    for s in range(n_seg):
        a = edges[s]
        e0, e1 = ev[s], ev[s + 1]
        i0, i1 = tv[s], tv[s + 1]
        w = delta[e0:e1] * np.exp(-p * (tau[e0:e1] - a))
        cw = np.cumsum(w)
        if i1 > i0:
            ts = t[i0:i1]
            k = np.searchsorted(tau[e0:e1], ts, side="right")
            inside = np.where(k > 0, cw[np.maximum(k - 1, 0)] if cw.size else 0.0, 0.0)
            out[i0:i1] = np.exp(p * (ts - a)) * (carry + inside)
        total = cw[-1] if cw.size else 0.0
        carry = np.exp(p * (edges[s + 1] - a)) * (carry + total)
    return out


def _poles(structure: str, a: float, b: float) -> tuple[complex, complex] | tuple[float, float]:
    """The two poles: ``overdamped`` from the lags ``(T1, T2)``, ``underdamped`` from
    ``(T, zeta)`` with ``zeta < 1`` (a double pole is split by a relative 1e-6)."""
    if structure == "overdamped":
        t1, t2 = max(a, b), min(a, b)
        if t1 - t2 <= 1e-6 * t1:
            t2 = t1 * (1.0 - 1e-6)
        return -1.0 / t1, -1.0 / t2
    T, zeta = a, b
    if zeta >= 1.0:
        root = math.sqrt(zeta * zeta - 1.0)
        t1, t2 = T * (zeta + root), T / (zeta + root)
        return _poles("overdamped", t1, t2)
    wd = math.sqrt(1.0 - zeta * zeta) / T
    p = complex(-zeta / T, wd)
    return p, p.conjugate()


def _unit_response(
    t: np.ndarray, tau: np.ndarray, delta: np.ndarray, poles: tuple[Any, Any]
) -> np.ndarray:
    """Response of a unit-DC-gain second-order lag with ``poles`` to steps ``delta`` at
    ``tau``, at the times ``t``: ``sum_k delta_k s(t - tau_k)``, ``s(x) = 1 + c1 e^{p1 x} +
    c2 e^{p2 x}``."""
    p1, p2 = poles
    steps = np.concatenate([[0.0], np.cumsum(delta)])[np.searchsorted(tau, t, side="right")]
    out: np.ndarray
    if isinstance(p1, complex):
        c1 = p2 / (p1 - p2)
        out = steps + 2.0 * np.real(c1 * _mode_sums(p1, tau, delta, t))
        return out
    c1, c2 = p2 / (p1 - p2), p1 / (p2 - p1)
    out = steps + c1 * _mode_sums(p1, tau, delta, t) + c2 * _mode_sums(p2, tau, delta, t)
    return out


def _events(t: np.ndarray, u: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and sizes of the input's changes as they reach the plant (delayed by ``L``)."""
    du = np.diff(u)
    k = np.flatnonzero(du) + 1
    return t[k] + L, du[k - 1]


def simulate(plant: SOPTD, t: ArrayLike, u: ArrayLike, y0: float = 0.0) -> np.ndarray:
    """Output of ``plant`` (true delay) at the times ``t`` for the input samples ``u`` held
    between samples, starting from the steady state of ``u[0]`` with output ``y0``.

    Examples
    --------
    >>> g = SOPTD(1.0, 1.0, 1.0, 1.0)   # e^{-s}/(s+1)^2
    >>> t = np.linspace(0.0, 30.0, 301)
    >>> y = simulate(g, t, np.where(t >= 1.0, 2.0, 0.0))
    >>> round(float(y[-1]), 6), float(y[t <= 2.0].max())
    (2.0, 0.0)
    """
    ta, ua = np.asarray(t, dtype=float), np.asarray(u, dtype=float)
    tau, delta = _events(ta, ua, plant.L)
    poles = _poles("underdamped", plant.T, plant.zeta)
    return y0 + plant.dc_gain * _unit_response(ta, tau, delta, poles)


def step_response(plant: SOPTD, t: ArrayLike) -> np.ndarray:
    """The plant's unit step response (a step at ``t = 0``, true delay) at the times ``t``."""
    ta = np.asarray(t, dtype=float)
    tau, delta = np.array([plant.L]), np.array([1.0])
    poles = _poles("underdamped", plant.T, plant.zeta)
    return plant.dc_gain * _unit_response(ta, tau, delta, poles)


# -- the fit --------------------------------------------------------------------------------


@dataclass
class Identification:
    """Result of :func:`identify`; ``to_dict()`` is the documented JSON document.

    ``stderr`` and ``ci95`` hold ``K, L, T, zeta`` (and ``dc_gain``); ``lags`` the two time
    constants of an overdamped fit, ``omega`` and ``zeta`` of an underdamped one. ``fitted`` is
    the model's output at the sample times.
    """

    plant: SOPTD
    structure: str
    stderr: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    fit: dict[str, float]
    n: int
    offsets: dict[str, float]
    warnings: list[str]
    fitted: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)

    @property
    def dc_gain(self) -> float:
        return self.plant.dc_gain

    @property
    def lags(self) -> dict[str, float]:
        g = self.plant
        if self.structure == "overdamped":
            root = math.sqrt(max(g.zeta * g.zeta - 1.0, 0.0))
            return {"T1": g.T * (g.zeta + root), "T2": g.T / (g.zeta + root)}
        return {"omega": g.omega, "zeta": g.zeta}

    def to_dict(self) -> dict[str, Any]:
        g = self.plant
        return {
            "plant": {"K": g.K, "L": g.L, "T": g.T, "zeta": g.zeta},
            "dc_gain": g.dc_gain,
            "structure": self.structure,
            "lags": self.lags,
            "stderr": dict(self.stderr),
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "fit": dict(self.fit),
            "n": self.n,
            "offsets": dict(self.offsets),
            "warnings": list(self.warnings),
        }


def _check_data(t: ArrayLike, u: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, ...]:
    arrays = []
    for name, v in (("t", t), ("u", u), ("y", y)):
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise DataError(name, "not numbers") from None
        if a.ndim != 1:
            raise DataError(name, "must be one column of numbers")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise DataError(name, f"row {int(bad[0]) + 1} is not a finite number")
        arrays.append(a)
    ta, ua, ya = arrays
    if not ta.size == ua.size == ya.size:
        raise ValueError(f"t, u and y must have one length, got {ta.size}, {ua.size}, {ya.size}")
    if ta.size < 10:
        raise ValueError(f"at least 10 samples are needed for 5 parameters, got {ta.size}")
    back = np.flatnonzero(np.diff(ta) <= 0)
    if back.size:
        raise DataError("t", f"time must increase, row {int(back[0]) + 2} does not")
    if np.all(ua == ua[0]):
        raise DataError("u", "the input is constant; a model needs an input change")
    return ta, ua, ya


def _projected(
    structure: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """Residuals with the gain and the offset solved linearly: ``(residual, Kdc, y0)``."""
    L, a, b = (float(v) for v in theta)
    tau, delta = _events(t, u, L)
    r = _unit_response(t, tau, delta, _poles(structure, a, b))
    A = np.column_stack([np.ones_like(r), r])
    (y0, kdc), *_ = np.linalg.lstsq(A, y, rcond=None)
    return y - (y0 + kdc * r), float(kdc), float(y0)


def _three_point_start(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
    """Starting values for one input step: the 20/50/80 % times of the smoothed response,
    matched to the model family's normalised step response (``{}`` when it does not apply)."""
    k = np.flatnonzero(np.diff(u))
    if k.size != 1:
        return {}
    t0 = t[k[0] + 1]
    after = t >= t0
    tail = max(3, int(0.1 * after.sum()))
    width = max(1, int(0.01 * after.sum()))
    ys = np.convolve(y, np.ones(width) / width, mode="same")  # light smoothing
    y_start, y_end = float(np.mean(y[~after][-tail:])), float(np.mean(ys[after][-tail:]))
    if not math.isfinite(y_start) or y_end == y_start:
        return {}
    r = (ys[after] - y_start) / (y_end - y_start)
    ta = t[after] - t0

    def crossing(level: float) -> float:
        i = np.flatnonzero(r >= level)
        return float(ta[i[0]]) if i.size else math.nan

    t20, t50, t80 = crossing(0.2), crossing(0.5), crossing(0.8)
    if not all(math.isfinite(v) for v in (t20, t50, t80)) or t80 <= t20:
        return {}
    ratio = (t50 - t20) / (t80 - t20)
    x = np.linspace(1e-3, 60.0, 6000)
    best: tuple[float, float, float] | None = None
    for zeta in np.concatenate([np.linspace(0.15, 0.95, 17), np.geomspace(1.0, 8.0, 20)]):
        s = step_response(SOPTD(1.0, 0.0, 1.0, float(zeta)), x)
        a20, a50, a80 = (float(x[np.argmax(s >= lv)]) for lv in (0.2, 0.5, 0.8))
        miss = abs((a50 - a20) / (a80 - a20) - ratio)
        if best is None or miss < best[0]:
            T = (t80 - t20) / (a80 - a20)
            best = (miss, float(zeta), T)
    assert best is not None
    _, zeta, T = best
    a20 = float(x[np.argmax(step_response(SOPTD(1.0, 0.0, 1.0, zeta), x) >= 0.2)])
    L = max(0.0, t20 - T * a20)
    out = {"underdamped": np.array([L, T, min(zeta, 0.95)])}
    root = math.sqrt(max(zeta * zeta - 1.0, 0.0))
    out["overdamped"] = np.array([L, T * (zeta + root), T / (zeta + root)])
    return out


def _coarse_start(
    structure: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, bounds: tuple[Any, Any]
) -> np.ndarray:
    """The best point of a coarse grid over the delay and the time constants."""
    idx = np.unique(np.linspace(0, t.size - 1, min(t.size, _COARSE_POINTS)).astype(int))
    first_change = t[np.flatnonzero(np.diff(u))[0] + 1]
    span = t[-1] - first_change
    dt = float(np.median(np.diff(t)))
    delays = np.linspace(0.0, 0.5 * span, 9)
    scales = np.geomspace(max(dt, span / 2000.0), span / 2.0, 9)
    shapes = (1.0, 0.5, 0.2, 0.05) if structure == "overdamped" else (0.3, 0.6, 0.9)
    best = (math.inf, np.array([0.0, scales[0], shapes[0]]))
    ts, ys = t[idx], y[idx]
    for L in delays:
        for T in scales:
            for shape in shapes:
                theta = np.array([L, T, T * shape if structure == "overdamped" else shape])
                theta = np.clip(theta, bounds[0], bounds[1])
                # events from every sample (the input between the chosen ones matters too)
                tau, delta = _events(t, u, float(theta[0]))
                r = _unit_response(ts, tau, delta, _poles(structure, theta[1], theta[2]))
                A = np.column_stack([np.ones_like(r), r])
                coef, *_ = np.linalg.lstsq(A, ys, rcond=None)
                sse = float(np.sum((ys - A @ coef) ** 2))
                if sse < best[0]:
                    best = (sse, theta)
    return best[1]


def _full_model(t: np.ndarray, u: np.ndarray, phi: np.ndarray) -> np.ndarray:
    K, L, T, zeta, y0 = (float(v) for v in phi)
    tau, delta = _events(t, u, L)
    return y0 + K * T * T * _unit_response(t, tau, delta, _poles("underdamped", T, zeta))


def _covariance(t: np.ndarray, u: np.ndarray, y: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``s^2 (J'J)^-1`` with ``J`` the central-difference Jacobian in ``(K, L, T, zeta, y0)``."""
    n, p = y.size, phi.size
    J = np.empty((n, p))
    scale = np.abs(phi) + np.array([0.0, float(t[-1] - t[0]) * 1e-3, 0.0, 0.0, 0.0])
    for i in range(p):
        h = 1e-6 * max(scale[i], 1e-8)
        lo, hi = phi.copy(), phi.copy()
        lo[i] -= h
        hi[i] += h
        if i == 1 and lo[i] < 0:  # the delay cannot go negative: one-sided
            lo[i] = phi[i]
            J[:, i] = (_full_model(t, u, hi) - _full_model(t, u, lo)) / h
            continue
        J[:, i] = (_full_model(t, u, hi) - _full_model(t, u, lo)) / (2.0 * h)
    residual = y - _full_model(t, u, phi)
    s2 = float(residual @ residual) / max(n - p, 1)
    cov: np.ndarray = s2 * np.linalg.pinv(J.T @ J)
    return cov


def identify(
    t: ArrayLike,
    u: ArrayLike,
    y: ArrayLike,
    *,
    structure: str = "auto",
) -> Identification:
    """Fit an SOPTD model (true delay) to logged input/output data.

    Parameters
    ----------
    t, u, y : array_like
        Sample times (strictly increasing, any spacing), input and output samples. The input
        is taken as held between samples; the record starts at a steady state.
    structure : {"auto", "overdamped", "underdamped"}
        Fit two real lags, an underdamped pair, or both and keep the better (default).

    Returns
    -------
    Identification
        The plant (``K, L, T, zeta``), standard errors and 95 % intervals, fit quality
        (``nrmse`` = 100 ||y - fit|| / ||y - mean(y)||, ``r2``, ``residual_std``), offsets and
        warnings.

    Examples
    --------
    >>> g = SOPTD.from_lags(2.0, 3.0, 1.0, L=0.5)
    >>> t = np.arange(0.0, 40.0, 0.05)
    >>> u = np.where(t >= 2.0, 1.0, 0.0)
    >>> res = identify(t, u, simulate(g, t, u, y0=5.0))
    >>> round(res.plant.dc_gain, 4), round(res.plant.L, 4), res.structure
    (2.0, 0.5, 'overdamped')
    """
    if structure not in STRUCTURES:
        raise OptionError("structure", f"must be one of {', '.join(STRUCTURES)}; got {structure!r}")
    ta, ua, ya = _check_data(t, u, y)
    try:
        with np.errstate(all="ignore"):
            return _identify(ta, ua, ya, structure)
    except (np.linalg.LinAlgError, OverflowError, ZeroDivisionError) as exc:
        raise ValueError(f"the data cannot be fitted ({type(exc).__name__}: {exc})") from None


def _identify(ta: np.ndarray, ua: np.ndarray, ya: np.ndarray, structure: str) -> Identification:
    first_change = float(ta[np.flatnonzero(np.diff(ua))[0] + 1])
    span = float(ta[-1] - first_change)
    if span <= 0:
        raise DataError("u", "the input changes only at the last sample")
    dt_min = float(np.min(np.diff(ta)))
    lo_T, hi_T = dt_min / 20.0, 20.0 * (ta[-1] - ta[0])
    L_max = 0.9 * span
    bounds = {
        "overdamped": (np.array([0.0, lo_T, lo_T]), np.array([L_max, hi_T, hi_T])),
        "underdamped": (np.array([0.0, lo_T, 0.05]), np.array([L_max, hi_T, 0.999])),
    }
    starts = _three_point_start(ta, ua, ya)
    candidates = ("overdamped", "underdamped") if structure == "auto" else (structure,)
    fits = []
    for s in candidates:
        x0s = [_coarse_start(s, ta, ua, ya, bounds[s])]
        if s in starts:
            x0s.append(np.clip(starts[s], bounds[s][0], bounds[s][1]))
        for x0 in x0s:
            sol = least_squares(
                lambda th, s=s: _projected(s, ta, ua, ya, th)[0],
                x0,
                bounds=bounds[s],
                x_scale="jac",
                xtol=1e-12,
                ftol=1e-12,
                gtol=1e-12,
                max_nfev=400,
            )
            fits.append((float(sol.cost), s, sol.x))
    _, chosen, theta = min(fits, key=lambda f: f[0])
    residual, kdc, y0 = _projected(chosen, ta, ua, ya, theta)
    L, a, b = (float(v) for v in theta)
    if not all(math.isfinite(v) for v in (L, a, b, kdc, y0)) or kdc == 0:
        raise ValueError("the data cannot be fitted: no finite model with a non-zero gain")
    if chosen == "overdamped":
        plant = SOPTD.from_lags(kdc, max(a, b), min(a, b), L)
    else:
        plant = SOPTD(kdc / (a * a), L, a, b)
    phi = np.array([plant.K, plant.L, plant.T, plant.zeta, y0])
    cov = _covariance(ta, ua, ya, phi)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    n, p = ya.size, 5
    from scipy.stats import t as student

    q = float(student.ppf(0.975, max(n - p, 1)))
    stderr = {name: float(se[i]) for i, name in enumerate(PARAMETERS)}
    grad = np.array([plant.T**2, 0.0, 2.0 * plant.K * plant.T, 0.0, 0.0])  # d(K T^2)
    stderr["dc_gain"] = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    values = {"K": plant.K, "L": plant.L, "T": plant.T, "zeta": plant.zeta}
    values["dc_gain"] = plant.dc_gain
    ci95 = {}
    for name, v in values.items():
        lo, hi = v - q * stderr[name], v + q * stderr[name]
        if name in ("L", "T", "zeta"):
            lo = max(lo, 0.0)
        ci95[name] = (lo, hi)
    sse = float(residual @ residual)
    sst = float(np.sum((ya - ya.mean()) ** 2))
    fit = {
        "nrmse": 100.0 * math.sqrt(sse / sst) if sst > 0 else 0.0,
        "r2": 1.0 - sse / sst if sst > 0 else 1.0,
        "residual_std": math.sqrt(sse / max(n - p, 1)),
    }
    warnings = _warnings(plant, chosen, ta, ua, stderr, values, fit, L_max)
    fitted = ya - residual
    return Identification(
        plant=plant,
        structure=chosen,
        stderr=stderr,
        ci95=ci95,
        fit=fit,
        n=int(n),
        offsets={"u0": float(ua[0]), "y0": y0},
        warnings=warnings,
        fitted=fitted,
        t=ta,
        u=ua,
        y=ya,
    )


def _warnings(
    plant: SOPTD,
    structure: str,
    t: np.ndarray,
    u: np.ndarray,
    stderr: dict[str, float],
    values: dict[str, float],
    fit: dict[str, float],
    L_max: float,
) -> list[str]:
    out = []
    changes = t[np.flatnonzero(np.diff(u)) + 1]
    span = t[-1] - t[0]
    if changes[0] - t[0] > 0.9 * span:
        out.append("input not exciting: its only changes come in the last 10 % of the record")
    if structure == "overdamped":
        root = math.sqrt(max(plant.zeta**2 - 1.0, 0.0))
        slowest = plant.T * (plant.zeta + root)
    else:
        slowest = plant.T / plant.zeta  # the envelope's time constant
    if t[-1] - changes[-1] < plant.L + 4.0 * slowest:
        out.append(
            "response not settled: the record ends less than L + 4 time constants "
            f"({plant.L + 4.0 * slowest:.4g}) after the last input change"
        )
    if plant.L <= 1e-9 * span:
        out.append("delay at its bound: L = 0 (the data show no dead time)")
    elif plant.L >= 0.999 * L_max:
        out.append("delay at its bound: L is as long as the record allows")
    for name in PARAMETERS:
        v = abs(values[name])
        if v > 0 and stderr[name] / v > POORLY_DETERMINED:
            out.append(
                f"{name} poorly determined: standard error {stderr[name]:.3g} is "
                f"{100 * stderr[name] / v:.0f} % of its value"
            )
    if fit["nrmse"] > POOR_FIT:
        out.append(f"fit poor: NRMSE {fit['nrmse']:.1f} % (above {POOR_FIT:.0f} %)")
    return out


def parse_csv(
    text: str, *, time: str = "t", input: str = "u", output: str = "y"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, y)`` from CSV text with a header row; the column names are the logger's
    (``time=..., input=..., output=...``). Errors name the column and the row."""
    import csv
    import io

    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise ValueError("the CSV is empty")
    header = [h.strip() for h in rows[0]]
    out = []
    for name in (time, input, output):
        if name not in header:
            listed = ", ".join(h if len(h) <= 40 else h[:37] + "..." for h in header[:20])
            more = ", ..." if len(header) > 20 else ""
            raise ValueError(f"no column {short(name)}; the header has {listed}{more}")
        j = header.index(name)
        values = []
        for i, row in enumerate(rows[1:], start=2):
            try:
                values.append(float(row[j]))
            except (IndexError, ValueError):
                cell = row[j] if j < len(row) else ""
                raise ValueError(
                    f"column {short(name)}, row {i}: {short(cell)} is not a number"
                ) from None
        out.append(np.array(values))
    return out[0], out[1], out[2]


def read_csv(
    path: str, *, time: str = "t", input: str = "u", output: str = "y"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, y)`` from a CSV file with a header row (see :func:`parse_csv`)."""
    with open(path, encoding="utf-8-sig") as fh:
        return parse_csv(fh.read(), time=time, input=input, output=output)
