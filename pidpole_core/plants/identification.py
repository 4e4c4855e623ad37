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

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from .._types import FloatArray
from ..choices import STRUCTURES
from ..exceptions import DataError, OptionError
from .compiled import grid_sse, line_fit, unit_response
from .plant import SOPTD

__all__ = [
    "Identification",
    "StepNotLogged",
    "identify",
    "parse_csv",
    "read_csv",
    "simulate",
    "step_response",
]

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


def _numpy_unit_response(
    t: np.ndarray, tau: np.ndarray, delta: np.ndarray, poles: tuple[Any, ...]
) -> FloatArray:
    """Response of a unit-DC-gain lag with one or two ``poles`` to steps ``delta`` at
    ``tau``, at the times ``t``: ``sum_k delta_k s(t - tau_k)``, ``s(x) = 1 - e^{p x}`` for one
    pole, ``1 + c1 e^{p1 x} + c2 e^{p2 x}`` for two (numpy, in segments: the reference of the
    compiled kernel :func:`pidpole_core.plants.compiled.unit_response`)."""
    steps: FloatArray = np.concatenate([[0.0], np.cumsum(delta)])[
        np.searchsorted(tau, t, side="right")
    ]
    if len(poles) == 1:
        one: FloatArray = steps - _mode_sums(poles[0], tau, delta, t)
        return one
    p1, p2 = poles
    if isinstance(p1, complex):
        c1 = p2 / (p1 - p2)
        pair: FloatArray = steps + 2.0 * np.real(c1 * _mode_sums(p1, tau, delta, t))
        return pair
    c1, c2 = p2 / (p1 - p2), p1 / (p2 - p1)
    lags: FloatArray = (
        steps + c1 * _mode_sums(p1, tau, delta, t) + c2 * _mode_sums(p2, tau, delta, t)
    )
    return lags


#: the response the fits use: the compiled kernel (its numpy twin for the benchmark's baseline)
_RESPONSE: Any = unit_response


def _unit_response(
    t: np.ndarray, tau: np.ndarray, delta: np.ndarray, poles: tuple[Any, ...]
) -> FloatArray:
    """:func:`_numpy_unit_response`'s value, by the compiled kernel (one pass, ~5x faster)."""
    out: FloatArray = _RESPONSE(t, tau, delta, poles)
    return out


def _events(
    t: np.ndarray, u: np.ndarray, L: float, u0: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Times and sizes of the input's changes as they reach the plant (delayed by ``L``);
    ``u0`` is the input before the record (default ``u[0]``: no change at ``t[0]``)."""
    du = np.diff(u, prepend=u[0] if u0 is None else u0)
    k = np.flatnonzero(du)
    return t[k] + L, du[k]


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

#: the time constants (or the pair) of each structure, after the gain and the delay
SHAPES: dict[str, tuple[str, ...]] = {
    "foptd": ("tau1",),
    "overdamped": ("tau1", "tau2"),
    "underdamped": ("T", "zeta"),
}
#: an FOPTD model is designed for as an SOPTD whose second lag is this fraction of the first
FOPTD_SECOND_LAG = 1e-3
#: |correlation| above which two parameters are reported as trading off
TRADE_OFF = 0.95


def _shape_poles(structure: str, shape: Sequence[float] | np.ndarray) -> tuple[Any, ...]:
    if structure == "foptd":
        return (-1.0 / shape[0],)
    if structure == "overdamped":
        return _poles("overdamped", shape[0], shape[1])
    return _poles("underdamped", shape[0], shape[1])


@dataclass(frozen=True)
class _Record:
    """The data a fit sees: sample times, the held input, the input before the record, and
    the output."""

    t: np.ndarray
    u: np.ndarray
    u0: float
    y: np.ndarray

    @functools.cached_property
    def changes(self) -> tuple[np.ndarray, np.ndarray]:
        """The times and sizes of the input's changes (:func:`_events` without a delay)."""
        return _events(self.t, self.u, 0.0, self.u0)

    def events(self, L: float) -> tuple[np.ndarray, np.ndarray]:
        """:func:`_events` with the delay ``L``."""
        tau, delta = self.changes
        return tau + L, delta


@dataclass(frozen=True)
class _Candidate:
    """One structure's least-squares fit, with or without a delay."""

    structure: str
    delayed: bool
    theta: np.ndarray  # (L,) + shape, or shape alone
    sse: float
    kdc: float
    y0: float
    n: int

    @property
    def L(self) -> float:
        return float(self.theta[0]) if self.delayed else 0.0

    @property
    def shape(self) -> np.ndarray:
        return self.theta[1:] if self.delayed else self.theta

    @property
    def k(self) -> int:
        """Parameters: the nonlinear ones, the gain and the offset."""
        return int(self.theta.size) + 2

    @property
    def bic(self) -> float:
        return self.n * math.log(max(self.sse, 1e-300) / self.n) + self.k * math.log(self.n)

    def parameters(self) -> dict[str, float]:
        out = {"dc_gain": self.kdc, "L": self.L}
        out.update(zip(SHAPES[self.structure], (float(v) for v in self.shape), strict=True))
        if self.structure == "overdamped" and out["tau2"] > out["tau1"]:
            out["tau1"], out["tau2"] = out["tau2"], out["tau1"]
        return out


@dataclass
class Identification:
    """Result of :func:`identify`; ``to_dict()`` is the documented JSON document.

    ``parameters`` is the model as the user reads it: ``dc_gain`` (output units per input
    unit), the delay ``L`` and the lags ``tau1 >= tau2`` (``foptd``: ``tau1``; ``underdamped``:
    ``T`` and ``zeta``); ``stderr``, ``ci95`` and ``covariance`` are of these (``covariance``
    with its parameter order). ``plant`` is the SOPTD model the designs take. ``candidates``
    lists every fitted structure with its BIC; ``fitted`` is the model's output at the samples.
    """

    plant: SOPTD
    structure: str
    parameters: dict[str, float]
    stderr: dict[str, float | None]
    ci95: dict[str, tuple[float | None, float | None]]
    covariance: dict[str, Any]
    candidates: list[dict[str, Any]]
    fit: dict[str, float]
    n: int
    offsets: dict[str, float]
    sample_interval: float
    warnings: list[str]
    fitted: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)

    @property
    def dc_gain(self) -> float:
        return self.parameters["dc_gain"]

    @property
    def delay_estimated(self) -> bool:
        """Whether the data tell a delay from zero (else ``L`` is exactly 0)."""
        return self.parameters["L"] > 0.0

    @property
    def lags(self) -> dict[str, float]:
        if self.structure == "underdamped":
            return {"omega": 1.0 / self.parameters["T"], "zeta": self.parameters["zeta"]}
        return {k: v for k, v in self.parameters.items() if k.startswith("tau")}

    def to_dict(self) -> dict[str, Any]:
        g = self.plant
        return {
            "plant": {"K": g.K, "L": g.L, "T": g.T, "zeta": g.zeta},
            "dc_gain": self.dc_gain,
            "structure": self.structure,
            "parameters": dict(self.parameters),
            "lags": self.lags,
            "stderr": dict(self.stderr),
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "interval": "log",
            "covariance": self.covariance,
            "criterion": "BIC",
            "candidates": self.candidates,
            "fit": dict(self.fit),
            "n": self.n,
            "offsets": dict(self.offsets),
            "sample_interval": self.sample_interval,
            "warnings": list(self.warnings),
            # the fitted first-order model itself, for the rules that use one (AMIGO, IMC)
            "foptd": {"dc_gain": self.dc_gain, "T": self.parameters["tau1"], "L": g.L}
            if self.structure == "foptd"
            else None,
        }


def _check_data(
    t: ArrayLike, u: ArrayLike, y: ArrayLike, initial_input: float | None
) -> tuple[np.ndarray, ...]:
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
    if initial_input is not None and not math.isfinite(initial_input):
        raise OptionError("initial_input", f"must be a finite number, got {initial_input!r}")
    if np.all(ua == ua[0]) and (initial_input is None or initial_input == ua[0]):
        if initial_input is None:
            raise StepNotLogged(float(ua[0]))
        raise DataError("u", "the input is constant; a model needs an input change")
    return ta, ua, ya


def _projected(
    structure: str, delayed: bool, rec: _Record, theta: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """Residuals with the gain and the offset solved linearly: ``(residual, Kdc, y0)``."""
    L = float(theta[0]) if delayed else 0.0
    shape = theta[1:] if delayed else theta
    tau, delta = rec.events(L)
    r = _unit_response(rec.t, tau, delta, _shape_poles(structure, shape))
    residual, kdc, y0, _ = line_fit(r, rec.y)
    return residual, kdc, y0


def _three_point_start(rec: _Record) -> dict[str, np.ndarray]:
    """Starting values ``(L, shape...)`` for one input step: the 20/50/80 % times of the
    smoothed response, matched to the model family's normalised step response (``{}`` when it
    does not apply)."""
    t, u, y = rec.t, rec.u, rec.y
    k = np.flatnonzero(np.diff(u, prepend=rec.u0))
    if k.size != 1:
        return {}
    t0 = t[k[0]]
    after = t >= t0
    tail = max(3, int(0.1 * after.sum()))
    width = max(1, int(0.01 * after.sum()))
    ys = np.convolve(y, np.ones(width) / width, mode="same")  # light smoothing
    y_start = float(np.mean(y[~after][-tail:])) if (~after).any() else float(y[0])
    y_end = float(np.mean(ys[after][-tail:]))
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
    root = math.sqrt(max(zeta * zeta - 1.0, 0.0))
    # one lag: 20 % and 80 % of 1 - e^{-x} lie 1.386 time constants apart
    tau = (t80 - t20) / math.log(4.0)
    return {
        "underdamped": np.array([L, T, min(zeta, 0.95)]),
        "overdamped": np.array([L, T * (zeta + root), T / (zeta + root)]),
        "foptd": np.array([max(0.0, t20 - tau * math.log(1.25)), tau]),
    }


def _coarse_start(
    structure: str, delayed: bool, rec: _Record, bounds: tuple[np.ndarray, np.ndarray]
) -> np.ndarray:
    """The best point of a coarse grid over the delay and the time constants."""
    t, u, u0, y = rec.t, rec.u, rec.u0, rec.y
    idx = np.unique(np.linspace(0, t.size - 1, min(t.size, _COARSE_POINTS)).astype(int))
    first_change = t[np.flatnonzero(np.diff(u, prepend=u0))[0]]
    span = t[-1] - first_change
    dt = float(np.median(np.diff(t)))
    delays = np.linspace(0.0, 0.5 * span, 9) if delayed else np.zeros(1)
    scales = np.geomspace(max(dt, span / 2000.0), span / 2.0, 9)
    shapes = {"foptd": (1.0,), "overdamped": (1.0, 0.5, 0.2, 0.05), "underdamped": (0.3, 0.6, 0.9)}
    ts, ys = t[idx], y[idx]
    thetas, poles = [], []
    for L in delays:
        for T in scales:
            for shape in shapes[structure]:
                tail = {"foptd": [T], "overdamped": [T, T * shape], "underdamped": [T, shape]}
                theta = np.array(([L] if delayed else []) + tail[structure])
                theta = np.clip(theta, bounds[0], bounds[1])
                thetas.append(theta)
                poles.append(_shape_poles(structure, theta[1:] if delayed else theta))
    # every grid point's fit in one compiled pass (the steps from every sample: the input
    # between the chosen ones matters too)
    tau, delta = rec.changes
    delays_of = np.array([float(th[0]) if delayed else 0.0 for th in thetas])
    if _RESPONSE is unit_response:
        sse = grid_sse(ts, ys, tau, delta, delays_of, poles)
    else:  # the reference path, point by point
        sse = np.array([line_fit(_RESPONSE(ts, tau + d, delta, p), ys)[3]
                        for d, p in zip(delays_of, poles, strict=True)])  # fmt: skip
    finite = np.where(np.isnan(sse), math.inf, sse)
    k = int(np.argmin(finite))  # the first of the least, as a strict "<" keeps it
    return thetas[k] if math.isfinite(finite[k]) else bounds[0]


def _model(structure: str, rec: _Record, phi: np.ndarray) -> np.ndarray:
    """The model's output for ``phi = (dc_gain, L, shape..., y0)``."""
    kdc, L, y0 = float(phi[0]), float(phi[1]), float(phi[-1])
    tau, delta = rec.events(L)
    return y0 + kdc * _unit_response(rec.t, tau, delta, _shape_poles(structure, phi[2:-1]))


def _covariance(structure: str, delayed: bool, rec: _Record, phi: np.ndarray) -> np.ndarray:
    """``s^2 (J'J)^-1`` with ``J`` the central-difference Jacobian in ``phi = (dc_gain, L,
    shape..., y0)``; without a delay the row and column of ``L`` are zero (``L`` is fixed)."""
    t, y = rec.t, rec.y
    n, p = y.size, phi.size
    free = [i for i in range(p) if delayed or i != 1]
    J = np.zeros((n, p))
    scale = np.abs(phi) + np.array([0.0, float(t[-1] - t[0]) * 1e-3] + [0.0] * (p - 2))
    for i in free:
        h = 1e-6 * max(scale[i], 1e-8)
        lo, hi = phi.copy(), phi.copy()
        lo[i] -= h
        hi[i] += h
        if i == 1 and lo[i] < 0:  # the delay cannot go negative: one-sided
            lo[i] = phi[i]
            J[:, i] = (_model(structure, rec, hi) - _model(structure, rec, lo)) / h
            continue
        J[:, i] = (_model(structure, rec, hi) - _model(structure, rec, lo)) / (2.0 * h)
    residual = y - _model(structure, rec, phi)
    s2 = float(residual @ residual) / max(n - len(free), 1)
    cov = np.zeros((p, p))
    sub = np.ix_(free, free)
    cov[sub] = s2 * np.linalg.pinv(J[:, free].T @ J[:, free])
    return cov


def identify(
    t: ArrayLike,
    u: ArrayLike,
    y: ArrayLike,
    *,
    structure: str = "auto",
    initial_input: float | None = None,
) -> Identification:
    """Fit a model with its true delay to logged input/output data (docs/method.md §16).

    Parameters
    ----------
    t, u, y : array_like
        Sample times (strictly increasing, any spacing), input and output samples. The input
        is taken as held between samples; the record starts at a steady state.
    structure : {"auto", "foptd", "overdamped", "underdamped"}
        One lag, two real lags, an underdamped pair, each with a delay or without; ``auto``
        (default) fits all and keeps the one of least BIC.
    initial_input : float, optional
        The input before the record, when the record starts after the input changed (a step
        that was not logged): the change to ``u[0]`` is taken at ``t[0]``, the output at rest
        at its first value until then.

    Returns
    -------
    Identification
        The model as read (``dc_gain``, ``L``, lags) with standard errors, 95 % intervals and
        the covariance, the SOPTD plant, every candidate's fit, the fit quality (``nrmse`` =
        100 ||y - fit|| / ||y - mean(y)||, ``r2``, ``residual_std``), offsets and warnings.

    Examples
    --------
    >>> g = SOPTD.from_lags(2.0, 3.0, 1.0, L=0.5)
    >>> t = np.arange(0.0, 40.0, 0.05)
    >>> u = np.where(t >= 2.0, 1.0, 0.0)
    >>> res = identify(t, u, simulate(g, t, u, y0=5.0))
    >>> round(res.dc_gain, 4), round(res.parameters["L"], 4), res.structure
    (2.0, 0.5, 'overdamped')
    """
    if structure not in STRUCTURES:
        raise OptionError("structure", f"must be one of {', '.join(STRUCTURES)}; got {structure!r}")
    ta, ua, ya = _check_data(t, u, y, initial_input)
    u0 = float(ua[0] if initial_input is None else initial_input)
    try:
        with np.errstate(all="ignore"):
            return _identify(_Record(ta, ua, u0, ya), structure)
    except (np.linalg.LinAlgError, OverflowError, ZeroDivisionError) as exc:
        raise ValueError(f"the data cannot be fitted ({type(exc).__name__}: {exc})") from None


class _Problem:
    """The projected residual of one candidate and its forward-difference Jacobian (steps as
    scipy's ``2-point`` takes them, ``sqrt(eps) max(1, |x|)``, turned inward at a bound),
    reusing the residual at the point the solver has just evaluated: ``least_squares`` asks
    for the Jacobian where it last asked for the residual, and scipy's own differences would
    evaluate it there again."""

    def __init__(
        self, structure: str, delayed: bool, rec: _Record, bounds: tuple[np.ndarray, np.ndarray]
    ) -> None:
        self.structure, self.delayed, self.rec = structure, delayed, rec
        self.lo, self.hi = bounds
        self._at: np.ndarray | None = None
        self._r: np.ndarray | None = None

    def residual(self, theta: np.ndarray) -> np.ndarray:
        r = _projected(self.structure, self.delayed, self.rec, theta)[0]
        self._at, self._r = theta.copy(), r
        return r

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        if self._at is not None and self._r is not None and np.array_equal(self._at, theta):
            f0 = self._r
        else:
            f0 = self.residual(theta)
        J = np.empty((f0.size, theta.size))
        for i in range(theta.size):
            x = theta.copy()
            h = _EPS_STEP * (1.0 if x[i] >= 0 else -1.0) * max(1.0, abs(x[i]))
            h = (x[i] + h) - x[i]
            if x[i] + h > self.hi[i] and x[i] - h >= self.lo[i]:
                h = -h  # the other side stays within the bounds
            x[i] += h
            J[:, i] = (_projected(self.structure, self.delayed, self.rec, x)[0] - f0) / h
        return J


#: scipy's relative step of forward differences
_EPS_STEP = float(np.finfo(float).eps) ** 0.5


def _fit(
    structure: str,
    delayed: bool,
    rec: _Record,
    bounds: tuple[np.ndarray, np.ndarray],
    start: np.ndarray | None,
) -> _Candidate:
    x0s = [_coarse_start(structure, delayed, rec, bounds)]
    if start is not None:
        x0s.append(np.clip(start if delayed else start[1:], bounds[0], bounds[1]))
    best: _Candidate | None = None
    for x0 in x0s:
        problem = _Problem(structure, delayed, rec, bounds)
        sol = least_squares(
            problem.residual,
            x0,
            jac=problem.jacobian,
            bounds=bounds,
            x_scale="jac",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=400,
        )
        residual, kdc, y0 = _projected(structure, delayed, rec, sol.x)
        sse = float(residual @ residual)
        if best is None or sse < best.sse:
            best = _Candidate(structure, delayed, sol.x, sse, kdc, y0, int(rec.y.size))
    assert best is not None
    return best


def _identify(rec: _Record, structure: str) -> Identification:
    ta, ua, u0, ya = rec.t, rec.u, rec.u0, rec.y
    changes = np.flatnonzero(np.diff(ua, prepend=u0))
    first_change = float(ta[changes[0]])
    span = float(ta[-1] - first_change)
    if span <= 0:
        raise DataError("u", "the input changes only at the last sample")
    dt_min = float(np.min(np.diff(ta)))
    lo_T, hi_T = dt_min / 20.0, 20.0 * (ta[-1] - ta[0])
    L_max = 0.9 * span
    shape_bounds = {
        "foptd": ([lo_T], [hi_T]),
        "overdamped": ([lo_T, lo_T], [hi_T, hi_T]),
        "underdamped": ([lo_T, 0.05], [hi_T, 0.999]),
    }
    starts = _three_point_start(rec)
    structures = tuple(SHAPES) if structure == "auto" else (structure,)
    fits = []
    for s in structures:
        lo, hi = shape_bounds[s]
        for delayed in (True, False):
            bounds = (
                np.array(([0.0] if delayed else []) + lo),
                np.array(([L_max] if delayed else []) + hi),
            )
            fits.append(_fit(s, delayed, rec, bounds, starts.get(s)))
    chosen = min(fits, key=lambda c: c.bic)
    if chosen.delayed and chosen.L <= 1e-9 * span:  # at the bound: the same as no delay
        chosen = next(c for c in fits if c.structure == chosen.structure and not c.delayed)
    params = chosen.parameters()
    if not all(math.isfinite(v) for v in params.values()) or params["dc_gain"] == 0:
        raise ValueError("the data cannot be fitted: no finite model with a non-zero gain")
    names = ["dc_gain", "L", *SHAPES[chosen.structure]]
    phi = np.array([params[k] for k in names] + [chosen.y0])
    cov = _covariance(chosen.structure, chosen.delayed, rec, phi)
    n, p = ya.size, chosen.k
    from scipy.stats import t as student

    q = float(student.ppf(0.975, max(n - p, 1)))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    stderr: dict[str, float | None] = {k: float(se[i]) for i, k in enumerate(names)}
    ci95: dict[str, tuple[float | None, float | None]] = {}
    for i, k in enumerate(names):
        ci95[k] = _log_interval(params[k], float(se[i]), q)
    if not chosen.delayed:
        stderr["L"] = None
        delayed_twin = next(c for c in fits if c.structure == chosen.structure and c.delayed)
        ci95["L"] = (0.0, _upper_delay(delayed_twin, rec, q))
    free = [i for i, k in enumerate(names) if chosen.delayed or k != "L"]
    covariance = {
        "parameters": [names[i] for i in free],
        "matrix": cov[np.ix_(free, free)].tolist(),
    }
    residual = ya - _model(chosen.structure, rec, phi)
    sse = float(residual @ residual)
    sst = float(np.sum((ya - ya.mean()) ** 2))
    fit = {
        "nrmse": 100.0 * math.sqrt(sse / sst) if sst > 0 else 0.0,
        "r2": 1.0 - sse / sst if sst > 0 else 1.0,
        "residual_std": math.sqrt(sse / max(n - p, 1)),
    }
    plant = _plant_of(chosen.structure, params)
    interval = float(np.median(np.diff(ta)))
    warnings = _warnings(chosen, params, rec, stderr, cov, names, fit, L_max, interval)
    candidates = [
        {
            "structure": c.structure,
            "delay": "estimated" if c.delayed else "zero",
            "bic": c.bic,
            "nrmse": 100.0 * math.sqrt(c.sse / sst) if sst > 0 else 0.0,
            "parameters": c.parameters(),
            "chosen": c is chosen,
        }
        for c in sorted(fits, key=lambda c: c.bic)
    ]
    return Identification(
        plant=plant,
        structure=chosen.structure,
        parameters=params,
        stderr=stderr,
        ci95=ci95,
        covariance=covariance,
        candidates=candidates,
        fit=fit,
        n=int(n),
        offsets={"u0": u0, "y0": chosen.y0},
        sample_interval=interval,
        warnings=warnings,
        fitted=ya - residual,
        t=ta,
        u=ua,
        y=ya,
    )


def _log_interval(value: float, se: float, q: float) -> tuple[float | None, float | None]:
    """The 95 % interval of a quantity of one sign, symmetric in its logarithm (delta
    method: the standard error of ``log|x|`` is ``se / |x|``), so it never changes sign."""
    if value == 0.0 or not math.isfinite(se):
        return (None, None)
    exponent = q * se / abs(value)
    if exponent > 700.0:  # no bound the data set: (0, inf) on the quantity's side
        return (0.0, None) if value > 0 else (None, 0.0)
    spread = math.exp(exponent)
    lo, hi = value / spread, value * spread
    return (min(lo, hi), max(lo, hi))


def _upper_delay(twin: _Candidate, rec: _Record, q: float) -> float | None:
    """The largest delay the data allow when they cannot tell it from zero: the delayed fit's
    estimate plus ``q`` of its standard errors."""
    names = ["dc_gain", "L", *SHAPES[twin.structure]]
    params = twin.parameters()
    phi = np.array([params[k] for k in names] + [twin.y0])
    cov = _covariance(twin.structure, True, rec, phi)
    se = math.sqrt(max(float(cov[1, 1]), 0.0))
    upper = twin.L + q * se
    return upper if math.isfinite(upper) else None


def _plant_of(structure: str, params: dict[str, float]) -> SOPTD:
    kdc, L = params["dc_gain"], params["L"]
    if structure == "underdamped":
        T = params["T"]
        return SOPTD(kdc / (T * T), L, T, params["zeta"])
    tau1 = params["tau1"]
    tau2 = params.get("tau2", FOPTD_SECOND_LAG * tau1)
    return SOPTD.from_lags(kdc, tau1, tau2, L)


def _warnings(
    chosen: _Candidate,
    params: dict[str, float],
    rec: _Record,
    stderr: dict[str, float | None],
    cov: np.ndarray,
    names: list[str],
    fit: dict[str, float],
    L_max: float,
    interval: float,
) -> list[str]:
    t, u, u0 = rec.t, rec.u, rec.u0
    out = []
    changes = t[np.flatnonzero(np.diff(u, prepend=u0))]
    span = t[-1] - t[0]
    if changes[0] - t[0] > 0.9 * span:
        out.append("input not exciting: its only changes come in the last 10 % of the record")
    if chosen.structure == "underdamped":
        slowest = params["T"] / params["zeta"]  # the envelope's time constant
    else:
        slowest = params["tau1"]
    L = params["L"]
    if t[-1] - changes[-1] < L + 4.0 * slowest:
        out.append(
            "response not settled: the record ends less than L + 4 time constants "
            f"({L + 4.0 * slowest:.4g}) after the last input change"
        )
    if not chosen.delayed:
        out.append(
            "no delay: the data cannot tell the dead time from 0 (the model without one has "
            f"the lower BIC), so L = 0; designs take L = half the sample interval "
            f"({interval / 2:.4g}) unless a minimum delay is given"
        )
    elif L >= 0.999 * L_max:
        out.append("delay at its bound: L is as long as the record allows")
    if chosen.structure == "underdamped" and params["zeta"] >= 0.998:
        out.append(
            "zeta at its bound (0.999): the data fit a critically damped pair; the two real "
            "lags (structure overdamped) describe it without a bound"
        )
    for name in names:
        se, v = stderr.get(name), abs(params[name])
        if se is not None and v > 0 and se / v > POORLY_DETERMINED:
            out.append(
                f"{name} poorly determined: standard error {se:.3g} against a value of {v:.4g}"
            )
    # parameters that trade off: the data tell a combination, not each
    free = [i for i, k in enumerate(names) if chosen.delayed or k != "L"]
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    for a_i, a in enumerate(free):
        for b in free[a_i + 1 :]:
            if sd[a] > 0 and sd[b] > 0:
                r = float(cov[a, b] / (sd[a] * sd[b]))
                if abs(r) > TRADE_OFF:
                    out.append(
                        f"{names[a]} and {names[b]} trade off (correlation {r:+.3f}): the data "
                        "determine a combination of the two better than either"
                    )
    if fit["nrmse"] > POOR_FIT:
        out.append(f"fit poor: NRMSE {fit['nrmse']:.1f} % (above {POOR_FIT:.0f} %)")
    return out


class StepNotLogged(DataError):
    """The input is constant over the record: the change was not logged (``value`` is the
    input's value from the first row on)."""

    def __init__(self, value: float) -> None:
        super().__init__(
            "u",
            f"the input is {value:.6g} from the first row on: the change was not logged; give "
            "the input before the record (initial_input), the output is taken at rest at its "
            "first value",
        )
        self.value = value


def parse_csv(
    text: str, *, time: str = "t", input: str = "u", output: str = "y"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, y)`` of a log's text (:func:`pidpole_core.plants.logs.parse_log`, which also
    says the input before the record and the sample interval)."""
    from .logs import parse_log

    log = parse_log(text, time=time, input=input, output=output)
    return log.t, log.u, log.y


def read_csv(
    path: str, *, time: str = "t", input: str = "u", output: str = "y"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, y)`` of a log file (:func:`pidpole_core.plants.logs.read_log`)."""
    from .logs import read_log

    log = read_log(path, time=time, input=input, output=output)
    return log.t, log.u, log.y
