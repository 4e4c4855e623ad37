"""The design pipeline: sample, match, test stability, reduce (docs/method.md §6-9).

Work is split by seeded sample blocks (:mod:`pidpole_core.tuning.sampling`) into shards, and the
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

from typing import TYPE_CHECKING

from ..._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .config import (
        DEFAULT_KP_FROM,
        METHOD_OPTIONS,
        POINT_COLUMNS,
        STABILITY_MODES,
        DesignConfig,
    )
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

_EXPORTS = {
    "DEFAULT_KP_FROM": ".config",
    "METHOD_OPTIONS": ".config",
    "DesignConfig": ".config",
    "DesignResult": ".result",
    "POINT_COLUMNS": ".config",
    "ReductionPlan": ".reduction",
    "STABILITY_MODES": ".config",
    "ShardResult": ".shards",
    "ShardSummary": ".reduction",
    "TIMING_KEYS": ".result",
    "design": ".run",
    "design_config": ".run",
    "finish_reduction": ".reduction",
    "in_block_order": ".shards",
    "merge_shards": ".shards",
    "page_blocks": ".points",
    "reduce_shards": ".reduction",
    "reduction_plan": ".reduction",
    "run_design": ".run",
    "sample_shard": ".kernel",
    "stable_points": ".points",
    "stable_points_many": ".points",
    "summarise_shard": ".reduction",
}
install_lazy_exports(__name__, _EXPORTS)

__all__ = [
    "DEFAULT_KP_FROM",
    "METHOD_OPTIONS",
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
