import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.cluster import KMeans

from pidpole_core.tuning.centroid import robust_centroid


def test_single_blob_is_unimodal_and_centroid_is_kmeans_k1():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, size=(3000, 3)) * [3.0, 0.1, 1.0] + [1.0, 0.2, 0.5]
    res = robust_centroid(pts)
    km = KMeans(n_clusters=1, n_init=10, random_state=0).fit(pts)
    np.testing.assert_allclose([res["Kp"], res["Ki"], res["Kd"]], km.cluster_centers_[0], rtol=1e-9)
    assert res["modality"]["k"] == 1
    assert len(res["modes"]) == 1 and res["modes"][0]["largest"]
    d = np.linalg.norm(pts - pts.mean(0), axis=1)
    assert res["median_distance"] == pytest.approx(np.median(d))
    assert res["median_sq_distance"] == pytest.approx(np.median(d**2))


def test_separated_modes_are_all_reported_largest_first():
    rng = np.random.default_rng(2)
    a = rng.normal([0, 0, 0], 0.05, size=(500, 3))
    b = rng.normal([3, 1, 2], 0.05, size=(200, 3))
    c = rng.normal([-3, 2, -1], 0.05, size=(100, 3))
    res = robust_centroid(np.vstack([b, c, a]))
    assert res["modality"]["k"] == 3
    sizes = [m["size"] for m in res["modes"]]
    assert sizes == [500, 200, 100]
    assert [m["largest"] for m in res["modes"]] == [True, False, False]
    np.testing.assert_allclose([res["modes"][0][k] for k in ("Kp", "Ki", "Kd")], a.mean(0))
    assert sum(m["fraction"] for m in res["modes"]) == pytest.approx(1.0)
    # the robust gains stay the overall mean (the paper's k = 1 centroid)
    np.testing.assert_allclose([res["Kp"], res["Ki"], res["Kd"]], np.vstack([a, b, c]).mean(0))


def test_tiny_sets_and_bad_shapes():
    res = robust_centroid(np.array([[1.0, 2.0, 3.0]]))
    assert res["n_stable"] == 1 and res["median_distance"] == 0.0
    with pytest.raises(ValueError):
        robust_centroid(np.empty((0, 3)))
    with pytest.raises(ValueError):
        robust_centroid(np.ones((4, 2)))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 1e12, allow_nan=False), min_size=1, max_size=60),
    st.booleans(),
)
def test_medians_from_one_partition_equal_numpy_bit_for_bit(values, ties):
    from pidpole_core.tuning.centroid import _medians

    d2 = np.array(values + values[:3] if ties else values)
    # the reference is numpy's own median of each array
    assert _medians(d2) == (float(np.median(np.sqrt(d2))), float(np.median(d2)))
