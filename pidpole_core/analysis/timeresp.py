"""Time responses, Padé-order invariance and closed-loop pole-zero maps (docs/method.md §11).

Responses are for a unit set-point step and a unit load-disturbance step at the plant input
(``y = G (u + d)``, the delay included in ``G``), with the exact delay or a Padé model.

Exact delay: the plant ``K/(s^2 + 2 zeta w s + w^2)`` and the controller's integrator are
integrated exactly over steps of ``h = L/M``; the delayed control signal enters as a
first-order hold of its samples, set-point and disturbance as exact steps. The derivative
kick ``Kd delta(t)`` of a set-point step reaches the plant at ``t = L`` as a jump ``K Kd`` of
``dy/dt``; ``u(t)`` is reported without its Dirac part (as ``u_kick = Kd`` elsewhere).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import linalg

from .._types import FloatArray
from ..choices import ANTI_WINDUP
from ..exceptions import OptionError
from ..plants.plant import SOPTD
from .lti import impulses_on_grid, realise
from .measures import PAPER_MEASURES, evaluate, pade_loop

#: ways to keep the integrator in step with a saturated actuator

__all__ = [
    "ANTI_WINDUP",
    "Responses",
    "default_horizon",
    "default_tracking_time",
    "pade_invariance",
    "pole_zero_map",
    "responses",
]

Gains = tuple[float, float, float]


@dataclass
class Responses:
    """``y`` and ``u`` on the time grid ``t`` for both experiments."""

    t: FloatArray
    setpoint_y: FloatArray
    setpoint_u: FloatArray
    disturbance_y: FloatArray
    disturbance_u: FloatArray
    model: str  # "exact" or "pade-<r>"

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "t": self.t.tolist(),
            "setpoint": {"y": self.setpoint_y.tolist(), "u": self.setpoint_u.tolist()},
            "disturbance": {"y": self.disturbance_y.tolist(), "u": self.disturbance_u.tolist()},
        }


def default_horizon(plant: SOPTD, gains: Sequence[float]) -> float:
    """Long enough for the slowest closed-loop mode (Padé-3) to decay by ~e^-8."""
    delta = pade_loop(plant, gains, 3).delta
    sigma = float(np.min(np.abs(np.roots(delta).real)))
    scale = plant.L + plant.T
    return float(np.clip(8.0 / max(sigma, 1e-12), 10.0 * scale, 2000.0 * scale))


def _foh_matrices(
    A: FloatArray, B: FloatArray, h: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact discretisation with first-order hold on the input (van Loan's block expm)."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n : n + m] = B * h
    M[n : n + m, n + m :] = np.eye(m)
    E = linalg.expm(M)
    phi = E[:n, :n]
    gamma1 = E[:n, n : n + m]  # integral of e^{A s} B: zero-order part
    gamma2 = E[:n, n + m :]  # weight of the input's slope over the step
    return phi, gamma1, gamma2


def _exact_responses(
    plant: SOPTD,
    gains: Gains,
    t_end: float,
    steps_per_delay: int,
    weights: tuple[float, float] = (1.0, 1.0),
    limits: tuple[float, float] | None = None,
    anti_windup: str = "back-calculation",
    tracking_time: float | None = None,
) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    Kp, Ki, Kd = gains
    b, c = weights
    K, L, w, z = plant.K, plant.L, plant.omega, plant.zeta
    lo, hi = limits if limits is not None else (-math.inf, math.inf)
    M = int(steps_per_delay)
    h = L / M
    # at least a step, as the exported controller's is at least its sample time: a pure I
    # controller's default (Ti = 0) would divide by zero
    Tt = max(default_tracking_time(gains), h) if tracking_time is None else float(tracking_time)
    n_steps = math.ceil(t_end / h)
    t = np.arange(n_steps + 1) * h
    # state X = [y, dy/dt, integral of e]; inputs: v (delayed plant input), r, d_delayed
    A = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * z * w, 0.0], [-1.0, 0.0, 0.0]])
    B = np.array([[0.0, 0.0], [K, 0.0], [0.0, 1.0]])  # columns: plant input, set-point
    phi, g1, g2 = _foh_matrices(A, B, h)
    from .compiled import ANTI_WINDUP_CODES, exact_loop  # numba: loaded when first needed

    out = {}
    for case in ("setpoint", "disturbance"):
        r = 1.0 if case == "setpoint" else 0.0
        d = 0.0 if case == "setpoint" else 1.0
        y, u, u_left = np.empty(n_steps + 1), np.empty(n_steps + 1), np.empty(n_steps + 1)
        # the derivative kick Kd delta(t) of a set-point step reaches dy/dt at t = L (no
        # limited actuator passes it)
        kick = K * Kd * c * r if r and limits is None else 0.0
        exact_loop(np.ascontiguousarray(phi), np.ascontiguousarray(g1), np.ascontiguousarray(g2),
                   np.array([Kp, Ki, Kd], dtype=float), float(b), r, d,
                   float(lo), float(hi), M, kick, ANTI_WINDUP_CODES[anti_windup], float(Tt), h,
                   y, u, u_left)  # fmt: skip
        out[case] = (y, u)
    return t, out


def default_tracking_time(gains: Gains) -> float:
    """The back-calculation's tracking time: ``sqrt(Ti Td)`` (the rule of thumb of Astrom and
    Hagglund), ``Ti`` without a derivative."""
    Kp, Ki, Kd = gains
    Ti = abs(Kp / Ki) if Ki != 0 else math.inf
    Td = abs(Kd / Kp) if Kp != 0 else 0.0
    return math.sqrt(Ti * Td) if Td > 0 and math.isfinite(Ti) else Ti


def _pade_responses(
    plant: SOPTD,
    gains: Gains,
    t_end: float,
    order: int,
    steps: int,
    weights: tuple[float, float] = (1.0, 1.0),
) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    Kp, Ki, Kd = gains
    b, c = weights
    loop = pade_loop(plant, gains, order)
    delta = loop.delta
    s_delta = np.polymul([1.0, 0.0], delta)
    PDp = np.polymul(loop.P, loop.Dp)
    KNp = loop.K * loop.Np
    Ncr = np.array([c * Kd, b * Kp, Ki])  # the set-point's path through the controller
    t_sp_y = realise(np.polymul(KNp, Ncr), s_delta)  # G Cr/(1 + L)/s
    f_num = np.polysub(np.polymul(Ncr, PDp), c * Kd * s_delta)  # Cr/(1 + L)/s - c Kd
    t_sp_u = realise(f_num, s_delta)
    t_d_y = realise(KNp, delta)  # Sd/s
    t_d_u = realise(-loop.num, s_delta)  # -T/s
    t, (ysp, usp, yd, ud) = impulses_on_grid([t_sp_y, t_sp_u, t_d_y, t_d_u], t_end, steps)
    return t, {"setpoint": (ysp, usp), "disturbance": (yd, ud)}


def responses(
    plant: SOPTD,
    gains: Sequence[float],
    *,
    pade_order: int | None = None,
    t_end: float | None = None,
    steps_per_delay: int = 200,
    setpoint_weights: tuple[float, float] = (1.0, 1.0),
    u_limits: tuple[float, float] | None = None,
    anti_windup: str = "back-calculation",
    tracking_time: float | None = None,
) -> Responses:
    """Set-point and load-disturbance step responses ``y(t)``, ``u(t)``.

    Parameters
    ----------
    plant : SOPTD
    gains : (Kp, Ki, Kd)
    pade_order : int or None
        ``None`` simulates the exact delay; an integer uses that Padé model.
    t_end : float, optional
        Horizon (default :func:`default_horizon`).
    steps_per_delay : int
        Time steps per dead time ``L`` (the grid is ``h = L / steps_per_delay``).
    setpoint_weights : (b, c)
        Two degrees of freedom: ``u = Kp (b r - y) + Ki/s (r - y) + Kd s (c r - y)``
        (``(1, 1)``: the one-degree-of-freedom PID; ``c = 0`` removes the derivative kick).
    u_limits : (lo, hi), optional
        Actuator limits (exact delay only; ``lo <= 0 <= hi``, the initial steady state). The
        derivative's impulse at a set-point step does not pass a limited actuator.
    anti_windup : {"back-calculation", "conditional", "none"}
        What keeps the integrator in step with a saturated actuator: back-calculation with
        ``tracking_time`` (default ``sqrt(Ti Td)``, or ``Ti`` without a derivative; at least a
        step), conditional integration (no integration that drives the actuator further out), or
        nothing.

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> r = responses(test_bench()["G5"], (0.5, 0.3, 0.2), t_end=80.0)
    >>> round(float(r.setpoint_y[-1]), 4), round(float(r.disturbance_y[-1]), 4)
    (1.0, 0.0)
    """
    Kp, Ki, Kd = (float(g) for g in gains)
    if not all(math.isfinite(g) for g in (Kp, Ki, Kd)):
        raise OptionError("gains", "must be finite")
    if plant.L <= 0:
        raise ValueError("responses need a dead time L > 0")
    horizon = float(t_end) if t_end is not None else default_horizon(plant, (Kp, Ki, Kd))
    if not (horizon > 0 and math.isfinite(horizon)):
        raise OptionError("t_end", "must be positive and finite")
    b, c = (float(v) for v in setpoint_weights)
    if not (math.isfinite(b) and math.isfinite(c)):
        raise OptionError("setpoint_weights", "must be finite")
    if anti_windup not in ANTI_WINDUP:
        raise OptionError("anti_windup", f"must be one of {', '.join(ANTI_WINDUP)}")
    limits = None
    if u_limits is not None:
        lo, hi = (float(v) for v in u_limits)
        if not (lo <= 0.0 <= hi and lo < hi):
            raise OptionError("u_limits", "must satisfy lo <= 0 <= hi (the initial steady state)")
        if pade_order is not None:
            raise ValueError("actuator limits are simulated with the exact delay only")
        limits = (lo, hi)
    if tracking_time is not None and not (tracking_time > 0 and math.isfinite(tracking_time)):
        raise OptionError("tracking_time", "must be positive")
    if int(steps_per_delay) < 1:
        raise OptionError("steps_per_delay", f"must be >= 1, got {steps_per_delay}")
    if pade_order is None:
        t, out = _exact_responses(
            plant,
            (Kp, Ki, Kd),
            horizon,
            steps_per_delay,
            (b, c),
            limits,
            anti_windup,
            tracking_time,
        )
        model = "exact"
    else:
        steps = math.ceil(horizon / plant.L * steps_per_delay)
        t, out = _pade_responses(plant, (Kp, Ki, Kd), horizon, int(pade_order), steps, (b, c))
        model = f"pade-{int(pade_order)}"
    (sp_y, sp_u), (d_y, d_u) = out["setpoint"], out["disturbance"]
    return Responses(t, sp_y, sp_u, d_y, d_u, model=model)


def pole_zero_map(
    plant: SOPTD, gains: Sequence[float], orders: Iterable[int] = range(1, 11)
) -> dict[int, dict[str, np.ndarray]]:
    """Closed-loop poles (roots of Delta) and zeros of ``T`` for each Padé order."""
    out = {}
    for r in orders:
        loop = pade_loop(plant, gains, int(r))
        poles = np.roots(loop.delta)
        zeros = np.roots(np.trim_zeros(loop.num, "f"))
        out[int(r)] = {"poles": poles, "zeros": zeros}
    return out


def pade_invariance(
    plant: SOPTD,
    gains: Sequence[float],
    orders: Sequence[int] = (3, 5, 7, 9),
    t_end: float | None = None,
) -> dict[str, Any]:
    """The controller evaluated at several Padé orders: measures and responses per order,
    and the exact-delay response for reference."""
    pid = tuple(float(g) for g in gains)
    horizon = t_end if t_end is not None else default_horizon(plant, pid)
    measures: dict[int, dict[str, Any]] = {}
    resp: dict[int | str, Responses] = {}
    for r in orders:
        ev = evaluate(plant, pid, pade_order=int(r), exact=False)
        measures[int(r)] = {"stable": ev.stable, **{k: ev[k] for k in PAPER_MEASURES}}
        resp[int(r)] = responses(plant, pid, pade_order=int(r), t_end=horizon)
    resp["exact"] = responses(plant, pid, t_end=horizon)
    return {"orders": list(orders), "measures": measures, "responses": resp}
