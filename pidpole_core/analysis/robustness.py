"""Robustness of fixed gains to plant perturbation (docs/method.md §12).

``L``, ``T`` and ``zeta`` (``K`` fixed) are perturbed together, each uniformly in
``[p (1 - d), p (1 + d)]``, ``n_plants`` seeded plants per level ``d``. Stability of all the
perturbed loops is decided at once: the Padé loop polynomials are built coefficient-wise for
arrays of plants and tested by the vectorised Routh array; the exact-delay test is vectorised
over plants too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._types import BoolArray, FloatArray
from ..exceptions import OptionError
from ..plants.plant import SOPTD
from ..tuning.matching import _polymul
from .batch import ISO_MEASURES, iso_measures
from .delay import exact_stable_params
from .pade import pade_polynomials
from .stability import _routh_columns

__all__ = [
    "DEFAULT_LEVELS",
    "iso_peaks",
    "iso_performance",
    "max_allowable_perturbation",
    "perturbed_plants",
]

#: 5 % steps; d = 1 would allow T = 0 or zeta = 0.
DEFAULT_LEVELS = tuple(round(0.05 * k, 2) for k in range(1, 20))
PAIRS = (("L", "T"), ("L", "zeta"), ("T", "zeta"))
Gains = tuple[float, float, float]


def perturbed_plants(
    plant: SOPTD, d: float, n: int, seed: int, level_index: int = 0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Arrays ``(L, T, zeta)`` of ``n`` perturbed plants, seeded per level."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(level_index),)))
    f = rng.uniform(1.0 - d, 1.0 + d, size=(3, int(n)))
    return plant.L * f[0], plant.T * f[1], plant.zeta * f[2]


def _pade_stable_many(
    K: float, L: FloatArray, T: FloatArray, zeta: FloatArray, gains: Gains, order: int
) -> BoolArray:
    """Routh stability of the Padé loop for arrays of plants, one gain triple."""
    Kp, Ki, Kd = gains
    w = 1.0 / T
    coeffs = np.stack([np.abs(pade_polynomials(1.0, order)[1])])[0]  # N/D at L = 1, ascending
    powers = [L**k for k in range(order + 1)]
    den = [coeffs[k] * powers[k] for k in range(order + 1)]
    num = [(-1.0) ** k * den[k] for k in range(order + 1)]
    s_p = [np.zeros_like(L), w * w, 2.0 * zeta * w, np.ones_like(L)]  # s P(s), ascending
    a = _polymul(s_p, den)
    nc = [Ki + 0.0 * L, Kp + 0.0 * L, Kd + 0.0 * L]
    b = _polymul(nc, num)
    n = len(a)
    cols = [a[j] + K * (b[j] if j < len(b) else 0.0) for j in range(n)]
    return _routh_columns([np.asarray(c, dtype=float) for c in cols])


def max_allowable_perturbation(
    plant: SOPTD,
    gains: Sequence[float],
    *,
    levels: Sequence[float] = DEFAULT_LEVELS,
    n_plants: int = 1000,
    seed: int = 0,
    pade_order: int = 3,
) -> dict[str, Any]:
    """Largest perturbation level ``d`` for which every perturbed loop is stable.

    Both criteria are reported: ``pade`` (the paper's convention, Padé of ``pade_order``) and
    ``exact`` (true delay). A level counts only if it and every smaller level pass (a scan in
    5 % steps from below). Stable loops have finite measures, so stability is the criterion.

    Returns
    -------
    dict
        ``levels``, per criterion the stable fraction per level and ``max_allowable``
        (``0.0`` when even the first level fails), ``n_plants``, ``seed``.

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> r = max_allowable_perturbation(test_bench()["G5"], (0.5, 0.3, 0.2), n_plants=200)
    >>> 0.0 <= r["pade"]["max_allowable"] <= 0.95
    True
    """
    Kp, Ki, Kd = (float(g) for g in gains)
    if not all(math.isfinite(g) for g in (Kp, Ki, Kd)):
        raise OptionError("gains", "must be finite")
    steps = [float(d) for d in levels]
    if any(not (0 < d < 1) for d in steps):
        raise ValueError("perturbation levels must lie in (0, 1)")
    if int(n_plants) < 1:
        raise OptionError("n_plants", "must be >= 1")
    result: dict[str, Any] = {"levels": steps, "n_plants": int(n_plants), "seed": int(seed)}
    fractions: dict[str, list[float]] = {"pade": [], "exact": []}
    for i, d in enumerate(steps):
        L, T, zeta = perturbed_plants(plant, d, n_plants, seed, i)
        pade = _pade_stable_many(plant.K, L, T, zeta, (Kp, Ki, Kd), pade_order)
        exact = exact_stable_params(plant.K, L, 1.0 / T, zeta, Kp, Ki, Kd)
        fractions["pade"].append(float(pade.mean()))
        fractions["exact"].append(float(exact.mean()))
    for key, frac in fractions.items():
        best = 0.0
        for d, f in zip(steps, frac, strict=True):
            if f < 1.0:
                break
            best = d
        result[key] = {"stable_fraction": frac, "max_allowable": best}
    result["pade"]["pade_order"] = int(pade_order)
    return result


def _iso_grid(
    plant: SOPTD,
    gains: Sequence[float],
    d: float,
    n: int,
    pairs: Sequence[tuple[str, str]],
    pade_order: int,
    keys: Sequence[str],
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    if not (0 < d < 1):
        raise OptionError("d", "must lie in (0, 1)")
    total, done = len(pairs) * n * n, 0
    out: dict[str, Any] = {"d": float(d), "n": int(n), "pairs": {}}
    nominal = {"L": plant.L, "T": plant.T, "zeta": plant.zeta}
    for a, b in pairs:
        xa = np.linspace(nominal[a] * (1 - d), nominal[a] * (1 + d), n)
        xb = np.linspace(nominal[b] * (1 - d), nominal[b] * (1 + d), n)
        params = {k: np.full((n, n), v) for k, v in nominal.items()}
        params[a] = np.broadcast_to(xa[None, :], (n, n))
        params[b] = np.broadcast_to(xb[:, None], (n, n))
        # the whole grid of the pair in one batch; grids[m][j, i] is (xa[i], xb[j])
        values = iso_measures(
            plant.K, params["L"], params["T"], params["zeta"], gains, pade_order, keys
        )
        grids = {m: values[m].reshape(n, n) for m in (*keys, "stable")}
        out["pairs"][f"{a},{b}"] = {a: xa, b: xb, "x": a, "y": b, "grids": grids}
        done += n * n
        if progress is not None:
            progress(done, total)
    return out


def iso_performance(
    plant: SOPTD,
    gains: Sequence[float],
    *,
    d: float = 0.5,
    n: int = 11,
    pairs: Sequence[tuple[str, str]] = PAIRS,
    pade_order: int = 3,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """The paper's 11 measures (and Ms, Mt) on ``n x n`` grids over pairs of parameters.

    For each pair, the two parameters sweep ``[p (1 - d), p (1 + d)]`` with the third at its
    nominal value. Unstable grid points hold ``inf`` norms (see :func:`evaluate`). Each pair's
    grid is one batch (:func:`pidpole_core.analysis.batch.iso_measures`);
    ``progress(cells_done, cells_total)`` is called after each pair.
    """
    return _iso_grid(plant, gains, d, n, pairs, pade_order, ISO_MEASURES, progress)


def iso_peaks(
    plant: SOPTD,
    gains: Sequence[float],
    *,
    d: float = 0.5,
    n: int = 11,
    pairs: Sequence[tuple[str, str]] = PAIRS,
    pade_order: int = 3,
    measures: Sequence[str] = ("Ms", "Mt"),
) -> dict[str, Any]:
    """Like :func:`iso_performance` for the sensitivity peaks ``Ms`` and/or ``Mt`` only
    (several times cheaper: no H2 norms, margins or time responses)."""
    peaks = tuple(measures)
    if not peaks or any(m not in ("Ms", "Mt") for m in peaks):
        raise OptionError("measures", "must name Ms and/or Mt")
    return _iso_grid(plant, gains, d, n, pairs, pade_order, peaks)
