"""``design()``: the whole pipeline in one process (the service runs the same steps)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from ...plants.plant import SOPTD
from ..matching import POLE_TYPES
from ..sampling import DesignSpace, n_blocks, split_blocks
from .config import DEFAULT_KP_FROM, METHOD_OPTIONS, DesignConfig
from .kernel import sample_shard
from .reduction import reduce_shards
from .result import DesignResult

__all__ = ["design", "design_config", "run_design"]


def design_config(
    plant: SOPTD,
    samples: int,
    seed: int,
    *,
    space: DesignSpace | None = None,
    preset: str | None = None,
    **options: Any,
) -> DesignConfig:
    """The :class:`DesignConfig` of :func:`design`'s keyword arguments (the same meaning):
    ``options`` are the method's (:data:`~pidpole_core.tuning.pipeline.config.METHOD_OPTIONS`);
    ``pole_types`` and ``kp_from`` may also be comma-separated text (``"real,mixed"``)."""
    unknown = sorted(set(options) - set(METHOD_OPTIONS))
    if unknown:
        raise TypeError(f"unknown design options: {', '.join(unknown)}")
    if space is not None and preset is not None:
        raise ValueError("give either space or preset, not both")
    if space is None:
        space = DesignSpace.preset(preset or "stated")
    return DesignConfig(plant=plant, samples=samples, seed=seed, space=space, **options)


def run_design(
    config: DesignConfig,
    shards: int = 1,
    progress: Callable[[int, int], None] | None = None,
    threads: int = 1,
    kernel: str = "auto",
    stage: Callable[[str], None] | None = None,
) -> DesignResult:
    """Sample ``config`` in ``shards`` parts one after another and reduce them.

    The result depends neither on ``shards`` nor on ``threads`` (blocks sampled side by side)
    nor on ``kernel`` (:func:`~pidpole_core.tuning.pipeline.kernel.resolve_kernel`).
    ``progress(blocks_done, blocks_total)`` is called after each block, ``stage(name)`` as
    each step of the reduction starts
    (:func:`~pidpole_core.tuning.pipeline.reduction.reduce_shards`).
    """
    start = time.perf_counter()
    total = n_blocks(config.samples)
    done = 0

    def tick(k: int) -> None:
        nonlocal done
        done += k
        if progress is not None:
            progress(done, total)

    results = [
        sample_shard(config, a, b, tick, kernel=kernel, threads=threads)
        for a, b in split_blocks(config.samples, shards)
    ]
    return reduce_shards(config, results, elapsed=lambda: time.perf_counter() - start, stage=stage)


def design(
    plant: SOPTD,
    samples: int,
    seed: int,
    *,
    space: DesignSpace | None = None,
    preset: str | None = None,
    pole_types: Sequence[str] = POLE_TYPES,
    kp_from: Sequence[str] = DEFAULT_KP_FROM,
    formulas: str = "derived",
    pade_order: int = 3,
    stability_pade_order: int | None = None,
    shards: int = 1,
    random_state: int = 0,
    stability: str = "pade",
    max_ms: float | None = None,
    min_pm: float | None = None,
    box_scale: str = "absolute",
    progress: Callable[[int, int], None] | None = None,
    threads: int = 1,
    stage: Callable[[str], None] | None = None,
) -> DesignResult:
    """Robust PID design for ``plant`` by Monte Carlo dominant pole placement.

    Parameters
    ----------
    plant : SOPTD
        The process (``L > 0``).
    samples, seed : int
        Number of Monte Carlo samples of ``(m, zeta_cl, omega_cl)`` and their seed.
    space, preset : DesignSpace or str, optional
        The sampled box; ``preset`` is ``"stated"`` (default) or ``"published"``. Give one.
    pole_types, kp_from : sequence of str
        Designs to evaluate: pole types x Kp expressions (default 3 x 4 = 12).
    formulas : {"derived", "printed"}
        Coefficient-matching variant (docs/method.md §6).
    pade_order, stability_pade_order : int
        Design order of the Padé model and the order used for the stability test
        (default: the design order).
    shards : int
        Evaluate the blocks in this many parts one after another; never changes the result.
    random_state : int
        Seed of the clustering (k-means restarts, silhouette subsample).
    stability : {"pade", "exact"}
        Count a sample as stable by Routh on the Padé loop (default, the paper's convention) or
        with the exact delay (argument principle, :func:`pidpole_core.analysis.delay.exact_stable`).
    max_ms, min_pm : float, optional
        Robustness targets with the true delay: keep only the stabilising samples whose loop
        has a peak sensitivity ``Ms <= max_ms`` and a phase margin ``Pm >= min_pm`` degrees
        (docs/method.md §19). The robust controller is the centroid of the kept set, or the
        kept point nearest it when the centroid misses a target (``robust_source``).
    box_scale : {"absolute", "plant"}
        The unit of the box's ``omega_cl``: rad/s (default, the paper's convention), or
        ``1/tau_s`` with ``tau_s`` the plant's time scale
        (:attr:`~pidpole_core.tuning.pipeline.config.DesignConfig.time_scale`), which makes
        the design time-stretch invariant (a plant ``a`` times slower gets the same stable
        counts and the gains ``Kp, Ki / a, Kd a``; docs/method.md §8).
    progress : callable, optional
        ``progress(blocks_done, blocks_total)`` after each block.
    stage : callable, optional
        ``stage(name)`` as each step of the reduction after the sampling starts (the points'
        summaries, then the modality check and the measures of each pole type).
    threads : int
        Sample this many blocks side by side (the compiled kernel and numpy release the GIL);
        never changes the result.

    Returns
    -------
    DesignResult

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> res = design(test_bench()["G5"], samples=20000, seed=1, preset="published")
    >>> doc = res.to_dict()
    >>> sorted(doc["counts"]) == ["complex", "mixed", "real"]
    True
    >>> res.selected["real"] in ("s1", "s2", "s3", "s4")
    True
    """
    # the method's options are this function's keyword arguments of the same names
    options = {name: value for name, value in locals().items() if name in METHOD_OPTIONS}
    config = design_config(plant, samples, seed, space=space, preset=preset, **options)
    return run_design(config, shards, progress, threads=threads, stage=stage)
