"""Text helpers shared by the library's and the service's error messages."""

from __future__ import annotations

__all__ = ["short"]


def short(value: object, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters: error messages never echo a large input.

    >>> short("x" * 100, 10)
    "'xxxxxx..."
    """
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
