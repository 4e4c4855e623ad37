"""Shared test configuration: hypothesis profiles (seeded; more examples under CI=true)."""

from hypothesis import HealthCheck, settings, strategies

from tests.helpers import in_ci

# CI gets more examples; a developer's run stays quick. Both are seeded via derandomize.
settings.register_profile(
    "ci",
    max_examples=200,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev",
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if in_ci() else "dev")

# hypothesis imports its random-strategy module on first use, and that import parses source
# (ast.parse). CPython 3.11.7 can fail such a parse deep inside a long call stack with
# "SystemError: AST constructor recursion depth mismatch" (seen once in the schemathesis
# contract test): resolve the strategy here, at a shallow depth, once per session.
strategies.randoms(use_true_random=True).validate()
