import os

from hypothesis import HealthCheck, settings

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
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def require(condition: bool, reason: str) -> None:
    """Skip a test whose service or tool is missing; in CI (CI=true) that is a failure."""
    import pytest

    if condition:
        return
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"required in CI: {reason}")
    pytest.skip(reason)
