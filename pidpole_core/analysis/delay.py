"""Stability and frequency-domain measures of the loop with the exact dead time (docs/method.md §7).

The closed loop's characteristic quasi-polynomial is

    Delta(s) = s P(s) + K Nc(s) e^{-Ls},   Nc(s) = Kd s^2 + Kp s + Ki,   P = s^2 + 2 zeta w s + w^2

of retarded type (principal term ``s^3``), so it has finitely many roots in the right half plane
and, by the argument principle, ``Z = 3/2 - (1/pi) * [arg Delta(jw)]_{w=0}^{inf}`` of them.
Writing ``Delta = jw P (1 + L)``, the change of ``arg(jw P)`` is exactly ``pi`` and that of
``arg(1 + L)`` is ``pi/2 + 2 pi n``, where ``n`` is the net signed number of crossings of the
negative real axis left of -1 by ``L(jw)``; hence ``Z = -2n`` and the loop is stable iff
``K Ki > 0`` and ``n = 0``.

Crossings left of -1 happen only where ``|L(jw)| > 1``. ``|L|^2 = 1`` is a cubic in ``u = w^2``
(below), whose positive roots bound at most two such frequency intervals. On each interval the
net signed number of crossings of the levels ``-pi (mod 2 pi)`` by the continuous phase
``phi(w)`` depends only on ``phi`` at the interval's ends. Everything is closed form and
vectorised: no frequency grid, no root finding beyond the cubic.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from .._types import BoolArray, ComplexArray, FloatArray
from ..plants.plant import SOPTD

Gains = tuple[float, float, float]

__all__ = ["exact_margins", "exact_stable", "gain_crossovers", "loop_phase"]

_TWO_PI = 2.0 * math.pi


def loop_phase(
    w: ArrayLike,
    K: ArrayLike,
    L: ArrayLike,
    wn: ArrayLike,
    zeta: ArrayLike,
    Kp: ArrayLike,
    Ki: ArrayLike,
    Kd: ArrayLike,
) -> FloatArray:
    """Continuous phase of ``L(jw) = K Nc(jw) e^{-jwL} / (jw P(jw))`` for ``w > 0`` (radians).

    ``atan2`` branches are continuous here: ``Im Nc(jw) = Kp w`` and ``Im P(jw) = 2 zeta wn w``
    keep their signs for ``w > 0``. At ``w = 0`` the limit from the right is returned.
    """
    w = np.asarray(w, dtype=float)
    K, L, wn, zeta, Kp, Ki, Kd = (np.asarray(v, dtype=float) for v in (K, L, wn, zeta, Kp, Ki, Kd))
    theta_k = np.where(np.asarray(K) < 0, math.pi, 0.0)
    # Kp * w is -0.0 for Kp < 0 at w = 0, which selects the right-hand limit of atan2
    theta_n = np.arctan2(Kp * w, Ki - Kd * w * w)
    theta_p = np.arctan2(2.0 * zeta * wn * w, wn * wn - w * w)
    phase: FloatArray = theta_k + theta_n - 0.5 * math.pi - theta_p - w * L
    return phase


def _polish(
    v: FloatArray, a: FloatArray, b: FloatArray, c: FloatArray, steps: int = 2
) -> FloatArray:
    """Newton steps on ``v^3 + a v^2 + b v + c`` (scaled coefficients)."""
    for _ in range(steps):
        f = ((v + a) * v + b) * v + c
        df = (3.0 * v + 2.0 * a) * v + b
        step = f / df
        v = np.where(np.isfinite(step), v - step, v)
    return v


def _crossover_roots(
    a: FloatArray, b: FloatArray, c: FloatArray
) -> tuple[FloatArray, BoolArray, FloatArray, FloatArray]:
    """Positive roots of ``h(u) = u^3 + a u^2 + b u + c`` with ``c < 0`` (vectorised, 1-D).

    ``h(0) < 0 < h(inf)`` gives one or three positive roots. Returns ``(u1, three, u2, u3)``:
    ``u1`` the smallest positive root for every sample, ``three`` the mask of samples with three
    positive roots, and ``u2 <= u3`` the other two for those samples only (``u[three]``). The
    trigonometric form yields ordered roots without sorting; Newton steps polish them.
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # scale u = s v so the coefficients are O(1): no overflow, no loss in p and q
        s = np.maximum(
            np.maximum(np.abs(a), np.sqrt(np.abs(b))), np.maximum(np.cbrt(np.abs(c)), 1.0)
        )
        a1, b1, c1 = a / s, b / (s * s), c / (s * s * s)
        third = a1 / 3.0
        p = b1 - a1 * third
        # explicit products: x**3 goes through the generic pow, ~50x slower per element
        q = (2.0 / 27.0) * a1 * a1 * a1 - b1 * third + c1
        p3 = p / 3.0
        disc = (q * 0.5) * (q * 0.5) + p3 * p3 * p3
        three_real = disc < 0
        r = np.sqrt(np.maximum(-p / 3.0, 0.0))
        theta = np.arccos(np.clip(-q / (2.0 * r * r * r), -1.0, 1.0)) / 3.0  # in [0, pi/3]
        two_r = 2.0 * r
        smallest = two_r * np.cos(theta - 4.0 * math.pi / 3.0) - third
        three = three_real & (smallest > 0)
        u1 = np.where(three, smallest, two_r * np.cos(theta) - third)  # else: the largest
        one = np.flatnonzero(~three_real)  # a single real root (rare): Cardano
        if one.size:
            sq = np.sqrt(disc[one])
            qh = -0.5 * q[one]
            u1[one] = np.cbrt(qh + sq) + np.cbrt(qh - sq) - third[one]
        u1 = _polish(u1, a1, b1, c1) * s
        idx = np.flatnonzero(three)
        u2 = u3 = np.empty(0)
        if idx.size:
            ai, bi, ci, si = a1[idx], b1[idx], c1[idx], s[idx]
            ti, ri = theta[idx], two_r[idx]
            u2 = _polish(ri * np.cos(ti - 2.0 * math.pi / 3.0) - third[idx], ai, bi, ci) * si
            u3 = _polish(ri * np.cos(ti) - third[idx], ai, bi, ci) * si
    return u1, three, u2, u3


def _crossover_cubic(
    K: ArrayLike, wn: ArrayLike, zeta: ArrayLike, Kp: ArrayLike, Ki: ArrayLike, Kd: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Coefficients of ``h(u) = u|P(j sqrt u)|^2 - K^2 |Nc(j sqrt u)|^2``; ``|L| > 1 <=> h < 0``."""
    K, wn, zeta, Kp, Ki, Kd = (np.asarray(v, dtype=float) for v in (K, wn, zeta, Kp, Ki, Kd))
    K2 = K * K
    a = (4.0 * zeta * zeta - 2.0) * wn * wn - K2 * Kd * Kd
    b = wn**4 - K2 * (Kp * Kp - 2.0 * Ki * Kd)
    c = -K2 * Ki * Ki
    return a, b, c


def gain_crossovers(plant: SOPTD, Kp: ArrayLike, Ki: ArrayLike, Kd: ArrayLike) -> FloatArray:
    """Gain-crossover frequencies ``|L(jw)| = 1`` (exact delay; the delay does not change |L|).

    Returns ``(3, ...)``, ascending, NaN where fewer than three exist.
    """
    P, Q, D = np.broadcast_arrays(*(np.asarray(g, dtype=float) for g in (Kp, Ki, Kd)))
    shape = P.shape
    a, b, c = _crossover_cubic(plant.K, plant.omega, plant.zeta, P.ravel(), Q.ravel(), D.ravel())
    u1, three, u2, u3 = _crossover_roots(a, b, c)
    out = np.full((3, u1.size), np.nan)
    out[0] = u1
    out[1, three], out[2, three] = u2, u3
    roots: FloatArray = np.sqrt(out).reshape((3, *shape))
    return roots


def _levels_below(phi: FloatArray) -> FloatArray:
    """Number of levels ``-pi + 2 pi k`` at or below ``phi`` (up to a constant)."""
    return np.floor((phi + math.pi) / _TWO_PI)


def exact_stable_params(
    K: ArrayLike,
    L: ArrayLike,
    wn: ArrayLike,
    zeta: ArrayLike,
    Kp: ArrayLike,
    Ki: ArrayLike,
    Kd: ArrayLike,
) -> BoolArray:
    """Vectorised exact-delay stability over broadcast plant parameters and gains."""
    arrays = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (K, L, wn, zeta, Kp, Ki, Kd))
    )
    shape = arrays[0].shape
    k, lag, w0, z, P, Q, D = (np.ravel(v) for v in arrays)
    a, b, c = _crossover_cubic(k, w0, z, P, Q, D)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        u1, three, u2, u3 = _crossover_roots(a, b, c)
        # phase at 0+: theta_K + atan2(+-0, Ki) - pi/2, i.e. -pi/2 or 3 pi/2 when K Ki > 0
        start = np.where((k < 0) & (P >= 0), 1.0, 0.0)
        n = _levels_below(loop_phase(np.sqrt(u1), k, lag, w0, z, P, Q, D)) - start
        idx = np.flatnonzero(three)
        if idx.size:
            args = [v[idx] if v.size > 1 else v for v in (k, lag, w0, z, P, Q, D)]
            n[idx] += _levels_below(loop_phase(np.sqrt(u3), *args)) - _levels_below(
                loop_phase(np.sqrt(u2), *args)
            )
        ok = (k * Q > 0) & (n == 0) & np.isfinite(u1)
        ok &= np.isfinite(k * P * Q * D) & np.isfinite(lag * w0 * z)
    stable: BoolArray = ok.reshape(shape)
    return stable


def exact_stable(plant: SOPTD, Kp: ArrayLike, Ki: ArrayLike, Kd: ArrayLike) -> BoolArray:
    """Whether the PID loop with the **exact** delay ``e^{-Ls}`` is stable, per gain triple.

    Parameters
    ----------
    plant : SOPTD
    Kp, Ki, Kd : array_like
        Gains, broadcast together.

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> g = test_bench()["G5"]
    >>> exact_stable(g, [0.5, 5.0], [0.3, 0.3], [0.2, 0.2]).tolist()
    [True, False]
    """
    return exact_stable_params(plant.K, plant.L, plant.omega, plant.zeta, Kp, Ki, Kd)


# -- margins and peaks with the exact delay (one controller) -----------------------------------


def _loop(plant: SOPTD, gains: Gains, w: ArrayLike, Tf: float = 0.0) -> ComplexArray:
    Kp, Ki, Kd = gains
    s = 1j * np.asarray(w, dtype=float)
    if Tf == 0.0:
        ideal: ComplexArray = (Kd * s * s + Kp * s + Ki) / s * plant.frequency_response(w)
        return ideal
    filtered: ComplexArray = (Kp + Ki / s + Kd * s / (Tf * s + 1.0)) * plant.frequency_response(w)
    return filtered


def _filtered_numerator(gains: Gains, Tf: float) -> Gains:
    """The PID with the filter ``Kd s/(Tf s + 1)`` over ``s (Tf s + 1)``: numerator
    ``(Kp Tf + Kd) s^2 + (Kp + Ki Tf) s + Ki``, returned as the gains ``(Kp', Ki, Kd')`` of
    the same shape (the unfiltered gains for ``Tf = 0``)."""
    Kp, Ki, Kd = gains
    if Tf == 0.0:
        return Kp, Ki, Kd
    return Kp + Ki * Tf, Ki, Kp * Tf + Kd


def _phase(plant: SOPTD, gains: Gains, w: ArrayLike, Tf: float = 0.0) -> FloatArray:
    """The loop's continuous phase; the filter ``1/(Tf s + 1)`` turns the controller's
    numerator into ``(Kp Tf + Kd) s^2 + (Kp + Ki Tf) s + Ki`` and adds ``-atan(Tf w)``."""
    Kp, Ki, Kd = gains
    K, L, wn, z = plant.K, plant.L, plant.omega, plant.zeta
    if Tf == 0.0:
        return loop_phase(w, K, L, wn, z, Kp, Ki, Kd)
    wa = np.asarray(w, dtype=float)
    shifted = loop_phase(wa, K, L, wn, z, *_filtered_numerator(gains, Tf))
    out: FloatArray = shifted - np.arctan(Tf * wa)
    return out


def _filtered_crossovers(plant: SOPTD, gains: Gains, Tf: float) -> FloatArray:
    """Every ``w > 0`` with ``|L(jw)| = 1`` for the filtered PID: roots of the quartic in
    ``u = w^2``, ``K^2 |Nc(jw)|^2 = u |P(jw)|^2 (1 + Tf^2 u)``, ascending."""
    a, Ki, b = _filtered_numerator(gains, Tf)  # the numerator (b s^2 + a s + Ki)
    wn, z, K = plant.omega, plant.zeta, plant.K
    P = np.polynomial.Polynomial
    num = K * K * (P([Ki, -b]) ** 2 + P([0.0, a * a]))
    lag = P([wn * wn, -1.0]) ** 2 + P([0.0, 4 * z * z * wn * wn])
    den = P([0.0, 1.0]) * lag * P([1.0, Tf * Tf])
    roots = (num - den).roots()
    real = np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots))
    u = np.sort(roots[real & (roots.real > 0)].real)
    out: FloatArray = np.sqrt(u)
    return out


def _filtered_stable(plant: SOPTD, gains: Gains, Tf: float) -> bool:
    """Stability with the exact delay of the filtered PID loop (docs/method.md §7): as without
    the filter, ``K Ki > 0`` and no net crossing of the negative real axis left of -1 by
    ``L(jw)`` over the frequency intervals where ``|L| > 1``."""
    _, Ki, _ = gains
    if not plant.K * Ki > 0:
        return False
    ws = _filtered_crossovers(plant, gains, Tf)
    if ws.size == 0:
        return False  # |L| > 1 at every frequency cannot be: a numerical failure
    edges = np.concatenate([[0.0], ws])
    n = 0.0
    tiny = 1e-9 * min(plant.omega, float(ws[0]))
    for a, b in itertools.pairwise(edges):
        if abs(_loop(plant, gains, 0.5 * (a + b), Tf)) <= 1.0:
            continue
        lo = max(a, tiny)
        n += float(_levels_below(_phase(plant, gains, b, Tf))) - float(
            _levels_below(_phase(plant, gains, lo, Tf))
        )
    return n == 0.0


def _magnitude_bound_frequency(plant: SOPTD, gains: Gains, eps: float) -> float:
    """A frequency beyond which ``|L(jw)| <= eps`` is guaranteed (triangle-inequality bound)."""
    Kp, Ki, Kd = (abs(g) for g in gains)
    K, wn = abs(plant.K), plant.omega
    # |L| <= K (Kd w^2 + Kp w + Ki) / (w (w^2 - wn^2)) for w > wn: largest root of
    # eps w^3 - K Kd w^2 - (K Kp + eps wn^2) w - K Ki
    roots = np.roots([eps, -K * Kd, -(K * Kp + eps * wn * wn), -K * Ki])
    real = roots[np.abs(roots.imag) < 1e-9 * np.maximum(1, np.abs(roots))].real
    return float(max(real.max(initial=0.0), wn) * 1.01 + 1e-9)


def _frequency_grid(plant: SOPTD, gains: Gains, w_stop: float) -> FloatArray:
    # log grid for the slow dynamics plus a linear grid fine enough for the delay's rotation
    lo = 1e-4 * min(plant.omega, 1.0 / max(plant.L, 1e-12))
    log_part = np.geomspace(lo, w_stop, 4000)
    step = math.pi / (16.0 * max(plant.L, 1e-12))
    n_lin = int(min(200_000, max(1000, w_stop / step)))
    return np.unique(np.concatenate([log_part, np.linspace(lo, w_stop, n_lin)]))


def _refine_peak(
    f: Callable[[float], float], w: FloatArray, values: FloatArray, top: int = 6
) -> tuple[float, float]:
    """Polish the largest local maxima of ``values = f(w)`` by bounded Brent search."""
    interior = np.flatnonzero((values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:])) + 1
    idx = np.concatenate([interior, [0, len(w) - 1]])
    idx = idx[np.argsort(values[idx])[::-1][:top]]
    best_v, best_w = float(values[idx[0]]), float(w[idx[0]])
    for i in idx:
        a, b = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
        if b <= a:
            continue
        res = minimize_scalar(
            lambda x: -f(x), bounds=(a, b), method="bounded", options={"xatol": 1e-12 * max(b, 1.0)}
        )
        if -res.fun > best_v:
            best_v, best_w = float(-res.fun), float(res.x)
    return best_v, best_w


#: phase crossovers refined by root search per scan (see _phase_crossover_gains)
_REFINED_CROSSOVERS = 16


def _phase_crossover_gains(
    plant: SOPTD, gains: Gains, w_lo: float, w_hi: float, Tf: float = 0.0
) -> list[float]:
    """``|L|`` at every phase crossover ``phi = -pi (mod 2 pi)`` in ``[w_lo, w_hi]``."""
    grid = _frequency_grid(plant, gains, w_hi)
    grid = grid[grid >= w_lo]
    phi = _phase(plant, gains, grid, Tf)
    level = _levels_below(phi)
    brackets = np.flatnonzero(np.diff(level) != 0)
    if len(brackets) > _REFINED_CROSSOVERS:
        # only the largest |L| is ever used: refine the brackets whose grid |L| is largest (the
        # grid resolves the delay's rotation, so the largest crossover is among them); large
        # gains make the crossovers many thousands, each a root search
        mag = np.abs(_loop(plant, gains, grid, Tf))
        estimate = np.maximum(mag[brackets], mag[brackets + 1])
        brackets = np.sort(brackets[np.argsort(estimate)[::-1][:_REFINED_CROSSOVERS]])
    if brackets.size == 0:
        return []
    target = -math.pi + _TWO_PI * np.maximum(level[brackets], level[brackets + 1])
    w = _phase_roots(plant, gains, Tf, grid[brackets], grid[brackets + 1], target)
    return [float(v) for v in np.abs(_loop(plant, gains, w, Tf))]


def _phase_slope(plant: SOPTD, gains: Gains, w: FloatArray, Tf: float) -> FloatArray:
    """``d phi / d w`` of :func:`_phase` (closed form: ``d atan2(y, x) = (x dy - y dx) /
    (x^2 + y^2)`` for the controller's and the plant's factors, ``-L`` for the delay)."""
    Kp, Ki, Kd = _filtered_numerator(gains, Tf)
    wn, z = plant.omega, plant.zeta
    x_n, y_n = Ki - Kd * w * w, Kp * w
    x_p, y_p = wn * wn - w * w, 2.0 * z * wn * w
    slope: FloatArray = (
        Kp * (Ki + Kd * w * w) / (x_n * x_n + y_n * y_n)
        - 2.0 * z * wn * (wn * wn + w * w) / (x_p * x_p + y_p * y_p)
        - plant.L
    )
    if Tf != 0.0:
        slope = slope - Tf / (1.0 + (Tf * w) ** 2)
    return slope


def _phase_roots(
    plant: SOPTD, gains: Gains, Tf: float, lo: FloatArray, hi: FloatArray, target: FloatArray
) -> FloatArray:
    """The frequencies in ``[lo, hi]`` where the phase crosses ``target``, all brackets at
    once: Newton steps on the closed-form slope, bisection wherever a step would leave the
    bracket, until the bracket or the step is at rounding level."""
    lo, hi = lo.astype(float).copy(), hi.astype(float).copy()
    f_lo = _phase(plant, gains, lo, Tf) - target
    w = 0.5 * (lo + hi)
    for _ in range(100):
        f = _phase(plant, gains, w, Tf) - target
        left = np.sign(f) == np.sign(f_lo)  # the root lies right of w
        lo, f_lo = np.where(left, w, lo), np.where(left, f, f_lo)
        hi = np.where(left, hi, w)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = w - f / _phase_slope(plant, gains, w, Tf)
        inside = np.isfinite(step) & (step > lo) & (step < hi)
        new = np.where(inside, step, 0.5 * (lo + hi))
        done = (np.abs(new - w) <= 1e-15 * np.abs(w)) | (hi - lo <= 1e-15 * np.abs(hi)) | (f == 0)
        w = np.where(f == 0, w, new)
        if done.all():
            break
    return w


def exact_margins(plant: SOPTD, gains: Sequence[float], Tf: float = 0.0) -> dict[str, Any]:
    """``stable, Gm, Pm, wgc, Ms, Mt`` of the loop with the exact delay (and the derivative
    filter ``Kd s/(Tf s + 1)`` when ``Tf > 0``).

    ``Gm`` is the smallest ratio ``1/|L|`` over all phase crossovers (``inf`` if none); ``Pm``
    (degrees) and ``wgc`` belong to the gain crossover with the smallest ``|Pm|``; ``Ms`` and
    ``Mt`` are the peaks of ``|1/(1+L)|`` and ``|L/(1+L)|`` (``inf`` when unstable). The
    delay makes the phase crossovers infinitely many: the scan stops where a bound on ``|L|``
    proves that no later crossover (or peak) can change the answer.
    """
    Kp, Ki, Kd = (float(g) for g in gains)
    pid = (Kp, Ki, Kd)
    Tf = float(Tf)
    if Tf == 0.0:
        stable = bool(exact_stable(plant, Kp, Ki, Kd))
        # gain crossovers, closed form
        wgc_all = gain_crossovers(plant, Kp, Ki, Kd)
        wgc_all = wgc_all[np.isfinite(wgc_all)]
    else:
        stable = _filtered_stable(plant, pid, Tf)
        wgc_all = _filtered_crossovers(plant, pid, Tf)
    pm, wgc = math.inf, math.nan
    for w in wgc_all:
        margin = math.degrees(float(_phase(plant, pid, w, Tf))) + 180.0
        margin = (margin + 180.0) % 360.0 - 180.0
        margin = 180.0 if margin == -180.0 else margin
        if abs(margin) < abs(pm):
            pm, wgc = margin, float(w)

    # Gm: scan until |L| is provably below the largest crossover |L| found so far
    w_hi = _magnitude_bound_frequency(plant, pid, 0.1)
    mags = _phase_crossover_gains(plant, pid, 0.0, w_hi, Tf)
    best = max(mags, default=0.0)
    if best > 0:
        w_far = _magnitude_bound_frequency(plant, pid, best)
        if w_far > w_hi:
            best = max([best, *_phase_crossover_gains(plant, pid, w_hi, w_far, Tf)])
    else:  # no crossover where |L| >= 0.1: look further, down to |L| = 1e-6
        mags = _phase_crossover_gains(
            plant, pid, w_hi, _magnitude_bound_frequency(plant, pid, 1e-6), Tf
        )
        best = max(mags, default=0.0)
    gm = 1.0 / best if best > 0 else math.inf

    if not stable:
        return {
            "stable": False,
            "Gm": float(gm),
            "Pm": float(pm),
            "wgc": float(wgc),
            "Ms": math.inf,
            "Mt": math.inf,
        }

    def s_mag(x: float) -> float:
        return float(abs(1.0 / (1.0 + _loop(plant, pid, x, Tf))))

    def t_mag(x: float) -> float:
        lx = _loop(plant, pid, x, Tf)
        return float(abs(lx / (1.0 + lx)))

    w_hi = _magnitude_bound_frequency(plant, pid, 0.05)
    grid = _frequency_grid(plant, pid, w_hi)
    Lw = _loop(plant, pid, grid, Tf)
    ms, _ = _refine_peak(s_mag, grid, np.abs(1.0 / (1.0 + Lw)))
    mt, _ = _refine_peak(t_mag, grid, np.abs(Lw / (1.0 + Lw)))
    ms, mt = max(ms, 1.0), max(mt, 1.0)  # |S| -> 1 at w -> inf; |T(0)| = 1 (integral action)
    # beyond w_hi, |S| <= 1/(1 - |L|) and |T| <= |L|/(1 - |L|) with |L| <= 0.05
    tail_eps = min(1.0 - 1.0 / ms, mt / (1.0 + mt), 0.05)
    if tail_eps < 0.05:
        w_far = _magnitude_bound_frequency(plant, pid, max(tail_eps, 1e-6))
        if w_far > w_hi:
            far = _frequency_grid(plant, pid, w_far)
            far = far[far >= w_hi]
            Lf = _loop(plant, pid, far, Tf)
            ms = max(ms, _refine_peak(s_mag, far, np.abs(1.0 / (1.0 + Lf)))[0])
    return {
        "stable": True,
        "Gm": float(gm),
        "Pm": float(pm),
        "wgc": float(wgc),
        "Ms": float(ms),
        "Mt": float(mt),
    }
