"""pidpole_core: robust PID design for SOPTD processes by dominant pole placement.

Pure numerics (no web, queue or database imports). See shared/spec/method.md for the contract.
"""

from .centroid import robust_centroid
from .delay import exact_margins, exact_stable
from .gains import POLE_TYPES, desired_polynomial, gains, kp_expressions
from .loop import LoopPolynomial, loop_polynomial
from .measures import MEASURE_KEYS, Evaluation, evaluate
from .pade import pade_coefficients, pade_polynomials
from .pipeline import DesignConfig, DesignResult, ShardResult, design, reduce_shards, run_shard
from .plant import SOPTD, test_bench
from .sampling import BLOCK_SIZE, PRESETS, DesignSpace
from .stability import eigen_stable, routh_hurwitz

__version__ = "0.1.0"

__all__ = [
    "BLOCK_SIZE",
    "MEASURE_KEYS",
    "POLE_TYPES",
    "PRESETS",
    "SOPTD",
    "DesignConfig",
    "DesignResult",
    "DesignSpace",
    "Evaluation",
    "LoopPolynomial",
    "ShardResult",
    "design",
    "desired_polynomial",
    "eigen_stable",
    "evaluate",
    "exact_margins",
    "exact_stable",
    "gains",
    "kp_expressions",
    "loop_polynomial",
    "pade_coefficients",
    "pade_polynomials",
    "reduce_shards",
    "robust_centroid",
    "routh_hurwitz",
    "run_shard",
    "test_bench",
]
