"""The exact-delay time responses' compiled kernel (numba): the loop of
:func:`pidpole_core.analysis.timeresp.responses` with the true delay, one step of ``h = L/M``
at a time (the plant and the integrator's state advanced by the exact first-order-hold
discretisation, the delayed control signal read ``M`` steps back, the actuator's limits and
the anti-windup). It is a recurrence, so it is a compiled loop of scalars, not a vectorised one:
a long horizon (a plant whose time constants are far apart) took seconds a controller as
Python steps.

Every operation is the one the Python loop did, in its order, on scalars (``phi @ X`` a row's
products added left to right); numpy's matrix product may fuse a multiply and an add, so the two
agree to rounding (``tests/core/analysis/test_timeresp.py``), not bit for bit.

Compiled on first use and cached on disk (``cache=True``), as the other kernels are.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["ANTI_WINDUP_CODES", "exact_loop", "warm_up"]

#: the kernel's code of each anti-windup (:data:`pidpole_core.choices.ANTI_WINDUP`)
ANTI_WINDUP_CODES = {"back-calculation": 1, "conditional": 2, "none": 0}


@numba.njit(cache=True, nogil=True)
def _limit(x, lo, hi):  # type: ignore[no-untyped-def]
    # min(max(x, lo), hi) as Python computes it (a NaN stays NaN)
    if lo > x:
        x = lo
    if hi < x:
        x = hi
    return x


@numba.njit(cache=True, nogil=True)
def exact_loop(  # type: ignore[no-untyped-def]
    phi, g1, g2, gains, b, r, d, lo, hi, M, kick, anti_windup, Tt, h, y, u, u_left
):
    """One experiment (set-point ``r`` weighted by ``b``, disturbance ``d``) into ``y``,
    ``u`` (``u(t_k+)``) and ``u_left`` (``u(t_k-)``); ``kick``: the delayed derivative kick
    of ``dy/dt`` at ``t = L`` (0 for none)."""
    Kp, Ki, Kd = gains[0], gains[1], gains[2]
    x0 = 0.0
    x1 = 0.0
    x2 = 0.0
    y[0] = 0.0
    u[0] = _limit(Kp * b * r, lo, hi)  # e(0+) = r, after the kick
    u_left[0] = 0.0
    for k in range(y.size - 1):
        j = k - M  # the step [t_k, t_k+1] sees u over [t_j, t_j+1]
        if j >= 0:
            v0 = u[j] + d
            v1 = u_left[j + 1] + d
        else:
            v0 = 0.0
            v1 = 0.0
        dv = v1 - v0
        n0 = phi[0, 0] * x0 + phi[0, 1] * x1 + phi[0, 2] * x2
        n1 = phi[1, 0] * x0 + phi[1, 1] * x1 + phi[1, 2] * x2
        n2 = phi[2, 0] * x0 + phi[2, 1] * x1 + phi[2, 2] * x2
        x0 = ((n0 + g1[0, 0] * v0) + g2[0, 0] * dv) + g1[0, 1] * r
        x1 = ((n1 + g1[1, 0] * v0) + g2[1, 0] * dv) + g1[1, 1] * r
        x2 = ((n2 + g1[2, 0] * v0) + g2[2, 0] * dv) + g1[2, 1] * r
        raw = Kp * (b * r - x0) + Ki * x2 - Kd * x1
        held = _limit(raw, lo, hi)
        if held != raw and Ki != 0:  # the actuator saturates: keep the integrator in step
            if anti_windup == 1:
                x2 += h * (held - raw) / (Ki * Tt)
            elif anti_windup == 2 and (r - x0) * (raw - held) * Ki > 0:
                x2 -= h * (r - x0)  # this step's integration drove it further out
            raw = Kp * (b * r - x0) + Ki * x2 - Kd * x1
            held = _limit(raw, lo, hi)
        u_left[k + 1] = held
        if k + 1 == M and kick != 0.0:
            x1 += kick  # the derivative kick, delayed
        y[k + 1] = x0
        u[k + 1] = _limit(Kp * (b * r - x0) + Ki * x2 - Kd * x1, lo, hi)


def warm_up() -> None:
    """Load (or compile) the kernel now (see :func:`pidpole_core.plants.compiled.warm_up`)."""
    eye = np.eye(3)
    g = np.zeros((3, 2))
    out = [np.empty(3) for _ in range(3)]
    exact_loop(eye, g, g, np.ones(3), 1.0, 1.0, 0.0, -np.inf, np.inf, 1, 0.0, 1, 1.0,
               0.1, *out)  # fmt: skip
