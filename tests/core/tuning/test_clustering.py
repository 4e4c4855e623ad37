"""pidpole_core.tuning.clustering against scikit-learn (the reference it replaces in the modality
check).

The documents must stay the same: the modality check's labels, its silhouettes (to rounding)
and every mode come out as they did with ``sklearn.cluster.KMeans(k, n_init=10)`` and
``sklearn.metrics.silhouette_score``. Stated tolerance: identical labels, centres to 1e-9
relative, silhouettes to 1e-12 absolute.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.cluster import KMeans
from sklearn.metrics import silhouette_score
from threadpoolctl import threadpool_limits

from pidpole_core import design, test_bench
from pidpole_core.tuning.centroid import SILHOUETTE_THRESHOLD, robust_centroid
from pidpole_core.tuning.clustering import kmeans, nearest_centre, silhouette_scores


def _mixture(rng: np.random.Generator) -> np.ndarray:
    modes = int(rng.integers(1, 5))
    return np.vstack(
        [
            rng.normal(
                rng.uniform(-5, 5, 3), rng.uniform(0.1, 2.0), (int(rng.integers(20, 1500)), 3)
            )
            for _ in range(modes)
        ]
    )


def _design_subsamples() -> list[np.ndarray]:
    # the standardised stable gains the modality check clusters, from bench designs
    out = []
    for name in ("G1", "G3", "G5", "G9"):
        res = design(test_bench()[name], 100_000, 2, preset="published")
        for rows in res.points.values():
            g = rows[:, 3:]
            out.append(((g - g.mean(0)) / g.std(0))[:3000])
    return out


def _same_as_sklearn(X: np.ndarray, k: int, seed: int) -> None:
    with threadpool_limits(1):
        ref = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(X)
    fit = kmeans(X, k, random_state=seed)
    np.testing.assert_array_equal(fit.labels, ref.labels_)
    np.testing.assert_allclose(fit.centres, ref.cluster_centers_, rtol=1e-9, atol=1e-12)
    assert fit.inertia == pytest.approx(ref.inertia_, rel=1e-9)
    np.testing.assert_array_equal(nearest_centre(X, fit.centres), ref.predict(X))


@pytest.mark.parametrize("case", range(24))
def test_kmeans_equals_sklearn_on_gaussian_mixtures(case):
    X = _mixture(np.random.default_rng(case))
    for k in (2, 3, 4):
        _same_as_sklearn(X, k, seed=case)


def test_kmeans_equals_sklearn_on_design_stable_sets():
    subsamples = _design_subsamples()
    assert len(subsamples) == 12
    for i, X in enumerate(subsamples):
        for k in (2, 3, 4):
            _same_as_sklearn(X, k, seed=i)


def test_silhouettes_equal_sklearn():
    rng = np.random.default_rng(7)
    for case in range(12):
        X = _mixture(rng)
        labellings = [kmeans(X, k, random_state=case).labels for k in (2, 3, 4)]
        size = min(1000, X.shape[0])
        mine = silhouette_scores(X, labellings, size, case)
        ref = [silhouette_score(X, lab, sample_size=size, random_state=case) for lab in labellings]
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-12)


def test_silhouette_of_a_sample_holding_one_cluster_is_nan():
    X = np.vstack([np.zeros((50, 3)), np.ones((1, 3))])
    labels = np.r_[np.zeros(50, int), [1]]
    # a sample of 10 rows that (with this seed) misses the single point of cluster 1
    idx = np.random.RandomState(0).permutation(51)[:10]
    assert 50 not in idx
    assert np.isnan(silhouette_scores(X, [labels], 10, 0)[0])


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(12, 400),
    k=st.integers(1, 4),
    seed=st.integers(0, 2**31 - 1),
    scale=st.floats(1e-3, 1e3),
)
def test_kmeans_invariants(n, k, seed, scale):
    X = np.random.default_rng(seed).normal(size=(n, 3)) * scale
    fit = kmeans(X, k, random_state=seed % 1000)
    assert fit.labels.shape == (n,) and set(np.unique(fit.labels)) <= set(range(k))
    # each point is labelled with its nearest centre and the inertia is theirs
    d2 = ((X[:, None, :] - fit.centres[None]) ** 2).sum(-1)
    assert np.all(d2[np.arange(n), fit.labels] <= d2.min(axis=1) * (1 + 1e-9) + 1e-12 * scale**2)
    assert fit.inertia == pytest.approx(d2[np.arange(n), fit.labels].sum(), rel=1e-9)
    # the same seed, the same fit; the input is not modified
    before = X.copy()
    again = kmeans(X, k, random_state=seed % 1000)
    np.testing.assert_array_equal(again.labels, fit.labels)
    np.testing.assert_array_equal(X, before)


def test_modality_check_decides_as_with_sklearn():
    # the whole check against one built from scikit-learn as the check used to be
    rng = np.random.default_rng(3)
    for X in [_mixture(rng) for _ in range(6)] + _design_subsamples()[:4]:
        res = robust_centroid(X, random_state=5)
        scale = X.std(axis=0)
        Z = (X - X.mean(0)) / scale
        idx = (
            np.random.default_rng(5).choice(len(X), 3000, replace=False) if len(X) > 3000 else None
        )
        sub = Z if idx is None else Z[idx]
        ref: dict[str, float] = {}
        with threadpool_limits(1):
            for k in (2, 3, 4):
                if sub.shape[0] < 10 * k:
                    break
                lab = KMeans(n_clusters=k, n_init=10, random_state=5).fit(sub).labels_
                ref[str(k)] = silhouette_score(
                    sub, lab, sample_size=min(1000, len(sub)), random_state=5
                )
        assert res["modality"]["silhouette"].keys() == ref.keys()
        for key, v in ref.items():
            assert res["modality"]["silhouette"][key] == pytest.approx(v, abs=1e-12)
        best = max(ref.values(), default=-1.0)
        top = max(ref.items(), key=lambda kv: kv[1])[0] if ref else "1"
        expected_k = int(top) if best > SILHOUETTE_THRESHOLD else 1
        assert res["modality"]["k"] == expected_k


def test_bad_input():
    with pytest.raises(ValueError):
        kmeans(np.zeros((3, 3)), 4)
    with pytest.raises(ValueError):
        kmeans(np.zeros(5), 2)
    with pytest.raises(ValueError):
        kmeans(np.zeros((5, 3)), 2, n_init=0)
