"""The design pipeline: sample, match, test stability, reduce (docs/method.md §6-9).

Work is split by seeded sample blocks (:mod:`pidpole_core.sampling`) into shards, and the
reduction into one summary per shard, so a distributed service runs almost all of it in
parallel and no split changes a bit of the result. One module per concern:

* :mod:`.config` -- :class:`DesignConfig`, what determines a result;
* :mod:`.kernel` -- :func:`sample_shard`, the hot loop (gains, loop polynomial, Routh);
* :mod:`.shards` -- :class:`ShardResult`, its storage format, :func:`merge_shards`;
* :mod:`.points` -- stable points regenerated from the seed and the masks;
* :mod:`.reduction` -- :func:`reduction_plan`, :func:`summarise_shard`,
  :func:`finish_reduction`;
* :mod:`.result` -- :class:`DesignResult` and its document;
* :mod:`.run` -- :func:`design`, the pipeline in one process.
"""

from .config import DEFAULT_KP_FROM, POINT_COLUMNS, STABILITY_MODES, DesignConfig
from .kernel import sample_shard
from .points import page_blocks, stable_points, stable_points_many
from .reduction import (
    ReductionPlan,
    ShardSummary,
    finish_reduction,
    reduce_shards,
    reduction_plan,
    summarise_shard,
)
from .result import TIMING_KEYS, DesignResult
from .run import design, design_config, run_design
from .shards import ShardResult, in_block_order, merge_shards

__all__ = [
    "DEFAULT_KP_FROM",
    "POINT_COLUMNS",
    "STABILITY_MODES",
    "TIMING_KEYS",
    "DesignConfig",
    "DesignResult",
    "ReductionPlan",
    "ShardResult",
    "ShardSummary",
    "design",
    "design_config",
    "finish_reduction",
    "in_block_order",
    "merge_shards",
    "page_blocks",
    "reduce_shards",
    "reduction_plan",
    "run_design",
    "sample_shard",
    "stable_points",
    "stable_points_many",
    "summarise_shard",
]
