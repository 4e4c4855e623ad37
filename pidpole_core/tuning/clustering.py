"""k-means for the modality check (docs/method.md §9): scikit-learn's algorithm, compiled.

The modality check clusters a few thousand 3-D points nine times per design, ten restarts
each. scikit-learn's ``KMeans`` spends ~1 ms per restart there, most of it in per-call
overhead, which made the check 3x the cost of sampling a 1e5-sample design. This module runs
the same algorithm with numba: greedy k-means++ seeding from the random numbers scikit-learn
draws (taken from numpy's ``RandomState`` in the same order), Lloyd iterations with its
stopping rules and empty-cluster relocation, the restart of least inertia kept as it keeps
it. On the same input it returns scikit-learn's labels and centres
(tests/core/tuning/test_clustering.py compares them) in a fifth of the time.
:func:`silhouette_scores` scores several labellings of one sample computing each pair's
distance once (``sklearn.metrics.silhouette_score``'s values to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike

from .._types import FloatArray, IntArray
from ..exceptions import OptionError

__all__ = ["KMeansFit", "kmeans", "nearest_centre", "silhouette_scores", "warm_up"]


@dataclass(frozen=True)
class KMeansFit:
    """The kept restart: ``labels`` (n,), ``centres`` (k, d), ``inertia``, iterations."""

    labels: IntArray
    centres: FloatArray
    inertia: float
    n_iter: int


@numba.njit(cache=True, nogil=True)
def _sum(a):  # type: ignore[no-untyped-def]
    # eight running sums: one would wait on its own previous addition at every element
    acc = np.zeros(8)
    n8 = a.size - a.size % 8
    for i in range(0, n8, 8):
        for r in range(8):
            acc[r] += a[i + r]
    total = 0.0
    for i in range(n8, a.size):
        total += a[i]
    return total + ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))


@numba.njit(cache=True, nogil=True)
def _to_all(XT, x_sq, p, out):  # type: ignore[no-untyped-def]
    # scikit-learn's _euclidean_distances(X[p], X, squared=True): -2 x.y + |y|^2 + |x|^2,
    # feature by feature over the transposed points so that the loops vectorise
    d, n = XT.shape
    yy = 0.0
    for f in range(d):
        yy += XT[f, p] * XT[f, p]
    out[:] = 0.0
    for f in range(d):
        c, row = XT[f, p], XT[f]
        for i in range(n):
            out[i] += c * row[i]
    for i in range(n):
        out[i] = max(-2.0 * out[i] + yy + x_sq[i], 0.0)


@numba.njit(cache=True, nogil=True)
def _transposed(X):  # type: ignore[no-untyped-def]
    n, d = X.shape
    XT = np.empty((d, n))
    for i in range(n):
        for f in range(d):
            XT[f, i] = X[i, f]
    return XT


@numba.njit(cache=True, nogil=True)
def _search_left(a, v):  # type: ignore[no-untyped-def]
    # numpy.searchsorted(a, v, side="left") on ascending a
    lo, hi = 0, a.size
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True)
def _plusplus(X, x_sq, k, first, draws):  # type: ignore[no-untyped-def]
    """Greedy k-means++ from scikit-learn's draws: ``first`` centre, then ``draws[c - 1]``
    (uniforms, one per local trial) for centre ``c``."""
    n, d = X.shape
    XT = _transposed(X)
    trials = draws.shape[1]
    centres = np.empty((k, d))
    for f in range(d):
        centres[0, f] = X[first, f]
    closest = np.empty(n)
    _to_all(XT, x_sq, first, closest)
    potential = _sum(closest)
    cand = np.empty((trials, n))
    cum = np.empty(n)
    ids = np.empty(trials, np.int64)
    for c in range(1, k):
        total = 0.0
        for i in range(n):  # numpy's cumsum order
            total += closest[i]
            cum[i] = total
        best_t, best_pot = 0, math.inf
        for t in range(trials):
            ids[t] = min(_search_left(cum, draws[c - 1, t] * potential), n - 1)
            _to_all(XT, x_sq, ids[t], cand[t])
            for i in range(n):
                cand[t, i] = min(closest[i], cand[t, i])
            pot = _sum(cand[t])
            if pot < best_pot:
                best_t, best_pot = t, pot
        potential = best_pot
        for i in range(n):
            closest[i] = cand[best_t, i]
        for f in range(d):
            centres[c, f] = X[ids[best_t], f]
    return centres


@numba.njit(cache=True, nogil=True)
def _assign(XT, centres, labels, best, dist):  # type: ignore[no-untyped-def]
    # nearest centre by |c|^2 - 2 x.c, the first of equals (scikit-learn's comparisons);
    # centre by centre over the transposed points, branch-free, so the loops vectorise
    d, n = XT.shape
    for j in range(centres.shape[0]):
        cn = 0.0
        for f in range(d):
            cn += centres[j, f] * centres[j, f]
        for i in range(n):
            dist[i] = 0.0
        for f in range(d):
            c, row = centres[j, f], XT[f]
            for i in range(n):
                dist[i] += row[i] * c
        for i in range(n):
            v = cn + -2.0 * dist[i]
            m = j == 0 or v < best[i]
            best[i] = v if m else best[i]
            labels[i] = j if m else labels[i]


@numba.njit(cache=True, nogil=True)
def _lloyd(X, centres_init, max_iter, tol):  # type: ignore[no-untyped-def]
    n, d = X.shape
    k = centres_init.shape[0]
    XT = _transposed(X)
    best, dist = np.empty(n), np.empty(n)
    centres = np.empty((k, d))
    new = np.zeros((k, d))
    for j in range(k):
        for f in range(d):
            centres[j, f] = centres_init[j, f]
    sums = np.zeros((k, d))  # of the points of each cluster under labels_old
    counts = np.zeros(k)
    weight = np.zeros(k)
    labels = np.empty(n, np.int64)
    labels_old = np.empty(n, np.int64)
    moved = np.empty(n, np.bool_)
    for i in range(n):
        labels[i] = labels_old[i] = -1
    strict = False
    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        _assign(XT, centres, labels, best, dist)
        # the clusters' sums kept up to date by the points that changed cluster (few after
        # the first iterations) instead of summed again
        for i in range(n):
            if labels[i] != labels_old[i]:
                if labels_old[i] >= 0:
                    counts[labels_old[i]] -= 1.0
                    for f in range(d):
                        sums[labels_old[i], f] -= X[i, f]
                counts[labels[i]] += 1.0
                for f in range(d):
                    sums[labels[i], f] += X[i, f]
        for j in range(k):
            weight[j] = counts[j]
            for f in range(d):
                new[j, f] = sums[j, f]
        for i in range(n):
            moved[i] = False
        for e in range(k):  # an empty cluster takes the point farthest from its centre
            if weight[e] != 0.0:
                continue
            far, p = -1.0, 0
            for i in range(n):
                dist_i = 0.0
                for f in range(d):
                    dist_i += (X[i, f] - centres[labels[i], f]) ** 2
                if dist_i > far and not moved[i]:
                    far, p = dist_i, i
            moved[p] = True
            old = labels[p]
            for f in range(d):
                new[old, f] -= X[p, f]
                new[e, f] = X[p, f]
            weight[e] = 1.0
            weight[old] -= 1.0
        shift_tot = 0.0
        for j in range(k):
            if weight[j] > 0:
                alpha = 1.0 / weight[j]
                for f in range(d):
                    new[j, f] *= alpha
            s = 0.0
            for f in range(d):
                s += (new[j, f] - centres[j, f]) ** 2
            shift_tot += math.sqrt(s) ** 2
        centres, new = new, centres
        same = True
        for i in range(n):
            if labels[i] != labels_old[i]:
                same = False
                break
        if same:
            strict = True
            break
        if shift_tot <= tol:
            break
        for i in range(n):
            labels_old[i] = labels[i]
    if not strict:
        _assign(XT, centres, labels, best, dist)
    sq = np.zeros(n)
    for i in range(n):
        for f in range(d):
            sq[i] += (X[i, f] - centres[labels[i], f]) ** 2
    return labels, centres, _sum(sq), n_iter


@numba.njit(cache=True, nogil=True)
def _same_clustering(a, b, k):  # type: ignore[no-untyped-def]
    """scikit-learn's _is_same_clustering: equal up to a permutation of the labels."""
    mapping = np.full(k, -1)
    for i in range(a.size):
        if mapping[a[i]] == -1:
            mapping[a[i]] = b[i]
        elif mapping[a[i]] != b[i]:
            return False
    return True


def kmeans(
    points: ArrayLike,
    k: int,
    *,
    n_init: int = 10,
    random_state: int = 0,
    max_iter: int = 300,
    tol: float = 1e-4,
) -> KMeansFit:
    """k-means with ``n_init`` k-means++ restarts: ``sklearn.cluster.KMeans(k, n_init=n_init,
    random_state=random_state).fit(points)``'s ``labels_``, ``cluster_centers_``, ``inertia_``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> pts = np.vstack([rng.normal(0, 0.1, (50, 3)), rng.normal(3, 0.1, (30, 3))])
    >>> fit = kmeans(pts, 2, random_state=0)
    >>> sorted(np.bincount(fit.labels).tolist())
    [30, 50]
    """
    X = np.array(points, dtype=float, order="C")
    if X.ndim != 2 or X.shape[0] < k or k < 1:
        raise OptionError("points", "must be (n, d) with n >= k >= 1")
    if n_init < 1 or max_iter < 1:
        raise ValueError("n_init and max_iter must be >= 1")
    mean = X.mean(axis=0)
    X -= mean
    x_sq = np.einsum("ij,ij->i", X, X)
    tol_abs = float(np.mean(np.var(X, axis=0)) * tol)
    rs = np.random.RandomState(random_state)
    # the draws of RandomState.choice(n, p=uniform) and of uniform(size=trials), in order
    cdf = np.cumsum(np.ones(X.shape[0]) / X.shape[0])
    cdf /= cdf[-1]
    trials = 2 + int(np.log(k))
    firsts = np.empty(n_init, np.int64)
    draws = np.empty((n_init, k - 1, trials))
    for r in range(n_init):
        firsts[r] = cdf.searchsorted(rs.random_sample(), side="right")
        draws[r] = rs.random_sample((k - 1) * trials).reshape(k - 1, trials)
    labels, centres, inertia, n_iter = _restarts(X, x_sq, k, firsts, draws, max_iter, tol_abs)
    return KMeansFit(labels, centres + mean, float(inertia), int(n_iter))


@numba.njit(cache=True, nogil=True)
def _restarts(X, x_sq, k, firsts, draws, max_iter, tol):  # type: ignore[no-untyped-def]
    # the restart of least inertia, an equal clustering not replacing an earlier one
    best = _lloyd(X, _plusplus(X, x_sq, k, firsts[0], draws[0]), max_iter, tol)
    for r in range(1, firsts.size):
        fit = _lloyd(X, _plusplus(X, x_sq, k, firsts[r], draws[r]), max_iter, tol)
        if fit[2] < best[2] and not _same_clustering(fit[0], best[0], k):
            best = fit
    return best


def nearest_centre(points: ArrayLike, centres: ArrayLike) -> IntArray:
    """The label of the nearest centre of each row (``KMeans.predict``)."""
    X = np.ascontiguousarray(points, dtype=float)
    C = np.ascontiguousarray(centres, dtype=float)
    labels = np.empty(X.shape[0], np.int64)
    _assign(X.T.copy(), C, labels, np.empty(X.shape[0]), np.empty(X.shape[0]))
    return labels


@numba.njit(cache=True, nogil=True)
def _cluster_distance_sums(S, labels, k):  # type: ignore[no-untyped-def]
    # sums[l, i, c]: distance of sample i to the members of cluster c under labelling l.
    # Each pair's distance is computed once (as sklearn's euclidean_distances computes it)
    # and added once per side under the other point's combined labels (l1, l2, ...), one
    # code among k1 k2 ... (24 for k = 2, 3, 4); the per-labelling sums are gathered at the end
    m, d = S.shape
    nq = labels.shape[0]
    sizes = np.ones(nq, np.int64)  # clusters per labelling
    for q in range(nq):
        for i in range(m):
            sizes[q] = max(sizes[q], labels[q, i] + 1)
    codes = 1
    for q in range(nq):
        codes *= sizes[q]
    code = np.zeros(m, np.int64)
    for i in range(m):
        for q in range(nq):
            code[i] = code[i] * sizes[q] + labels[q, i]
    sq = np.zeros(m)
    for i in range(m):
        for f in range(d):
            sq[i] += S[i, f] * S[i, f]
    by_code = np.zeros((m, codes))
    ST = _transposed(S)
    row = np.empty(m)
    acc = np.zeros((4, codes))
    for i in range(m):
        # one row of distances at a time, feature by feature: the loops vectorise
        for j in range(i + 1, m):
            row[j] = 0.0
        for f in range(d):
            c, col = S[i, f], ST[f]
            for j in range(i + 1, m):
                row[j] += c * col[j]
        for j in range(i + 1, m):
            row[j] = math.sqrt(max(-2.0 * row[j] + sq[i] + sq[j], 0.0))
        for r in range(4):  # four interleaved running sums per code: no waiting on one
            for c in range(codes):
                acc[r, c] = 0.0
        ci = code[i]
        for j in range(i + 1, m):
            acc[j & 3, code[j]] += row[j]
            by_code[j, ci] += row[j]
        for c in range(codes):
            by_code[i, c] += (acc[0, c] + acc[1, c]) + (acc[2, c] + acc[3, c])
    sums = np.zeros((nq, m, k))
    for c in range(codes):
        rest = c
        for q in range(nq - 1, -1, -1):  # the code's label under each labelling
            lab = rest % sizes[q]
            rest //= sizes[q]
            for i in range(m):
                sums[q, i, lab] += by_code[i, c]
    return sums


def silhouette_scores(
    points: ArrayLike, labellings: list[IntArray], sample_size: int, random_state: int
) -> list[float]:
    """Mean silhouette of each labelling on one seeded sample of ``sample_size`` rows:
    ``sklearn.metrics.silhouette_score(points, labels, sample_size=, random_state=)`` for
    each (to rounding), every pair's distance computed once for all labellings (nan where
    the sample holds a single cluster, which scikit-learn refuses)."""
    if not labellings:
        return []
    X = np.asarray(points, dtype=float)
    idx = np.random.RandomState(random_state).permutation(X.shape[0])[:sample_size]
    labels = np.ascontiguousarray(np.asarray(labellings)[:, idx], dtype=np.int64)
    k = int(labels.max()) + 1
    sums = _cluster_distance_sums(np.ascontiguousarray(X[idx]), labels, k)
    rows = np.arange(idx.size)
    out = []
    for q, lab in enumerate(labels):
        counts = np.bincount(lab, minlength=k).astype(float)
        if np.count_nonzero(counts) < 2:
            out.append(math.nan)
            continue
        own = counts[lab]
        a = sums[q, rows, lab] / np.maximum(own - 1.0, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            other = sums[q] / counts
        other[rows, lab] = np.inf
        other[:, counts == 0] = np.inf
        b = other.min(axis=1)
        s = np.where(own > 1, (b - a) / np.maximum(a, b), 0.0)
        out.append(float(np.mean(np.nan_to_num(s))))
    return out


def warm_up() -> None:
    """Compile (first use after an installation, ~5 s) or load (~0.3 s) these kernels now."""
    X = np.random.default_rng(0).normal(size=(40, 3))
    fit = kmeans(X, 2, n_init=1)
    nearest_centre(X, fit.centres)
    silhouette_scores(X, [fit.labels], 20, 0)
