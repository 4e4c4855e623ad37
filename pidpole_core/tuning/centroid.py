"""Robust centroid of a stable set and its modality (docs/method.md §9)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..exceptions import OptionError

__all__ = [
    "centroid_from_summary",
    "robust_centroid",
    "sq_distances",
    "sq_norms",
    "subsample_indices",
]

#: Silhouette above which a k > 1 clustering is taken as real structure ("strong" in
#: Kaufman & Rousseeuw's scale); a single convex blob cut by k-means scores well below it.
SILHOUETTE_THRESHOLD = 0.7
MODALITY_SUBSAMPLE = 3000
_SILHOUETTE_SAMPLE = 1000


def sq_norms(dev: np.ndarray) -> np.ndarray:
    """Squared norms of the rows of ``dev`` (n, 3), summed in a fixed order per row, so a
    row's value never depends on the array it is part of."""
    out: np.ndarray = dev[:, 0] * dev[:, 0] + dev[:, 1] * dev[:, 1] + dev[:, 2] * dev[:, 2]
    return out


def sq_distances(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Squared distances of the rows of ``points`` (n, 3) to ``centre`` (:func:`sq_norms`)."""
    return sq_norms(points - centre)


def subsample_indices(n: int, random_state: int) -> np.ndarray:
    """Indices (in draw order) of the rows the modality check clusters: all rows when there
    are at most :data:`MODALITY_SUBSAMPLE`, else a seeded draw without replacement."""
    if n <= MODALITY_SUBSAMPLE:
        return np.arange(n)
    return np.random.default_rng(random_state).choice(n, MODALITY_SUBSAMPLE, replace=False)


def _medians(d2: np.ndarray) -> tuple[float, float]:
    """``(np.median(np.sqrt(d2)), np.median(d2))`` from one partition: ``sqrt`` keeps the
    order, so both medians come from the same middle elements, combined as numpy does."""
    d2 = np.asarray(d2, dtype=float)
    n = d2.shape[0]
    if n == 0 or np.isnan(d2).any():
        return float(np.median(np.sqrt(d2))), float(np.median(d2))
    k = n // 2
    if n % 2:
        mid = np.partition(d2, k)[k : k + 1]
    else:
        mid = np.partition(d2, [k - 1, k])[k - 1 : k + 1]
    return float(np.mean(np.sqrt(mid))), float(np.mean(mid))


def _summary(centre: np.ndarray, size: int, d2: np.ndarray) -> dict[str, Any]:
    median_distance, median_sq_distance = _medians(d2)
    return {
        "Kp": float(centre[0]),
        "Ki": float(centre[1]),
        "Kd": float(centre[2]),
        "size": int(size),
        "median_distance": median_distance,
        "median_sq_distance": median_sq_distance,
    }


def _cluster_summary(points: np.ndarray, centre: np.ndarray) -> dict[str, Any]:
    return _summary(centre, points.shape[0], sq_distances(points, centre))


def robust_centroid(
    points: np.ndarray,
    *,
    max_modes: int = 4,
    n_init: int = 10,
    random_state: int = 0,
) -> dict[str, Any]:
    """Centroid of the stable gains and a modality check over ``k = 1..max_modes``.

    The robust gains are the k-means centroid with ``k = 1``, which is exactly the mean.
    Modality: k-means (``n_init`` restarts; scikit-learn's algorithm, compiled in
    :mod:`pidpole_core.tuning.clustering`) on standardised gains for ``k = 2..max_modes``, scored
    by the
    silhouette on a seeded subsample; the stable set is called multimodal when
    the best silhouette exceeds :data:`SILHOUETTE_THRESHOLD`, and then every mode is reported
    (centroid, size, median distance, median squared distance), the largest marked.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Stable ``(Kp, Ki, Kd)``.

    Returns
    -------
    dict
        ``Kp, Ki, Kd, n_stable, median_distance, median_sq_distance, modes, modality``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> two = np.vstack([rng.normal(0, 0.1, (300, 3)), rng.normal(5, 0.1, (100, 3))])
    >>> res = robust_centroid(two)
    >>> res["modality"]["k"], [m["size"] for m in res["modes"]]
    (2, [300, 100])
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise OptionError("points", "must have shape (n, 3)")
    n = pts.shape[0]
    if n == 0:
        raise ValueError("no stable points")
    centre = pts.mean(axis=0)
    sub = pts[subsample_indices(n, random_state)]
    return centroid_from_summary(
        n,
        centre,
        sq_distances(pts, centre),
        pts.std(axis=0),
        sub,
        lambda: pts,
        max_modes=max_modes,
        n_init=n_init,
        random_state=random_state,
    )


def centroid_from_summary(
    n: int,
    centre: np.ndarray,
    d2: np.ndarray,
    scale: np.ndarray,
    subsample: np.ndarray,
    points: Callable[[], np.ndarray],
    *,
    max_modes: int = 4,
    n_init: int = 10,
    random_state: int = 0,
) -> dict[str, Any]:
    """:func:`robust_centroid` from what a distributed reduction gathers.

    ``centre`` is the mean of the ``n`` stable gains, ``d2`` their squared distances to it
    (any order), ``scale`` their standard deviation per gain, ``subsample`` the rows at
    :func:`subsample_indices` (in that order). ``points()`` returns every stable row; it is
    called only when the set is multimodal (the modes' summaries need every member).
    """
    from .clustering import kmeans, nearest_centre, silhouette_scores

    mean = np.asarray(centre, dtype=float)
    whole = _summary(mean, n, d2)
    result = {
        "Kp": whole["Kp"],
        "Ki": whole["Ki"],
        "Kd": whole["Kd"],
        "n_stable": n,
        "median_distance": whole["median_distance"],
        "median_sq_distance": whole["median_sq_distance"],
    }
    unit = np.array(scale, dtype=float)
    unit[unit == 0] = 1.0
    sub = (np.asarray(subsample, dtype=float) - mean) / unit
    fits = {}
    for k in range(2, max_modes + 1):
        if sub.shape[0] < 10 * k:
            break
        fit = kmeans(sub, k, n_init=n_init, random_state=random_state)
        if len(np.unique(fit.labels)) >= 2:
            fits[k] = fit
    size = min(_SILHOUETTE_SAMPLE, sub.shape[0])
    values = silhouette_scores(sub, [f.labels for f in fits.values()], size, random_state)
    scores: dict[str, float] = {}
    best_k, best_score, best_fit = 1, -1.0, None
    for (k, fit), score in zip(fits.items(), values, strict=True):
        if not np.isfinite(score):
            continue  # one cluster only in the silhouette's sample
        scores[str(k)] = score
        if score > best_score:
            best_k, best_score, best_fit = k, score, fit
    modes: list[dict[str, Any]] = []
    if best_fit is not None and best_score > SILHOUETTE_THRESHOLD:
        pts = np.asarray(points(), dtype=float)
        labels = nearest_centre((pts - mean) / unit, best_fit.centres)
        for label in range(best_k):
            member = pts[labels == label]
            if member.shape[0]:
                modes.append(_cluster_summary(member, member.mean(axis=0)))
        modes.sort(key=lambda mode: -mode["size"])
    else:
        best_k = 1
        modes.append(whole)
    for i, mode in enumerate(modes):
        mode["fraction"] = mode["size"] / n
        mode["largest"] = i == 0
    result["modes"] = modes
    result["modality"] = {"k": best_k, "silhouette": scores, "threshold": SILHOUETTE_THRESHOLD}
    return result
