"""The iso-performance measures of one controller over many plants at once (docs/method.md §12).

:func:`iso_measures` gives, for arrays of plants, what :func:`pidpole_core.evaluate` gives one
plant for the keys of the iso grids (the paper's 11 measures, ``Ms`` and ``Mt``) on the Padé
loop, batched over the plants instead of one evaluation per grid point:

* stability by the vectorised Routh array;
* H2 norms from the Lyapunov equation of each plant's controllable realisation, solved for
  all plants in one batched linear solve (Kronecker form), after a frequency scaling that
  gives every characteristic polynomial roots of unit geometric mean;
* H-infinity norms by the Boyd–Balakrishnan iteration run in lock-step over all plants and
  systems: the frequencies where ``|H(jw)| = gamma`` are the positive roots of the polynomial
  ``|N(jw)|^2 - gamma^2 |D(jw)|^2`` in ``w^2``, found for the whole batch by batched
  companion eigenvalues; the value returned is attained and certified within ``2e-9``
  relative of the supremum (evaluate polishes further, to ~1e-14);
* the margins and ``Jinfu`` (a time-domain peak) by evaluate's own per-plant code.

tests/core/analysis/test_batch.py checks every key against :func:`evaluate` plant by plant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .._types import FloatArray
from ..exceptions import OptionError
from ..plants.plant import SOPTD
from .lti import realise
from .measures import PAPER_MEASURES, _horizon, _margins, _sup_abs, pade_loop
from .pade import pade_polynomials
from .stability import polynomial_roots, routh_hurwitz

__all__ = ["ISO_MEASURES", "iso_measures"]

#: The measures of the iso grids: the paper's 11 measures plus the sensitivity peaks.
ISO_MEASURES = (*PAPER_MEASURES, "Ms", "Mt")
_RTOL = 1e-9


def _mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Products of batched descending polynomials ``(B, m) x (B, n) -> (B, m + n - 1)``."""
    out = np.zeros((a.shape[0], a.shape[1] + b.shape[1] - 1))
    for j in range(b.shape[1]):
        out[:, j : j + a.shape[1]] += a * b[:, j : j + 1]
    return out


def _pad(a: FloatArray, n: int) -> FloatArray:
    """Left-pad batched descending polynomials to ``n`` coefficients."""
    return np.concatenate([np.zeros((a.shape[0], n - a.shape[1])), a], axis=1)


def _scaled(num: FloatArray, den: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``num/den`` (descending, padded to one length ``n + 1``) made monic and frequency
    scaled, ``s = alpha s~`` with ``alpha`` the geometric mean of the roots' magnitudes."""
    lead = den[:, :1]
    a, b = den / lead, num / lead
    n = a.shape[1] - 1
    alpha = np.abs(a[:, n]) ** (1.0 / n)
    alpha = np.where(np.isfinite(alpha) & (alpha > 0), alpha, 1.0)
    powers = alpha[:, None] ** -np.arange(n + 1)[None, :]
    return b * powers, a * powers, alpha


def _h2(num: FloatArray, den: FloatArray, ok: np.ndarray) -> FloatArray:
    """H2 norms of strictly proper ``num/den`` (``inf`` where not ``ok``)."""
    out = np.full(num.shape[0], math.inf)
    if not ok.any():
        return out
    b, a, alpha = _scaled(num[ok], den[ok])
    m, n = a.shape[0], a.shape[1] - 1
    A = np.zeros((m, n, n))
    A[:, 0, :] = -a[:, 1:]
    A[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    eye = np.eye(n)
    # vec(A P + P A^T) = M vec(P), row-major vec: M[(i,j),(k,l)] = A_ik d_jl + d_ik A_jl
    M = np.einsum("bik,jl->bijkl", A, eye) + np.einsum("ik,bjl->bijkl", eye, A)
    rhs = np.zeros((m, n * n))
    rhs[:, 0] = -1.0  # -B B^T with B = e_1
    P = np.linalg.solve(M.reshape(m, n * n, n * n), rhs[..., None])[..., 0].reshape(m, n, n)
    C = b[:, 1:]
    val = np.einsum("bi,bij,bj->b", C, P, C)
    out[ok] = np.sqrt(np.maximum(val, 0.0) * alpha)
    return out


def _even_square(p: FloatArray) -> FloatArray:
    """``|p(jw)|^2`` as ascending polynomials in ``u = w^2``, from descending ``p``."""
    asc = p[:, ::-1]
    n = asc.shape[1]
    sign = (-1.0) ** np.arange(n)
    prod = _mul(asc[:, ::-1], (asc * sign)[:, ::-1])[:, ::-1]  # p(s) p(-s), ascending
    even = prod[:, 0::2]
    out: FloatArray = even * (-1.0) ** np.arange(even.shape[1])  # s^2 = -u
    return out


def _magnitude(num: FloatArray, den: FloatArray, w: FloatArray) -> FloatArray:
    """``|num(jw)/den(jw)|`` for each row's frequencies ``w`` (B, k) (nan stays nan)."""
    s = 1j * w
    n_val = np.zeros(w.shape, complex)
    d_val = np.zeros(w.shape, complex)
    for i in range(num.shape[1]):
        n_val = n_val * s + num[:, i : i + 1]
        d_val = d_val * s + den[:, i : i + 1]
    out: FloatArray = np.abs(n_val / d_val)
    return out


def _positive_roots(coef: FloatArray) -> FloatArray:
    """Positive real roots of ascending polynomials (B, n + 1), as ``(B, n)`` with nan where
    there is none (ascending per row; none at all where the leading coefficient vanished)."""
    roots = polynomial_roots(coef)
    scale = np.maximum(1.0, np.abs(roots))
    with np.errstate(invalid="ignore"):
        real = (np.abs(roots.imag) <= 1e-7 * scale) & (roots.real > 0)
    return np.sort(np.where(real, roots.real, np.nan), axis=1)


def _hinf(num: FloatArray, den: FloatArray, poles: np.ndarray, ok: np.ndarray) -> FloatArray:
    """H-infinity norms of proper ``num/den`` (``inf`` where not ``ok``); ``poles`` are the
    roots of ``den``, giving the starting lower bound as in
    :func:`pidpole_core.analysis.lti.hinf_norm`."""
    out = np.full(num.shape[0], math.inf)
    if not ok.any():
        return out
    b, a, alpha = _scaled(num[ok], den[ok])
    lam = poles[ok] / alpha[:, None]
    cands = np.concatenate([np.zeros((lam.shape[0], 1)), np.abs(lam.imag), np.abs(lam)], axis=1)
    glb = np.nanmax(_magnitude(b, a, cands), axis=1)
    glb = np.maximum(glb, np.abs(b[:, 0]))  # the feedthrough, reached at w -> inf
    nn, dd = _even_square(b), _even_square(a)
    active = np.ones(glb.shape, bool)
    for _ in range(60):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        gamma = (1.0 + 2.0 * _RTOL) * glb[idx]
        coef = nn[idx] - gamma[:, None] ** 2 * dd[idx]
        u = _positive_roots(coef)
        w = np.sqrt(u)
        mids = 0.5 * (w[:, :-1] + w[:, 1:])
        mags = _magnitude(b[idx], a[idx], np.where(np.isnan(mids), 0.0, mids))
        mags = np.where(np.isnan(mids), -np.inf, mags)
        best = mags.max(axis=1) if mags.shape[1] else np.full(idx.size, -np.inf)
        better = best > glb[idx]
        glb[idx[better]] = best[better]
        active[idx[~better]] = False
    out[ok] = glb
    return out


def iso_measures(
    K: ArrayLike,
    L: ArrayLike,
    T: ArrayLike,
    zeta: ArrayLike,
    gains: Sequence[float],
    pade_order: int = 3,
    measures: Sequence[str] = ISO_MEASURES,
) -> dict[str, FloatArray]:
    """The iso-grid ``measures`` (default :data:`ISO_MEASURES`, the only keys known) and
    ``stable`` of the PID ``gains`` on each SOPTD plant ``(K, L, T, zeta)`` (broadcast
    arrays), with the Padé-``pade_order`` delay.

    Equals ``evaluate(plant, gains, pade_order, exact=False)`` plant by plant (H-infinity
    norms within 2e-9 relative, the rest to rounding); unstable plants hold ``inf`` norms and
    their margins.

    Examples
    --------
    >>> from pidpole_core import evaluate, test_bench
    >>> g = test_bench()["G5"]
    >>> out = iso_measures([g.K] * 2, [g.L, 2 * g.L], [g.T] * 2, [g.zeta] * 2, (0.5, 0.3, 0.2))
    >>> out["stable"].tolist()
    [True, True]
    >>> bool(abs(out["Ms"][0] - evaluate(g, (0.5, 0.3, 0.2), exact=False)["Ms"]) < 1e-8)
    True
    """
    from threadpoolctl import threadpool_limits

    unknown = [m for m in measures if m not in ISO_MEASURES]
    if unknown:
        raise ValueError(f"unknown measure {unknown[0]!r}: one of {', '.join(ISO_MEASURES)}")
    try:
        pid = tuple(float(g) for g in gains)
    except (TypeError, ValueError):
        raise OptionError("gains", "must be three numbers (Kp, Ki, Kd)") from None
    if len(pid) != 3 or not all(math.isfinite(g) for g in pid):
        raise OptionError("gains", "must be three finite numbers (Kp, Ki, Kd)")
    # thousands of tiny LAPACK calls: BLAS threads only add wake-ups (up to 16 ms an expm
    # on this 2-core machine, against 25 us on one thread)
    with threadpool_limits(1):
        return _iso_measures(K, L, T, zeta, pid, pade_order, set(measures))


def _iso_measures(
    K: ArrayLike,
    L: ArrayLike,
    T: ArrayLike,
    zeta: ArrayLike,
    gains: Sequence[float],
    pade_order: int,
    wanted: set[str],
) -> dict[str, FloatArray]:
    Kb, Lb, Tb, zb = (
        np.asarray(v, dtype=float).ravel() for v in np.broadcast_arrays(K, L, T, zeta)
    )
    Kp, Ki, Kd = (float(g) for g in gains)
    size = Kb.size
    plants = [SOPTD(float(Kb[i]), float(Lb[i]), float(Tb[i]), float(zb[i])) for i in range(size)]
    pade = [pade_polynomials(Li, pade_order) for Li in Lb]
    Np = np.array([p[0][::-1] for p in pade])  # descending
    Dp = np.array([p[1][::-1] for p in pade])
    w = 1.0 / Tb
    P = np.stack([np.ones(size), 2.0 * zb * w, w * w], axis=1)
    Nc = np.tile([Kd, Kp, Ki], (size, 1))
    PDp = _mul(P, Dp)
    num = Kb[:, None] * _mul(Nc, Np)
    den = np.concatenate([PDp, np.zeros((size, 1))], axis=1)  # s P Dp
    width = den.shape[1]
    delta = den + _pad(num, width)
    stable = routh_hurwitz(delta, ascending=False) & (Ki * Kb != 0)
    poles = polynomial_roots(delta, ascending=False)

    systems = {  # numerators over delta: S/s (set-point error), Sd/s (load), T, S
        "e": _pad(PDp, width),
        "d": _pad(Kb[:, None] * Np, width),
        "n": _pad(num, width),
        "s": den,
    }
    out: dict[str, FloatArray] = {"stable": stable}
    for key in ("e", "d", "n"):
        if f"J2{key}" in wanted:
            out[f"J2{key}"] = _h2(systems[key], delta, stable)
        if f"Jinf{key}" in wanted or (key == "n" and "Mt" in wanted):
            out[f"Jinf{key}"] = _hinf(systems[key], delta, poles, stable)
    if "Ms" in wanted:
        out["Ms"] = _hinf(systems["s"], delta, poles, stable)
    if "Mt" in wanted:
        out["Mt"] = out["Jinfn"]
    # the control signal after a set-point step (less its kick and, for J2u, final value)
    s_delta = np.concatenate([delta, np.zeros((size, 1))], axis=1)
    f_num = _pad(_mul(Nc, PDp), width + 1) - Kd * s_delta
    if "J2u" in wanted:
        u_inf = 1.0 / (Kb * Tb * Tb)
        h_num = f_num - u_inf[:, None] * _pad(delta, width + 1)  # divisible by s
        out["J2u"] = _h2(_pad(h_num[:, :-1], width), delta, stable)
    if wanted & {"Gm", "Pm", "wgc"}:
        margins = np.array(
            [_margins(pade_loop(p, (Kp, Ki, Kd), pade_order)) for p in plants]
        ).reshape(size, 3)
        out["Gm"], out["Pm"], out["wgc"] = margins.T
    if "Jinfu" in wanted:
        jinfu = np.full(size, math.inf)
        for i in np.flatnonzero(stable):
            jinfu[i] = _sup_abs(realise(f_num[i], s_delta[i]), _horizon(delta[i]))
        out["Jinfu"] = jinfu
    out = {k: v for k, v in out.items() if k in wanted or k == "stable"}
    return out
