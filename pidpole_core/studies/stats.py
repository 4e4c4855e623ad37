"""Hypothesis tests on the stable sets across groups (docs/method.md §14).

Groups are plant x pole type; the variables of a stable point are its gains and its design
specification. Four families of tests:

* :func:`manova_oneway` — one-way MANOVA across groups (statsmodels' ``MANOVA``).
* :func:`manova_repeated` — the repeated-measures MANOVA as the paper reports it, computed here
  from the formulas of §14: within-subject contrasts ``C`` (``p - 1`` columns orthogonal to the
  constant), hypotheses ``A B C = D`` on the intercept and on the group effect of a
  cell-means model ``Y = X B``.
* :func:`kruskal_bonferroni` — Kruskal–Wallis per variable (scipy), Bonferroni-adjusted.
* :func:`ks_normality` — Kolmogorov–Smirnov test of each standardised variable against the
  standard normal (parameters estimated from the data, as the paper does; this makes the test
  conservative — Lilliefors' correction is not applied).

F approximations follow SAS (the same as statsmodels): Wilks by Rao, Pillai and Roy's upper
bound by the usual ``s, m, n`` formulas, Hotelling–Lawley by McKeon when ``n > 0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import OptionError

__all__ = [
    "MANOVA_STATS",
    "VARIABLES",
    "hypothesis_tests",
    "kruskal_bonferroni",
    "ks_normality",
    "manova_oneway",
    "manova_repeated",
    "multivariate_statistics",
]

#: Variables of a stable point, in the paper's order (zc = zeta_cl, wc = omega_cl).
VARIABLES = ("Kp", "Ki", "Kd", "zeta_cl", "omega_cl", "m")
MANOVA_STATS = ("pillai", "wilks", "hotelling", "roy")
_SM_NAMES = {
    "pillai": "Pillai's trace",
    "wilks": "Wilks' lambda",
    "hotelling": "Hotelling-Lawley trace",
    "roy": "Roy's greatest root",
}


def _check(Y: ArrayLike, groups: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2:
        raise OptionError("Y", "must be a 2-D array (observations x variables)")
    labels, codes = np.unique(np.asarray(groups), return_inverse=True)
    if codes.shape[0] != Y.shape[0]:
        raise OptionError("groups", "must have one label per row of Y")
    if not np.all(np.isfinite(Y)):
        raise OptionError("Y", "must be finite")
    if labels.size < 2:
        raise ValueError("at least two groups are needed")
    if Y.shape[0] - labels.size < Y.shape[1]:
        raise ValueError("too few observations for the number of groups and variables")
    return Y, labels, codes


def multivariate_statistics(Qh: np.ndarray, Qe: np.ndarray, q: int, dfe: int) -> dict[str, Any]:
    """The four statistics of hypothesis and error SSCP matrices with their F approximations.

    ``q`` is the rank of the hypothesis, ``dfe`` the error degrees of freedom and
    ``p = Qe.shape[0]`` the number of (transformed) responses.
    """
    from scipy import stats as sps

    p = Qe.shape[0]
    lam = np.linalg.eigvals(np.linalg.solve(Qe, Qh)).real  # eigenvalues of Qe^-1 Qh
    lam = np.clip(np.sort(lam)[::-1], 0.0, None)
    V = float(np.trace(Qh @ np.linalg.inv(Qh + Qe)))
    Lam = float(np.linalg.det(Qe) / np.linalg.det(Qh + Qe))
    U = float(np.trace(np.linalg.solve(Qe, Qh)))
    Theta = float(lam[0])
    s = min(p, q)
    m = (abs(p - q) - 1) / 2
    n = (dfe - p - 1) / 2
    out = {}

    df1 = s * (2 * m + s + 1)
    df2 = s * (2 * n + s + 1)
    out["pillai"] = (V, df2 / df1 * V / (s - V), df1, df2)

    r = dfe - (p - q + 1) / 2
    u = (p * q - 2) / 4
    t = np.sqrt((p * p * q * q - 4) / (p * p + q * q - 5)) if p * p + q * q - 5 > 0 else 1.0
    df1, df2 = p * q, r * t - 2 * u
    root = Lam ** (1 / t)
    out["wilks"] = (Lam, (1 - root) / root * df2 / df1, df1, df2)

    if n > 0:
        b = (p + 2 * n) * (q + 2 * n) / (2 * (2 * n + 1) * (n - 1))
        df1, df2 = p * q, 4 + (p * q + 2) / (b - 1)
        c = (df2 - 2) / (2 * n)
        F = df2 / df1 * U / c
    else:
        df1, df2 = s * (2 * m + s + 1), s * (s * n + 1)
        F = df2 / df1 / s * U
    out["hotelling"] = (U, F, df1, df2)

    big = max(p, q)
    df1, df2 = big, dfe - big + q
    out["roy"] = (Theta, df2 / df1 * Theta, df1, df2)
    return {
        name: {
            "value": float(value),
            "F": float(F),
            "df1": float(d1),
            "df2": float(d2),
            "p": float(sps.f.sf(F, d1, d2)),
        }
        for name, (value, F, d1, d2) in out.items()
    }


def _helmert(p: int) -> np.ndarray:
    """``p x (p - 1)`` orthonormal contrasts: each column sums to zero."""
    C = np.zeros((p, p - 1))
    for j in range(1, p):
        C[:j, j - 1] = 1.0
        C[j, j - 1] = -j
        C[:, j - 1] /= np.linalg.norm(C[:, j - 1])
    return C


def manova_repeated(
    Y: ArrayLike, groups: ArrayLike, contrast: np.ndarray | None = None
) -> dict[str, Any]:
    """Repeated-measures MANOVA of docs/method.md §14 (own implementation of the formulas).

    Cell-means model ``Y = X B`` (``X`` one-hot in the groups, ``B`` the group means), within
    contrasts ``C`` (default: orthonormal Helmert, ``p - 1`` columns; the statistics do not
    depend on the basis), ``D = 0``::

        R = Y - X B,  Qe = C' R'R C,  T = A B C - D,  Z = A (X'X)^-1 A',  Qh = T' Z^-1 T

    ``A`` is ``(1/g) 1'`` for the intercept (the unweighted mean of the group means, as with
    effect coding) and the ``g - 1`` differences to the last group for the group effect.

    Returns
    -------
    dict
        ``{"intercept": {stat: {...}}, "group": {stat: {...}}}`` with stats pillai, wilks,
        hotelling, roy, each ``value, F, df1, df2, p``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> Y = rng.normal(size=(270, 6))
    >>> g = np.repeat(np.arange(27), 10)
    >>> res = manova_repeated(Y, g)
    >>> res["intercept"]["pillai"]["df1"], res["group"]["pillai"]["df1"]
    (5.0, 130.0)
    """
    Y, labels, codes = _check(Y, groups)
    n, p = Y.shape
    g = labels.size
    C = _helmert(p) if contrast is None else np.asarray(contrast, dtype=float)
    if C.shape[0] != p:
        raise OptionError("contrast", f"must have {p} rows")
    counts = np.bincount(codes, minlength=g).astype(float)
    B = np.zeros((g, p))
    np.add.at(B, codes, Y)
    B /= counts[:, None]  # (X'X)^-1 X'Y with X one-hot
    R = Y - B[codes]
    Qe = C.T @ (R.T @ R) @ C
    dfe = n - g
    xtx_inv = np.diag(1.0 / counts)
    hypotheses = {
        "intercept": np.full((1, g), 1.0 / g),
        "group": np.hstack([np.eye(g - 1), -np.ones((g - 1, 1))]),
    }
    out = {}
    for name, A in hypotheses.items():
        T = A @ B @ C
        Z = A @ xtx_inv @ A.T
        Qh = T.T @ np.linalg.solve(Z, T)
        out[name] = multivariate_statistics(Qh, Qe, int(np.linalg.matrix_rank(Z)), dfe)
    return out


def manova_oneway(
    Y: ArrayLike, groups: ArrayLike, names: Sequence[str] | None = None
) -> dict[str, Any]:
    """One-way MANOVA across groups with statsmodels: ``{stat: {value, F, df1, df2, p}}``."""
    import pandas as pd
    from statsmodels.multivariate.manova import MANOVA
    from threadpoolctl import threadpool_limits

    Y, labels, codes = _check(Y, groups)
    names = list(names) if names is not None else [f"y{i}" for i in range(Y.shape[1])]
    exog = pd.get_dummies(pd.Categorical(codes), prefix="g", drop_first=True, dtype=float)
    exog.insert(0, "Intercept", 1.0)
    L = np.hstack([np.zeros((labels.size - 1, 1)), np.eye(labels.size - 1)])
    # one BLAS thread: a multi-threaded reduction rounds differently from run to run, and the
    # same study must give the same document in-process and on a worker
    with threadpool_limits(1):
        fit = MANOVA(pd.DataFrame(Y, columns=names), exog)
        table = fit.mv_test([("group", L)]).results["group"]["stat"]
    return {
        key: {
            "value": float(table.loc[sm, "Value"]),
            "F": float(table.loc[sm, "F Value"]),
            "df1": float(table.loc[sm, "Num DF"]),
            "df2": float(table.loc[sm, "Den DF"]),
            "p": float(table.loc[sm, "Pr > F"]),
        }
        for key, sm in _SM_NAMES.items()
    }


def kruskal_bonferroni(Y: ArrayLike, groups: ArrayLike, names: Sequence[str]) -> dict[str, Any]:
    """Kruskal–Wallis H per variable; ``p_bonferroni = min(1, p * number of variables)``."""
    from scipy import stats as sps  # scipy.stats costs ~0.3 s to import: only when used

    Y, labels, codes = _check(Y, groups)
    out = {}
    for j, name in enumerate(names):
        h, p = sps.kruskal(*(Y[codes == k, j] for k in range(labels.size)))
        out[name] = {"chi2": float(h), "p": float(p), "p_bonferroni": min(1.0, p * len(names))}
    return out


def ks_normality(Y: ArrayLike, names: Sequence[str]) -> dict[str, Any]:
    """One-sample Kolmogorov–Smirnov test of each standardised variable against N(0, 1)."""
    from scipy import stats as sps

    Y = np.asarray(Y, dtype=float)
    out = {}
    for j, name in enumerate(names):
        col = Y[:, j]
        sd = col.std(ddof=1)
        z = (col - col.mean()) / sd if sd > 0 else col - col.mean()
        res = sps.kstest(z, "norm")
        out[name] = {"statistic": float(res.statistic), "p": float(res.pvalue), "n": int(col.size)}
    return out


def hypothesis_tests(
    Y: ArrayLike, groups: ArrayLike, names: Sequence[str] = VARIABLES
) -> dict[str, Any]:
    """All §14 tests: ``{"manova", "manova_repeated", "kruskal", "ks", "groups", "n"}``."""
    Y, labels, _ = _check(Y, groups)
    return {
        "variables": list(names),
        "groups": int(labels.size),
        "n": int(Y.shape[0]),
        "manova": manova_oneway(Y, groups, names),
        "manova_repeated": manova_repeated(Y, groups),
        "kruskal": kruskal_bonferroni(Y, groups, names),
        "ks": ks_normality(Y, names),
    }
