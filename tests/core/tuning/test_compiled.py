"""The compiled kernel gives the numpy path's results bit for bit (issue 14): the numpy path is
the reference, over random plants, boxes, seeds, design and stability orders; threads never
change a number either."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pidpole_core import SOPTD, design, test_bench
from pidpole_core.analysis.loop import loop_polynomial
from pidpole_core.tuning.matching import kp_expressions
from pidpole_core.tuning.pipeline import design_config, sample_shard, stable_points
from pidpole_core.tuning.pipeline import kernel as kernel_module
from pidpole_core.tuning.pipeline.compiled import BlockStage, _module, block_gains, cache_dir
from pidpole_core.tuning.pipeline.kernel import _design_gains, _monic, resolve_kernel
from pidpole_core.tuning.sampling import (
    BLOCK_SIZE,
    DesignSpace,
    block_samples,
    block_streams,
    block_uniforms,
    n_blocks,
)


def same_shards(a, b, designs) -> None:
    for key in designs:
        assert np.array_equal(a.block_counts[key], b.block_counts[key]), key
        assert np.array_equal(a.block_sums[key], b.block_sums[key]), key  # bits: no tolerance
        assert all(np.array_equal(x, y) for x, y in zip(a.masks[key], b.masks[key], strict=True))
        for x, y in zip(a.positions[key], b.positions[key], strict=True):  # kept when sparse
            assert (x is None) == (y is None), key
            assert x is None or np.array_equal(x, y), key
        for packed, count in zip(a.masks[key], a.block_counts[key], strict=True):
            assert int(np.unpackbits(packed).sum()) == count, key  # padding bits are zeros


plants = st.builds(
    SOPTD,
    K=st.floats(0.01, 20) | st.floats(-20, -0.01),
    L=st.floats(0.05, 12),
    T=st.floats(0.05, 8),
    zeta=st.floats(0.1, 5),
)


@st.composite
def boxes(draw):
    def rng(lo, hi):
        a = draw(st.floats(lo, hi))
        return a, a + draw(st.floats(0.01, hi))

    return DesignSpace(m=rng(0.0, 12.0), zeta_cl=rng(0.05, 3.0), omega_cl=rng(0.01, 3.0))


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    plant=plants,
    space=boxes(),
    seed=st.integers(0, 2**32),
    order=st.sampled_from([1, 2, 3, 4, 6]),
    check=st.sampled_from([None, 2, 3, 5]),
    samples=st.integers(1, BLOCK_SIZE + 5000),
)
def test_the_compiled_kernel_equals_the_numpy_path(plant, space, seed, order, check, samples):
    cfg = design_config(plant, samples, seed, space=space, pade_order=order,
                        stability_pade_order=check, kp_from=kp_expressions(order))  # fmt: skip
    blocks = n_blocks(samples)
    numpy_path = sample_shard(cfg, 0, blocks, kernel="numpy")
    compiled = sample_shard(cfg, 0, blocks, kernel="numba")
    same_shards(numpy_path, compiled, cfg.designs)
    # the gains themselves, every candidate, stable or not (inf and nan included)
    loop = _monic(loop_polynomial(plant, order))
    specs = block_samples(space, seed, 0, samples)
    for pt in cfg.pole_types:
        a = _design_gains(cfg, loop, pt, specs, cfg.kp_from, "numpy")
        b = block_gains(loop, order, pt, specs, cfg.kp_from)
        for x, y in zip((a[1], a[2], *a[0].values()), (b[1], b[2], *b[0].values()), strict=True):
            assert np.array_equal(x, y, equal_nan=True)


def test_the_bench_designs_and_their_points_are_identical_with_either_kernel(monkeypatch):
    for name in ("G1", "G5", "G9"):
        cfg = design_config(test_bench()[name], 3 * BLOCK_SIZE + 17, 4, preset="published")
        a = sample_shard(cfg, 0, 4, kernel="numpy")
        b = sample_shard(cfg, 0, 4, kernel="numba")
        same_shards(a, b, cfg.designs)
        key = ("real", "s1")
        monkeypatch.setenv("PIDPOLE_KERNEL", "numpy")
        pa = stable_points(cfg, a.masks[key], *key)
        monkeypatch.setenv("PIDPOLE_KERNEL", "numba")
        pb = stable_points(cfg, a.masks[key], *key)
        assert np.array_equal(pa, pb)


def test_the_exact_delay_test_is_identical_with_compiled_gains():
    cfg = design_config(test_bench()["G5"], BLOCK_SIZE // 4, 2, preset="published",
                        stability="exact")  # fmt: skip
    same_shards(sample_shard(cfg, 0, 1, kernel="numpy"), sample_shard(cfg, 0, 1, kernel="numba"),
                cfg.designs)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, 3 * 16384 + 300),
    scale=st.integers(0, 8),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_compiled_sums_are_numpys_pairwise_sums(n, scale, seed):
    # the reference is numpy's own sum (what the numpy path calls), at every length around
    # its 8-term unrolling and 128-term blocks; terms of mixed signs and magnitudes
    rng = np.random.default_rng(seed)
    a = rng.standard_normal(n) * 10.0 ** rng.integers(-scale - 3, scale + 3, n)
    mod = _module(3, 3)
    assert 0.0 + mod._pairwise(a, 0, n) == a.sum()
    if n > 10:
        assert 0.0 + mod._pairwise(a, 5, n - 10) == a[5 : n - 5].sum()


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    space=boxes(),
    seed=st.integers(0, 2**63) | st.integers(2**64 - 2, 2**128),
    block=st.integers(0, 2**20) | st.just(2**63),
    n=st.integers(0, 700) | st.just(BLOCK_SIZE),
)
def test_the_compiled_draws_are_numpys_generator(space, seed, block, n):
    # the reference is numpy's PCG64 itself (Generator.random of the block's generator):
    # the three streams of block_streams stepped in compiled code give its doubles, scaled
    # to the box as block_samples scales them
    out = np.full((3, n), np.nan)
    states, jump = block_streams(seed, block)
    _module(3, 3).draw_block(states, jump, space.lows, space.widths, out)
    assert np.array_equal(out, block_samples(space, seed, block, block * BLOCK_SIZE + n))
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(block,)))
    u = rng.random(3 * n).reshape(n, 3)
    assert np.array_equal(u, block_uniforms(seed, block, np.empty((n, 3))))
    assert np.array_equal(out, space.lows[:, None] + space.widths[:, None] * u.T)


def test_the_stage_refuses_outputs_it_would_overrun():
    # the compiled code writes the caller's arrays unchecked: a short or mistyped one is an
    # error before it runs
    loop = _monic(loop_polynomial(test_bench()["G5"], 3))
    stage = BlockStage(loop, loop, 3, 3, np.zeros(3), np.ones(3), ("s1", "s2"), 4096)
    specs = stage.draw(block_streams(1, 0), 100)
    good = np.empty(2, np.int64), np.empty((2, 3)), np.empty((2, 13), np.uint8)
    stage.run("real", specs, *good)
    for bad in (
        (np.empty(1, np.int64), good[1], good[2]),
        (good[0], np.empty((2, 2)), good[2]),
        (good[0], good[1], np.empty((2, 12), np.uint8)),
        (good[0], good[1], np.empty((2, 13), np.int8)),
        (good[0].astype(np.int32), good[1], good[2]),
    ):
        with pytest.raises(ValueError, match="outputs for 2 Kp candidates and 100 samples"):
            stage.run("real", specs, *bad)


def test_the_compiled_stage_is_the_chunked_path_on_a_partial_and_sparse_block():
    # a last block of 8k + 3 samples (padding bits, the words beyond it in a reused buffer
    # from a larger block) and a plant where most designs keep < 1/16 of the samples (sparse
    # positions): the compiled stage equals the numpy path; then the chunked compiled path
    # (robustness targets keep it) equals the numpy path with the same targets
    for samples in (2 * BLOCK_SIZE + 8 * 1001 + 3, 7):
        cfg = design_config(test_bench()["G9"], samples, 3, preset="published")
        blocks = n_blocks(samples)
        numpy_path = sample_shard(cfg, 0, blocks, kernel="numpy")
        same_shards(numpy_path, sample_shard(cfg, 0, blocks, kernel="numba"), cfg.designs)
        if samples > BLOCK_SIZE:
            kept = sample_shard(cfg, 0, 1).positions.values()
            assert any(p is not None for ps in kept for p in ps)
    cfg = design_config(test_bench()["G5"], 5000, 3, preset="published", max_ms=2.0)
    same_shards(sample_shard(cfg, 0, 1, kernel="numpy"), sample_shard(cfg, 0, 1, kernel="numba"),
                cfg.designs)  # fmt: skip


def test_a_short_last_block_and_an_empty_one_need_no_second_compilation():
    # a thread's buffers from a full block, then the short last block: its samples are a
    # C-contiguous view, so each compiled function keeps one version; a block past the
    # samples is empty on either path, also in the larger buffers the thread kept
    cfg = design_config(test_bench()["G5"], BLOCK_SIZE + 5, 3, preset="published")
    same_shards(sample_shard(cfg, 0, 2, kernel="numpy"), sample_shard(cfg, 0, 2, kernel="numba"),
                cfg.designs)  # fmt: skip
    module = _module(cfg.pade_order, cfg.pade_order)
    for name in ("draw_block", "stage_complex", "stage_real", "stage_mixed"):
        assert len(getattr(module, name).signatures) == 1, name
    small = design_config(test_bench()["G5"], 10, 3, preset="published")
    same_shards(sample_shard(small, 0, 2, kernel="numpy"),
                sample_shard(small, 0, 2, kernel="numba"), small.designs)  # fmt: skip


@pytest.mark.parametrize("threads", [2, 3])
def test_threads_never_change_a_number(threads):
    cfg = design_config(test_bench()["G7"], 5 * BLOCK_SIZE + 3, 9, preset="published")
    one = sample_shard(cfg, 0, n_blocks(cfg.samples))
    many = sample_shard(cfg, 0, n_blocks(cfg.samples), threads=threads)
    same_shards(one, many, cfg.designs)
    for a, b in zip(one.positions["real", "s1"], many.positions["real", "s1"], strict=True):
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            assert np.array_equal(a, b)
    serial = design(test_bench()["G7"], 2 * BLOCK_SIZE, 9, preset="published").to_dict()
    threaded = design(test_bench()["G7"], 2 * BLOCK_SIZE, 9, preset="published",
                      threads=threads).to_dict()  # fmt: skip
    serial.pop("timing"), threaded.pop("timing")
    assert serial == threaded


def test_the_kernel_choice():
    cfg = design_config(test_bench()["G5"], 1000, 1, preset="published")
    assert resolve_kernel(cfg) == "numba" and resolve_kernel(cfg, "numpy") == "numpy"
    printed = design_config(test_bench()["G5"], 1000, 1, preset="published", formulas="printed")
    assert resolve_kernel(printed, "numba") == "numpy"  # the misprints keep the numpy path
    with pytest.raises(ValueError, match="kernel must be"):
        resolve_kernel(cfg, "fortran")
    with pytest.raises(ValueError, match="threads must be"):
        sample_shard(cfg, 0, 1, threads=0)


def test_the_generated_kernels_are_cached_where_configured(tmp_path, monkeypatch):
    import pidpole_core.tuning.pipeline.compiled as compiled

    monkeypatch.setenv("PIDPOLE_KERNEL_CACHE", str(tmp_path / "kernels"))
    assert cache_dir() == tmp_path / "kernels"
    compiled._module.cache_clear()
    try:
        cfg = design_config(test_bench()["G5"], 5000, 1, preset="published")
        a = sample_shard(cfg, 0, 1, kernel="numba")
        written = list((tmp_path / "kernels").glob("pidpole_kernel_r3_c3_*.py"))
        assert len(written) == 1 and "do not edit" in written[0].read_text()
        same_shards(a, kernel_module.sample_shard(cfg, 0, 1, kernel="numpy"), cfg.designs)
    finally:
        compiled._module.cache_clear()
