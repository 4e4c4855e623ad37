"""The design pipeline: sharding invariance, counts against brute force, the result document."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pidpole_core.sampling as sampling
from pidpole_core import (
    PRESETS,
    DesignConfig,
    DesignSpace,
    ShardResult,
    design,
    eigen_stable,
    gains,
    loop_polynomial,
    reduce_shards,
    run_shard,
    test_bench,
)
from pidpole_core.sampling import block_samples, n_blocks, split_blocks

BENCH = test_bench()


def _same(a, b):
    da, db = a.to_dict(), b.to_dict()
    da.pop("timing"), db.pop("timing")
    assert da == db


def test_shards_1_and_7_identical_at_the_real_block_size():
    g = BENCH["G9"]
    samples = 8 * sampling.BLOCK_SIZE + 123  # 9 blocks, last one partial
    one = design(g, samples, seed=3, preset="published", shards=1)
    seven = design(g, samples, seed=3, preset="published", shards=7)
    _same(one, seven)
    assert one.counts == seven.counts
    assert sum(one.counts.values()) > 0


@settings(max_examples=15)
@given(
    seed=st.integers(0, 2**32),
    samples=st.integers(1, 5000),
    shards=st.integers(2, 9),
    name=st.sampled_from(sorted(BENCH)),
)
def test_sharding_never_changes_the_result(seed, samples, shards, name):
    # small blocks so that few samples make many blocks (the contract is per block)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sampling, "BLOCK_SIZE", 512)
        one = design(BENCH[name], samples, seed, preset="published", shards=1)
        many = design(BENCH[name], samples, seed, preset="published", shards=shards)
    _same(one, many)


def test_samples_depend_only_on_seed_and_index(monkeypatch):
    monkeypatch.setattr(sampling, "BLOCK_SIZE", 100)
    space = PRESETS["stated"]
    full = np.hstack([block_samples(space, 9, b, 1000) for b in range(n_blocks(1000))])
    shorter = np.hstack([block_samples(space, 9, b, 650) for b in range(n_blocks(650))])
    np.testing.assert_array_equal(full[:, :650], shorter)
    assert not np.array_equal(block_samples(space, 9, 0, 1000), block_samples(space, 9, 1, 1000))
    for shards in (1, 3, 10, 20):
        edges = split_blocks(1000, shards)
        assert edges[0][0] == 0 and edges[-1][1] == 10
        assert all(a[1] == b[0] for a, b in itertools.pairwise(edges))


@pytest.mark.parametrize("name", ["G2", "G5", "G9"])
@pytest.mark.parametrize("formulas", ["derived", "printed"])
def test_counts_equal_a_brute_force_eigenvalue_count(name, formulas):
    g = BENCH[name]
    samples, seed = 3000, 11
    res = design(g, samples, seed, preset="published", formulas=formulas)
    m, zc, wc = block_samples(PRESETS["published"], seed, 0, samples)
    lp = loop_polynomial(g, 3)
    for (pt, kf), count in res.counts.items():
        Kp, Ki, Kd = gains(g, m, zc, wc, pole_type=pt, kp_from=kf, formulas=formulas)
        stable = eigen_stable(lp.coefficients(Kp, Ki, Kd))
        assert count == int(stable.sum()), (pt, kf)
        pts = res.stable_points(pt, kf)
        want = np.c_[Kp, Ki, Kd][stable]
        scale = np.abs(np.c_[Kp, Ki, Kd]).max(axis=0)  # Kp can cancel to ~0
        assert np.all(np.abs(pts[:, 3:] - want) <= 1e-12 * scale)
        np.testing.assert_allclose(pts[:, :3], np.c_[m, zc, wc][stable], rtol=0)


def test_stability_at_another_pade_order_is_counted_with_that_order():
    g = BENCH["G5"]
    res = design(g, 2000, 5, preset="published", eval_pade_order=7)
    m, zc, wc = block_samples(PRESETS["published"], 5, 0, 2000)
    lp7 = loop_polynomial(g, 7)
    Kp, Ki, Kd = gains(g, m, zc, wc, pole_type="real", kp_from="s2")
    assert res.counts["real", "s2"] == int(eigen_stable(lp7.coefficients(Kp, Ki, Kd)).sum())


def test_robust_gains_are_the_mean_of_the_selected_stable_set():
    res = design(BENCH["G4"], 50000, 2, preset="published")
    for pt in ("complex", "real", "mixed"):
        best = res.selected[pt]
        assert res.counts[pt, best] == max(res.counts[pt, kf] for kf in ("s1", "s2", "s3", "s4"))
        pts = res.stable_points(pt)[:, 3:]
        robust = res.robust[pt]
        np.testing.assert_allclose([robust["Kp"], robust["Ki"], robust["Kd"]], pts.mean(0))
        d = np.linalg.norm(pts - pts.mean(0), axis=1)
        assert robust["median_distance"] == pytest.approx(np.median(d))
        assert robust["median_sq_distance"] == pytest.approx(np.median(d**2))
        assert robust["n_stable"] == len(pts)


def test_published_box_holds_more_stable_samples_than_the_stated_one():
    # method.md §8: most stabilising samples have omega_cl < 1
    stated = design(BENCH["G5"], 20000, 1, preset="stated")
    published = design(BENCH["G5"], 20000, 1, preset="published")
    assert sum(published.counts.values()) > 3 * sum(stated.counts.values())


def test_result_document_has_the_documented_keys():
    doc = design(BENCH["G1"], 5000, 0, preset="published").to_dict()
    for key in (
        "plant",
        "design_space",
        "samples",
        "seed",
        "pade_order",
        "formulas",
        "counts",
        "selected",
        "robust",
        "timing",
    ):
        assert key in doc
    assert doc["plant"] == {
        "name": "G1",
        "K": 1 / 9,
        "L": 1.0,
        "T": 3.0,
        "zeta": pytest.approx(0.4),
    }
    assert doc["design_space"] == {"m": [0.0, 10.0], "zeta_cl": [0.0, 5.0], "omega_cl": [0.0, 10.0]}
    assert set(doc["counts"]) == {"complex", "real", "mixed"}
    assert set(doc["counts"]["real"]) == {"s1", "s2", "s3", "s4"}
    assert set(doc["timing"]) == {"sampling_s", "clustering_s", "total_s"}
    for pt, robust in doc["robust"].items():
        assert robust is None or {
            "Kp",
            "Ki",
            "Kd",
            "n_stable",
            "median_distance",
            "median_sq_distance",
            "modes",
        } <= set(robust), pt


def test_no_stable_sample_gives_null_robust_entries():
    doc = design(BENCH["G8"], 2000, 0, preset="stated").to_dict()
    assert doc["counts"]["real"] == {"s1": 0, "s2": 0, "s3": 0, "s4": 0}
    assert doc["selected"]["real"] is None and doc["robust"]["real"] is None


def test_shard_results_round_trip_through_arrays():
    cfg = DesignConfig(BENCH["G5"], 3 * sampling.BLOCK_SIZE + 7, 4, PRESETS["published"])
    parts = [run_shard(cfg, a, b) for a, b in split_blocks(cfg.samples, 2)]
    back = [ShardResult.from_arrays(p.to_arrays(), cfg.samples) for p in parts]
    _same(reduce_shards(cfg, parts), reduce_shards(cfg, back))
    with pytest.raises(ValueError, match="cover"):
        reduce_shards(cfg, parts[:1])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"samples": 0}, "samples must be >= 1"),
        ({"seed": -1}, "seed"),
        ({"pole_types": ["real", "bogus"]}, "pole_types"),
        ({"kp_from": ["s9"]}, "kp_from"),
        ({"formulas": "printed", "pade_order": 4}, "order 3"),
        ({"preset": "wide"}, "preset"),
    ],
)
def test_design_rejects_bad_arguments(kwargs, message):
    args = {"samples": 100, "seed": 0} | kwargs
    with pytest.raises(ValueError, match=message):
        design(BENCH["G1"], args.pop("samples"), args.pop("seed"), **args)


@pytest.mark.parametrize("bad", [(1, float("nan")), (5, 1), (-1, 2), ("a", 2)])
def test_design_space_rejects_bad_ranges(bad):
    with pytest.raises(ValueError):
        DesignSpace(m=bad)
