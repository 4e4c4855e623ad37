"""Performance measures of one PID controller on an SOPTD plant (docs/method.md §10).

With the Padé model ``e^{-Ls} ~ Np/Dp`` of order ``r`` and ``Delta = s P Dp + K Nc Np``:

    S  = s P Dp / Delta        T  = K Nc Np / Delta
    Sd = K s Np / Delta        Su = Nc P Dp / Delta

(descending coefficient arrays throughout this module). H2 norms come from Lyapunov
equations, H-infinity norms from the Boyd–Balakrishnan iteration, margins from polynomial
roots over all crossovers, time-domain measures from exact state propagation on a grid.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import simpson

from ..exceptions import OptionError
from ..plants.plant import SOPTD
from .delay import exact_margins
from .lti import (
    SS,
    h2_norm,
    hinf_norm,
    impulse_on_grid,
    impulses_on_grid,
    newton_stationary,
    realise,
)
from .pade import pade_polynomials
from .stability import routh_hurwitz

__all__ = ["MEASURE_KEYS", "Evaluation", "evaluate", "pade_loop"]

#: The eleven measures of the paper's tables, in its order.
PAPER_MEASURES = ("J2d", "Jinfd", "J2u", "Jinfu", "J2n", "Jinfn", "J2e", "Jinfe", "Gm", "Pm", "wgc")
MEASURE_KEYS = (
    *PAPER_MEASURES,
    "Ms",
    "Mt",
    "u_kick",
    "IAE_sp",
    "ISE_sp",
    "ITAE_sp",
    "IAE_ld",
    "ISE_ld",
    "ITAE_ld",
)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False  # computed once and shared: nobody may change it
    return a


@dataclass(frozen=True)
class PadeLoop:
    """The loop ``C G`` with a Padé delay as descending polynomials (scipy's convention):
    ``L = num / den``, characteristic polynomial ``delta = den + num``. (The ascending,
    gain-affine form used by the sampler is :class:`pidpole_core.analysis.loop.LoopPolynomial`.)"""

    K: float
    P: np.ndarray
    Np: np.ndarray
    Dp: np.ndarray
    Nc: np.ndarray
    #: the derivative filter's denominator ``Tf s + 1`` (``[1]`` without a filter)
    Dc: np.ndarray = field(default_factory=lambda: np.array([1.0]))

    @functools.cached_property
    def num(self) -> np.ndarray:
        return _frozen(self.K * np.polymul(self.Nc, self.Np))

    @functools.cached_property
    def den(self) -> np.ndarray:
        return _frozen(np.polymul([1.0, 0.0], np.polymul(self.Dc, np.polymul(self.P, self.Dp))))

    @functools.cached_property
    def delta(self) -> np.ndarray:
        return _frozen(np.polyadd(self.den, self.num))


def pade_loop(
    plant: SOPTD, gains: Sequence[float], pade_order: int = 3, Tf: float = 0.0
) -> PadeLoop:
    """The Padé loop of ``plant`` with the PID ``gains = (Kp, Ki, Kd)`` and, for ``Tf > 0``,
    the derivative filter ``Kd s/(Tf s + 1)``."""
    Kp, Ki, Kd = (float(g) for g in gains)
    num, den = pade_polynomials(plant.L, pade_order)
    w = plant.omega
    if Tf == 0.0:
        Nc, Dc = np.array([Kd, Kp, Ki]), np.array([1.0])
    else:  # Kp + Ki/s + Kd s/(Tf s + 1) = ((Kp Tf + Kd) s^2 + (Kp + Ki Tf) s + Ki) / (s (Tf s + 1))
        Nc, Dc = np.array([Kp * Tf + Kd, Kp + Ki * Tf, Ki]), np.array([Tf, 1.0])
    return PadeLoop(
        K=plant.K,
        P=np.array([1.0, 2.0 * plant.zeta * w, w * w]),
        Np=num[::-1].copy(),
        Dp=den[::-1].copy(),
        Nc=Nc,
        Dc=Dc,
    )


def _wrap_degrees(x: float) -> float:
    x = (x + 180.0) % 360.0 - 180.0
    return 180.0 if x == -180.0 else x


def _jw_poly(p: np.ndarray) -> np.ndarray:
    """Coefficients (descending in w) of ``p(jw)`` as complex numbers."""
    n = p.size - 1
    out: np.ndarray = p * (1j) ** np.arange(n, -1, -1)
    return out


def _positive_real_roots(poly: np.ndarray, refine: Callable[[float], float]) -> np.ndarray:
    # leading coefficients ~eps of the largest (e.g. from Kd ~ 0) only add roots near infinity,
    # where |L| ~ 0: they cannot set a margin, and np.roots would return inf for them
    big = np.max(np.abs(poly)) if poly.size else 0.0
    if big == 0 or not np.isfinite(big):
        return np.array([])
    keep = np.flatnonzero(np.abs(poly) > 1e-14 * big)
    roots = np.roots(poly[keep[0] :])
    scale = np.maximum(1.0, np.abs(roots))
    real = roots[(np.abs(roots.imag) <= 1e-6 * scale) & (roots.real > 0)].real
    return np.array([refine(w) for w in real])


def _newton(poly: np.ndarray) -> Callable[[float], float]:
    dpoly = np.polyder(poly)

    def refine(w: float) -> float:
        for _ in range(4):
            d = np.polyval(dpoly, w)
            if d == 0:
                break
            step = np.polyval(poly, w) / d
            w = w - step
            if abs(step) <= 1e-15 * abs(w):
                break
        return float(w)

    return refine


def _margins(loop: PadeLoop) -> tuple[float, float, float]:
    """Gm (ratio, smallest over phase crossovers), Pm (deg) and wgc of the crossover with the
    smallest |Pm|, for the rational loop ``num/den``."""
    N, D = _jw_poly(loop.num), _jw_poly(loop.den)
    cross = np.polymul(N, np.conj(D))  # L(jw) |D|^2 as a polynomial in w
    im = np.real_if_close(cross.imag)
    mag = np.real(np.polysub(np.polymul(N, np.conj(N)), np.polymul(D, np.conj(D))))

    def L_at(w: float) -> complex:
        s = 1j * w
        return complex(np.polyval(loop.num, s) / np.polyval(loop.den, s))

    gm = math.inf
    for w in _positive_real_roots(np.asarray(im, dtype=float), _newton(np.asarray(im, float))):
        value = L_at(w)
        if value.real < 0 and abs(value) > 0:
            gm = min(gm, 1.0 / abs(value))
    pm, wgc = math.inf, math.nan
    for w in _positive_real_roots(mag, _newton(mag)):
        margin = _wrap_degrees(math.degrees(np.angle(L_at(w))) + 180.0)
        if abs(margin) < abs(pm):
            pm, wgc = margin, float(w)
    return gm, pm, wgc


def _horizon(delta: np.ndarray) -> float:
    """Time after which every mode has decayed by e^-40 (for the integrals and the sup)."""
    sigma = float(np.min(np.abs(np.roots(delta).real)))
    return 40.0 / max(sigma, 1e-9)


def _time_integrals(
    systems: Sequence[SS], t_end: float, steps: int = 20000
) -> list[tuple[float, float, float]]:
    """``(IAE, ISE, ITAE)`` of each system's impulse response (one shared propagation)."""
    t, ys = impulses_on_grid(systems, t_end, steps)
    a = np.abs(ys)
    # a uniform grid: scipy's composite rule with dx (its x= branch costs 5x more)
    dt = t_end / steps
    iae, ise, itae = (simpson(v, dx=dt, axis=1) for v in (a, ys * ys, t * a))
    return [(float(iae[i]), float(ise[i]), float(itae[i])) for i in range(len(systems))]


def _sup_abs(sys: SS, t_end: float, steps: int = 20000) -> float:
    """``sup_t |C e^{At} B|`` on a grid, polished around the largest sample by Newton steps
    on the derivative (kept inside the two neighbouring grid intervals)."""
    t, y = impulse_on_grid(sys, t_end, steps)
    k = int(np.argmax(np.abs(y)))
    best = float(abs(y[k]))
    a, b = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
    x = newton_stationary(lambda v: (sys.impulse_at(v, 1), sys.impulse_at(v, 2)), float(t[k]), a, b)
    return max(best, abs(sys.impulse_at(x)))


@dataclass
class Evaluation:
    """Measures of one controller; ``to_dict()`` is the documented JSON object."""

    plant: SOPTD
    gains: tuple[float, float, float]
    pade_order: int
    stable: bool
    measures: dict[str, float]
    exact: dict[str, Any] | None = None
    poles: np.ndarray | None = field(default=None, repr=False)
    #: the derivative filter's time constant (0: the ideal PID)
    Tf: float = 0.0
    #: the set-point weights (b, c) of a two-degree-of-freedom controller
    setpoint_weights: tuple[float, float] = (1.0, 1.0)

    def __getitem__(self, key: str) -> float:
        return self.measures[key]

    def to_dict(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "plant": self.plant.to_dict(),
            "gains": dict(zip(("Kp", "Ki", "Kd"), self.gains, strict=True)),
            "pade_order": self.pade_order,
            "Tf": self.Tf,
            "setpoint_weights": list(self.setpoint_weights),
            "stable": self.stable,
        }
        doc.update(self.measures)
        if self.exact is not None:
            doc["exact"] = dict(self.exact)
        return doc


def evaluate(
    plant: SOPTD,
    gains: Sequence[float],
    pade_order: int = 3,
    exact: bool = True,
    Tf: float = 0.0,
    setpoint_weights: tuple[float, float] = (1.0, 1.0),
) -> Evaluation:
    """Every measure of docs/method.md §10 for the PID ``gains = (Kp, Ki, Kd)`` on ``plant``.

    Parameters
    ----------
    plant : SOPTD
    gains : (float, float, float)
        Parallel PID gains ``Kp, Ki, Kd``.
    pade_order : int
        Order of the Padé delay model used for the norms, margins and time responses
        (3 is the paper's convention).
    exact : bool
        Also compute the ``exact`` block: stability, Gm, Pm, wgc, Ms, Mt with ``e^{-Ls}``.
    Tf : float
        The derivative filter ``Kd s/(Tf s + 1)`` (0: the ideal PID); every measure, on the
        Padé loop and in the exact block, is then that of the filtered loop, and ``u_kick``
        (the weight of the derivative's impulse) is 0.
    setpoint_weights : (b, c)
        Two degrees of freedom, ``u = Kp (b r - y) + Ki/s (r - y) + Kd s (c r - y)``: the
        set-point measures (``J2e, Jinfe, Jinfu, J2u, u_kick``, ``*_sp``) are those of the
        weighted set-point path; the feedback's (margins, peaks, load and noise) do not change.

    Returns
    -------
    Evaluation
        Unstable (Padé) loops have ``stable=False`` and infinite norms; margins are still given.

    Notes
    -----
    ``Jinfu`` and ``J2u`` concern ``u(t)`` for a unit set-point step without its Dirac part
    ``Kd delta(t)`` (reported as ``u_kick = Kd``). ``J2u`` is the L2 norm of ``u - u(inf)``
    with ``u(inf) = 1/G(0)``: the plain L2 norm diverges, and the paper's column depends on an
    unstated simulation horizon (it is not reproducible).

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> ev = evaluate(test_bench()["G5"], (0.5, 0.3, 0.2))
    >>> ev.stable, round(ev["Gm"], 3), round(ev["Mt"], 6)
    (True, 5.723, 1.0)
    """
    if not isinstance(plant, SOPTD):
        raise TypeError("plant must be an SOPTD")
    if plant.L <= 0:
        raise ValueError("evaluation with a Padé model needs a dead time L > 0")
    try:
        Kp, Ki, Kd = (float(g) for g in gains)
    except (TypeError, ValueError):
        raise OptionError("gains", "must be three numbers (Kp, Ki, Kd)") from None
    if not all(math.isfinite(g) for g in (Kp, Ki, Kd)):
        raise OptionError("gains", "must be finite")
    if isinstance(pade_order, bool) or int(pade_order) != pade_order or pade_order < 1:
        raise OptionError("pade_order", "must be an integer >= 1")
    pade_order = int(pade_order)
    Tf = float(Tf)
    if not (math.isfinite(Tf) and Tf >= 0.0):
        raise OptionError("Tf", "must be a finite number >= 0")
    loop = pade_loop(plant, (Kp, Ki, Kd), pade_order, Tf)
    delta = loop.delta
    stable = bool(routh_hurwitz(delta, ascending=False)) and Ki * plant.K != 0
    gm, pm, wgc = _margins(loop)
    m: dict[str, float] = dict.fromkeys(MEASURE_KEYS, math.inf)
    b, c = (float(v) for v in setpoint_weights)
    if not (math.isfinite(b) and math.isfinite(c)):
        raise OptionError("setpoint_weights", "must be finite")
    kick = c * Kd if Tf == 0.0 else 0.0  # a filtered derivative has no impulse
    m.update({"Gm": gm, "Pm": pm, "wgc": wgc, "u_kick": kick})
    if stable:
        K, P, Np, Dp, Nc = loop.K, loop.P, loop.Np, loop.Dp, loop.Nc
        PDp = np.polymul(P, Dp)
        if (b, c) == (1.0, 1.0):
            e_sp = realise(np.polymul(PDp, loop.Dc), delta)  # S/s: set-point error
            Nr = Nc
        else:  # the set-point's own path Cr = Nr/(s Dc): e/r = (Delta - K Np Nr)/Delta
            Nr = np.array(
                [c * Kd, b * Kp, Ki] if Tf == 0.0 else [b * Kp * Tf + c * Kd, b * Kp + Ki * Tf, Ki]
            )
            e_num = np.polysub(delta, np.polymul(K * Np, Nr))
            e_sp = realise(np.polydiv(e_num, [1.0, 0.0])[0], delta)  # divisible by s
        y_ld = realise(np.polymul(K * Np, loop.Dc), delta)  # Sd/s: output after a load step
        t_noise = realise(loop.num, delta)  # T
        sens = realise(loop.den, delta)  # S
        m["J2e"], m["Jinfe"] = h2_norm(e_sp), hinf_norm(e_sp)[0]
        m["J2d"], m["Jinfd"] = h2_norm(y_ld), hinf_norm(y_ld)[0]
        m["J2n"], m["Jinfn"] = h2_norm(t_noise), hinf_norm(t_noise)[0]
        m["Mt"] = m["Jinfn"]
        m["Ms"] = hinf_norm(sens)[0]
        # control signal for a unit set-point step: Su/s = kick + F(s), F strictly proper
        s_delta = np.polymul([1.0, 0.0], delta)
        f_num = np.polysub(np.polymul(Nr, PDp), kick * s_delta)
        u_inf = 1.0 / plant.dc_gain
        h_num = np.polysub(f_num, u_inf * delta)  # (F - u_inf/s) * s Delta: divisible by s
        h_num = np.polydiv(h_num, [1.0, 0.0])[0]
        t_end = _horizon(delta)
        m["J2u"] = h2_norm(realise(h_num, delta))
        m["Jinfu"] = _sup_abs(realise(f_num, s_delta), t_end)
        sp, ld = _time_integrals([e_sp, y_ld], t_end)
        m["IAE_sp"], m["ISE_sp"], m["ITAE_sp"] = sp
        m["IAE_ld"], m["ISE_ld"], m["ITAE_ld"] = ld
    ex = exact_margins(plant, (Kp, Ki, Kd), Tf) if exact else None
    m = {k: float(v) for k, v in m.items()}
    return Evaluation(plant, (Kp, Ki, Kd), pade_order, stable, m, ex, np.roots(delta), Tf, (b, c))
